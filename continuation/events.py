"""Bifurcations of periodic orbits along a branch: test functions, detection, refinement.

Detection compares two consecutive branch points:

* fold (turning point of cycles): sign change of ``dp/ds``, the parameter component of
  the unit tangent (BifurcationKit's fold test);
* branch point of cycles: the number of real nontrivial multipliers above +1 changes
  while ``dp/ds`` keeps its sign (a multiplier crosses +1 without a fold: symmetry
  breaking, a pitchfork of cycles);
* period doubling: the number of real nontrivial multipliers below -1 changes;
* Neimark–Sacker: the number of non-real nontrivial multipliers outside the unit circle
  changes.

A planar (2-state) cycle has one nontrivial multiplier, ``exp(∮ div f dt)``, real and
positive, so it never gets a period doubling or a Neimark–Sacker point: those tests are
not run for ``n = 2``, whatever the (possibly degraded) numbers say.

Refinement is a root search for a continuous test function on the chord parameter
``sigma in [0, 1]`` between the two points; every evaluation is a corrector solve on the
hyperplane through ``u_a + sigma (u_b - u_a)`` normal to the chord (see
:mod:`railhunt.continuation.branch`).  Test functions: ``dp/ds`` (fold), ``mu - 1`` of the
real positive multiplier nearest +1 in ``|log mu|`` (branch point), ``Re mu + 1`` of the real multiplier nearest
-1 (period doubling), ``|mu| - 1`` of the complex
multiplier with modulus nearest 1 (Neimark–Sacker).  The root search is the Illinois
variant of regula falsi, which keeps a bracket and converges superlinearly.

The reported precision is the larger of a root-finding bound and the sample's
``p_error`` (first-order effect of the integration error on the located ``p``).  The
root-finding bound is the change of ``p`` over the final bracket for PD / NS; at a fold
``p`` is extremal, so it is ``|dp/ds| * (bracket arclength) / 2`` instead (``dp/ds``
varies linearly through zero).  A fold's precision also includes the discretisation
error of the flow (``final_error`` of :func:`locate_event`): the shooting residual is
evaluated once at the located fold with a finer integration (RK4 on twice the mesh,
CVODES at rtol/100 and atol/100), and the fold moves by ``|psi . dG| / |psi . G_p|`` under
that change ``dG`` (``psi`` the left null vector of ``G_x``); for fixed-step RK4 this is
what keeps a coarse mesh from claiming the Newton tolerance as its precision.  The
multiplier events get the same kind of widening from their test function
(:mod:`railhunt.continuation.branch`).

Statuses (:data:`STATUSES`): ``"converged"`` when the refinement met the requested
``p_tol``; ``"limited"`` when it stopped short of ``p_tol`` because the integration error
``p_error`` (or, rarely, the resolution of the chord) bounds the achievable precision: the
location is as good as the integrator allows and ``precision`` (> ``p_tol``) says how
good; tighten the integrator to do better.  Both are usable locations (:data:`LOCATED`,
:attr:`SpecialPoint.located`).  ``"guess"`` when not refined or the refinement failed;
``"suspect"`` when the accuracy gate fails (it wins over ``"limited"``).

Accuracy gate: a located point is ``"converged"`` or ``"limited"`` only where its test data
can be trusted.  It is ``"suspect"`` (with the reason in ``message``) when the trivial
multiplier of the located orbit or of either bracket end is off 1 by more than
``trivial_tol``, or when that error (the size of the integration error in the monodromy
and hence in every test function) is not below the change of the test function across
the bracket.  Near a homoclinic end of a branch the monodromy is ill conditioned and
its eigenvalues are noise; sign changes seen there are reported, but as suspect.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from railhunt.continuation.floquet import Floquet
from railhunt.continuation.jsonable import fields_json

__all__ = ["SpecialPoint", "EventSample", "KINDS", "STATUSES", "LOCATED", "ORBIT_EVENTS", "detect_events",
           "event_function", "locate_event", "accuracy_issues"]

KINDS = ("fold", "branch_point", "period_doubling", "neimark_sacker", "hopf")
STATUSES = ("converged", "limited", "guess", "suspect")
#: statuses whose location is usable: refined to ``p_tol`` ("converged") or as far as the
#: integration error allows ("limited", error bound in ``precision``)
LOCATED = ("converged", "limited")
#: event kinds of periodic orbits, in detection order
ORBIT_EVENTS = ("fold", "branch_point", "period_doubling", "neimark_sacker")


@dataclass(frozen=True)
class SpecialPoint:
    """A bifurcation found on a branch.

    Attributes
    ----------
    kind : {"fold", "branch_point", "period_doubling", "neimark_sacker", "hopf"}
    index : int
        Index of the branch point just after the event (for "hopf": 0, the branch
        emanates from it).
    p : float
        Value of the continuation parameter at the event (parameter units).
    x0 : array (n,)
        Point of the orbit at the event (the equilibrium for "hopf").
    period : float, s
    status : {"converged", "limited", "guess", "suspect"}
        ``"converged"`` when the refinement met its tolerance and the Floquet data pass
        the accuracy gate (module docstring); ``"limited"`` when the data pass the gate
        but the refinement stopped at the integration error, above the requested
        tolerance (the achievable error is ``precision``; the reason in ``message``);
        ``"suspect"`` when the gate fails (reason in ``message``; it wins over
        ``"limited"``); ``"guess"`` when not refined or the refinement failed.
    precision : float
        Estimated error in ``p`` (parameter units); nan when unknown.
    located : bool (property)
        ``status in LOCATED``: ``"converged"`` or ``"limited"``, a usable location.
    multipliers : complex array (n,) or None
        Floquet multipliers at the event.
    iterations : int
        Refinement evaluations (corrector solves).
    message : str
    par : str
        Name of the continuation parameter ("" when unknown).
    params : array (m,) or None
        Full parameter vector at the event.
    tangent : array (N n + 2,) or None
        Unit tangent ``[nodes, T, p]`` of the branch at the event (the branch's shooting
        discretisation and weighted norm); used to switch branches.
    """

    kind: str
    index: int
    p: float
    x0: np.ndarray
    period: float
    status: str
    precision: float
    multipliers: np.ndarray | None = None
    iterations: int = 0
    message: str = ""
    par: str = ""
    params: np.ndarray | None = None
    tangent: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, got {self.kind!r}")
        if self.status not in STATUSES:
            raise ValueError(f"status must be one of {STATUSES}, got {self.status!r}")

    @property
    def located(self) -> bool:
        """A usable location: status ``"converged"`` or ``"limited"`` (:data:`LOCATED`)."""
        return self.status in LOCATED

    def to_json(self) -> dict:
        """All fields as plain JSON values (nan -> None, complex -> [re, im])."""
        return fields_json(self)


@dataclass(frozen=True)
class EventSample:
    """What a refinement needs at one point: parameter, orbit, tangent and Floquet data.

    Attributes
    ----------
    p : float
        Continuation parameter value.
    x0 : array (n,)
    period : float, s
    tangent_p : float
        Parameter component of the unit tangent, oriented along the branch.
    floquet : Floquet
    converged : bool
    p_error : float
        Estimated error of ``p`` at this sample caused by the integration and Newton
        errors of the corrector (parameter units); 0 when not estimated.
    tangent : array or None
        The whole unit tangent, when known.
    """

    p: float
    x0: np.ndarray
    period: float
    tangent_p: float
    floquet: Floquet
    converged: bool = True
    p_error: float = 0.0
    tangent: np.ndarray | None = None


def _is_real(mu: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    return np.abs(mu.imag) <= tol * np.maximum(1.0, np.abs(mu))


def event_function(kind: str, s: EventSample) -> float:
    """Value of the continuous test function of ``kind`` at ``s`` (nan when undefined)."""
    mu = s.floquet.nontrivial
    if kind == "fold":
        return float(s.tangent_p)
    if kind == "branch_point":
        # nearest +1 on a log scale: a multiplier just past 1 (2.1) must win over a
        # strongly damped one (1e-6), which is nearer 1 in absolute terms
        pos = mu[_is_real(mu) & (mu.real > 0)].real
        if pos.size == 0:
            return np.nan
        return float(pos[np.argmin(np.abs(np.log(pos)))] - 1.0)
    if kind == "period_doubling":
        real = mu[_is_real(mu)]
        if real.size == 0:
            return np.nan
        return float(real[np.argmin(np.abs(real.real + 1.0))].real + 1.0)
    if kind == "neimark_sacker":
        cplx = mu[~_is_real(mu)]
        if cplx.size == 0:
            return np.nan
        return float(np.abs(cplx[np.argmin(np.abs(np.abs(cplx) - 1.0))]) - 1.0)
    raise ValueError(f"no test function for kind {kind!r}")


def detect_events(a: EventSample, b: EventSample, kinds: tuple[str, ...] = ORBIT_EVENTS) -> list[str]:
    """Kinds of events between two consecutive branch points, in the order of ``kinds``.

    A branch point needs a real multiplier crossing +1 *without* a sign change of
    ``dp/ds`` (with one, the crossing is the fold's own multiplier).  Period doubling and
    Neimark–Sacker are never reported for a planar system (one nontrivial multiplier).
    """
    found = []
    fold = np.sign(a.tangent_p) * np.sign(b.tangent_p) < 0
    if "fold" in kinds and fold:
        found.append("fold")
    if ("branch_point" in kinds and not fold
            and a.floquet.n_real_above_one() != b.floquet.n_real_above_one()):
        found.append("branch_point")
    if a.floquet.nontrivial.size < 2:
        return found
    if "period_doubling" in kinds and a.floquet.n_real_below_minus_one() != b.floquet.n_real_below_minus_one():
        found.append("period_doubling")
    if "neimark_sacker" in kinds and a.floquet.n_complex_outside() != b.floquet.n_complex_outside():
        found.append("neimark_sacker")
    return found


def _precision(kind: str, lo: tuple, hi: tuple, best: EventSample, chord_length: float) -> float:
    """Root-finding error bound in ``p`` for the bracket ``[lo, hi]``."""
    if kind == "fold":
        # p is extremal at the root: the bracket ends' p values bound nothing, the slope does
        return 0.5 * abs(best.tangent_p) * (hi[0] - lo[0]) * chord_length
    return max(abs(lo[2].p - best.p), abs(hi[2].p - best.p))


def _integration_error(kind: str, fl: Floquet, trivial_tol: float) -> float:
    """The integration error of an orbit's Floquet data as seen by the test function of ``kind``.

    ``|mu_trivial - 1|``; at a fold or branch point, where the trivial and the critical multiplier
    form a Jordan block at 1 that an error eps splits by O(sqrt(eps)), the pair's mean
    (:attr:`Floquet.pair_error`) instead, provided both lie within sqrt(trivial_tol) of 1 (a
    Jordan split, not two unrelated multipliers that happen to average to 1).
    """
    err = float(fl.trivial_error)
    if kind in ("fold", "branch_point") and float(fl.pair_spread) <= math.sqrt(trivial_tol):
        err = min(err, float(fl.pair_error))
    return err


def accuracy_issues(kind: str, samples: tuple[EventSample, ...], change: float, trivial_tol: float) -> list[str]:
    """Reasons why the test data of ``kind`` at ``samples`` cannot be trusted (empty: trusted).

    Parameters
    ----------
    kind : str
    samples : tuple of EventSample
        The located point and the ends of its bracket.
    change : float
        ``|g(a) - g(b)|``, the change of the test function across the bracket.
    trivial_tol : float
        Largest acceptable ``|mu_trivial - 1|``.
    """
    err = max(_integration_error(kind, s.floquet, trivial_tol) for s in samples)
    why = []
    if not np.isfinite(err) or err > trivial_tol:
        why.append(f"trivial multiplier off 1 by {err:.3g} > trivial_tol={trivial_tol:g}")
    if not (np.isfinite(change) and err < change):
        why.append(f"integration error {err:.3g} (|mu_trivial - 1|) is not below the change "
                   f"{change:.3g} of the {kind} test function")
    return why


def locate_event(kind: str, solve_at: Callable[[float], EventSample | None], a: EventSample, b: EventSample,
                 index: int, p_tol: float = 1e-10, max_iterations: int = 40,
                 chord_length: float = np.nan, trivial_tol: float = 1e-3,
                 final_error: Callable[[EventSample], tuple[float, str]] | None = None) -> SpecialPoint | None:
    """Refine an event of ``kind`` between branch points ``a`` (sigma=0) and ``b`` (sigma=1).

    Parameters
    ----------
    kind : str
    solve_at : callable ``sigma -> EventSample or None``
        Corrector solve on the hyperplane at chord position ``sigma``; None on failure.
    a, b : EventSample
        The two branch points.
    index : int
        Branch index of ``b``.
    p_tol : float
        Target precision in ``p`` (parameter units); the search also stops once the
        bracket is narrower than the integration error ``p_error`` of the best sample
        (status ``"limited"`` when the precision is then larger than ``p_tol``).
    max_iterations : int
        Limit on corrector solves.
    chord_length : float
        Arclength between ``a`` and ``b`` in the branch's norm (needed for the fold
        precision, ``|p* - p| <= |dp/ds| * |s* - s| / 2``, since ``dp/ds`` is linear near a fold).
    trivial_tol : float
        Accuracy gate (module docstring): above this ``|mu_trivial - 1|`` the point is
        ``"suspect"``.
    final_error : callable ``EventSample -> (float, str)``, optional
        An error of ``p`` that the refinement cannot see, estimated once at the located
        sample after the search (the fold's discretisation error, from one residual with a
        finer integration: :mod:`railhunt.continuation.branch`), and a sentence about it
        (nan with the reason when not estimated).  The precision is widened to it when it
        is larger, and the status rule below applies to the widened precision.  It never
        moves the located ``p``.

    Returns
    -------
    SpecialPoint or None
        Status ``"converged"`` (precision <= ``p_tol``), ``"limited"`` (refined as far as
        the integration error allows, precision > ``p_tol``), ``"suspect"`` (accuracy
        gate failed) or ``"guess"`` (refinement failed).
        None when the test function does not change sign (a false detection, e.g. two
        real multipliers outside the unit circle becoming a complex pair).
    """
    ga, gb = event_function(kind, a), event_function(kind, b)
    if not (np.isfinite(ga) and np.isfinite(gb)) or ga * gb > 0:
        return None
    lo, hi = (0.0, ga, a), (1.0, gb, b)
    best = a if abs(ga) <= abs(gb) else b
    side = 0
    it = 0
    status, message = "guess", f"{kind}: refinement hit the iteration limit {max_iterations}"
    while it < max_iterations:
        (s0, g0, _), (s1, g1, _) = lo, hi
        s = s1 - g1 * (s1 - s0) / (g1 - g0) if g1 != g0 else 0.5 * (s0 + s1)
        # keep the new point strictly inside the bracket (protects against round-off)
        width = s1 - s0
        s = min(max(s, s0 + 1e-3 * width), s1 - 1e-3 * width)
        smp = solve_at(s)
        it += 1
        if smp is None or not smp.converged:
            status, message = "guess", f"{kind}: corrector failed at sigma={s:.6g}"
            break
        g = event_function(kind, smp)
        if not np.isfinite(g):
            status, message = "guess", f"{kind}: test function undefined at sigma={s:.6g}"
            break
        if abs(g) <= abs(event_function(kind, best)):
            best = smp
        if g == 0.0:
            lo = hi = (s, g, smp)
        elif g * g0 < 0:
            hi = (s, g, smp)
            lo = (s0, g0 / 2 if side == -1 else g0, lo[2])
            side = -1
        else:
            lo = (s, g, smp)
            hi = (s1, g1 / 2 if side == 1 else g1, hi[2])
            side = 1
        precision = _precision(kind, lo, hi, best, chord_length)
        # refining below the integration error of p buys nothing
        if precision <= max(p_tol, best.p_error) or hi[0] - lo[0] <= 1e-14:
            status, message = "converged", ""
            break
    precision = max(_precision(kind, lo, hi, best, chord_length), best.p_error)
    extra, note = np.nan, ""
    if status == "converged" and final_error is not None:
        extra, note = final_error(best)
    widened = bool(np.isfinite(extra) and extra > precision)
    if widened:
        precision = float(extra)
    if status == "converged" and precision > p_tol:
        status = "limited"
        if widened:
            message = (f"precision {precision:.3g} limited by the integration error (requested {p_tol:.3g}): "
                       f"{note}; tighten the integrator to do better")
        elif best.p_error >= precision:
            message = (f"precision {precision:.3g} limited by the integration error (requested {p_tol:.3g}); "
                       "tighten the integrator to do better")
        else:  # the bracket collapsed in sigma before the root bound reached p_tol
            message = (f"precision {precision:.3g} limited by the resolution of the chord (requested {p_tol:.3g}; "
                       f"integration error {best.p_error:.3g})")
    if note and not np.isfinite(extra):
        message = "; ".join(m for m in (message, note) if m)  # the estimate was skipped: say why
    why = accuracy_issues(kind, (a, b, best), abs(ga - gb), trivial_tol)
    if why:
        status = "suspect"
        message = "; ".join(why + ([message] if message else []))
    return SpecialPoint(kind, index, float(best.p), np.array(best.x0, float), float(best.period), status,
                        float(precision), best.floquet.multipliers, it, message, tangent=best.tangent)
