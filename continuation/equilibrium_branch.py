"""Pseudo-arclength continuation of equilibria ``f(x, p) = 0`` in one named parameter.

``continue_equilibria(problem, "mu", x0)`` follows the branch of equilibria through
``x0`` with the curve machinery of :mod:`railhunt.continuation.curve` (unknowns
``u = (x, p_par)``, ``G = f``, ``dG/du = [f_x, f_p]`` by AD) and returns a
:class:`~railhunt.continuation.branch.Branch` with ``kind="equilibrium"``, the type the
periodic orbits use.  Special points:

* **fold** (limit point): the parameter component of the unit tangent changes sign
  between two accepted steps (a controlled step: a reversal of the predictor is
  rejected, never reported); located where that component vanishes;
* **branch point**: ``det [f_x f_p; t^T]`` changes sign (it keeps its sign through a
  fold); located where it vanishes;
* **Hopf**: the number of eigenvalues with positive real part changes by an even number
  and the eigenvalue nearest the imaginary axis is complex on both sides; refined by
  Newton on the augmented Hopf system
  (:func:`railhunt.continuation.hopf.solve_hopf`), which also gives ``l1``.

The metric is the one of :class:`~railhunt.continuation.branch.PseudoArclength`:
``<a, b>_W = theta mean(a_x b_x / x_scale^2) + (1 - theta) a_p b_p / p_scale^2``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from railhunt.continuation.branch import Branch, PseudoArclength
from railhunt.continuation.curve import (CurvePoint, CurveProblem, CurveSettings, bordered_determinant, locate,
                                         tangent_component, trace_curve)
from railhunt.continuation.events import SpecialPoint
from railhunt.continuation.hopf import solve_hopf
from railhunt.continuation.newton import NewtonSettings
from railhunt.continuation.problem import Problem

__all__ = ["EquilibriumSettings", "continue_equilibria", "equilibrium_weights"]

_DETECT = ("fold", "branch_point", "hopf")


@dataclass(frozen=True)
class EquilibriumSettings:
    """Bounds, detection and step control of :func:`continue_equilibria`.

    Parameters
    ----------
    curve : CurveSettings
        Steps and corrector (``tol`` in the units of ``f``).
    p_min, p_max : float
        Bounds of the continuation parameter; the branch ends at the first point outside.
    state_max : float
        The branch ends at the first point with ``max|x| > state_max``.
    detect : tuple of str
        Subset of ``("fold", "branch_point", "hopf")``.
    hopf_newton : NewtonSettings
        Newton settings of the Hopf refinement (with ``floor_factor``, a Hopf point where
        Newton stops at its noise floor is ``"limited"``, not ``"converged"``).
    imag_tol : float
        Eigenvalues with ``|Im| <= imag_tol * (1 + |lambda|)`` count as real.
    """

    curve: CurveSettings = field(default_factory=CurveSettings)
    p_min: float = -math.inf
    p_max: float = math.inf
    state_max: float = math.inf
    detect: tuple[str, ...] = _DETECT
    hopf_newton: NewtonSettings = field(default_factory=NewtonSettings)
    imag_tol: float = 1e-9

    def __post_init__(self) -> None:
        if not (self.p_min < self.p_max):
            raise ValueError(f"need p_min < p_max, got p_min={self.p_min!r}, p_max={self.p_max!r}")
        if not (self.state_max > 0):
            raise ValueError(f"state_max must be > 0, got {self.state_max!r}")
        bad = [d for d in self.detect if d not in _DETECT]
        if bad:
            raise ValueError(f"detect entries must be in {_DETECT}, got {bad!r}")
        if not (self.imag_tol >= 0):
            raise ValueError(f"imag_tol must be >= 0, got {self.imag_tol!r}")


def equilibrium_weights(n: int, method: PseudoArclength) -> np.ndarray:
    """Weights (n+1,) of the metric of :class:`PseudoArclength` for ``u = (x, p)``."""
    xs = np.broadcast_to(np.asarray(method.x_scale, float), (n,))
    return np.concatenate([method.theta / (n * xs**2), [(1.0 - method.theta) / method.p_scale**2]])


def _eigenvalues(problem: Problem, x: np.ndarray, p: np.ndarray) -> np.ndarray:
    lam = np.linalg.eigvals(problem.jac_x(x, p))
    return lam[np.lexsort((-lam.imag, -lam.real))]


def _hopf_between(lam_a: np.ndarray, lam_b: np.ndarray, imag_tol: float) -> bool:
    """A complex pair crossed the imaginary axis: the unstable count changed by an even number
    and the eigenvalue nearest the axis is non-real at both ends (a pair that merges on the
    real axis, or a real eigenvalue that crosses at a fold, is not a Hopf point)."""
    change = int(np.sum(lam_b.real > 0)) - int(np.sum(lam_a.real > 0))
    if change == 0 or change % 2:
        return False
    near_a, near_b = lam_a[np.argmin(np.abs(lam_a.real))], lam_b[np.argmin(np.abs(lam_b.real))]
    return all(abs(z.imag) > imag_tol * (1.0 + abs(z)) for z in (near_a, near_b))


def continue_equilibria(problem: Problem, par: str, x0: np.ndarray | None = None, p: np.ndarray | None = None,
                        settings: EquilibriumSettings = EquilibriumSettings(),
                        method: PseudoArclength = PseudoArclength(), *, direction: int = 1) -> Branch:
    """Branch of equilibria through ``(x0, p)`` in parameter ``par``, with folds, Hopf and branch points.

    Parameters
    ----------
    problem : Problem
    par : str
        Continuation parameter.
    x0 : array (n,), optional
        Equilibrium (or a guess: it is corrected at fixed ``p[par]``); default ``problem.x0``.
    p : array (m,), optional
        Parameters at the start; default ``problem.p0``.
    settings : EquilibriumSettings
    method : PseudoArclength
        Metric (``theta``, ``x_scale``, ``p_scale``); ``min_tangent_cos`` is taken from
        ``settings.curve``.
    direction : {+1, -1}
        Initial sense of ``par``.

    Returns
    -------
    Branch
        ``kind="equilibrium"``; ``status`` ``"max_steps"``, ``"p_bound"``, ``"state_bound"``,
        ``"ds_min"`` or ``"start_failed"`` (then without points).
    """
    k = problem.index(par)
    n = problem.n
    base = problem.p0.copy() if p is None else np.asarray(p, float).reshape(-1).copy()
    x_start = problem.x0 if x0 is None else np.asarray(x0, float).reshape(-1)
    if x_start.size != n or base.size != problem.m:
        raise ValueError(f"x0 must have {n} entries and p {problem.m}, got {x_start.size} and {base.size}")
    s = settings

    def params(u: np.ndarray) -> np.ndarray:
        pv = base.copy()
        pv[k] = u[-1]
        return pv

    def evaluate(u: np.ndarray):
        x, pv = u[:n], params(u)
        return problem.f(x, pv), np.hstack([problem.jac_x(x, pv), problem.jac_p(x, pv)[:, [k]]]), None

    def stop(u: np.ndarray) -> str | None:
        if not (s.p_min <= u[-1] <= s.p_max):
            return f"p_bound: {par}={u[-1]:.6g} left [{s.p_min:g}, {s.p_max:g}]"
        if np.max(np.abs(u[:n])) > s.state_max:
            return f"state_bound: max|x| = {np.max(np.abs(u[:n])):.6g} > state_max={s.state_max:g}"
        return None

    tests = {}
    if "fold" in s.detect:
        tests["fold"] = tangent_component(n)
    if "branch_point" in s.detect:
        tests["branch_point"] = bordered_determinant
    curve = CurveProblem(evaluate, equilibrium_weights(n, method), tests, stop,
                         lambda u: f"{par}={u[-1]:.10g}")
    trace = trace_curve(curve, np.append(x_start, base[k]), s.curve, direction=direction)
    status, message = trace.status, trace.message
    if status == "bound":
        status, message = message.split(": ", 1)
    pts = trace.points
    if pts and stop(pts[-1].u):
        pts = pts[:-1]  # the branch ends before leaving the bounds
    lam = np.array([_eigenvalues(problem, q.u[:n], params(q.u)) for q in pts]).reshape(len(pts), n)

    specials: list[SpecialPoint] = []
    for ev in trace.events:
        if ev.index < len(pts):
            specials.append(_located(curve, s.curve, ev.name, pts[ev.index - 1], pts[ev.index], ev.index, n))
    if "hopf" in s.detect:
        for i in range(1, len(pts)):
            if _hopf_between(lam[i - 1], lam[i], s.imag_tol):
                specials.append(_hopf(problem, par, params, pts[i - 1], pts[i], lam[i - 1], lam[i], i, s))
    specials.sort(key=lambda sp: sp.index)
    return _assemble(par, pts, lam, specials, status, message, s.imag_tol)


def _located(curve: CurveProblem, settings: CurveSettings, kind: str, a: CurvePoint, b: CurvePoint, index: int,
             n: int) -> SpecialPoint:
    test = curve.tests[kind]
    pt, iterations, width, why = locate(curve, a, b, test, settings)
    if pt is None:
        return SpecialPoint(kind, index, float(b.u[-1]), b.u[:n].copy(), math.nan, "guess",
                            float(abs(b.u[-1] - a.u[-1])), None, iterations, f"not located: {why}")
    # the tangent is du/ds in the weighted arclength s: p moves by |dp/ds| * width across the final
    # bracket; at a fold dp/ds vanishes linearly, p(s) is extremal and the error is quadratic in width
    if kind == "fold":
        chord = math.sqrt(float(np.sum(curve.weights * (b.u - a.u) ** 2)))
        curvature = abs(float(b.tangent[-1] - a.tangent[-1])) / max(chord, 1e-300)
        precision = 0.5 * curvature * width**2
    else:
        precision = abs(float(pt.tangent[-1])) * width
    status = "converged" if not why else "guess"
    return SpecialPoint(kind, index, float(pt.u[-1]), pt.u[:n].copy(), math.nan, status, float(precision), None,
                        iterations, why)


def _hopf(problem: Problem, par: str, params, a: CurvePoint, b: CurvePoint, lam_a: np.ndarray, lam_b: np.ndarray,
          index: int, s: EquilibriumSettings) -> SpecialPoint:
    n = problem.n
    cand = np.flatnonzero(lam_b.imag > s.imag_tol * (1.0 + np.abs(lam_b)))
    j = int(cand[np.argmin(np.abs(lam_b[cand].real))]) if cand.size else int(np.argmin(np.abs(lam_b.real)))
    ia = int(np.argmin(np.abs(lam_a - lam_b[j])))
    ra, rb = lam_a[ia].real, lam_b[j].real
    w = ra / (ra - rb) if ra != rb else 0.5
    w = min(max(w, 0.0), 1.0)
    u = (1 - w) * a.u + w * b.u
    omega = abs((1 - w) * lam_a[ia].imag + w * lam_b[j].imag)
    hp = solve_hopf(problem, par, params(u), u[:n], omega, None, s.hopf_newton)
    lo, hi = sorted((a.u[-1], b.u[-1]))
    slack = hi - lo
    if hp.converged and lo - slack <= hp.value <= hi + slack:
        # Newton stopped at its noise floor (residual in (tol, floor_factor tol]): located as well as the
        # evaluation noise allows, not to tol
        floor = hp.status == "noise_floor"
        residual = max(s.hopf_newton.tol, hp.residual_norm) if floor else s.hopf_newton.tol
        precision = residual / max(abs(hp.crossing_speed), 1e-300) if np.isfinite(hp.crossing_speed) else math.nan
        note = (f"; precision limited by the noise floor of Newton (residual {hp.residual_norm:.3g} > tol "
                f"{s.hopf_newton.tol:.3g})" if floor else "")
        return SpecialPoint("hopf", index, hp.value, hp.x.copy(), 2 * math.pi / hp.omega,
                            "limited" if floor else "converged", float(precision), None, hp.iterations,
                            f"omega={hp.omega:.10g}, l1={hp.l1:.6g}{note}")
    why = hp.message if not hp.converged else f"Newton went to {par}={hp.value:.6g}, outside the bracket"
    return SpecialPoint("hopf", index, float(u[-1]), u[:n].copy(), 2 * math.pi / omega if omega > 0 else math.nan,
                        "guess", float(hi - lo), None, hp.iterations, f"not refined ({hp.status}): {why}")


def _assemble(par: str, pts: list[CurvePoint], lam: np.ndarray, specials: list[SpecialPoint], status: str,
              message: str, imag_tol: float) -> Branch:
    k = len(pts)
    n = lam.shape[1] if lam.ndim == 2 else 0
    x = np.array([q.u[:-1] for q in pts]).reshape(k, n)
    period = np.full(k, math.nan)
    for i in range(k):
        cplx = lam[i][lam[i].imag > imag_tol * (1.0 + np.abs(lam[i]))]
        if cplx.size:
            period[i] = 2 * math.pi / cplx[np.argmax(cplx.real)].imag
    return Branch(
        par=par,
        p=np.array([q.u[-1] for q in pts]),
        x0=x,
        period=period,
        amplitude=np.zeros(k),
        stable=np.all(lam.real < 0, axis=1) if k else np.zeros(0, bool),
        multipliers=np.full((k, n), math.nan + 0j),
        trivial_error=np.full(k, math.nan),
        iterations=np.array([q.iterations for q in pts], int),
        residual_norm=np.array([q.residual_norm for q in pts]),
        ds=np.array([q.ds for q in pts]),
        nodes=x[:, None, :],
        special_points=tuple(specials),
        status=status,
        message=message,
        kind="equilibrium",
        eigenvalues=lam,
    )
