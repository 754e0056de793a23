"""A special point refined only as far as the integration error allows is "limited", not "converged".

Issue 12, item 7c: when the requested ``event_p_tol`` is below what the integration allows,
the refinement stops at the integration error; the point is then ``"limited"`` (a usable
location, :data:`~railhunt.continuation.events.LOCATED`, with the achievable error in
``precision``), and ``"suspect"`` still wins when the accuracy gate fails.

Test system: the Rössler system (O. E. Rössler, "An equation for continuous chaos",
Phys. Lett. A 57 (1976) 397-398), ``x' = -y - z, y' = x + a y, z' = b + z (x - c)`` with
``a = b = 0.2``: its period-1 cycle loses stability in the first period doubling of the
cascade near ``c = 2.83`` (period 1 at ``c = 2.5``, period 2 at ``c = 3.5``: S. H. Strogatz,
*Nonlinear Dynamics and Chaos*, 2nd ed., 2015, Sec. 12.4; Kuznetsov, *Elements of Applied
Bifurcation Theory*, 3rd ed., Sec. 10.3, computes the same cascade).  No closed form exists,
so the reference is the same point with CVODES at rtol = atol = 1e-12.
"""
import numpy as np
import pytest

from railhunt.continuation.branch import ContinuationSettings, trace
from railhunt.continuation.events import LOCATED, STATUSES, EventSample, SpecialPoint, locate_event
from railhunt.continuation.floquet import floquet
from railhunt.continuation.integrators import IntegratorSettings
from railhunt.continuation.problem import Problem
from railhunt.continuation.shooting import ShootingSettings, find_periodic_orbit


def rossler() -> Problem:
    def f(x, p):
        return [-x[1] - x[2], x[0] + p[0] * x[1], p[1] + x[2] * (x[0] - p[2])]

    return Problem.from_callable(f, 3, ["a", "b", "c"], p0=[0.2, 0.2, 2.5])


def first_period_doubling(integrator: IntegratorSettings, p_tol: float) -> SpecialPoint:
    P = rossler()
    sh = ShootingSettings(integrator=integrator)
    o = find_periodic_orbit(P, [-3.5, 0.0, 0.03], 5.75, settings=sh)
    assert o.converged
    br = trace(P, o, par="c", settings=ContinuationSettings(ds=0.05, ds_max=0.2, max_steps=30, p_max=3.2,
                                                            shooting=sh, event_p_tol=p_tol))
    pds = br.special("period_doubling")
    assert len(pds) == 1, br.special_points
    return pds[0]


@pytest.fixture(scope="module")
def reference() -> SpecialPoint:
    return first_period_doubling(IntegratorSettings(rtol=1e-12, atol=1e-12), 1e-12)


def test_reference_period_doubling_is_near_the_published_c(reference):
    assert reference.located and reference.p == pytest.approx(2.83, abs=0.01)
    assert reference.precision < 1e-8


# 1e-10: below the corrector's own p_error (~1e-10 from the Newton tolerance), locate_event stops short of it;
# 1e-6: reached by the refinement, but the multiplier's RK4 error (RK4 at twice the steps) widens the precision
# beyond it afterwards (branch._with_test_function_error)
@pytest.mark.parametrize("p_tol", [1e-10, 1e-6])
def test_coarse_rk4_with_a_tiny_tolerance_is_limited_and_honest(reference, p_tol):
    # 100 fixed RK4 steps per period (h ~ 0.06): the period doubling moves by ~2e-5 in c, above the
    # requested tolerance, and no refinement removes that
    pd = first_period_doubling(IntegratorSettings(method="rk4", steps=100), p_tol)
    assert pd.status == "limited" and pd.located and pd.status in LOCATED
    assert pd.precision > 10 * p_tol and "integration error" in pd.message
    # the stated precision covers the actual error (against the tight reference, whose own error is tiny)
    error = abs(pd.p - reference.p)
    assert error > p_tol  # the RK4 error is real, so the status is not merely cautious
    assert error <= pd.precision + reference.precision
    assert pd.precision < 1e-3  # ... and the bound is not vacuous


def test_tight_integrator_meets_a_reachable_tolerance_and_is_converged(reference):
    pd = first_period_doubling(IntegratorSettings(), 1e-6)  # CVODES at rtol 1e-10
    assert pd.status == "converged" and pd.located
    assert abs(pd.p - reference.p) <= pd.precision + reference.precision
    assert pd.precision <= 1e-6


# ------------------------------------------------------------------ locate_event on a model test function
def _sample(sigma: float, p_error: float, monodromy: np.ndarray) -> EventSample:
    """A fold along a chord: ``dp/ds = 0.5 - sigma`` and ``p = -(sigma - 0.5)^2``, extremal at sigma = 0.5."""
    fl = floquet(monodromy, np.array([1.0, 0.0, 0.0]))  # the trivial multiplier belongs to e_1
    return EventSample(p=-(sigma - 0.5) ** 2, x0=np.array([sigma, 0.0, 0.0]), period=1.0, tangent_p=0.5 - sigma,
                       floquet=fl, p_error=p_error)


@pytest.mark.parametrize("p_error, p_tol, status", [(1e-6, 1e-12, "limited"), (0.0, 1e-12, "converged"),
                                                    (1e-6, 1e-5, "converged")])
def test_locate_event_says_limited_exactly_when_the_integration_error_exceeds_p_tol(p_error, p_tol, status):
    M = np.diag([1.0, 0.5, 0.3])
    sp = locate_event("fold", lambda s: _sample(s, p_error, M), _sample(0.0, p_error, M), _sample(1.0, p_error, M),
                      index=1, p_tol=p_tol, chord_length=1.0)
    assert sp.status == status and sp.located
    assert abs(sp.p) <= max(sp.precision, 1e-15)  # the fold is at p = 0
    if status == "limited":
        assert sp.precision == pytest.approx(p_error) and sp.precision > p_tol
        assert "limited by the integration error" in sp.message
    else:
        assert sp.precision <= p_tol and sp.message == ""


def test_suspect_wins_over_limited():
    # a trivial multiplier off 1 by 1e-2 fails the accuracy gate: the point is suspect, whatever its precision
    M = np.diag([1.01, 0.5, 0.3])
    sp = locate_event("fold", lambda s: _sample(s, 1e-6, M), _sample(0.0, 1e-6, M), _sample(1.0, 1e-6, M),
                      index=1, p_tol=1e-12, chord_length=1.0)
    assert sp.status == "suspect" and not sp.located
    assert "trivial multiplier" in sp.message and "limited by the integration error" in sp.message


def test_statuses_and_located():
    assert STATUSES == ("converged", "limited", "guess", "suspect") and LOCATED == ("converged", "limited")
    for status in STATUSES:
        sp = SpecialPoint("fold", 0, 0.0, np.zeros(2), 1.0, status, 0.0)
        assert sp.located == (status in LOCATED)
