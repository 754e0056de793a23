"""Curves of codimension-one points in two parameters, by extended systems and pseudo-arclength.

Every curve is a :class:`~railhunt.continuation.curve.CurveProblem` traced by
:func:`~railhunt.continuation.curve.trace_curve`, so it is followed through turning
points in either parameter (a curve that turns back is not lost, as it is with a sweep
of one parameter).

Hopf curves (:func:`hopf_curve`)
    The standard augmented system of :mod:`railhunt.continuation.hopf`
    (``f = 0``, ``J v = i omega v``, ``w^H v = 1``; unknowns ``x, par, omega, v``) with
    ``par2`` free as well.  ``dG/d par2`` is a central difference of the same system
    written for ``par2`` (:func:`~railhunt.continuation.hopf.hopf_system`), so there is
    one implementation of the system; the Jacobian is evaluated only when Newton takes a
    step.  Codimension-two points on the curve:

    * **Bogdanov–Takens**: ``omega`` passes through 0.  In these unknowns the curve goes
      on smoothly with ``omega < 0`` and retraces the same Hopf points (the conjugate
      eigenvector), so the curve ends there with status ``"bogdanov_takens"``.  The
      augmented system in ``omega`` is singular at ``omega = 0``, so the bracketed point is
      then solved by Newton on the regular defining system of a Bogdanov–Takens point
      (:func:`bogdanov_takens_point`: ``f = 0``, ``J v1 = 0``, ``J v2 = v1`` plus two
      normalisations; Kuznetsov, *Elements of Applied Bifurcation Theory*, 3rd ed.,
      Sec. 10.2.2), which gives it to the corrector tolerance;
    * **generalised Hopf** (Bautin): the first Lyapunov coefficient ``l1`` (computed by
      :func:`~railhunt.continuation.hopf.solve_hopf` at every point, normalisation of
      :class:`~railhunt.continuation.hopf.HopfPoint`) changes sign.

Every curve can be read at given values of ``par2`` (``at_values2``): each reading is a
corrector solve of the extended system with ``par2`` held at the value
(:func:`~railhunt.continuation.curve.read_at`), i.e. an exact point of the curve, not an
interpolation between its points (:class:`Codim2Reading`).

Folds of cycles: :func:`railhunt.continuation.cycle_fold_curve.fold_of_cycles_curve`
    (shooting plus a minimally augmented fold condition), returning the same
    :class:`Codim2Curve`.

Fold curves of equilibria (:func:`fold_curve`)
    ``f = 0``, ``J v = 0``, ``<v_ref, v> = 1``; unknowns ``x, par, v, par2``.  Points on
    the curve: **Bogdanov–Takens** (``<w, v>`` through 0, ``w`` the left null vector:
    the zero eigenvalue becomes double) and **cusp** (``<w, B(v, v)>`` through 0: the
    quadratic coefficient of the fold vanishes).

"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Any, Callable

import casadi as ca
import numpy as np

from railhunt.continuation.curve import (CurvePoint, CurveProblem, CurveSettings, locate, read_at,
                                         trace_curve)
from railhunt.continuation.events import LOCATED
from railhunt.continuation.hopf import HopfPoint, first_lyapunov, hopf_system, solve_hopf
from railhunt.continuation.lru import LRUCache
from railhunt.continuation.newton import NewtonSettings, newton
from railhunt.continuation.problem import Problem

__all__ = ["Codim2Settings", "Codim2Point", "Codim2Reading", "Codim2Curve", "hopf_curve", "fold_curve",
           "bogdanov_takens_point"]

CODIM2_KINDS = ("bogdanov_takens", "generalised_hopf", "cusp")


@dataclass(frozen=True)
class Codim2Settings:
    """Bounds, metric and detection of a two-parameter curve.

    Parameters
    ----------
    curve : CurveSettings
        Steps and corrector (``tol`` in the units of the residual).
    p_scale, p2_scale : float
        Typical change of ``par`` / ``par2`` along the curve (their units).
    x_scale : float
        Typical change of the states (state units).
    theta : float in (0, 1)
        Weight of the states (and the period) against the two parameters.
    p_min, p_max, p2_min, p2_max : float
        Bounds; the curve ends at the first point outside.
    detect : tuple of str
        Subset of ``("bogdanov_takens", "generalised_hopf", "cusp")``; each curve uses
        the ones that exist on it.
    newton : NewtonSettings
        For the Hopf solves that give ``l1`` along Hopf curves.
    l1_function : callable ``(Problem, HopfPoint) -> float``, optional
        The first Lyapunov coefficient along Hopf curves (default
        :func:`~railhunt.continuation.hopf.first_lyapunov`); e.g. a one-sided limit for a
        vector field whose third derivatives jump at the equilibrium.
    """

    curve: CurveSettings = field(default_factory=CurveSettings)
    p_scale: float = 1.0
    p2_scale: float = 1.0
    x_scale: float = 1.0
    theta: float = 0.5
    p_min: float = -math.inf
    p_max: float = math.inf
    p2_min: float = -math.inf
    p2_max: float = math.inf
    detect: tuple[str, ...] = CODIM2_KINDS
    newton: NewtonSettings = field(default_factory=NewtonSettings)
    l1_function: Callable[[Problem, HopfPoint], float] | None = None

    def __post_init__(self) -> None:
        for name in ("p_scale", "p2_scale", "x_scale"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive finite number, got {v!r}")
        if not (0.0 < self.theta < 1.0):
            raise ValueError(f"theta must be in (0, 1), got {self.theta!r}")
        if not (self.p_min < self.p_max and self.p2_min < self.p2_max):
            raise ValueError(f"need p_min < p_max and p2_min < p2_max, got [{self.p_min!r}, {self.p_max!r}] and "
                             f"[{self.p2_min!r}, {self.p2_max!r}]")
        bad = [d for d in self.detect if d not in CODIM2_KINDS]
        if bad:
            raise ValueError(f"detect entries must be in {CODIM2_KINDS}, got {bad!r}")
        if self.l1_function is not None and not callable(self.l1_function):
            raise ValueError(f"l1_function must be callable (problem, hopf) -> float, got {self.l1_function!r}")


@dataclass(frozen=True, eq=False)
class Codim2Point:
    """A codimension-two point found on a curve.

    Attributes
    ----------
    kind : {"bogdanov_takens", "generalised_hopf", "cusp"}
    index : int
        Index of the curve point just after it.
    value, value2 : float
        ``par`` and ``par2`` there (their units).
    p : array (m,)
    x : array (n,)
        Equilibrium (or a point of the cycle).
    status : {"converged", "limited", "guess"}
        ``"limited"``: a Bogdanov-Takens point whose Newton polish stopped at its noise
        floor (``NewtonSettings.floor_factor``), above the corrector tolerance.
    precision : float
        Weighted chord length of the final bracket, in units of ``p_scale``/``p2_scale``
        (for a polished Bogdanov-Takens point: its last Newton correction).
    iterations : int
    message : str
    located : bool (property)
        ``status`` is ``"converged"`` or ``"limited"``: a usable location.
    """

    kind: str
    index: int
    value: float
    value2: float
    p: np.ndarray
    x: np.ndarray
    status: str
    precision: float
    iterations: int
    message: str = ""

    @property
    def located(self) -> bool:
        """A usable location: status ``"converged"`` or ``"limited"`` (:data:`~railhunt.continuation.events.LOCATED`)."""
        return self.status in LOCATED


@dataclass(frozen=True, eq=False)
class Codim2Reading:
    """The curve at a requested value of ``par2`` (a corrector solve with ``par2`` held there).

    Attributes
    ----------
    value2 : float
        The requested ``par2`` (its units).
    value : float
        ``par`` on the curve there (nan unless converged).
    x : array (n,)
        Equilibrium (first shooting node for folds of cycles); nan unless converged.
    omega : float
        Hopf frequency (rad / time unit; nan on other curves).
    period : float
        Period of the cycle (``2 pi / omega`` on Hopf curves; nan on fold curves).
    l1 : float
        First Lyapunov coefficient (Hopf curves with ``"generalised_hopf"`` detected; else nan).
    iterations : int
        Corrector iterations.
    residual_norm : float
        Max-norm of the extended system's residual at the reading.
    status : {"converged", "not_reached", "failed"}
    message : str
    hopf : HopfPoint or None (property)
        On Hopf curves: the reading as a :class:`~railhunt.continuation.hopf.HopfPoint`
        in ``par`` at ``par2 = value2`` (eigenvectors, crossing speed; ``l1`` as the
        curve's, nan when generalised Hopf points are not detected), built on first access
        by ``hopf_factory``.
    """

    value2: float
    value: float
    x: np.ndarray
    omega: float
    period: float
    l1: float
    iterations: int
    residual_norm: float
    status: str
    message: str = ""
    hopf_factory: Callable[[], HopfPoint] | None = field(default=None, repr=False)

    @property
    def converged(self) -> bool:
        return self.status == "converged"

    @cached_property
    def hopf(self) -> HopfPoint | None:
        """On Hopf curves the reading as a HopfPoint (computed on first access; None elsewhere)."""
        return self.hopf_factory() if self.hopf_factory is not None else None


@dataclass(frozen=True, eq=False)
class Codim2Curve:
    """A curve of Hopf points, folds or folds of cycles in ``(par, par2)`` (k points).

    Attributes
    ----------
    kind : {"hopf", "fold", "fold_of_cycles"}
    par, par2 : str
    values, values2 : array (k,)
        ``par`` and ``par2`` along the curve (their units).
    x : array (k, n)
        Equilibria (first shooting node for folds of cycles).
    omega : array (k,)
        Hopf frequency (rad / time unit); nan on other curves.
    l1 : array (k,)
        First Lyapunov coefficient on Hopf curves (nan where not computed).
    period : array (k,)
        Period of the cycle (fold of cycles); ``2 pi / omega`` on Hopf curves; nan on folds.
    iterations : int array (k,)
    special_points : tuple of Codim2Point
    status : str
        ``"max_steps"``, ``"p_bound"``, ``"p2_bound"``, ``"bogdanov_takens"``, ``"ds_min"`` or
        ``"start_failed"``.
    message : str
    readings : tuple of Codim2Reading
        The curve at the requested ``at_values2``, in their order.
    """

    kind: str
    par: str
    par2: str
    values: np.ndarray
    values2: np.ndarray
    x: np.ndarray
    omega: np.ndarray
    l1: np.ndarray
    period: np.ndarray
    iterations: np.ndarray
    special_points: tuple[Codim2Point, ...]
    status: str
    message: str
    readings: tuple[Codim2Reading, ...] = ()

    def __len__(self) -> int:
        return int(self.values.size)

    def special(self, kind: str) -> list[Codim2Point]:
        """Special points of one kind, in curve order."""
        return [s for s in self.special_points if s.kind == kind]

    def reading(self, value2: float) -> Codim2Reading:
        """The reading at ``par2 = value2`` (relative match 1e-12); KeyError if it was not requested."""
        for r in self.readings:
            if math.isclose(r.value2, value2, rel_tol=1e-12, abs_tol=0.0) or r.value2 == value2:
                return r
        raise KeyError(f"no reading at {self.par2} = {value2!r}; read at {[r.value2 for r in self.readings]}")

    def to_json(self) -> str:
        """The curve as a JSON object (arrays as lists, nan as null)."""
        def clean(a: Any) -> Any:
            if isinstance(a, np.ndarray):
                return [clean(v) for v in a.tolist()]
            if isinstance(a, list):
                return [clean(v) for v in a]
            if isinstance(a, float):
                return a if math.isfinite(a) else None
            return a

        d = {k: clean(getattr(self, k)) for k in ("kind", "par", "par2", "values", "values2", "x", "omega", "l1",
                                                  "period", "iterations", "status", "message")}
        d["special_points"] = [{k: clean(getattr(sp, k)) for k in ("kind", "index", "value", "value2", "p", "x",
                                                                   "status", "precision", "iterations", "message")}
                               for sp in self.special_points]
        d["readings"] = [{k: clean(getattr(r, k)) for k in ("value2", "value", "x", "omega", "period", "l1",
                                                             "iterations", "residual_norm", "status", "message")}
                         for r in self.readings]
        return json.dumps(d)


# ---------------------------------------------------------------------------- shared pieces
def _bounds(par: str, par2: str, s: Codim2Settings, i1: int, i2: int):
    def stop(u: np.ndarray) -> str | None:
        if not (s.p_min <= u[i1] <= s.p_max):
            return f"p_bound: {par}={u[i1]:.6g} left [{s.p_min:g}, {s.p_max:g}]"
        if not (s.p2_min <= u[i2] <= s.p2_max):
            return f"p2_bound: {par2}={u[i2]:.6g} left [{s.p2_min:g}, {s.p2_max:g}]"
        return None
    return stop


def _describe(par: str, par2: str, i1: int, i2: int):
    return lambda u: f"{par}={u[i1]:.10g}, {par2}={u[i2]:.10g}"


def _end(trace_status: str, trace_message: str) -> tuple[str, str]:
    if trace_status == "bound":
        status, message = trace_message.split(": ", 1)
        return status, message
    return trace_status, trace_message


def _readings(curve: CurveProblem, points: list[CurvePoint], i2: int, par2: str, values2: Any,
              settings: CurveSettings, unpack) -> tuple[Codim2Reading, ...]:
    """:func:`read_at` on ``u[i2]``, turned into readings by ``unpack(point) -> dict`` of the curve's quantities."""
    out = []
    for r in read_at(curve, points, i2, values2, settings):
        if r.point is None:
            out.append(Codim2Reading(r.value, math.nan, np.full(0, math.nan), math.nan, math.nan, math.nan, 0,
                                     math.nan, r.status, f"{par2} = {r.value:.10g}: {r.message}"))
            continue
        q = r.point
        fields = {"omega": math.nan, "period": math.nan, "l1": math.nan, **unpack(q)}
        out.append(Codim2Reading(r.value, iterations=q.iterations, residual_norm=q.residual_norm, status=r.status,
                                 message=r.message, **fields))
    return tuple(out)


def _codim2(curve: CurveProblem, settings: CurveSettings, kind: str, a: CurvePoint, b: CurvePoint, index: int,
            i1: int, i2: int, params, n: int) -> Codim2Point:
    pt, iterations, width, why = locate(curve, a, b, curve.tests[kind], settings)
    src = pt if pt is not None else b
    status = "converged" if pt is not None and not why else "guess"
    return Codim2Point(kind, index, float(src.u[i1]), float(src.u[i2]), params(src.u), src.u[:n].copy(), status,
                       float(width if pt is not None else math.nan), iterations, why)


# ---------------------------------------------------------------------------- Hopf curves
def hopf_curve(problem: Problem, hopf: HopfPoint, par2: str, settings: Codim2Settings = Codim2Settings(), *,
               direction: int = 1, at_values2: Any = ()) -> Codim2Curve:
    """Curve of Hopf points through ``hopf`` in ``(hopf.par, par2)``.

    Parameters
    ----------
    problem : Problem
    hopf : HopfPoint
        A converged Hopf point.
    par2 : str
        The second free parameter.
    settings : Codim2Settings
    direction : {+1, -1}
        Initial sense of ``par2``.
    at_values2 : sequence of float
        Values of ``par2`` at which to read the curve exactly (:attr:`Codim2Curve.readings`,
        each with its :class:`~railhunt.continuation.hopf.HopfPoint`).

    Returns
    -------
    Codim2Curve
        ``kind="hopf"``, with Bogdanov–Takens and generalised-Hopf points.

    Notes
    -----
    The normalisation ``w^H v = 1`` uses the start eigenvector ``w = hopf.q`` all along
    the curve; it fails only if the critical eigenvector turns by 90 degrees, so for a
    very long curve restart from a point of it.  The augmented system in ``omega`` is
    singular at a Bogdanov–Takens point itself: the sign change of ``omega`` only
    brackets it, and :func:`bogdanov_takens_point` then solves its regular defining
    system by Newton from the bracket (status ``"converged"`` to the corrector
    tolerance; ``"limited"`` when that Newton stops at its noise floor above it;
    ``"guess"`` with the reason when it fails).
    """
    if not hopf.converged:
        raise ValueError(f"the starting Hopf point is not converged (status {hopf.status!r})")
    par = hopf.par
    if par2 == par:
        raise ValueError(f"par2 must differ from the Hopf parameter {par!r}")
    n = problem.n
    k1, k2 = problem.index(par), problem.index(par2)
    base = np.asarray(hopf.p, float).copy()
    w = np.asarray(hopf.q, complex) / np.linalg.norm(hopf.q)
    i_om = n + 1

    def params(u: np.ndarray) -> np.ndarray:
        pv = base.copy()
        pv[k1], pv[k2] = u[n], u[-1]
        return pv

    def evaluate(u: np.ndarray):
        z, pv = u[:-1], params(u)
        residual, jac = hopf_system(problem, par, pv, w)
        residual2, _ = hopf_system(problem, par2, pv, w)

        def jacobian() -> np.ndarray:
            # dG/d par2 by a central difference of the same system written for par2 (two residual
            # evaluations instead of its whole Jacobian; the error is O(h^2))
            h = 1e-6 * max(abs(u[-1]), s.p2_scale * 1e-3)
            z2 = z.copy()
            z2[n] = u[-1] + h
            plus = residual2(z2)
            z2[n] = u[-1] - h
            return np.hstack([jac(z), ((plus - residual2(z2)) / (2 * h))[:, None]])

        return residual(z), jacobian, None

    l1_of = settings.l1_function if settings.l1_function is not None else first_lyapunov
    with_l1 = "generalised_hopf" in settings.detect
    hopf_cache: dict[bytes, HopfPoint] = {}

    def hopf_at(pt: CurvePoint) -> HopfPoint:
        """The curve point as a HopfPoint in ``par`` (with l1 when generalised Hopf points are detected)."""
        key = pt.u.tobytes()
        if key not in hopf_cache:
            u = pt.u
            v = u[n + 2:2 * n + 2] + 1j * u[2 * n + 2:3 * n + 2]
            om = float(u[i_om])
            if om < 0:
                om, v = -om, v.conj()
            # the point solves the system to the corrector's tolerance: no Newton step is needed at that tolerance
            newton_settings = replace(settings.newton, tol=max(settings.newton.tol, settings.curve.tol))
            hp = solve_hopf(problem, par, params(u), u[:n], om, v, newton_settings, compute_l1=False)
            if hp.converged and with_l1:
                hp = replace(hp, l1=float(l1_of(problem, hp)))
            hopf_cache[key] = hp
        return hopf_cache[key]

    def l1_test(pt: CurvePoint) -> float:
        hp = hopf_at(pt)
        return hp.l1 if hp.converged else math.nan

    tests: dict[str, Any] = {}
    if "bogdanov_takens" in settings.detect:
        tests["bogdanov_takens"] = lambda pt: float(pt.u[i_om])
    if "generalised_hopf" in settings.detect:
        tests["generalised_hopf"] = l1_test
    bounds = _bounds(par, par2, settings, n, 3 * n + 2)
    omega_sign = 1.0 if hopf.omega > 0 else -1.0

    def stop(u: np.ndarray) -> str | None:
        if omega_sign * u[i_om] < 0:
            return "bogdanov_takens: omega passed through 0 (Bogdanov-Takens point); beyond it the curve retraces itself"
        return bounds(u)

    s = settings
    xs, th = s.x_scale, s.theta
    weights = np.concatenate([np.full(n, th / (2 * n + 1) / xs**2), [(1 - th) / 2 / s.p_scale**2],
                              [th / (2 * n + 1) / max(abs(hopf.omega), 1e-12)**2],
                              np.full(2 * n, th / (2 * n + 1) / 2 / n),
                              [(1 - th) / 2 / s.p2_scale**2]])
    curve = CurveProblem(evaluate, weights, tests, stop, _describe(par, par2, n, 3 * n + 2))
    u0 = np.concatenate([hopf.x, [hopf.value, hopf.omega], w.real, w.imag, [base[k2]]])
    trace = trace_curve(curve, u0, s.curve, direction=direction)
    status, message = _end(trace.status, trace.message)
    pts = trace.points
    specials = [_codim2(curve, s.curve, ev.name, pts[ev.index - 1], pts[ev.index], ev.index, n, 3 * n + 2, params, n)
                for ev in trace.events]
    specials = [_polish_bt(problem, par, par2, sp, pts[sp.index], s) if sp.kind == "bogdanov_takens" else sp
                for sp in specials]

    def unpack(q: CurvePoint) -> dict[str, Any]:
        om = abs(float(q.u[i_om]))
        l1 = math.nan
        if with_l1:  # computed already by the test function at this point
            hp = hopf_at(q)
            l1 = hp.l1 if hp.converged else math.nan
        return {"value": float(q.u[n]), "x": q.u[:n].copy(), "omega": om, "period": 2 * math.pi / om, "l1": l1,
                "hopf_factory": lambda: hopf_at(q)}

    readings = _readings(curve, pts, 3 * n + 2, par2, at_values2, s.curve, unpack)
    if pts and stop(pts[-1].u):
        pts = pts[:-1]
    k = len(pts)
    om = np.array([q.u[i_om] for q in pts])
    l1 = np.array([q.tests.get("generalised_hopf", math.nan) for q in pts])
    return Codim2Curve("hopf", par, par2, np.array([q.u[n] for q in pts]), np.array([q.u[-1] for q in pts]),
                       np.array([q.u[:n] for q in pts]).reshape(k, n), np.abs(om), l1,
                       2 * math.pi / np.abs(om) if k else np.zeros(0), np.array([q.iterations for q in pts], int),
                       tuple(specials), status, message, readings)


# ---------------------------------------------------------------------------- extended systems in CasADi
#: built extended systems per (kind, right-hand side, ...); the least recently used go first
_SYSTEM_FUNCTIONS: LRUCache = LRUCache(8)


def _system_function(name: str, problem: Problem, k1: int, k2: int, build) -> ca.Function:
    """An extended system's CasADi function, built once per right-hand side and parameter pair.

    ``build(S, x, a, b, pb, f)`` gets the symbol type, the states, ``par`` (``a``), ``par2``
    (``b``), the other parameters ``pb`` and ``f(x, p)`` in them, and returns the Function.
    """
    key = (name, id(problem.rhs), k1, k2)
    hit = _SYSTEM_FUNCTIONS.get(key)
    if hit is not None and hit[1] is problem.rhs:  # the stored reference keeps id() from being reused
        return hit[0]
    S = ca.SX if isinstance(problem.symbols[0], ca.SX) else ca.MX
    x, a, b, pb = S.sym("x", problem.n), S.sym("a"), S.sym("b"), S.sym("p", problem.m)
    # element by element: CasADi slices a 1-vector into 1x0 pieces that vertcat mishandles
    pv = ca.vertcat(*[a if i == k1 else b if i == k2 else pb[i] for i in range(problem.m)])
    fn = build(S, x, a, b, pb, problem.rhs(x, pv))
    _SYSTEM_FUNCTIONS[key] = (fn, problem.rhs)
    return fn


def _bt_functions(problem: Problem, k1: int, k2: int) -> ca.Function:
    """``(z, p, r) -> (G, dG/dz)`` of the Bogdanov-Takens system, ``z = (x, a, b, v1, v2)``."""
    def build(S, x, a, b, pb, f):
        n = problem.n
        v1, v2, r = S.sym("v1", n), S.sym("v2", n), S.sym("r", n)
        g = ca.vertcat(f, ca.jtimes(f, x, v1), ca.jtimes(f, x, v2) - v1, ca.dot(r, v1) - 1, ca.dot(r, v2))
        z = ca.vertcat(x, a, b, v1, v2)
        return ca.Function("bt_G", [z, pb, r], [g, ca.jacobian(g, z)])

    return _system_function("bogdanov_takens", problem, k1, k2, build)


def bogdanov_takens_point(problem: Problem, par: str, par2: str, x: np.ndarray, p: np.ndarray,
                          settings: NewtonSettings = NewtonSettings()) -> tuple[np.ndarray, np.ndarray, Any, float]:
    """Bogdanov–Takens point near ``(x, p)`` by Newton on its regular defining system.

    Unknowns ``x, par, par2`` and the Jordan chain ``v1, v2`` of the double zero
    eigenvalue; equations ``f(x, p) = 0``, ``J v1 = 0``, ``J v2 = v1``, ``<r, v1> = 1``,
    ``<r, v2> = 0`` (``r`` the start guess of ``v1``).  At a non-degenerate
    Bogdanov–Takens point with independent parameters this system is regular (Kuznetsov,
    *Elements of Applied Bifurcation Theory*, 3rd ed., Sec. 10.2.2; Govaerts, *Numerical
    Methods for Bifurcations of Dynamical Equilibria*, SIAM 2000, Sec. 4.4), so Newton
    converges quadratically, unlike the Hopf system in ``omega``, which is singular there.

    Parameters
    ----------
    problem : Problem
    par, par2 : str
        The two free parameters.
    x : array (n,)
        Guess of the equilibrium.
    p : array (m,)
        Guess of the parameter vector (``par`` and ``par2`` included).
    settings : NewtonSettings

    Returns
    -------
    x : array (n,)
    p : array (m,)
    result : NewtonResult
        Of the Newton iteration (``converged``, ``status``, ``message``, ``iterations``).
    error : float
        Size of one more Newton step in ``(par, par2)`` at the solution (max-norm, their
        units): the error estimate of the located point.
    """
    n = problem.n
    k1, k2 = problem.index(par), problem.index(par2)
    base = np.asarray(p, float).reshape(-1).copy()
    x = np.asarray(x, float).reshape(-1)
    J = problem.jac_x(x, base)
    _, _, Vt = np.linalg.svd(J)
    v1 = Vt[-1] / np.linalg.norm(Vt[-1])
    # v2 from J v2 = v1, <v1, v2> = 0 (least squares: J is only nearly singular at the guess)
    v2 = np.linalg.lstsq(np.vstack([J, v1]), np.append(v1, 0.0), rcond=None)[0]
    fn = _bt_functions(problem, k1, k2)

    def residual(z: np.ndarray) -> np.ndarray:
        return np.asarray(fn(z, base, v1)[0], float).reshape(-1)

    def jacobian(z: np.ndarray) -> np.ndarray:
        return np.asarray(fn(z, base, v1)[1], float)

    res = newton(residual, jacobian, np.concatenate([x, [base[k1], base[k2]], v1, v2]), settings)
    z = res.z
    error = math.nan
    if res.converged:
        try:
            dz = np.linalg.solve(jacobian(z), residual(z))
            error = float(np.max(np.abs(dz[n:n + 2])))
        except np.linalg.LinAlgError:
            error = math.inf
    pv = base.copy()
    pv[k1], pv[k2] = z[n], z[n + 1]
    return z[:n].copy(), pv, res, error


def _polish_bt(problem: Problem, par: str, par2: str, sp: Codim2Point, after: CurvePoint,
               settings: Codim2Settings) -> Codim2Point:
    """The bracketed Bogdanov-Takens point ``sp`` solved by :func:`bogdanov_takens_point`."""
    k1, k2 = problem.index(par), problem.index(par2)
    newton_settings = replace(settings.newton, tol=settings.curve.tol)
    x, pv, res, error = bogdanov_takens_point(problem, par, par2, sp.x, sp.p, newton_settings)
    bracket = math.hypot((sp.value - after.u[problem.n]) / settings.p_scale,
                         (sp.value2 - after.u[-1]) / settings.p2_scale)
    moved = math.hypot((pv[k1] - sp.value) / settings.p_scale, (pv[k2] - sp.value2) / settings.p2_scale)
    if not res.converged or not moved <= 10 * max(bracket, settings.curve.event_tol) + 1e-6:
        why = (f"Newton on the Bogdanov-Takens system {res.status}: {res.message}" if not res.converged else
               f"Newton on the Bogdanov-Takens system went {moved:.3g} (weighted) from the bracket, more than "
               f"10 times its size {bracket:.3g}: another point")
        return replace(sp, status="guess", message=why)
    precision = math.hypot(error / settings.p_scale, error / settings.p2_scale)
    floor = res.status == "noise_floor"  # residual above tol: located as well as the evaluation noise allows
    return replace(sp, value=float(pv[k1]), value2=float(pv[k2]), p=pv, x=x, status="limited" if floor else "converged",
                   precision=precision, iterations=sp.iterations + res.iterations,
                   message=f"Newton on the Bogdanov-Takens system, {res.iterations} steps, residual "
                           f"{res.residual_norm:.2g}" + (f" (noise floor, above tol {newton_settings.tol:.2g})"
                                                         if floor else ""))


# ---------------------------------------------------------------------------- fold curves
def _fold_functions(problem: Problem, k1: int, k2: int) -> ca.Function:
    """``(x, a, v, b, v_ref) -> (G, dG/d(x, a, v, b), B(v, v))`` of the fold system."""
    def build(S, x, a, b, pb, f):
        n = problem.n
        v, vref = S.sym("v", n), S.sym("vref", n)
        jv = ca.jtimes(f, x, v)
        g = ca.vertcat(f, jv, ca.dot(vref, v) - 1)
        unknowns = ca.vertcat(x, a, v, b)
        return ca.Function("fold_G", [unknowns, pb, vref], [g, ca.jacobian(g, unknowns), ca.jtimes(jv, x, v)])

    return _system_function("fold", problem, k1, k2, build)


def fold_curve(problem: Problem, par: str, x: np.ndarray, p: np.ndarray, par2: str,
               settings: Codim2Settings = Codim2Settings(), *, direction: int = 1) -> Codim2Curve:
    """Curve of folds (limit points) of equilibria through the fold ``(x, p)`` in ``(par, par2)``.

    Parameters
    ----------
    problem : Problem
    par : str
        Parameter in which ``(x, p)`` is a fold (e.g. the ``SpecialPoint`` of kind
        ``"fold"`` of :func:`~railhunt.continuation.equilibrium_branch.continue_equilibria`).
    x : array (n,)
    p : array (m,)
    par2 : str
    settings : Codim2Settings
    direction : {+1, -1}
        Initial sense of ``par2``.

    Returns
    -------
    Codim2Curve
        ``kind="fold"``, with Bogdanov–Takens and cusp points.
    """
    if par2 == par:
        raise ValueError(f"par2 must differ from the fold parameter {par!r}")
    n = problem.n
    k1, k2 = problem.index(par), problem.index(par2)
    base = np.asarray(p, float).reshape(-1).copy()
    x = np.asarray(x, float).reshape(-1)
    fn = _fold_functions(problem, k1, k2)
    _, _, Vt = np.linalg.svd(problem.jac_x(x, base))
    vref = Vt[-1] / np.linalg.norm(Vt[-1])

    def params(u: np.ndarray) -> np.ndarray:
        pv = base.copy()
        pv[k1], pv[k2] = u[n], u[-1]
        return pv

    def evaluate(u: np.ndarray):
        g, jac, _ = fn(u, base, vref)
        return np.asarray(g, float).reshape(-1), np.asarray(jac, float), None

    w_border = np.linalg.svd(problem.jac_x(x, base))[0][:, -1]

    def left(pt: CurvePoint) -> np.ndarray:
        # left null vector from a bordered solve with fixed borders: continuous along the curve
        # (an SVD would give it up to an arbitrary sign at every point)
        J = problem.jac_x(pt.u[:n], params(pt.u))
        A = np.block([[J.T, w_border[:, None]], [w_border[None, :], np.zeros((1, 1))]])
        rhs = np.zeros(n + 1)
        rhs[-1] = 1.0
        wl = np.linalg.solve(A, rhs)[:n]
        return wl / np.linalg.norm(wl)

    def bt_test(pt: CurvePoint) -> float:
        v = pt.u[n + 1:2 * n + 1]
        return float(left(pt) @ v) / np.linalg.norm(v)

    def cusp_test(pt: CurvePoint) -> float:
        v = pt.u[n + 1:2 * n + 1]
        bvv = np.asarray(fn(pt.u, base, vref)[2], float).reshape(-1) / np.linalg.norm(v) ** 2
        return float(left(pt) @ bvv)

    tests: dict[str, Any] = {}
    if "bogdanov_takens" in settings.detect:
        tests["bogdanov_takens"] = bt_test
    if "cusp" in settings.detect:
        tests["cusp"] = cusp_test
    s = settings
    xs, th = s.x_scale, s.theta
    weights = np.concatenate([np.full(n, th / (2 * n) / xs**2), [(1 - th) / 2 / s.p_scale**2],
                              np.full(n, th / (2 * n) / n), [(1 - th) / 2 / s.p2_scale**2]])
    curve = CurveProblem(evaluate, weights, tests, _bounds(par, par2, s, n, 2 * n + 1),
                         _describe(par, par2, n, 2 * n + 1))
    u0 = np.concatenate([x, [base[k1]], vref, [base[k2]]])
    trace = trace_curve(curve, u0, s.curve, direction=direction)
    status, message = _end(trace.status, trace.message)
    pts = trace.points
    specials = [_codim2(curve, s.curve, ev.name, pts[ev.index - 1], pts[ev.index], ev.index, n, 2 * n + 1, params, n)
                for ev in trace.events]
    if pts and curve.stop(pts[-1].u):
        pts = pts[:-1]
    k = len(pts)
    nan = np.full(k, math.nan)
    return Codim2Curve("fold", par, par2, np.array([q.u[n] for q in pts]), np.array([q.u[-1] for q in pts]),
                       np.array([q.u[:n] for q in pts]).reshape(k, n), nan, nan.copy(), nan.copy(),
                       np.array([q.iterations for q in pts], int), tuple(specials), status, message)

