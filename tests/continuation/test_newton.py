"""Damped Newton solver and equilibria: convergence order, damping, failures as status."""
import math

import numpy as np
import pytest

from railhunt.continuation.equilibria import find_equilibrium
from railhunt.continuation.newton import ConvergenceError, NewtonSettings, newton
from railhunt.continuation.problem import Problem


def test_quadratic_convergence_constant_sqrt2():
    # Newton on F(z) = z^2 - 2: e_{k+1} / e_k^2 -> F''/(2F') = 1/(2 sqrt 2), and with
    # r = F(z) ~ 2 sqrt2 e this gives r_{k+1} / r_k^2 -> 1/8 exactly in the limit.
    res = newton(lambda z: z**2 - 2.0, lambda z: np.array([[2.0 * z[0]]]), np.array([3.0]),
                 NewtonSettings(tol=1e-15, damping=False))
    assert res.converged and res.status == "converged"
    assert res.z[0] == pytest.approx(math.sqrt(2.0), abs=4e-16)
    h = res.history
    assert res.iterations == h.size - 1 and res.residual_norm == h[-1]
    ratios = [h[k + 1] / h[k] ** 2 for k in range(h.size - 1) if h[k + 1] > 1e-12]
    # the last ratio above round-off is in the asymptotic regime: within 5 % of 1/8
    assert ratios[-1] == pytest.approx(1 / 8, rel=0.05)
    assert res.iterations <= 6  # from z0 = 3 (error 1.6), 6 steps reach 1e-15 quadratically


def test_two_dimensional_system_known_root():
    # circle x^2 + y^2 = 4 meets the line y = x at (sqrt2, sqrt2)
    f = lambda z: np.array([z[0] ** 2 + z[1] ** 2 - 4.0, z[1] - z[0]])  # noqa: E731
    j = lambda z: np.array([[2 * z[0], 2 * z[1]], [-1.0, 1.0]])  # noqa: E731
    res = newton(f, j, np.array([1.0, 3.0]))
    assert res.converged
    np.testing.assert_allclose(res.z, [math.sqrt(2), math.sqrt(2)], atol=1e-12)
    assert np.all(np.diff(res.history) < 0)  # the damped iteration is monotone in |F|


def test_damping_rescues_arctan():
    # Pure Newton on arctan diverges from |z0| > 1.3917 (classical example); backtracking converges to 0.
    f = lambda z: np.arctan(z)  # noqa: E731
    j = lambda z: np.array([[1.0 / (1.0 + z[0] ** 2)]])  # noqa: E731
    pure = newton(f, j, np.array([2.0]), NewtonSettings(damping=False, max_iter=8))
    assert not pure.converged and abs(pure.z[0]) > 1e3
    damped = newton(f, j, np.array([2.0]))
    assert damped.converged and abs(damped.z[0]) < 1e-10


def test_failures_are_statuses_and_named_exception():
    # z^2 + 1 = 0 has no real root and a singular Jacobian at 0
    f = lambda z: z**2 + 1.0  # noqa: E731
    j = lambda z: np.array([[2.0 * z[0]]])  # noqa: E731
    sing = newton(f, j, np.array([0.0]))
    assert not sing.converged and sing.status == "singular_jacobian" and sing.iterations == 0
    stuck = newton(f, j, np.array([0.5]))
    assert not stuck.converged and stuck.status in ("line_search_failed", "max_iter")
    with pytest.raises(ConvergenceError) as info:
        stuck.raise_if_failed()
    assert info.value.result is stuck
    capped = newton(f, j, np.array([0.5]), NewtonSettings(damping=False, max_iter=3))
    assert capped.status == "max_iter" and capped.iterations == 3 and capped.history.size == 4


@pytest.mark.parametrize("kwargs, shown", [
    ({"tol": -1.0}, "-1.0"), ({"tol": float("nan")}, "nan"), ({"max_iter": 0}, "0"),
    ({"max_iter": 2.5}, "2.5"), ({"damping": "yes"}, "'yes'"), ({"min_step": 1.5}, "1.5"),
    ({"step_tol": -1e-3}, "-0.001"),
])
def test_settings_validation_shows_bad_value(kwargs, shown):
    with pytest.raises(ValueError, match=list(kwargs)[0]) as info:
        NewtonSettings(**kwargs)
    assert shown in str(info.value)


def test_find_equilibrium_brusselator():
    # Brusselator x' = a - (b+1) x + x^2 y, y' = b x - x^2 y: equilibrium (a, b/a)
    prob = Problem.from_callable(
        lambda x, p: [p[0] - (p[1] + 1) * x[0] + x[0] ** 2 * x[1], p[1] * x[0] - x[0] ** 2 * x[1]],
        2, ["a", "b"], x0=[1.0, 1.0], p0=[2.0, 3.0])
    eq = find_equilibrium(prob)
    assert eq.converged and eq.iterations <= 8
    np.testing.assert_allclose(eq.x, [2.0, 1.5], atol=1e-12)
    # trace b - 1 - a^2 = -2 < 0 and det a^2 = 4 > 0: stable focus with eigenvalues -1 +- i sqrt3
    assert eq.stable
    np.testing.assert_allclose(sorted(eq.eigenvalues, key=lambda z: z.imag), [-1 - 1j * math.sqrt(3), -1 + 1j * math.sqrt(3)],
                               atol=1e-12)
    eq2 = find_equilibrium(prob, prob.params(b=6.0), x_guess=[1.9, 2.0])  # trace 1 > 0: unstable
    assert eq2.converged and not eq2.stable
    np.testing.assert_allclose(eq2.x, [2.0, 3.0], atol=1e-12)


def test_noise_floor_stops_with_a_status_that_says_so():
    # F(z) = z - 1 plus evaluation noise of size 1e-8 (like an integrated flow map): no step can get
    # |F| below ~1e-8, so tol = 1e-12 is unreachable; with floor_factor 1e5 Newton stops at the floor
    # with status "noise_floor" (usable, converged) instead of running into max_iter
    from railhunt.continuation.newton import solve

    rng = np.random.default_rng(1)
    noisy = lambda z: (z - 1.0 + 1e-8 * rng.uniform(-1, 1, 1), np.eye(1), None)  # noqa: E731
    res = solve(noisy, np.array([3.0]), NewtonSettings(tol=1e-12, damping=False, floor_factor=1e5, step_tol=0))
    assert res.status == "noise_floor" and res.converged and 1e-12 < res.residual_norm <= 1e-7
    assert "limits the tolerance" in res.message
    assert abs(res.z[0] - 1.0) <= 1e-7
    strict = solve(noisy, np.array([3.0]), NewtonSettings(tol=1e-12, damping=False, step_tol=0, max_iter=6))
    assert strict.status == "max_iter" and not strict.converged


def test_integration_failure_and_divergence_are_statuses():
    from railhunt.continuation.integrators import IntegrationError
    from railhunt.continuation.newton import solve

    def fails_beyond_two(z):
        if z[0] > 2.0:
            raise IntegrationError("step size underflow")
        return z**2 - 9.0, np.array([[2 * z[0]]]), None

    res = solve(fails_beyond_two, np.array([1.0]), NewtonSettings(damping=False))
    assert res.status == "integration_failed" and "underflow" in res.message and res.z[0] == 1.0
    # pure Newton on the cube root maps z to -2 z, so |F| grows by 2^(1/3) per step: 10-fold after 10 steps
    grow = solve(lambda z: (np.cbrt(z), np.array([[np.abs(z[0]) ** (-2 / 3) / 3]]), None), np.array([1.0]),
                 NewtonSettings(damping=False, divergence_factor=10.0, max_iter=50))
    assert grow.status == "diverged" and not grow.converged and grow.iterations == 10


def test_chord_reaches_the_same_root_with_fewer_jacobians():
    # circle x^2 + y^2 = 4 meets the line y = x at (sqrt2, sqrt2).  Newton-chord keeps the first Jacobian
    # while it contracts the residual (Deuflhard 2004, Sec. 2.1.4: the simplified Newton method converges
    # linearly with a rate O(|z0 - z*|)), so from a near guess it needs one Jacobian for several steps.
    calls = {"jac": 0}

    def evaluate(z):
        def jac():
            calls["jac"] += 1
            return np.array([[2 * z[0], 2 * z[1]], [-1.0, 1.0]]), ("at", z.copy())
        return np.array([z[0] ** 2 + z[1] ** 2 - 4.0, z[1] - z[0]]), jac, None

    from railhunt.continuation.newton import solve
    root = math.sqrt(2.0)
    chord = NewtonSettings(tol=1e-13, damping=False, chord=True, chord_contraction=0.3, jacobian_at_solution=True)
    res = solve(evaluate, np.array([1.45, 1.40]), chord)
    assert res.converged
    np.testing.assert_allclose(res.z, [root, root], atol=1e-13)
    # linear, not quadratic: more steps than Jacobians; the last Jacobian (and its data) is at the solution
    assert res.jacobians == calls["jac"] and res.jacobians < res.iterations
    np.testing.assert_allclose(res.jacobian, [[2 * root, 2 * root], [-1.0, 1.0]], atol=1e-12)
    assert res.data[0] == "at" and np.array_equal(res.data[1], res.z)
    # a contraction of at most 0.3 per kept-Jacobian step
    assert np.all(res.history[1:] <= 0.3 * res.history[:-1] + 1e-15)


def test_chord_refreshes_a_stale_jacobian_and_limits_its_evaluations():
    # a given jacobian0 that is wrong (the identity) does not contract: it is replaced at the current iterate
    from railhunt.continuation.newton import solve
    f = lambda z: np.array([z[0] ** 2 + z[1] ** 2 - 4.0, z[1] - z[0]])  # noqa: E731
    j = lambda z: np.array([[2 * z[0], 2 * z[1]], [-1.0, 1.0]])  # noqa: E731
    settings = NewtonSettings(tol=1e-12, damping=False, chord=True, max_iter=40)
    res = solve(lambda z: (f(z), lambda: j(z), None), np.array([1.0, 3.0]), settings, jacobian0=np.eye(2))
    assert res.converged and res.refreshed >= 1
    np.testing.assert_allclose(res.z, [math.sqrt(2), math.sqrt(2)], atol=1e-12)
    capped = solve(lambda z: (f(z), lambda: j(z), None), np.array([1.0, 3.0]),
                   NewtonSettings(tol=1e-12, damping=False, chord=True, chord_contraction=1e-6, max_jacobians=2))
    assert capped.status == "max_iter" and capped.jacobians == 2 and "2 Jacobian evaluations" in capped.message
