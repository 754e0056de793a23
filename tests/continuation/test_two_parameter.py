"""Two-parameter curves by extended systems: Hopf and fold curves that turn, Bogdanov-Takens,
generalised Hopf and cusp points, checked against closed forms and independent solves."""
import math

import numpy as np
import pytest
from scipy.optimize import fsolve

from railhunt.continuation.branch import PseudoArclength
from railhunt.continuation.curve import CurveSettings
from railhunt.continuation.equilibrium_branch import EquilibriumSettings, continue_equilibria
from railhunt.continuation.hopf import solve_hopf
from railhunt.continuation.problem import Problem
from railhunt.continuation.two_parameter import Codim2Settings, fold_curve, hopf_curve

EPS = 0.01  # Bazykin's prey self-limitation (Kuznetsov, Elements of Applied Bifurcation Theory, 3rd ed., Ch. 8)


def bazykin() -> Problem:
    """Bazykin's predator-prey system with gamma = 1, eps = 0.01 (Kuznetsov, Elements of Applied Bifurcation Theory, 3rd ed., Ch. 8, Bazykin example)."""
    def f(x, p):
        alpha, delta = p[0], p[1]
        return [x[0] - x[0] * x[1] / (1 + alpha * x[0]) - EPS * x[0] ** 2,
                -x[1] + x[0] * x[1] / (1 + alpha * x[0]) - delta * x[1] ** 2]
    return Problem.from_callable(f, 2, ["alpha", "delta"], x0=[1.0, 1.0 - EPS], p0=[0.0, 0.0])


@pytest.fixture(scope="module")
def bt_point():
    """Bogdanov-Takens point of Bazykin's model by a second method: f = 0, tr J = 0, det J = 0 (fsolve)."""
    P = bazykin()

    def eqs(z):
        x, p = z[:2], np.array([z[2], z[3]])
        J = P.jac_x(x, p)
        return [*P.f(x, p), np.trace(J), np.linalg.det(J)]

    z = fsolve(eqs, [6.3, 3.6, 0.45, 0.18], xtol=1e-14)
    assert np.max(np.abs(eqs(z))) < 1e-12
    return z


def test_bazykin_hopf_points_and_transcritical_branch_point_at_delta_zero():
    # delta = 0: x1 = 1/(1 - alpha), and trace J = 0 gives alpha^2 - (1 - eps) alpha + eps = 0; the branch
    # meets the predator-free branch x = (1/eps, 0) at alpha = 1 - eps.  AUTO prints HB at 1.020625E-02 and
    # 9.797938E-01 and BP at 9.900000E-01 (AUTO demo "baz" of Kuznetsov's Bazykin model, J. Sieber's readme).
    P = bazykin()
    b = continue_equilibria(P, "alpha", settings=EquilibriumSettings(p_min=0, p_max=0.995,
                                                                     curve=CurveSettings(ds=0.01, ds_max=0.05, tol=1e-13)),
                            method=PseudoArclength(x_scale=20.0, p_scale=0.1))
    roots = sorted(np.roots([1.0, -(1 - EPS), EPS]).real)
    hopf = b.special("hopf")
    assert [sp.status for sp in hopf] == ["converged", "converged"]
    np.testing.assert_allclose([sp.p for sp in hopf], roots, atol=1e-10)
    np.testing.assert_allclose([sp.p for sp in hopf], [1.020625e-2, 9.797938e-1], atol=5e-8)  # AUTO's 7 digits
    bp = b.special("branch_point")
    # the predator density (and f_2 with it) vanishes at the branch point: |f| <= tol leaves alpha
    # uncertain by ~1e-7 there, and the corrector on the chord is singular at the crossing
    assert len(bp) == 1 and bp[0].p == pytest.approx(1 - EPS, abs=1e-6)
    np.testing.assert_allclose(bp[0].x0, [1 / EPS, 0.0], atol=1e-4)


def test_bazykin_hopf_curve_turns_and_ends_at_the_bogdanov_takens_point(bt_point):
    # Kuznetsov, Elements of Applied Bifurcation Theory, 3rd ed., Ch. 8 (Bazykin example): the Hopf curve of
    # Bazykin's system leaves the alpha axis at the first Hopf point and ends at a Bogdanov-Takens point
    P = bazykin()
    alpha_h = min(np.roots([1.0, -0.99, 0.01]).real)  # delta = 0 Hopf point (closed form)
    hp = solve_hopf(P, "alpha", P.params(alpha=alpha_h), [1 / (1 - alpha_h), 1.0], 1.0)
    c = hopf_curve(P, hp, "delta", Codim2Settings(p_min=0, p_max=1, p2_min=-0.01, p2_max=1,
                                                  curve=CurveSettings(ds=0.01, ds_max=0.05, max_steps=400)))
    assert c.status == "bogdanov_takens" and len(c) > 20
    # it turns: delta rises above the end point's value and comes back (a delta sweep would stop there)
    assert c.values2.max() > c.values2[-1] + 0.05
    # every point is a Hopf point: tr J = 0 and det J = omega^2 (independent of the augmented system)
    for a, d, x, om in zip(c.values, c.values2, c.x, c.omega):
        J = P.jac_x(x, P.params(alpha=a, delta=d))
        assert abs(np.trace(J)) < 1e-9 and np.linalg.det(J) == pytest.approx(om**2, abs=1e-9)
    bt = c.special("bogdanov_takens")
    assert len(bt) == 1 and bt[0].status == "converged"
    # the sign change of omega brackets it; Newton on the regular Bogdanov-Takens system (not the Hopf system,
    # singular at omega = 0) gives it to the corrector tolerance
    np.testing.assert_allclose([bt[0].value, bt[0].value2], bt_point[2:], atol=1e-10)
    np.testing.assert_allclose(bt[0].x, bt_point[:2], atol=1e-9)
    assert bt[0].precision < 1e-10
    assert np.all(np.isfinite(c.l1)) and np.all(c.l1[:5] < 0)  # supercritical near delta = 0


def test_bogdanov_takens_polish_stopped_at_the_newton_noise_floor_is_limited(bt_point):
    # the same Bazykin curve with a tolerance below round-off (1e-17) and a noise floor: Newton on the
    # Bogdanov-Takens system ends at residual ~3e-16 > tol, so the point is "limited", not "converged"
    from railhunt.continuation.newton import NewtonSettings
    P = bazykin()
    alpha_h = min(np.roots([1.0, -0.99, 0.01]).real)
    hp = solve_hopf(P, "alpha", P.params(alpha=alpha_h), [1 / (1 - alpha_h), 1.0], 1.0)
    curve = CurveSettings(ds=0.01, ds_max=0.05, max_steps=400, tol=1e-17, floor_factor=1e4)
    c = hopf_curve(P, hp, "delta", Codim2Settings(p_min=0, p_max=1, p2_min=-0.01, p2_max=1, curve=curve,
                                                  newton=NewtonSettings(floor_factor=1e4, damping=False, step_tol=0.0)))
    bt = c.special("bogdanov_takens")
    assert len(bt) == 1 and bt[0].status == "limited" and "noise floor" in bt[0].message and bt[0].located
    np.testing.assert_allclose([bt[0].value, bt[0].value2], bt_point[2:], atol=1e-10)


def test_bazykin_hopf_curve_read_at_given_delta_equals_independent_hopf_solves():
    # readings are corrector solves at fixed delta, so they must equal an independent solve of f = 0, tr J = 0
    # at that delta (fsolve, a second method) to the corrector tolerance, not to an interpolation error
    P = bazykin()
    alpha_h = min(np.roots([1.0, -0.99, 0.01]).real)
    hp = solve_hopf(P, "alpha", P.params(alpha=alpha_h), [1 / (1 - alpha_h), 1.0], 1.0)
    deltas = [0.013, 0.05, 0.1234, 0.17]
    c = hopf_curve(P, hp, "delta", Codim2Settings(p_min=0, p_max=1, p2_min=-0.01, p2_max=1,
                                                  curve=CurveSettings(ds=0.05, ds_max=0.2, max_steps=400)),
                   at_values2=deltas + [0.5])
    assert [r.status for r in c.readings] == ["converged"] * 4 + ["not_reached"]
    assert "delta = 0.5" in c.readings[-1].message
    for r in c.readings[:4]:
        def eqs(z, d=r.value2):
            p = P.params(alpha=z[2], delta=d)
            return [*P.f(z[:2], p), np.trace(P.jac_x(z[:2], p))]
        z = fsolve(eqs, [*r.x * 1.01, r.value * 1.01], xtol=1e-13)
        assert np.max(np.abs(eqs(z))) < 1e-12
        assert r.value == pytest.approx(z[2], abs=1e-10) and r.hopf.converged
        np.testing.assert_allclose(r.x, z[:2], atol=1e-9)
        assert r.omega == pytest.approx(math.sqrt(np.linalg.det(P.jac_x(z[:2], P.params(alpha=z[2], delta=r.value2)))),
                                        abs=1e-9)
    assert c.reading(0.05) is c.readings[1]


def bogdanov() -> Problem:
    """Bogdanov normal form x' = y, y' = beta1 + beta2 x + x^2 - x y.

    Kuznetsov, Elements of Applied Bifurcation Theory, 3rd ed., Sec. 8.4, with s = -1.
    """
    def f(x, p):
        return [x[1], p[0] + p[1] * x[0] + x[0] ** 2 - x[0] * x[1]]
    return Problem.from_callable(f, 2, ["beta1", "beta2"], x0=[0.0, 0.0], p0=[0.0, -1.0])


def test_bogdanov_normal_form_hopf_curve_ends_at_the_analytic_bogdanov_takens_point():
    # Kuznetsov, 3rd ed., Sec. 8.4: the equilibrium x = 0 of the normal form has tr J = -x = 0 and det J = -beta2,
    # so the Hopf curve is beta1 = 0, beta2 < 0 with omega = sqrt(-beta2), and it ends at the Bogdanov-Takens
    # point beta1 = beta2 = 0 (x = y = 0)
    P = bogdanov()
    hp = solve_hopf(P, "beta1", P.params(beta1=0.01, beta2=-1.0), [0.01, 0.0], 1.0)
    assert hp.converged and hp.value == pytest.approx(0.0, abs=1e-14)
    c = hopf_curve(P, hp, "beta2", Codim2Settings(p2_min=-2, p2_max=1, curve=CurveSettings(ds=0.05, ds_max=0.2)),
                   at_values2=[-0.64, -0.09])
    assert c.status == "bogdanov_takens"
    np.testing.assert_allclose(c.values, 0.0, atol=1e-12)
    np.testing.assert_allclose(c.omega, np.sqrt(-c.values2), atol=1e-9)
    np.testing.assert_allclose([r.omega for r in c.readings], [0.8, 0.3], atol=1e-9)
    bt = c.special("bogdanov_takens")
    assert len(bt) == 1 and bt[0].status == "converged"
    np.testing.assert_allclose([bt[0].value, bt[0].value2, *bt[0].x], 0.0, atol=1e-12)


def shifted_bautin(c: float = 0.3) -> Problem:
    """Bautin normal form (Kuznetsov, 3rd ed., Sec. 8.3) on a curved Hopf curve with l1 nonlinear along it.

    ``z' = (mu + i omega) z + a z |z|^2 - z |z|^4`` with ``mu = beta1 - beta2^2``,
    ``omega = 1 + beta2^2 / 2`` and ``a = beta2^3 + beta2 - c``: the Hopf curve is the parabola
    ``beta1 = beta2^2``, and the generalised Hopf point is the real root of ``beta2^3 + beta2 = c``.
    """
    def f(x, p):
        mu, om, a = p[0] - p[1] ** 2, 1 + p[1] ** 2 / 2, p[1] ** 3 + p[1] - c
        r2 = x[0] ** 2 + x[1] ** 2
        return [mu * x[0] - om * x[1] + a * r2 * x[0] - r2**2 * x[0],
                om * x[0] + mu * x[1] + a * r2 * x[1] - r2**2 * x[1]]
    return Problem.from_callable(f, 2, ["beta1", "beta2"], x0=[0.0, 0.0], p0=[1.0, -1.0])


def test_generalised_hopf_on_a_curved_hopf_curve_to_the_curve_tolerance():
    c_gh = 0.3
    P = shifted_bautin(c_gh)
    hp = solve_hopf(P, "beta1", P.params(beta1=0.9, beta2=-1.0), [0.0, 0.0], 1.5)
    c = hopf_curve(P, hp, "beta2", Codim2Settings(p2_min=-1.5, p2_max=1.5, curve=CurveSettings(ds=0.05, ds_max=0.2)))
    assert c.status == "p2_bound"
    np.testing.assert_allclose(c.values, c.values2**2, atol=1e-9)
    # Bautin: l1 = Re c1 / omega with c1 = 2 a for the normalisation q^H q = 1 (see hopf.py)
    np.testing.assert_allclose(c.l1, 2 * (c.values2**3 + c.values2 - c_gh) / (1 + c.values2**2 / 2), atol=1e-9)
    root = next(r.real for r in np.roots([1.0, 0.0, 1.0, -c_gh]) if abs(r.imag) < 1e-12)
    gh = c.special("generalised_hopf")
    assert len(gh) == 1 and gh[0].status == "converged"
    assert gh[0].value2 == pytest.approx(root, abs=1e-10) and gh[0].value == pytest.approx(root**2, abs=1e-10)


def test_bazykin_fold_curve_has_both_bogdanov_takens_points_and_a_cusp(bt_point):
    P = bazykin()
    delta = 0.2
    x0 = fsolve(lambda x: P.f(x, P.params(delta=delta)), [1.0, 1.0])
    b = continue_equilibria(P, "alpha", x0, P.params(delta=delta),
                            EquilibriumSettings(p_min=0, p_max=1.5, curve=CurveSettings(ds=0.01, ds_max=0.05,
                                                                                         max_steps=2000)),
                            PseudoArclength(x_scale=20.0, p_scale=0.1))
    fold = b.special("fold")[0]
    settings = Codim2Settings(p_min=0, p_max=1, p2_min=0, p2_max=1, x_scale=20,
                              curve=CurveSettings(ds=0.01, ds_max=0.05, max_steps=1000))
    c = fold_curve(P, "alpha", fold.x0, P.params(alpha=fold.p, delta=delta), "delta", settings, direction=-1)
    assert c.status == "p2_bound"
    for a, d, x in zip(c.values, c.values2, c.x):
        J = P.jac_x(x, P.params(alpha=a, delta=d))
        assert abs(np.linalg.det(J)) < 1e-8 * (1 + np.max(np.abs(J)) ** 2)
    bt = c.special("bogdanov_takens")
    cusp = c.special("cusp")
    assert len(bt) == 2 and len(cusp) == 1 and all(sp.status == "converged" for sp in bt + cusp)
    np.testing.assert_allclose([bt[0].value, bt[0].value2], bt_point[2:], atol=1e-9)
    # the second BT point satisfies tr J = det J = 0 as well
    J = P.jac_x(bt[1].x, bt[1].p)
    assert abs(np.trace(J)) < 1e-8 and abs(np.linalg.det(J)) < 1e-8
    # at a cusp the fold curve has a cusp in the parameter plane: delta is extremal along the curve there
    i = cusp[0].index
    assert (c.values2[i] - c.values2[i - 1]) * (c.values2[min(i + 1, len(c) - 1)] - c.values2[i]) <= 0 \
        or abs(cusp[0].value2 - c.values2[i]) < 1e-3


def bautin() -> Problem:
    """Bautin normal form z' = (beta1 + i) z + beta2 z |z|^2 - z |z|^4 (Kuznetsov, Elements of Applied Bifurcation Theory, 3rd ed., Sec. 8.3)."""
    def f(x, p):
        r2 = x[0] ** 2 + x[1] ** 2
        return [p[0] * x[0] - x[1] + p[1] * r2 * x[0] - r2**2 * x[0],
                x[0] + p[0] * x[1] + p[1] * r2 * x[1] - r2**2 * x[1]]
    return Problem.from_callable(f, 2, ["beta1", "beta2"], x0=[0.0, 0.0], p0=[0.0, 1.0])


def test_bautin_generalised_hopf_point_where_l1_vanishes():
    # Hopf curve beta1 = 0 with omega = 1; with q^H q = 1 normalisation l1 = 2 beta2 / omega (see hopf.py),
    # so l1 changes sign at the generalised Hopf point beta1 = beta2 = 0
    P = bautin()
    hp = solve_hopf(P, "beta1", P.params(beta1=0.01), [0.0, 0.0], 1.0)
    c = hopf_curve(P, hp, "beta2", Codim2Settings(p2_min=-1, p2_max=2, curve=CurveSettings(ds=0.05, ds_max=0.2)),
                   direction=-1)
    assert c.status == "p2_bound"
    np.testing.assert_allclose(c.values, 0.0, atol=1e-12)
    np.testing.assert_allclose(c.omega, 1.0, atol=1e-12)
    np.testing.assert_allclose(c.l1, 2 * c.values2, atol=1e-10)
    gh = c.special("generalised_hopf")
    assert len(gh) == 1 and gh[0].status == "converged" and abs(gh[0].value2) < 1e-10
    assert not c.special("bogdanov_takens")
    assert '"generalised_hopf"' in c.to_json()


def test_settings_validation_shows_bad_value():
    with pytest.raises(ValueError, match="'zero_hopf'"):
        Codim2Settings(detect=("zero_hopf",))
    with pytest.raises(ValueError, match="-1"):
        Codim2Settings(p_scale=-1)
    with pytest.raises(ValueError, match="par2 must differ"):
        P = bautin()
        hopf_curve(P, solve_hopf(P, "beta1", P.params(beta1=0.01), [0.0, 0.0], 1.0), "beta1")


def test_bautin_fold_of_cycles_curve_is_the_parabola_beta1_equals_minus_beta2_squared_over_4():
    # Cycles of the Bautin normal form have r^4 - beta2 r^2 - beta1 = 0 and period 2 pi; two of them
    # merge where beta2^2 + 4 beta1 = 0, at r^2 = beta2 / 2 (Kuznetsov, 3rd ed., Sec. 8.3).  The start
    # orbit is near (not on) the fold; it is corrected onto the curve first.
    from railhunt.continuation.cycle_fold_curve import fold_of_cycles_curve
    from railhunt.continuation.shooting import find_periodic_orbit

    P = bautin()
    orbit = find_periodic_orbit(P, [math.sqrt(0.51), 0.0], 2 * math.pi, P.params(beta1=-0.2499, beta2=1.0))
    assert orbit.converged
    settings = Codim2Settings(p2_min=0.2, p2_max=2.0, x_scale=0.5,
                              curve=CurveSettings(ds=0.05, ds_max=0.2, tol=1e-9, max_corrector_iterations=15,
                                                  floor_factor=100))
    up = fold_of_cycles_curve(P, orbit, "beta1", "beta2", settings, at_values2=[1.3, 1.77, 0.5])
    down = fold_of_cycles_curve(P, orbit, "beta1", "beta2", settings, direction=-1, at_values2=[0.5, 0.77])
    # readings: corrector solves at the requested beta2, exact to the tolerance (not interpolated)
    assert [r.status for r in up.readings] == ["converged", "converged", "not_reached"]
    assert [r.status for r in down.readings] == ["converged", "converged"]
    for r in [*up.readings[:2], *down.readings]:
        assert r.value == pytest.approx(-r.value2**2 / 4, abs=1e-9)
        assert r.x[0] ** 2 + r.x[1] ** 2 == pytest.approx(r.value2 / 2, abs=1e-8)
        assert r.period == pytest.approx(2 * math.pi, abs=1e-8)
    for c in (up, down):
        assert c.kind == "fold_of_cycles" and c.status == "p2_bound" and len(c) >= 4
        np.testing.assert_allclose(c.values, -c.values2**2 / 4, atol=1e-8)
        np.testing.assert_allclose(c.x[:, 0] ** 2 + c.x[:, 1] ** 2, c.values2 / 2, atol=1e-8)
        np.testing.assert_allclose(c.period, 2 * math.pi, atol=1e-8)
    assert up.values2.max() > 1.9 and down.values2.min() < 0.4
