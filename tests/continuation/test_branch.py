"""Continuation of periodic orbits: Hopf start, fold of cycles, PD and NS detection."""
import types

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from railhunt.continuation.branch import (AmplitudeMeasure, ContinuationSettings, PseudoArclength,
                                          start_from_hopf, trace)
from railhunt.continuation.problem import Problem
from railhunt.continuation.shooting import ShootingSettings, find_periodic_orbit

TWO_PI = 2 * np.pi


def subcritical() -> Problem:
    """r' = mu r + r^3 - r^5, theta' = 1 in Cartesian coordinates."""
    def f(x, p):
        r2 = x[0] ** 2 + x[1] ** 2
        g = p[0] + r2 - r2 ** 2
        return [g * x[0] - x[1], x[0] + g * x[1]]

    return Problem.from_callable(f, 2, ["mu"], p0=[0.0])


def hopf_at_origin(l1: float) -> types.SimpleNamespace:
    # J = [[0, -1], [1, 0]] at mu = 0, J q = i q.  With q^H q = 1 the cubic term r^3 gives
    # c1 = 2, i.e. l1 = Re c1 / omega = 2 (the sign is what matters)
    return types.SimpleNamespace(par="mu", p=np.array([0.0]), x=np.zeros(2), omega=1.0,
                                 q=np.array([1.0, -1.0j]) / np.sqrt(2), l1=l1)


SETTINGS = ContinuationSettings(ds=0.02, ds_max=0.1, max_steps=60, p_min=-1.0, p_max=0.5, amplitude_max=1.2)


@pytest.fixture(scope="module")
def nf_branch():
    P = subcritical()
    start = start_from_hopf(P, hopf_at_origin(2.0), amplitude=0.1)
    points = []
    br = trace(P, start, settings=SETTINGS, callback=lambda i, pt: points.append((i, pt.p)))
    return P, start, br, points


def test_hopf_start_is_on_the_subcritical_side(nf_branch):
    _, start, _, _ = nf_branch
    assert start.converged and start.side == -1 and start.message == ""
    assert start.crossing_speed == pytest.approx(1.0, abs=1e-12)  # Re lambda = mu
    # orbit of radius 0.1 exists at mu = -r^2 + r^4 (exact); the predictor says -l1 omega eps^2 / alpha'
    r = np.linalg.norm(start.orbit.x0)
    assert r == pytest.approx(0.1, abs=1e-9)
    assert start.orbit.p[0] == pytest.approx(-r**2 + r**4, abs=1e-9)
    assert start.predicted_dp == pytest.approx(-0.01, rel=1e-12)
    assert start.orbit.period == pytest.approx(TWO_PI, abs=1e-8)


def test_fold_of_cycles_is_located_exactly(nf_branch):
    _, _, br, _ = nf_branch
    folds = br.special("fold")
    assert len(folds) == 1
    fold = folds[0]
    # the requested 1e-10 is below what CVODES at rtol 1e-10 allows: the status and the message say so
    assert fold.status == "limited" and fold.located
    assert fold.precision > SETTINGS.event_p_tol and "limited by the integration error" in fold.message
    # 1e-8 relative; CVODES at rtol 1e-10 gives ~5e-10 here, and the estimate must cover the error
    assert abs(fold.p + 0.25) < 2.5e-9
    assert abs(fold.p + 0.25) <= fold.precision < 1e-8
    assert np.linalg.norm(fold.x0) == pytest.approx(np.sqrt(0.5), abs=1e-6)
    assert fold.period == pytest.approx(TWO_PI, abs=1e-8)
    assert br.special("hopf")[0].p == 0.0


def test_radius_and_stability_on_both_branches(nf_branch):
    _, _, br, _ = nf_branch
    assert br.status == "p_bound"
    ifold = br.special("fold")[0].index
    mu, r2 = br.p, np.sum(br.x0**2, axis=1)
    assert np.all(mu[:ifold] <= 0) and br.p.min() >= -0.25 - 1e-9
    unstable_r2 = (1 - np.sqrt(1 + 4 * mu)) / 2
    stable_r2 = (1 + np.sqrt(1 + 4 * mu)) / 2
    # the square root magnifies errors close to the fold: compare where 1 + 4 mu > 1e-3
    away = 1 + 4 * mu > 1e-3
    np.testing.assert_allclose(r2[:ifold][away[:ifold]], unstable_r2[:ifold][away[:ifold]], atol=1e-8)
    np.testing.assert_allclose(r2[ifold:][away[ifold:]], stable_r2[ifold:][away[ifold:]], atol=1e-8)
    assert not br.stable[:ifold].any() and br.stable[ifold:].all()
    # nontrivial multiplier exp(T d(r')/dr) on r = const orbits, T = 2 pi
    nontrivial = np.exp(TWO_PI * (mu + 3 * r2 - 5 * r2**2))
    got = np.array([m[np.argmax(np.abs(m - 1))] if i != ifold else m[1] for i, m in enumerate(br.multipliers)])
    np.testing.assert_allclose(got.real, nontrivial, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(br.period, TWO_PI, atol=1e-8)
    # default amplitude max|x_0| over 64 samples: within 1 - cos(pi/64) of the radius
    np.testing.assert_allclose(br.amplitude, np.sqrt(r2), rtol=1.3e-3)


def test_cost_newton_iterations_per_corrector(nf_branch):
    _, _, br, points = nf_branch
    assert br.iterations[1:].max() <= 4
    assert len(br) <= 40
    assert br.special("fold")[0].iterations <= 10
    assert [i for i, _ in points] == list(range(len(br)))


def test_multiple_shooting_branch_finds_the_same_fold():
    P = subcritical()
    sh = ShootingSettings(segments=3)
    start = start_from_hopf(P, hopf_at_origin(2.0), dp=0.01, settings=sh)
    assert start.orbit.p[0] == pytest.approx(-0.0099, abs=1e-8)  # eps from l1 gives r = 0.1; Newton tol 1e-9 in x
    br = trace(P, start, settings=ContinuationSettings(ds=0.03, ds_max=0.1, max_steps=30, p_min=-1.0,
                                                        p_max=0.0, shooting=sh))
    fold = br.special("fold")[0]
    assert abs(fold.p + 0.25) < 2.5e-9
    assert br.status == "p_bound"
    with pytest.raises(ValueError, match="outside"):
        trace(P, start, settings=ContinuationSettings(p_max=-0.1, shooting=sh))


def test_stuart_landau_hopf_start_is_supercritical_even_without_l1():
    def f(x, p):
        q = x[0] ** 2 + x[1] ** 2
        return [p[0] * x[0] - x[1] - q * x[0], x[0] + p[0] * x[1] - q * x[1]]

    P = Problem.from_callable(f, 2, ["r"])
    for l1 in (-2.0, np.nan):
        h = types.SimpleNamespace(par="r", p=np.array([0.0]), x=np.zeros(2), omega=1.0,
                                  q=np.array([1.0j, 1.0]), l1=l1)  # q only up to a complex factor
        start = start_from_hopf(P, h, amplitude=0.2)
        assert start.converged and start.side == 1
        assert start.orbit.p[0] == pytest.approx(0.04, abs=1e-8)  # r = radius^2 (Newton tol 1e-9 in x)
    with pytest.raises(ValueError, match="l1"):
        start_from_hopf(P, h, dp=0.01)


def test_callback_can_stop_and_bounds_stop():
    P = subcritical()
    start = start_from_hopf(P, hopf_at_origin(2.0), amplitude=0.1)
    br = trace(P, start, settings=SETTINGS, callback=lambda i, pt: i == 3)
    assert br.status == "callback" and len(br) == 4
    br = trace(P, start, settings=ContinuationSettings(ds=0.02, p_min=-0.1, max_steps=50))
    assert br.status == "p_bound" and br.p.min() >= -0.1
    big = ContinuationSettings(ds=0.02, amplitude_max=0.3, amplitude=AmplitudeMeasure(kind="half_range"))
    br = trace(P, start, settings=big)
    assert br.status == "amplitude_bound" and br.amplitude.max() <= 0.3


def test_settings_validation_shows_the_bad_value():
    with pytest.raises(ValueError, match="ds=0.5"):
        ContinuationSettings(ds=0.5, ds_max=0.1)
    with pytest.raises(ValueError, match="'flip'"):
        ContinuationSettings(detect=("fold", "flip"))
    with pytest.raises(ValueError, match="1.5"):
        PseudoArclength(theta=1.5)


def rossler() -> Problem:
    def f(x, p):
        return [-x[1] - x[2], x[0] + p[0] * x[1], p[1] + x[2] * (x[0] - p[2])]

    return Problem.from_callable(f, 3, ["a", "b", "c"], p0=[0.2, 0.2, 2.5])


def test_period_doubling_in_the_rossler_system():
    P = rossler()
    # period-1 cycle at c = 2.5: a guess from the section y = 0 of the attractor
    o = find_periodic_orbit(P, [-3.5, 0.0, 0.03], 5.75)
    assert o.converged and o.stable
    br = trace(P, o, par="c", settings=ContinuationSettings(ds=0.05, ds_max=0.2, max_steps=30, p_max=3.2))
    pds = br.special("period_doubling")
    assert len(pds) == 1 and pds[0].located
    pd = pds[0]
    # first period doubling of the period-1 cycle for a = b = 0.2 near c = 2.83 (period-1 at
    # c = 2.5, period-2 at c = 3.5 in Strogatz' Roessler figures)
    assert pd.p == pytest.approx(2.83, abs=0.01)
    assert pd.precision < 1e-7
    assert np.min(np.abs(pd.multipliers + 1)) < 1e-7
    assert br.stable[: pd.index].all() and not br.stable[pd.index:].any()
    # independent check of the multiplier -1: finite-difference monodromy with scipy's DOP853
    p = P.params(c=pd.p)

    def end(x):
        s = solve_ivp(lambda t, z: P.f(z, p), (0, pd.period), x, method="DOP853", rtol=1e-12, atol=1e-12)
        return s.y[:, -1]

    h = 1e-5
    M = np.array([(end(pd.x0 + h * e) - end(pd.x0 - h * e)) / (2 * h) for e in np.eye(3)]).T
    assert np.min(np.abs(np.linalg.eigvals(M) + 1)) < 1e-4


def test_neimark_sacker_on_a_constructed_torus_bifurcation():
    # (x1, x2): cycle of radius sqrt(1 + mu), period 2 pi; (z1, z2): transverse focus with
    # rate mu and frequency w, so the nontrivial multipliers are exp(2 pi (mu +- i w)) and
    # a complex pair leaves the unit circle at mu = 0
    w = 0.3

    def f(x, p):
        mu = p[0]
        g = 1 + mu - x[0] ** 2 - x[1] ** 2
        s = x[2] ** 2 + x[3] ** 2
        return [g * x[0] - x[1], x[0] + g * x[1],
                (mu - s) * x[2] - w * x[3] + 0.5 * x[0] * x[2] * x[3], w * x[2] + (mu - s) * x[3]]

    P = Problem.from_callable(f, 4, ["mu"], p0=[-0.2])
    o = find_periodic_orbit(P, [0.9, 0.0, 0.0, 0.0], 6.3)
    assert o.converged and o.stable
    br = trace(P, o, par="mu", settings=ContinuationSettings(ds=0.05, max_steps=20, p_max=0.2))
    ns = br.special("neimark_sacker")
    assert len(ns) == 1 and ns[0].located
    assert abs(ns[0].p) < 1e-8
    mu = ns[0].multipliers
    pair = mu[np.abs(mu.imag) > 1e-6]
    np.testing.assert_allclose(np.abs(pair), 1.0, atol=1e-8)
    np.testing.assert_allclose(np.sort(np.abs(np.angle(pair))), [TWO_PI * w] * 2, atol=1e-7)
    assert not br.special("period_doubling") and not br.special("fold")


def test_newton_chord_corrector_traces_the_same_branch():
    # the same subcritical normal form with Newton-chord correctors (ShootingSettings(chord=True)): the kept
    # Jacobian changes the iteration, not the solutions; radii on both branches and the fold at mu = -1/4
    # against the closed form, as test_radius_and_stability_on_both_branches and the fold test do
    from dataclasses import replace
    P = subcritical()
    settings = replace(SETTINGS, shooting=replace(SETTINGS.shooting, chord=True))
    br = trace(P, start_from_hopf(P, hopf_at_origin(2.0), amplitude=0.1), settings=settings)
    assert br.status == "p_bound"
    folds = br.special("fold")
    assert len(folds) == 1 and abs(folds[0].p + 0.25) <= folds[0].precision < 1e-8
    ifold = folds[0].index
    mu, r2 = br.p, np.sum(br.x0**2, axis=1)
    away = 1 + 4 * mu > 1e-3
    np.testing.assert_allclose(r2[:ifold][away[:ifold]], ((1 - np.sqrt(1 + 4 * mu)) / 2)[:ifold][away[:ifold]],
                               atol=1e-8)
    np.testing.assert_allclose(r2[ifold:][away[ifold:]], ((1 + np.sqrt(1 + 4 * mu)) / 2)[ifold:][away[ifold:]],
                               atol=1e-8)
    assert not br.stable[:ifold].any() and br.stable[ifold:].all()
