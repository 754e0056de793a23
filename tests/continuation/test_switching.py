"""Beginning branches elsewhere than at a Hopf point: from an orbit, and by switching.

* Symmetry breaking: a Z2-equivariant skew product of a Stuart–Landau cycle and a
  transverse pitchfork, ``z' = (mu + x1) z - z^3`` (symmetry ``z -> -z``).  The
  symmetric cycle ``z = 0`` has the transverse multiplier ``exp(∮ (mu + x1) dt) =
  exp(2 pi mu)``, so a real multiplier crosses +1 at ``mu = 0`` with no fold (a branch
  point of cycles).  On the broken branch ``w = 1/z^2`` solves the linear equation
  ``w' = -2 (mu + x1(t)) w + 2`` (Bernoulli's substitution), whose periodic solution is
  a quadrature: an independent check of the switched orbits.
* Period doubling: the Rössler system ``x' = -y - z, y' = x + a y, z' = b + z (x - c)``
  at a = b = 0.2.  The period-1 cycle doubles at c ≈ 2.832 and the period-2 cycle at
  c ≈ 3.837 (the first two steps of the cascade, e.g. Strogatz, *Nonlinear Dynamics and
  Chaos*, Section 12.4, shows period 1 at c = 2.5 and period 2 at c = 3.5); at c = 5.7 the
  period-2 cycle has period 11.7586260717 and the Floquet multiplier -3.512006980
  (ChaosBook, "Roessler's model", cns.physics.gatech.edu/ChaosBook/extras/simon/Roessler.html).
"""
import json

import numpy as np
import pytest
from scipy.integrate import quad

from railhunt.continuation.branch import ContinuationSettings, trace
from railhunt.continuation.problem import Problem
from railhunt.continuation.shooting import find_periodic_orbit
from railhunt.continuation.switching import start_from_orbit, switch_branch

TWO_PI = 2 * np.pi


def skew_pitchfork() -> Problem:
    def f(x, p):
        g = 1 - x[0] ** 2 - x[1] ** 2
        return [g * x[0] - x[1], x[0] + g * x[1], (p[0] + x[0]) * x[2] - x[2] ** 3]

    return Problem.from_callable(f, 3, ["mu"], p0=[-0.2], state_names=["x1", "x2", "z"])


def z_squared_exact(x0: np.ndarray, mu: float) -> float:
    """``z(0)^2`` of the periodic solution through ``x0`` (Bernoulli substitution, by quadrature)."""
    th = np.arctan2(x0[1], x0[0])
    A = lambda t: mu * t + np.sin(t + th) - np.sin(th)  # noqa: E731  ∫_0^t (mu + cos(s + th)) ds
    integral = quad(lambda s: np.exp(2 * A(s)), 0, TWO_PI, epsabs=1e-14, epsrel=1e-13)[0]
    decay = np.exp(-2 * A(TWO_PI))
    return (1 - decay) / (2 * decay * integral)


SYM = ContinuationSettings(ds=0.05, ds_max=0.1, max_steps=10, p_max=0.3)


@pytest.fixture(scope="module")
def symmetric():
    P = skew_pitchfork()
    start = start_from_orbit(P, [1.0, 0.0, 0.0], 6.3, None, "mu")  # a guess: shooting makes it exact
    return P, start, trace(P, start, settings=SYM)


def test_start_from_orbit_is_a_first_class_start(symmetric):
    _, start, br = symmetric
    assert start.converged and start.par == "mu"
    assert start.orbit.period == pytest.approx(TWO_PI, abs=1e-8)
    assert br.p[0] == -0.2 and np.all(np.diff(br.p) > 0)  # direction=+1
    np.testing.assert_allclose(br.x0[:, 2], 0.0, atol=1e-12)  # the symmetric cycle z = 0


def test_symmetry_breaking_branch_point_is_detected_without_a_fold(symmetric):
    _, _, br = symmetric
    bps = br.special("branch_point")
    assert len(bps) == 1 and not br.special("fold")
    bp = bps[0]
    assert bp.located  # "limited": the requested 1e-10 is below the integration error
    assert abs(bp.p) < 1e-8  # exp(2 pi mu) = 1; CVODES at rtol 1e-10 gives ~3e-9
    # the claimed precision covers that error: the multiplier's own integration error is in it
    assert abs(bp.p) <= bp.precision < 1e-8
    assert np.min(np.abs(bp.multipliers - 1.0)) < 1e-8
    # symmetric cycle stable before, unstable after: the transverse multiplier is exp(2 pi mu)
    assert br.stable[br.p < 0].all() and not br.stable[br.p > 0].any()


def test_switch_onto_the_symmetry_broken_branch(symmetric):
    P, _, br = symmetric
    bp = br.special("branch_point")[0]
    new = switch_branch(P, bp, SYM)
    assert new.converged, new.message
    br2 = trace(P, new, settings=SYM)
    assert br2.special_points[0].kind == "branch_point" and br2.special_points[0].index == 0
    assert np.all(np.abs(br2.x0[:, 2]) > 0.1)  # z != 0: the symmetry z -> -z is broken
    assert np.all(br2.p > 0) and br2.stable.all()  # supercritical pitchfork: stable, beyond mu = 0
    for x0, mu in zip(br2.x0, br2.p):
        assert x0[2] ** 2 == pytest.approx(z_squared_exact(x0, mu), rel=1e-7)
    mirror = switch_branch(P, bp, SYM, side=-1)  # the other side is the mirror image
    assert mirror.converged and mirror.orbit.x0[2] == pytest.approx(-new.orbit.x0[2], rel=1e-6)


def rossler() -> Problem:
    def f(x, p):
        return [-x[1] - x[2], x[0] + p[0] * x[1], p[1] + x[2] * (x[0] - p[2])]

    return Problem.from_callable(f, 3, ["a", "b", "c"], p0=[0.2, 0.2, 2.5])


def test_switch_onto_the_period_doubled_rossler_branch():
    P = rossler()
    o = find_periodic_orbit(P, [-3.5, 0.0, 0.03], 5.75)
    one = trace(P, o, par="c", settings=ContinuationSettings(ds=0.05, ds_max=0.2, max_steps=30, p_max=3.2))
    pd = one.special("period_doubling")[0]
    # "limited" (CVODES at rtol 1e-10 allows no 1e-10 in c): a usable location, and switch_branch takes it
    assert pd.status == "limited" and pd.p == pytest.approx(2.832, abs=1e-3)
    settings = ContinuationSettings(ds=0.05, ds_max=0.3, max_steps=60, p_max=5.7)
    new = switch_branch(P, pd, settings)
    assert new.converged, new.message
    assert new.orbit.period == pytest.approx(2 * pd.period, rel=1e-3)
    assert json.loads(json.dumps(new.to_json()))["special_point"]["kind"] == "period_doubling"
    # a genuinely new orbit: after one old period it is not back where it started
    x_T = new.orbit.nodes[1] if new.orbit.nodes.shape[0] == 2 else None
    assert x_T is not None and np.linalg.norm(x_T - new.orbit.x0) > 1e-2
    two = trace(P, new, settings=settings)
    assert two.status == "p_bound"
    assert np.all(two.period > 1.9 * pd.period)
    pds = two.special("period_doubling")
    assert pds[0].index == 0 and pds[0].p == pd.p  # the switch point is recorded
    assert len(pds) == 2 and pds[1].located
    assert pds[1].p == pytest.approx(3.837, abs=2e-3)  # period 2 -> 4
    assert two.stable[two.p < pds[1].p].all() and not two.stable[two.p > pds[1].p].any()
    # the period-2 orbit at c = 5.7 against ChaosBook's values
    last = np.argmax(two.p)
    o57 = find_periodic_orbit(P, two.x0[last], two.period[last], P.params(c=5.7))
    assert o57.converged
    assert o57.period == pytest.approx(11.7586260717, abs=1e-7)
    assert np.min(np.abs(o57.multipliers - (-3.512006980))) < 1e-6
    # the branch as plain JSON: special points with their values, complex multipliers as [re, im]
    d = json.loads(json.dumps(two.to_json()))
    assert d["status"] == "p_bound" and d["special_points"][1]["p"] == pds[1].p
    assert d["multipliers"][0][0] == [two.multipliers[0][0].real, two.multipliers[0][0].imag]
