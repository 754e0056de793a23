"""The Hopf system's Jacobian assembled from its blocks is CasADi's Jacobian of the whole system."""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from railhunt.continuation.hopf import _augmented_functions, _augmented_jacobian
from railhunt.continuation.problem import Problem


def _lorenz_like() -> Problem:
    """Lorenz with a cubic term and a parameter in every equation (nonzero second and third derivatives)."""
    def f(x, p):
        return [p[0] * (x[1] - x[0]) + 0.1 * x[2] ** 3, x[0] * (p[1] - x[2]) - x[1],
                x[0] * x[1] - p[2] * x[2] + p[0] * x[0] ** 2]
    return Problem.from_callable(f, 3, ("sigma", "rho", "beta"), p0=[10.0, 28.0, 8.0 / 3.0])


@pytest.mark.parametrize("par", ["sigma", "rho", "beta"])
def test_blocks_equal_the_full_jacobian(par):
    prob = _lorenz_like()
    idx = prob.index(par)
    g, j_a, h = _augmented_functions(prob, idx)
    n = prob.n
    z, p, w = ca.SX.sym("z", 3 * n + 2), ca.SX.sym("p", prob.m), ca.SX.sym("w", 2 * n)
    full = ca.Function("dG", [z, p, w], [ca.jacobian(g(z, p, w), z)])
    rng = np.random.default_rng(idx)
    for _ in range(5):
        zv, pv, wv = rng.normal(size=3 * n + 2), rng.normal(size=prob.m), rng.normal(size=2 * n)
        want = full(zv, pv, wv).full()
        got = _augmented_jacobian(j_a, h, zv, pv, wv)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.max(np.abs(want)))


def test_mapped_multilinear_forms_equal_one_call_per_real_evaluation():
    import itertools

    from railhunt.continuation.hopf import _complex_form, _multilinear_functions

    prob = _lorenz_like()
    b_fun, c_fun = _multilinear_functions(prob)
    rng = np.random.default_rng(5)
    x, p = rng.normal(size=3), prob.p0
    u, v, w = (rng.normal(size=3) + 1j * rng.normal(size=3) for _ in range(3))
    for fun, args in ((b_fun, (u, v)), (b_fun, (u, u.conj())), (c_fun, (u, v, w))):
        want = np.zeros(3, dtype=complex)
        for parts in itertools.product((0, 1), repeat=len(args)):
            real = [a.imag if k else a.real for a, k in zip(args, parts)]
            want += (1j ** sum(parts)) * np.asarray(fun(x, p, *real), dtype=float).reshape(-1)
        np.testing.assert_array_equal(_complex_form(fun, x, p, *args), want)


def test_batched_first_lyapunov_equals_one_state_at_a_time():
    """first_lyapunov_at (symmetric forms, two mapped Functions for all states) is the term-by-term formula."""
    from dataclasses import replace

    from railhunt.continuation.hopf import (_complex_form, _multilinear_functions, first_lyapunov_at,
                                            solve_hopf)

    prob = _lorenz_like()
    rng = np.random.default_rng(7)
    # any point, frequency and vectors will do for an identity of the arithmetic
    hp = replace(solve_hopf(prob, "rho", prob.p0, rng.normal(size=3), 9.6, compute_l1=False),
                 p=prob.p0, x=rng.normal(size=3), omega=2.5, q=rng.normal(size=3) + 1j * rng.normal(size=3),
                 p_adjoint=rng.normal(size=3) + 1j * rng.normal(size=3))
    b_fun, c_fun = _multilinear_functions(prob)

    def l1_old(x):  # first_lyapunov before the batching: one complex form per term
        p, om, q, pa = hp.p, hp.omega, hp.q, hp.p_adjoint
        a = prob.jac_x(x, p)
        qb = q.conj()
        b_qqb = _complex_form(b_fun, x, p, q, qb).real
        h11 = np.linalg.solve(a, b_qqb)
        h20 = np.linalg.solve(2j * om * np.eye(prob.n) - a, _complex_form(b_fun, x, p, q, q))
        total = (np.vdot(pa, _complex_form(c_fun, x, p, q, q, qb))
                 - 2.0 * np.vdot(pa, _complex_form(b_fun, x, p, q, h11.astype(complex)))
                 + np.vdot(pa, _complex_form(b_fun, x, p, qb, h20)))
        return float(total.real / (2.0 * om))

    states = [hp.x, hp.x + 1e-3, hp.x - np.array([0.1, 0.0, 0.2])]
    want = [l1_old(x) for x in states]
    np.testing.assert_allclose(first_lyapunov_at(prob, hp, states), want, rtol=1e-12)
    one_by_one = [first_lyapunov_at(prob, replace(hp, x=x), [x])[0] for x in states]
    np.testing.assert_array_equal(one_by_one, first_lyapunov_at(prob, hp, states))  # the map changes nothing
