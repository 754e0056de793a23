"""Special points are "converged" only where the Floquet data can be trusted.

Test system: a planar oscillator whose cycles are the level sets of a Hamiltonian,

    x' = y,   y' = x - x^2 + k y (mu - H),   H = y^2/2 - x^2/2 + x^3/3,

so that ``dH/dt = k y^2 (mu - H)`` and every level set ``H = mu`` is invariant
(the energy-level construction of exact limit cycles; cf. Guckenheimer & Holmes,
*Nonlinear Oscillations, Dynamical Systems, and Bifurcations of Vector Fields*, 1983,
Section 4.5 on homoclinic loops of the Hamiltonian ``x'' = x - x^2``).  For
``-1/6 < mu < 0`` the cycle ``H = mu`` lies inside the homoclinic loop ``H = 0`` of the
saddle at the origin: the branch is born at a Hopf point of the centre ``(1, 0)`` at
``mu = -1/6`` (Jacobian ``[[0, 1], [-1, k (mu + 1/6)]]``: omega = 1, ``d Re lambda / d mu
= k/2``) and ends at the homoclinic orbit at ``mu = 0`` with the period -> infinity.
``mu`` grows monotonically along it (no fold), and its nontrivial multiplier is
``exp(∮ div f dt) = exp(-k ∮ y^2 dt) = exp(-k A(mu))`` with ``A`` the area inside the cycle.
"""
import numpy as np
import pytest
from scipy.integrate import quad
from scipy.optimize import brentq

from railhunt.continuation.branch import ContinuationSettings, PseudoArclength, start_from_hopf, trace
from railhunt.continuation.hopf import solve_hopf
from railhunt.continuation.problem import Problem

K = 0.5


def hamiltonian(x, y):
    return y**2 / 2 - x**2 / 2 + x**3 / 3


def level_set_oscillator() -> Problem:
    def f(x, p):
        return [x[1], x[0] - x[0] ** 2 + K * x[1] * (p[0] - hamiltonian(x[0], x[1]))]

    return Problem.from_callable(f, 2, ["mu"], p0=[-1 / 6])


def area_inside(mu: float) -> float:
    """Area enclosed by ``H = mu`` (-1/6 < mu < 0): ``2 ∫ sqrt(2 (mu + x^2/2 - x^3/3)) dx``."""
    g = lambda x: 2 * (mu + x**2 / 2 - x**3 / 3)  # noqa: E731
    a, b = brentq(g, 1e-12, 1.0), brentq(g, 1.0, 1.5)
    return 2 * quad(lambda x: np.sqrt(max(g(x), 0.0)), a, b, limit=200)[0]


@pytest.fixture(scope="module", params=[pytest.param(0.9, id="tangent_cos_0.9"),
                                        pytest.param(-1.0, id="no_tangent_criterion", marks=pytest.mark.slow)])
def branch(request):
    P = level_set_oscillator()
    h = solve_hopf(P, "mu", [-1 / 6 + 0.01], [1.0, 0.0], 1.0)
    start = start_from_hopf(P, h, amplitude=("x0", 0.05))
    br = trace(P, start, PseudoArclength(min_tangent_cos=request.param),
               ContinuationSettings(ds=0.05, ds_max=0.5, max_steps=30, p_max=0.1))
    return h, br


def test_hopf_point_is_the_analytic_one(branch):
    h, _ = branch
    assert h.value == pytest.approx(-1 / 6, abs=1e-10)
    assert h.omega == pytest.approx(1.0, abs=1e-10) and h.period == pytest.approx(2 * np.pi, abs=1e-9)
    assert h.crossing_speed == pytest.approx(K / 2, abs=1e-10)


def test_branch_climbs_to_the_homoclinic_orbit_on_the_level_sets(branch):
    _, br = branch
    assert np.all(np.diff(br.p) > 0), "mu must grow monotonically: no reversal, no retracing"
    assert br.p[-1] < 0 and br.p[-1] > -1e-4  # the homoclinic orbit is at mu = 0
    assert br.period[-1] > 2.4 * br.period[0]  # period -> infinity (logarithmically in mu)
    np.testing.assert_allclose(hamiltonian(br.x0[:, 0], br.x0[:, 1]), br.p, atol=1e-7)


def test_multiplier_is_exp_of_the_divergence_integral_where_trusted(branch):
    _, br = branch
    good = np.flatnonzero(br.trivial_error < 1e-6)
    assert good.size >= 5
    for i in good:
        mu_nontrivial = br.multipliers[i][np.argmax(np.abs(br.multipliers[i] - 1))]
        assert mu_nontrivial.real == pytest.approx(np.exp(-K * area_inside(br.p[i])), rel=1e-5)
    assert br.trivial_error.max() > 0.1  # the Floquet data do degrade towards the homoclinic end


def test_no_false_special_points(branch):
    _, br = branch
    assert not br.special("period_doubling") and not br.special("neimark_sacker")  # planar
    assert not br.special("fold")  # mu is monotone along the branch
    others = [s for s in br.special_points if s.kind != "hopf"]
    for s in others:  # whatever the degraded multipliers suggest is flagged, with the reason
        assert s.status == "suspect" and "trivial multiplier" in s.message


def subcritical() -> Problem:
    """r' = mu r + r^3 - r^5, theta' = 1: unstable cycles r^2 = (1 - sqrt(1 + 4 mu)) / 2 from the
    Hopf point mu = 0 to the fold of cycles at mu = -1/4, r^2 = 1/2 (the DESIGN notes' normal form)."""
    def f(x, p):
        r2 = x[0] ** 2 + x[1] ** 2
        g = p[0] + r2 - r2**2
        return [g * x[0] - x[1], x[0] + g * x[1]]

    return Problem.from_callable(f, 2, ["mu"], p0=[0.0])


@pytest.mark.parametrize("p_scale, theta, ds, ds_max", [(0.03, 0.5, 0.2, 1.0), (0.1, 0.5, 0.2, 1.0),
                                                         (0.3, 0.1, 0.3, 0.3), (0.3, 0.5, 1.0, 1.0)])
def test_loose_steps_across_a_fold_neither_miss_it_nor_jump(p_scale, theta, ds, ds_max):
    # with no tangent criterion, big steps in a metric that weights the parameter heavily used to
    # cross the fold onto the equilibrium r = 0 (a solution of the shooting equations for any T),
    # or jump from the unstable to the stable cycles and retrace the branch back to the Hopf point
    # (a "fold" at mu = 0, the fold at -1/4 seen as a "branch point"); a jump shows as a trivial
    # multiplier that leaps, or as an event whose refinement cannot follow the chord
    P = subcritical()
    h = solve_hopf(P, "mu", [0.01], [0.0, 0.0], 1.0)
    start = start_from_hopf(P, h, amplitude=("x0", 0.1))
    br = trace(P, start, PseudoArclength(min_tangent_cos=-1.0, p_scale=p_scale, theta=theta),
               ContinuationSettings(ds=ds, ds_max=ds_max, max_steps=40, p_min=-1.0, p_max=0.5, amplitude_max=1.5))
    radius = np.linalg.norm(br.x0, axis=1)
    assert radius.min() > 0.09  # never onto the equilibrium
    assert np.all(np.diff(radius) > 0)  # from the Hopf point over the fold onto the stable cycles, no retracing
    folds = br.special("fold")
    assert len(folds) == 1 and folds[0].located and abs(folds[0].p + 0.25) < 1e-8  # converged or limited
    assert not br.special("branch_point")
    mu, r2 = br.p, radius**2
    below = r2 < 0.5 - 1e-3
    np.testing.assert_allclose(r2[below], (1 - np.sqrt(1 + 4 * mu[below])) / 2, atol=1e-7)


def test_a_perturbed_jordan_block_at_a_fold_is_judged_by_the_pair_mean():
    # At a fold of cycles the trivial and the critical multiplier form a Jordan block at 1; an integration
    # error eps splits it into 1 +- sqrt(eps) (the eigenvalues of [[1, 1], [eps, 1]]). The gate must see eps,
    # not sqrt(eps): the pair's mean is exactly 1 here.  Far-apart multipliers that merely average to 1
    # (0.5 and 1.5: garbage, not a split) are still judged one by one.
    from railhunt.continuation.events import EventSample, accuracy_issues
    from railhunt.continuation.floquet import floquet

    eps = 4e-5
    block = np.array([[1.0, 1.0], [eps, 1.0]])
    M = np.zeros((3, 3))
    M[:2, :2] = block
    M[2, 2] = 0.3
    fl = floquet(M, np.array([1.0, np.sqrt(eps), 0.0]))       # f along the eigenvector of 1 + sqrt(eps)
    assert fl.trivial_error == pytest.approx(np.sqrt(eps), rel=1e-6)
    assert fl.pair_error < 1e-12 and fl.pair_spread == pytest.approx(np.sqrt(eps), rel=1e-6)
    sample = EventSample(p=0.0, x0=np.zeros(3), period=1.0, tangent_p=0.0, floquet=fl)
    assert accuracy_issues("fold", (sample,), 1.0, trivial_tol=1e-3) == []
    assert any("trivial multiplier" in w for w in accuracy_issues("period_doubling", (sample,), 1.0, trivial_tol=1e-3))
    far = floquet(np.diag([0.5, 1.5, 0.3]), np.array([0.0, 1.0, 0.0]))
    assert far.pair_error < 1e-12 and far.pair_spread == pytest.approx(0.5)
    sample = EventSample(p=0.0, x0=np.zeros(3), period=1.0, tangent_p=0.0, floquet=far)
    assert any("trivial multiplier" in w for w in accuracy_issues("fold", (sample,), 1.0, trivial_tol=1e-3))
