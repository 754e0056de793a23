"""Pseudo-arclength continuation of periodic orbits in one named parameter.

``trace(problem, start, PseudoArclength(), ContinuationSettings(...), par=...)`` follows
a branch of periodic orbits (after BifurcationKit.jl's ``continuation(prob, PALC(),
ContinuationPar(...))``).  The unknowns are ``u = [nodes, T, p_par]`` of the shooting
discretisation; each step predicts along the unit tangent, ``u_pred = u + ds t``, and
corrects with Newton on the shooting equations plus the arclength condition
``<t, u - u_pred>_W = 0``, with the phase condition referred to the previous orbit.

The weighted inner product follows BifurcationKit:
``<a, b>_W = theta * mean(a_x b_x / scale_x^2) + (1 - theta) a_p b_p / p_scale^2``, where
the mean runs over all state entries of the nodes and the period.  Give ``x_scale`` and
``p_scale`` in the units of the problem so that both parts are O(1) along the branch.

:func:`start_from_hopf` computes the first orbit next to a Hopf point at a prescribed
amplitude (the parameter is an unknown, so the side of the Hopf point comes out of the
solve and is checked against the sign of the first Lyapunov coefficient).  A branch can
also begin at any orbit or leave a branch point of cycles or a period doubling
(:class:`BranchStart`, made by :mod:`railhunt.continuation.switching`).

Steps are accepted only when the corrector converged, the new tangent still points
along the step just made (a predictor reversal is retried smaller, never taken for a
fold), the tangent turned less than ``min_tangent_cos`` allows, and the trivial Floquet
multiplier did not jump beyond ``trivial_tol`` (the corrector fell onto another solution,
such as the equilibrium).  Special points are then gated by accuracy
(:mod:`railhunt.continuation.events`): ``"suspect"`` where the Floquet data cannot be trusted,
``"limited"`` where they can but the integration error keeps the location from ``event_p_tol``.
For fixed-step integrators the fold precision includes the discretisation error, estimated
from one residual on twice the mesh (:meth:`_Tracer.fold_discretisation_error`; CVODES:
rtol/100); multiplier events are widened by their test function's integration error
(:func:`_with_test_function_error`).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Callable

import casadi as ca
import numpy as np

from railhunt.continuation.events import (ORBIT_EVENTS, EventSample, SpecialPoint, accuracy_issues, detect_events,
                                          event_function, locate_event)
from railhunt.continuation.floquet import Floquet, floquet
from railhunt.continuation.integrators import IntegrationError, flow_map
from railhunt.continuation.jsonable import fields_json
from railhunt.continuation.problem import Problem
from railhunt.continuation.shooting import (NewtonOutcome, PeriodicOrbit, ShootingSettings, ShootingSystem,
                                            newton_solve, sample_nodes)

__all__ = ["PseudoArclength", "AmplitudeMeasure", "ContinuationSettings", "BranchPoint", "Branch",
           "HopfStart", "trace", "start_from_hopf"]

_EVENT_KINDS = ORBIT_EVENTS
#: safety factor on a two-mesh error estimate (Roache's grid convergence index for two grids,
#: P. J. Roache, J. Fluids Eng. 116 (1994) 405-413): the fold's discretisation error bound
_GCI_SAFETY = 3.0


# ---------------------------------------------------------------------------- settings
@dataclass(frozen=True)
class PseudoArclength:
    """Pseudo-arclength predictor–corrector with a weighted inner product.

    Parameters
    ----------
    theta : float in (0, 1)
        Weight of the state part (nodes and period) against the parameter part.
    x_scale : float or tuple of n floats
        Typical size of state changes along the branch (state units).
    period_scale : float, s, optional
        Typical size of period changes; default: the start period.
    p_scale : float
        Typical size of parameter changes (parameter units).
    min_tangent_cos : float
        A step is rejected (and ``ds`` shrunk) when the cosine between successive
        tangents falls below this: it guards against jumping between branches.
    scaled_phase : bool
        Take the Poincaré / integral phase condition orthogonal to the flow in the units
        of ``x_scale`` instead of raw state units.  Recommended whenever the states have
        different units (metres and m/s, or a state in mm): in raw units the section is
        tilted towards the states with large numbers and the orbit slides along itself
        from step to step until the tangent turns too much.  (Off by default only to
        keep results recorded with the raw-unit section reproducible.)
    """

    theta: float = 0.5
    x_scale: float | tuple[float, ...] = 1.0
    period_scale: float | None = None
    p_scale: float = 1.0
    min_tangent_cos: float = 0.9
    scaled_phase: bool = False

    def __post_init__(self) -> None:
        if not (0.0 < self.theta < 1.0):
            raise ValueError(f"theta must be in (0, 1), got {self.theta!r}")
        xs = np.atleast_1d(np.asarray(self.x_scale, float))
        if not np.all(xs > 0) or not np.all(np.isfinite(xs)):
            raise ValueError(f"x_scale must be positive and finite, got {self.x_scale!r}")
        if self.period_scale is not None and not (self.period_scale > 0):
            raise ValueError(f"period_scale must be > 0, got {self.period_scale!r}")
        if not (self.p_scale > 0):
            raise ValueError(f"p_scale must be > 0, got {self.p_scale!r}")
        if not (-1.0 <= self.min_tangent_cos < 1.0):
            raise ValueError(f"min_tangent_cos must be in [-1, 1), got {self.min_tangent_cos!r}")


_AMPLITUDE_KINDS = ("max_abs", "half_range", "callable")


@dataclass(frozen=True)
class AmplitudeMeasure:
    """A scalar size of an orbit, from samples over one period.

    Parameters
    ----------
    kind : {"max_abs", "half_range", "callable"}
        ``max_t |x_index(t)|``, ``(max - min) / 2`` of ``x_index``, or ``fn(t, x)``.
    index : int
        State index for the built-in measures.
    fn : callable ``(t (k,), x (k, n)) -> float``, optional
        Required for ``kind="callable"``.
    n_samples : int
        Samples per period.
    """

    kind: str = "max_abs"
    index: int = 0
    fn: Callable[[np.ndarray, np.ndarray], float] | None = None
    n_samples: int = 64

    def __post_init__(self) -> None:
        if self.kind not in _AMPLITUDE_KINDS:
            raise ValueError(f"kind must be one of {_AMPLITUDE_KINDS}, got {self.kind!r}")
        if self.kind == "callable" and self.fn is None:
            raise ValueError("kind='callable' needs fn(t, x) -> float")
        if self.index < 0:
            raise ValueError(f"index must be >= 0, got {self.index!r}")
        if self.n_samples < 4:
            raise ValueError(f"n_samples must be >= 4, got {self.n_samples!r}")

    def __call__(self, t: np.ndarray, x: np.ndarray) -> float:
        """Amplitude of the sampled orbit ``x`` (k, n) at times ``t`` (k,)."""
        if self.kind == "callable":
            return float(self.fn(t, x))  # type: ignore[misc]
        xi = x[:, self.index]
        if self.kind == "max_abs":
            return float(np.max(np.abs(xi)))
        return float(0.5 * (np.max(xi) - np.min(xi)))


@dataclass(frozen=True)
class ContinuationSettings:
    """Step control, bounds and detection for :func:`trace`.

    Parameters
    ----------
    ds, ds_min, ds_max : float
        Initial, smallest and largest step in the weighted arclength.
    max_steps : int
        Maximum number of new branch points.
    p_min, p_max : float
        Parameter bounds (parameter units); the branch stops before leaving them.
    amplitude : AmplitudeMeasure
    amplitude_max : float
        Stop when the amplitude exceeds this.
    state_max : float
        Stop when any node state exceeds this in absolute value.
    period_max : float, s
        Stop when the period exceeds this (e.g. approach to a homoclinic orbit).
    grow, shrink : float
        Step factors after an easy corrector solve / a failed one.
    easy_iterations : int
        A corrector needing at most this many Newton iterations grows the step.
    max_corrector_iterations : int
    shooting : ShootingSettings
        Discretisation; its ``tol`` is also the corrector tolerance.
    detect : tuple of str
        Subset of ``("fold", "branch_point", "period_doubling", "neimark_sacker")``.
    refine : bool
        Locate detected events (otherwise they are reported as guesses).
    event_p_tol : float
        Target precision of refined events in ``p`` (parameter units).  An event that the
        integration error keeps from it is ``"limited"`` (:mod:`railhunt.continuation.events`),
        its achievable error in ``precision``.
    max_event_iterations : int
        Corrector solves per refinement.
    trivial_tol : float
        Accuracy gate of special points: where ``|mu_trivial - 1|`` exceeds this (or is not
        below the change of the test function) a located point is ``"suspect"``
        (:mod:`railhunt.continuation.events`).
    """

    ds: float = 0.01
    ds_min: float = 1e-6
    ds_max: float = 0.1
    max_steps: int = 200
    p_min: float = -np.inf
    p_max: float = np.inf
    amplitude: AmplitudeMeasure = field(default_factory=AmplitudeMeasure)
    amplitude_max: float = np.inf
    state_max: float = np.inf
    period_max: float = np.inf
    grow: float = 1.5
    shrink: float = 0.5
    easy_iterations: int = 2
    max_corrector_iterations: int = 6
    shooting: ShootingSettings = field(default_factory=ShootingSettings)
    detect: tuple[str, ...] = _EVENT_KINDS
    refine: bool = True
    event_p_tol: float = 1e-10
    max_event_iterations: int = 40
    trivial_tol: float = 1e-3

    def __post_init__(self) -> None:
        if not (0 < self.ds_min <= self.ds <= self.ds_max):
            raise ValueError(f"need 0 < ds_min <= ds <= ds_max, got ds_min={self.ds_min!r}, ds={self.ds!r}, ds_max={self.ds_max!r}")
        if self.max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {self.max_steps!r}")
        if not (self.p_min < self.p_max):
            raise ValueError(f"need p_min < p_max, got p_min={self.p_min!r}, p_max={self.p_max!r}")
        for name in ("amplitude_max", "state_max", "period_max"):
            if not (getattr(self, name) > 0):
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if not (self.grow >= 1.0):
            raise ValueError(f"grow must be >= 1, got {self.grow!r}")
        if not (0.0 < self.shrink < 1.0):
            raise ValueError(f"shrink must be in (0, 1), got {self.shrink!r}")
        if self.easy_iterations < 0:
            raise ValueError(f"easy_iterations must be >= 0, got {self.easy_iterations!r}")
        if self.max_corrector_iterations < 1:
            raise ValueError(f"max_corrector_iterations must be >= 1, got {self.max_corrector_iterations!r}")
        bad = [k for k in self.detect if k not in _EVENT_KINDS]
        if bad:
            raise ValueError(f"detect entries must be in {_EVENT_KINDS}, got {bad!r}")
        if not (self.event_p_tol > 0):
            raise ValueError(f"event_p_tol must be > 0, got {self.event_p_tol!r}")
        if self.max_event_iterations < 1:
            raise ValueError(f"max_event_iterations must be >= 1, got {self.max_event_iterations!r}")
        if not (self.trivial_tol > 0):
            raise ValueError(f"trivial_tol must be > 0, got {self.trivial_tol!r}")


# ---------------------------------------------------------------------------- results
@dataclass(frozen=True)
class BranchPoint:
    """One accepted point of a branch (passed to the ``callback`` of :func:`trace`).

    Attributes
    ----------
    index : int
    p : float
        Continuation parameter value.
    params : array (m,)
        Full parameter vector.
    x0 : array (n,)
    nodes : array (N, n)
    period : float, s
    amplitude : float
    stable : bool
    multipliers : complex array (n,)
    floquet : Floquet
    iterations : int
        Corrector Newton iterations (0 for the start point).
    residual_norm : float
    ds : float
        Step that produced this point (0 for the start point).
    tangent : array (N n + 2,)
        Unit tangent ``[nodes, T, p]`` in the weighted norm, oriented along the branch.
    """

    index: int
    p: float
    params: np.ndarray
    x0: np.ndarray
    nodes: np.ndarray
    period: float
    amplitude: float
    stable: bool
    multipliers: np.ndarray
    floquet: Floquet
    iterations: int
    residual_norm: float
    ds: float
    tangent: np.ndarray


@dataclass(frozen=True)
class Branch:
    """A branch of periodic orbits as column arrays (k points).

    Attributes
    ----------
    par : str
        Name of the continuation parameter.
    p : array (k,)
    x0 : array (k, n)
    period : array (k,), s
    amplitude : array (k,)
    stable : bool array (k,)
    multipliers : complex array (k, n)
        Largest modulus first.
    trivial_error : array (k,)
        ``|mu_trivial - 1|`` per point.
    iterations : int array (k,)
        Corrector Newton iterations per point.
    residual_norm : array (k,)
    ds : array (k,)
    nodes : array (k, N, n)
    special_points : tuple of SpecialPoint
    status : str
        Why the branch ended: ``"max_steps"``, ``"p_bound"``, ``"amplitude_bound"``,
        ``"state_bound"``, ``"period_bound"``, ``"ds_min"`` or ``"callback"``.
    message : str
    kind : {"periodic_orbit", "equilibrium"}
        What the points are.  On an equilibrium branch
        (:func:`railhunt.continuation.equilibrium_branch.continue_equilibria`) ``x0`` is the
        equilibrium, ``nodes`` is ``x0[:, None, :]``, ``period`` is ``2 pi / omega`` of
        the least stable complex pair (nan without one), ``amplitude`` is 0, and
        ``multipliers`` / ``trivial_error`` are nan.
    eigenvalues : complex array (k, n) or None
        Eigenvalues of ``df/dx`` per point (equilibrium branches), by decreasing real part.
    """

    par: str
    p: np.ndarray
    x0: np.ndarray
    period: np.ndarray
    amplitude: np.ndarray
    stable: np.ndarray
    multipliers: np.ndarray
    trivial_error: np.ndarray
    iterations: np.ndarray
    residual_norm: np.ndarray
    ds: np.ndarray
    nodes: np.ndarray
    special_points: tuple[SpecialPoint, ...]
    status: str
    message: str = ""
    kind: str = "periodic_orbit"
    eigenvalues: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.p.size)

    def special(self, kind: str) -> list[SpecialPoint]:
        """Special points of one kind, in branch order."""
        return [s for s in self.special_points if s.kind == kind]

    def to_json(self) -> dict:
        """All fields as plain JSON values (nan -> None, complex -> [re, im])."""
        return fields_json(self)


@dataclass(frozen=True)
class HopfStart:
    """First periodic orbit next to a Hopf point, ready for :func:`trace`.

    Attributes
    ----------
    par : str
    orbit : PeriodicOrbit
    hopf_p : float
        Parameter value at the Hopf point.
    hopf_x : array (n,)
        Equilibrium at the Hopf point.
    hopf_period : float, s
        ``2 pi / omega``.
    eps : float
        Normal-form amplitude used (``x ≈ x_H + 2 eps Re(q e^{i omega t})``, ``|q| = 1``).
    crossing_speed : float
        ``Re dlambda/dp`` at the Hopf point (1/s per parameter unit; the same name as on
        :class:`~railhunt.continuation.hopf.HopfPoint`).
    predicted_dp : float
        ``-l1 omega eps^2 / Re lambda'`` (nan without l1).
    side : int
        +1 / -1: the orbit lies above / below ``hopf_p``.
    converged : bool
    status : str
    message : str
        Notes, e.g. disagreement between the side found and the sign of l1.
    """

    par: str
    orbit: PeriodicOrbit
    hopf_p: float
    hopf_x: np.ndarray
    hopf_period: float
    eps: float
    crossing_speed: float
    predicted_dp: float
    side: int
    converged: bool
    status: str
    message: str = ""

    def to_json(self) -> dict:
        """All fields as plain JSON values (nan -> None, complex -> [re, im])."""
        return fields_json(self)


@dataclass(frozen=True)
class BranchStart:
    """A converged orbit to begin a branch from, and which way to go.

    Made by :func:`~railhunt.continuation.switching.start_from_orbit` (any orbit, e.g.
    from a long simulation) or :func:`~railhunt.continuation.switching.switch_branch`
    (the first orbit of a new branch at a branch point of cycles or a period doubling).

    Attributes
    ----------
    par : str
        Continuation parameter.
    orbit : PeriodicOrbit
        The first orbit of the branch.
    direction : {+1, -1}
        Initial sense of the parameter (used when ``origin`` is None).
    origin : PeriodicOrbit or None
        The orbit the branch leaves from (at a switch: the bifurcating orbit, period
        doubled for a period doubling); the branch moves away from it.
    special_point : SpecialPoint or None
        The bifurcation switched at (recorded as index 0 of the new branch).
    converged : bool
    status : str
    message : str
    """

    par: str
    orbit: PeriodicOrbit
    direction: int = 1
    origin: PeriodicOrbit | None = None
    special_point: SpecialPoint | None = None
    converged: bool = True
    status: str = "converged"
    message: str = ""

    def to_json(self) -> dict:
        """All fields as plain JSON values (nan -> None, complex -> [re, im])."""
        return fields_json(self)


# ---------------------------------------------------------------------------- machinery
class _Tracer:
    """Shooting system with a free parameter, the weighted metric and corrector solves."""

    def __init__(self, problem: Problem, k: int, method: PseudoArclength, settings: ContinuationSettings,
                 period0: float) -> None:
        self.problem, self.k, self.method, self.settings = problem, k, method, settings
        self.sys = ShootingSystem(problem, settings.shooting)
        n, N = self.sys.n, self.sys.N
        xs = np.broadcast_to(np.asarray(method.x_scale, float), (n,))
        ts = method.period_scale if method.period_scale is not None else period0
        wx = np.concatenate([np.tile(1.0 / xs**2, N), [1.0 / ts**2]]) * method.theta / (N * n + 1)
        self.phase_scale = np.array(xs) if method.scaled_phase else None
        self.w = np.concatenate([wx, [(1.0 - method.theta) / method.p_scale**2]])
        #: ``G_u`` (N n + 1, N n + 2) at the last accepted point (Newton-chord starts from it)
        self.jacobian: np.ndarray | None = None
        self._fine_flow: Any = None  # flow.refined(), built at the first fold

    def p_error(self, kind: str, A: np.ndarray, nodes: np.ndarray) -> float:
        """First-order error of an event's ``p`` from residual errors of size ``delta``.

        ``delta`` is the Newton tolerance or, for CVODES, ``100 (rtol max|x| + atol)``
        (global errors of BDF codes are commonly 1-100 times the local tolerance; RK4
        truncation errors are not estimated here: a located fold gets them from
        :meth:`fold_discretisation_error`).  At a fold the
        shift is ``|psi|_1 delta / |psi . G_p|`` with ``psi`` the left null vector of the
        state block ``G_x``; elsewhere the parameter row of the bordered inverse is used.
        """
        integ = self.settings.shooting.integrator
        delta = self.settings.shooting.tol
        if integ.method == "cvodes":
            delta = max(delta, 100.0 * (integ.rtol * max(1.0, float(np.max(np.abs(nodes)))) + integ.atol))
        try:
            if kind == "fold":
                psi, den = _fold_left_null(A[:-1])
                return float(np.sum(np.abs(psi)) * delta / den) if den > 0 else np.inf
            e = np.zeros(A.shape[0])
            e[-1] = 1.0
            z = np.linalg.solve(A.T, e)
            return float(np.sum(np.abs(z[:-1])) * delta)
        except (np.linalg.LinAlgError, ZeroDivisionError, FloatingPointError):
            return np.nan

    def fold_discretisation_error(self, u: np.ndarray, GU: np.ndarray, base_p: np.ndarray) -> tuple[float, str]:
        """Error of a located fold's ``p`` from the discretisation of the flow, and a sentence about it.

        The shooting residual is evaluated once more at the fold ``u = [nodes, T, p]`` with
        the finer flow ``flow.refined()`` (RK4 with twice the steps, CVODES at rtol/100 and
        atol/100; residual only, no sensitivities): ``dG = phi_fine - phi`` per segment.  To
        first order that change of ``G`` moves the fold by ``|psi . dG| / |psi . G_p|``
        (``psi`` the left null vector of the state block ``G_x`` of ``GU``, as in
        :meth:`p_error`): the error of this fold relative to the finer one.  For RK4
        (order 4) the fold's own error is then ``16/15`` of that shift (Richardson); for
        CVODES the shift itself.  The returned bound is ``_GCI_SAFETY = 3`` times that
        estimate (Roache's safety factor for two meshes): on the normal form
        ``r' = mu r + r^3 - r^5`` at 20-160 RK4 steps the estimate is within 0.5 % of the
        true error, so the bound is 3.0 times it.  nan, with the reason, for a user flow
        without ``refined()`` or when the finer integration fails.
        """
        flow = self.sys.flow
        if not callable(getattr(flow, "refined", None)):
            return np.nan, (f"the discretisation error of the fold is not estimated: the flow "
                            f"({type(flow).__name__}) has no refined() method")
        integ = self.settings.shooting.integrator
        n, N = self.sys.n, self.sys.N
        nodes, T = self.sys.unpack(u[:-1])
        p = self.params(base_p, u)
        try:
            if self._fine_flow is None:
                self._fine_flow = flow.refined()
            fine = self._fine_flow
            dG = np.zeros(N * n + 1)  # the phase row does not depend on the integration
            for i in range(N):
                dG[i * n:(i + 1) * n] = fine(nodes[i], T / N, p) - flow(nodes[i], T / N, p)
        except (IntegrationError, NotImplementedError, ValueError) as err:
            return np.nan, f"the discretisation error of the fold is not estimated: the finer integration failed ({err})"
        try:
            psi, den = _fold_left_null(GU)
        except np.linalg.LinAlgError:
            return np.nan, "the discretisation error of the fold is not estimated: no SVD of G_x"
        shift = abs(psi @ dG) / den if den > 0 else np.inf
        if integ.method == "rk4":
            err = _GCI_SAFETY * shift * 16.0 / 15.0
            how = f"{2 * integ.steps} instead of {integ.steps} RK4 steps"
        else:
            err = _GCI_SAFETY * shift
            how = f"CVODES at rtol {integ.rtol / 100:.2g} instead of {integ.rtol:.2g}"
        return float(err), (f"discretisation error of the flow (the fold moves by {shift:.3g} on {how}; "
                            f"error bound {_GCI_SAFETY:g} times the estimate)")

    def floquet_jump(self, cur: BranchPoint, out: NewtonOutcome) -> str:
        """Why a converged corrector step left the branch ("" if it did not).

        The trivial multiplier measures how far the Floquet data can be trusted; it
        degrades gradually along a branch (towards a homoclinic orbit) but jumps when
        the corrector lands on another solution of the shooting equations, above all an
        equilibrium (any T solves them there).  A jump from within ``trivial_tol`` to
        more than ``trivial_tol`` and 100 times the current value rejects the step.
        """
        nodes, _ = self.sys.unpack(out.u[:-1])
        try:
            err = floquet(out.data.monodromy, self.problem.f(nodes[0], self.params(cur.params, out.u))).trivial_error
        except ValueError:
            return "the corrector collapsed onto an equilibrium (f = 0 at the orbit)"
        before = cur.floquet.trivial_error
        tol = self.settings.trivial_tol
        if before <= tol < err and err > 100.0 * before:
            return (f"the Floquet data jumped (|mu_trivial - 1| from {before:.2g} to {err:.2g}): the corrector "
                    f"left the branch, e.g. onto an equilibrium")
        return ""

    def phase(self, nodes: np.ndarray, params: np.ndarray) -> tuple[np.ndarray, float]:
        """Phase condition referred to ``nodes`` (in the metric's units when ``scaled_phase``)."""
        return self.sys.phase_row(nodes, params, self.phase_scale)

    def params(self, base: np.ndarray, u: np.ndarray) -> np.ndarray:
        p = base.copy()
        p[self.k] = u[-1]
        return p

    def norm(self, v: np.ndarray) -> float:
        return float(np.sqrt(np.sum(self.w * v * v)))

    def tangent(self, JG: np.ndarray, ref: np.ndarray) -> np.ndarray:
        """Unit tangent (weighted) of the curve ``G = 0`` with ``<t, ref>_W > 0``."""
        A = np.vstack([JG, self.w * ref])
        rhs = np.zeros(A.shape[0])
        rhs[-1] = 1.0
        t = np.linalg.solve(A, rhs)
        return t / self.norm(t)

    def correct(self, u_guess: np.ndarray, base_p: np.ndarray, normal: np.ndarray, anchor: np.ndarray,
                phase: tuple[np.ndarray, float]) -> NewtonOutcome:
        """Newton on ``G(u) = 0``, ``<normal, u - anchor>_W = 0``.

        With Newton-chord shooting (``ShootingSettings.chord``) the Jacobian ``G_u`` of the
        last accepted point (:attr:`jacobian`) starts the iteration, its phase row replaced
        by ``phase``.
        """
        wn = self.w * normal
        fun = self.sys.equations(lambda u: self.params(base_p, u), phase, par=self.k,
                                 extra=lambda u: (np.array([wn @ (u - anchor)]), wn[None, :]))
        J0 = None
        if self.settings.shooting.chord and self.jacobian is not None:
            J0 = np.vstack([self.jacobian[:-1], np.concatenate([phase[0], np.zeros(2)]), wn])
        return self.sys.solve(fun, u_guess, self.settings.max_corrector_iterations, J0)

    def easy(self, out: NewtonOutcome) -> bool:
        """The corrector had an easy time, so the next step may grow: at most ``easy_iterations``
        Newton steps, or, with Newton-chord, the kept Jacobian of the last point sufficed (none
        evaluated before the one at the solution)."""
        s = self.settings
        if s.shooting.chord:
            return out.refreshed == 0 and out.jacobians <= 1
        return out.iterations <= s.easy_iterations

    def point(self, index: int, u: np.ndarray, base_p: np.ndarray, out: NewtonOutcome, t: np.ndarray,
              ds: float) -> BranchPoint:
        nodes, T = self.sys.unpack(u[:-1])
        p = self.params(base_p, u)
        fl = floquet(out.data.monodromy, self.problem.f(nodes[0], p))
        ts, xs = sample_nodes(self.sys.flow, nodes, T, p, self.settings.amplitude.n_samples)
        amp = self.settings.amplitude(ts, xs)
        return BranchPoint(index, float(u[-1]), p, nodes[0].copy(), nodes.copy(), T, amp, fl.stable,
                           fl.multipliers, fl, out.iterations, out.residual_norm, ds, t)


def _fold_left_null(GU: np.ndarray) -> tuple[np.ndarray, float]:
    """At a fold: the left null vector ``psi`` of the state block ``G_x`` of ``GU = [G_x, G_p]``
    (N n + 1, N n + 2) and ``|psi . G_p|``, which turns a residual change ``dG`` into the fold's
    shift ``|psi . dG| / |psi . G_p|``."""
    psi = np.linalg.svd(GU[:, :-1])[0][:, -1]
    return psi, abs(psi @ GU[:, -1])


def _unknowns(pt: BranchPoint) -> np.ndarray:
    return np.concatenate([pt.nodes.reshape(-1), [pt.period, pt.p]])


def _sample(pt: BranchPoint) -> EventSample:
    return EventSample(pt.p, pt.x0, pt.period, float(pt.tangent[-1]), pt.floquet, tangent=pt.tangent)


def _beyond_bounds(s: ContinuationSettings, pt: BranchPoint) -> bool:
    """The point ends the branch by amplitude, state or period (then its events are not sought)."""
    return pt.amplitude > s.amplitude_max or np.max(np.abs(pt.nodes)) > s.state_max or pt.period > s.period_max


def _events(tr: _Tracer, par: str, base_p: np.ndarray, a: BranchPoint,
            b: BranchPoint) -> tuple[list[SpecialPoint], str]:
    """Special points between consecutive points ``a``, ``b``, and why the step looks like a jump.

    A refinement whose corrector fails somewhere on the chord means the two points are not
    joined by the branch the chord follows: the step jumped (onto another branch of cycles,
    say), and it is retried smaller.
    """
    found, jumped = [], ""
    for kind in detect_events(_sample(a), _sample(b), tuple(tr.settings.detect)):
        sp, failed = _refine(tr, kind, a, b)
        if failed:
            jumped = f"the {kind} between the points cannot be refined ({sp.message if sp else 'no root'}): the step jumped"
        if sp is not None:
            found.append(replace(sp, par=par, params=tr.params(base_p, np.array([sp.p]))))
    return found, jumped


def _refine(tr: _Tracer, kind: str, a: BranchPoint, b: BranchPoint) -> tuple[SpecialPoint | None, bool]:
    """The located event and whether a corrector solve on the chord failed."""
    ua, ub = _unknowns(a), _unknowns(b)
    d = ub - ua
    phase = tr.phase(a.nodes, a.params)
    failures: list[float] = []
    solved: dict[int, tuple[EventSample, np.ndarray, np.ndarray]] = {}  # id -> (sample, u, G_u)

    def solve_at(sigma: float) -> EventSample | None:
        anchor = ua + sigma * d
        try:
            out = tr.correct(anchor, a.params, d, anchor, phase)
        except IntegrationError:
            out = None
        if out is None or not out.converged:
            failures.append(sigma)
            return None
        t = tr.tangent(out.jacobian[:-1], d)
        nodes, T = tr.sys.unpack(out.u[:-1])
        p = tr.params(a.params, out.u)
        fl = floquet(out.data.monodromy, tr.problem.f(nodes[0], p))
        smp = EventSample(float(out.u[-1]), nodes[0].copy(), T, float(t[-1]), fl, True,
                          tr.p_error(kind, out.jacobian, nodes), t)
        solved[id(smp)] = (smp, out.u.copy(), out.jacobian[:-1])
        return smp

    sa, sb = _sample(a), _sample(b)

    def fold_error(best: EventSample) -> tuple[float, str]:
        # the fold's discretisation error at the located sample (its solve's Jacobian; an end of the
        # chord, where the refinement never improved on it, gets its Jacobian evaluated)
        hit = solved.get(id(best))
        if hit is not None and hit[0] is best:
            return tr.fold_discretisation_error(hit[1], hit[2], a.params)
        pt = a if best is sa else b
        u = _unknowns(pt)
        try:
            GU = tr.sys.evaluate(u[:-1], pt.params, tr.phase(pt.nodes, pt.params), par=tr.k).jac
        except IntegrationError as err:
            return np.nan, f"the discretisation error of the fold is not estimated ({err})"
        return tr.fold_discretisation_error(u, GU, a.params)

    s = tr.settings
    if not s.refine:
        ga, gb = event_function(kind, sa), event_function(kind, sb)
        w = ga / (ga - gb) if np.isfinite(ga) and np.isfinite(gb) and ga != gb else 0.5
        if kind == "fold":
            # linear interpolation of dp/ds misplaces the extremum; the larger end is the safer guess
            p_guess = max(a.p, b.p) if a.tangent[-1] > 0 else min(a.p, b.p)
        else:
            p_guess = a.p + w * (b.p - a.p)
        why = accuracy_issues(kind, (sa, sb), abs(ga - gb), s.trivial_tol)
        return SpecialPoint(kind, b.index, float(p_guess), b.x0.copy(), b.period, "suspect" if why else "guess",
                            float(abs(b.p - a.p)), b.multipliers, 0, "; ".join(["not refined"] + why),
                            tangent=b.tangent), False
    sp = locate_event(kind, solve_at, sa, sb, b.index, s.event_p_tol, s.max_event_iterations, tr.norm(d),
                      s.trivial_tol, final_error=fold_error if kind == "fold" else None)
    if sp is None or kind == "fold":  # the fold's precision includes its discretisation error (fold_error)
        return sp, bool(failures)
    return _with_test_function_error(tr, kind, sp, a, b), bool(failures)


def _with_test_function_error(tr: _Tracer, kind: str, sp: SpecialPoint, a: BranchPoint,
                              b: BranchPoint) -> SpecialPoint:
    """Widen a multiplier event's precision by the integration error of its test function.

    The test function (a multiplier) is recomputed once at the located orbit with a
    tighter integration (CVODES at rtol/100, atol/100; RK4 with twice the steps); the
    change ``dg``, divided by the smaller secant slope of the test function from the
    located point to either end of the bracket, bounds the error of ``p`` that no
    refinement removes.  A ``"converged"`` point whose precision is so widened beyond
    ``event_p_tol`` becomes ``"limited"`` (located as well as the integration allows).
    Skipped for a user-given flow map (``ShootingSettings.flow``), which cannot be refined.
    """
    shooting = tr.settings.shooting
    if shooting.flow is not None:
        return sp
    integ = shooting.integrator
    finer = (replace(integ, rtol=integ.rtol / 100, atol=integ.atol / 100) if integ.method == "cvodes"
             else replace(integ, steps=2 * integ.steps))
    p = tr.params(a.params, np.array([sp.p]))
    try:
        M = flow_map(tr.problem, finer).jacobian(sp.x0, sp.period, p).dx0
        fine = floquet(M, tr.problem.f(sp.x0, p))
    except (IntegrationError, ValueError):
        return sp
    coarse_g = event_function(kind, EventSample(sp.p, sp.x0, sp.period, 0.0, floquet(_monodromy(tr, sp, p),
                                                                                      tr.problem.f(sp.x0, p))))
    fine_g = event_function(kind, EventSample(sp.p, sp.x0, sp.period, 0.0, fine))
    ga, gb = event_function(kind, _sample(a)), event_function(kind, _sample(b))
    if not all(np.isfinite([coarse_g, fine_g, ga, gb])) or sp.p in (a.p, b.p):
        return sp
    # the smaller secant slope from the root to either end: conservative where g curves
    slope = min(abs(ga - coarse_g) / abs(sp.p - a.p), abs(gb - coarse_g) / abs(b.p - sp.p))
    if not slope > 0:
        return sp
    p_int = abs(fine_g - coarse_g) / slope
    if p_int <= sp.precision:
        return sp
    note = (f"precision widened to {p_int:.3g} by the integration error of the test function "
            f"({abs(fine_g - coarse_g):.2g})")
    status = "limited" if sp.status == "converged" and p_int > tr.settings.event_p_tol else sp.status
    return replace(sp, precision=float(p_int), status=status, message="; ".join(m for m in (sp.message, note) if m))


def _monodromy(tr: _Tracer, sp: SpecialPoint, p: np.ndarray) -> np.ndarray:
    """Whole-period monodromy at the located orbit with the branch's own integration."""
    return tr.sys.flow.jacobian(sp.x0, sp.period, p, tr.k).dx0  # as the corrector integrates it


def _initial_tangent(tr: _Tracer, JG: np.ndarray) -> np.ndarray:
    # null vector of the (N n + 1) x (N n + 2) Jacobian, computed in the weighted coordinates
    sw = np.sqrt(tr.w)
    _, _, Vt = np.linalg.svd(JG / sw[None, :])
    t = Vt[-1] / sw
    return t / tr.norm(t)


def trace(problem: Problem, start: PeriodicOrbit | HopfStart | BranchStart,
          method: PseudoArclength = PseudoArclength(),
          settings: ContinuationSettings = ContinuationSettings(), *, par: str | None = None,
          direction: int = 1, callback: Callable[[int, BranchPoint], Any] | None = None) -> Branch:
    """Pseudo-arclength continuation of a branch of periodic orbits in parameter ``par``.

    Parameters
    ----------
    problem : Problem
    start : PeriodicOrbit, HopfStart or BranchStart
        A converged orbit (then ``par`` is required), the result of
        :func:`start_from_hopf` (then the branch moves away from the Hopf point), or a
        :class:`BranchStart` (away from its ``origin``, else in its ``direction``).
    method : PseudoArclength
    settings : ContinuationSettings
    par : str, optional
        Name of the continuation parameter (default: ``start.par`` for a HopfStart).
    direction : {+1, -1}
        Initial sense of the parameter for a PeriodicOrbit start.
    callback : callable ``(step_index, BranchPoint) -> bool | None``, optional
        Called for every accepted point, the start included; returning True stops the
        branch with status ``"callback"``.

    Returns
    -------
    Branch

    Raises
    ------
    ValueError
        Unknown parameter, bad direction, a start outside the parameter bounds, or a
        start orbit that did not converge.
    """
    if direction not in (1, -1):
        raise ValueError(f"direction must be +1 or -1, got {direction!r}")
    hopf_sp: SpecialPoint | None = None
    origin: PeriodicOrbit | None = None
    if isinstance(start, BranchStart):
        if par is not None and par != start.par:
            raise ValueError(f"par={par!r} differs from the start's parameter {start.par!r}")
        par, orbit, origin, direction = start.par, start.orbit, start.origin, start.direction
        if start.special_point is not None:
            hopf_sp = replace(start.special_point, index=0,
                              message=f"switched from this {start.special_point.kind}; {start.special_point.message}")
    elif isinstance(start, HopfStart):
        if par is not None and par != start.par:
            raise ValueError(f"par={par!r} differs from the Hopf start's parameter {start.par!r}")
        par = start.par
        orbit = start.orbit
        hopf_sp = SpecialPoint("hopf", 0, start.hopf_p, start.hopf_x.copy(), start.hopf_period, "converged",
                               np.nan, None, 0, "given Hopf point; the branch emanates from it")
    else:
        orbit = start
    if par is None:
        raise ValueError("par is required when starting from a PeriodicOrbit")
    if not orbit.converged:
        raise ValueError(f"start orbit did not converge (status {orbit.status!r}): {orbit.message}")
    k = problem.index(par)
    s = settings
    if not (s.p_min <= orbit.p[k] <= s.p_max):
        raise ValueError(f"start {par}={orbit.p[k]:.6g} is outside [p_min, p_max] = [{s.p_min:g}, {s.p_max:g}]")
    tr = _Tracer(problem, k, method, s, orbit.period)
    if np.atleast_2d(orbit.nodes).shape[0] != tr.sys.N:
        nodes0 = tr.sys.initial_nodes(orbit.x0, orbit.period, orbit.p)
    else:
        nodes0 = np.atleast_2d(orbit.nodes)
    base_p = np.array(orbit.p, float)
    u = np.concatenate([nodes0.reshape(-1), [orbit.period, base_p[k]]])

    # re-solve the start on its own phase reference: gives the Jacobian with the parameter column
    phase = tr.phase(nodes0, base_p)
    out = tr.correct(u, base_p, np.eye(u.size)[-1], u, phase)
    if not out.converged:
        hint = tr.sys.rk4_hint(nodes0, orbit.period, base_p)
        raise ValueError(f"start orbit does not converge with these shooting settings (status {out.status!r}): "
                         f"{hint + '; ' if hint else ''}{out.message}")
    u = out.u
    tr.jacobian = out.jacobian[:-1]
    t = _initial_tangent(tr, out.jacobian[:-1])
    if origin is not None:
        # near the bifurcation the Jacobian has a second small singular value: orient (and
        # solve) the tangent with the secant from the origin, which the SVD could confuse
        N0 = np.atleast_2d(origin.nodes).shape[0]
        onodes = (np.atleast_2d(origin.nodes) if N0 == tr.sys.N
                  else tr.sys.initial_nodes(origin.x0, origin.period, origin.p))
        away = u - np.concatenate([onodes.reshape(-1), [origin.period, origin.p[k]]])
        t = tr.tangent(out.jacobian[:-1], away)
        sgn = 1.0
    elif isinstance(start, HopfStart):
        sgn = np.sign(t[: tr.sys.n] @ (u[: tr.sys.n] - start.hopf_x))
    else:
        sgn = direction * np.sign(t[-1])
    t = t * (sgn if sgn != 0 else 1.0)

    points = [tr.point(0, u, base_p, out, t, 0.0)]
    specials: list[SpecialPoint] = [hopf_sp] if hopf_sp is not None else []
    status, message = "max_steps", ""
    if callback is not None and callback(0, points[0]):
        return _assemble(par, points, specials, "callback", "stopped by callback at the start point")
    ds = s.ds
    for step in range(1, s.max_steps + 1):
        cur = points[-1]
        phase = tr.phase(cur.nodes, cur.params)
        accepted = None
        while accepted is None:
            pred = u + ds * t
            out = tr.correct(pred, base_p, t, pred, phase)  # integration failures come back as a status
            if out.converged:
                t_new = tr.tangent(out.jacobian[:-1], t)
                if np.sum(tr.w * t_new * (out.u - u)) <= 0.0:
                    # the new tangent points back over the step just made: the corrector
                    # fell onto the branch behind us (a reversal, not a fold)
                    why = "predictor reversal"
                elif np.sum(tr.w * t_new * t) >= method.min_tangent_cos:
                    why = tr.floquet_jump(cur, out)
                    if not why:
                        p_new = float(out.u[-1])
                        pt = tr.point(step, out.u, base_p, out, t_new, ds) if s.p_min <= p_new <= s.p_max else None
                        found, why = ([], "") if pt is None or _beyond_bounds(s, pt) else _events(tr, par, base_p, cur, pt)
                        if not why or ds * s.shrink < s.ds_min:
                            accepted = (out, t_new, pt, found)
                            break
                else:
                    why = "tangent turned too much"
            else:
                why = f"corrector {out.status}: {out.message}"
            ds *= s.shrink
            if ds < s.ds_min:
                status, message = "ds_min", f"step {step}: ds fell below ds_min={s.ds_min:g} ({why})"
                hint = tr.sys.rk4_hint(cur.nodes, cur.period, cur.params)
                if hint:
                    message = f"{message}; {hint}"
                break
        if accepted is None:
            break
        out, t_new, pt, found = accepted
        if pt is None:
            status, message = "p_bound", f"parameter {par}={float(out.u[-1]):.6g} left [{s.p_min:g}, {s.p_max:g}]"
            break
        if pt.amplitude > s.amplitude_max:
            status, message = "amplitude_bound", f"amplitude {pt.amplitude:.6g} > amplitude_max={s.amplitude_max:g}"
            break
        if np.max(np.abs(pt.nodes)) > s.state_max:
            status, message = "state_bound", f"a state exceeds state_max={s.state_max:g}"
            break
        if pt.period > s.period_max:
            status, message = "period_bound", f"period {pt.period:.6g} s > period_max={s.period_max:g} s"
            break
        specials.extend(found)
        points.append(pt)
        u, t = out.u, t_new
        tr.jacobian = out.jacobian[:-1]
        if tr.easy(out):
            ds = min(ds * s.grow, s.ds_max)
        if callback is not None and callback(step, pt):
            status, message = "callback", f"stopped by callback at step {step}"
            break
    return _assemble(par, points, specials, status, message)


def _assemble(par: str, pts: list[BranchPoint], specials: list[SpecialPoint], status: str, message: str) -> Branch:
    return Branch(
        par=par,
        p=np.array([q.p for q in pts]),
        x0=np.array([q.x0 for q in pts]),
        period=np.array([q.period for q in pts]),
        amplitude=np.array([q.amplitude for q in pts]),
        stable=np.array([q.stable for q in pts], bool),
        multipliers=np.array([q.multipliers for q in pts]),
        trivial_error=np.array([q.floquet.trivial_error for q in pts]),
        iterations=np.array([q.iterations for q in pts], int),
        residual_norm=np.array([q.residual_norm for q in pts]),
        ds=np.array([q.ds for q in pts]),
        nodes=np.array([q.nodes for q in pts]),
        special_points=tuple(specials),
        status=status,
        message=message,
    )


# ---------------------------------------------------------------------------- Hopf start
def _normalized_q(q: np.ndarray) -> np.ndarray:
    """``q`` scaled to ``|q| = 1`` and rotated so that ``Re q ⟂ Im q`` with ``|Re q| >= |Im q|``."""
    q = np.asarray(q, complex).reshape(-1)
    q = q / np.linalg.norm(q)
    a, b = q.real, q.imag
    phi = 0.5 * np.arctan2(-2.0 * (a @ b), a @ a - b @ b)
    best = None
    for ph in (phi, phi + 0.5 * np.pi):
        qq = q * np.exp(1j * ph)
        if best is None or np.linalg.norm(qq.real) > np.linalg.norm(best.real):
            best = qq
    return best


def _crossing_speed(problem: Problem, k: int, x: np.ndarray, p: np.ndarray, omega: float, q: np.ndarray) -> float:
    """``Re dlambda/dp_k`` of the eigenvalue ``i omega`` along the equilibrium branch.

    ``lambda' = w^T (dJ/dp_k) q / (w^T q)`` with ``J^T w = i omega w`` and
    ``dJ/dp_k = f_xp + f_xx[dx/dp_k]``, ``dx/dp_k = -J^{-1} f_p``; the second derivatives
    are directional derivatives taken by CasADi AD.
    """
    xs, ps, f = problem.symbols
    sym = type(xs)
    v, dx, dp = sym.sym("v", problem.n), sym.sym("dx", problem.n), sym.sym("dp", problem.m)
    Jv = ca.jtimes(f, xs, v)
    D = ca.Function("dJv", [xs, ps, v, dx, dp], [ca.jtimes(Jv, ca.vertcat(xs, ps), ca.vertcat(dx, dp))])
    J = problem.jac_x(x, p)
    dxdp = -np.linalg.solve(J, problem.jac_p(x, p)[:, k])
    e = np.zeros(problem.m)
    e[k] = 1.0
    Jq = (np.asarray(D(x, p, q.real, dxdp, e), float).reshape(-1)
          + 1j * np.asarray(D(x, p, q.imag, dxdp, e), float).reshape(-1))
    lam, W = np.linalg.eig(J.T)
    w = W[:, np.argmin(np.abs(lam - 1j * omega))]
    return float(((w @ Jq) / (w @ q)).real)


def start_from_hopf(problem: Problem, hopf: Any, amplitude: float | tuple[str, float] | None = None,
                    dp: float | None = None, settings: ShootingSettings = ShootingSettings()) -> HopfStart:
    """First periodic orbit of the branch born at a Hopf point.

    The predictor is ``x(t) ≈ x_H + 2 eps Re(q e^{i omega t})``, ``T ≈ 2 pi / omega``
    (``|q| = 1``).  From the normal form ``z' = lambda(p) z + c1 |z|^2 z`` with
    ``Re lambda ≈ alpha' (p - p_H)`` (``alpha'`` the crossing speed) and ``Re c1 = l1 omega``
    (Kuznetsov's normalisation ``<q, q> = 1``), the cycle has
    ``alpha' (p - p_H) + l1 omega eps^2 = 0``, so

        p - p_H = -l1 omega eps^2 / alpha'   (predicted_dp),

    i.e. a subcritical Hopf (l1 > 0) with alpha' > 0 has its cycles at p < p_H.

    With ``amplitude`` the orbit is solved with its size prescribed and the parameter
    free (unknowns ``[nodes, T, p_par]``), so the side of the Hopf point comes out of the
    solve.  l1 is only trusted for the side: Newton starts at the crossing value
    ``p_H`` and, if that fails, from ``p_H ± delta`` (the side l1 predicts first, then the
    other; ``delta = 0.01 omega / |alpha'|``, where the eigenvalue has moved by 1 % of
    omega).  This matters on vector fields that are only C¹ at the equilibrium (a
    smoothed dead band): their l1 is large or of the wrong sign, since the third
    derivatives at the equilibrium say nothing about finite amplitudes.  When the side
    found disagrees with l1, or the found ``p - p_H`` is off the prediction by more than a
    factor of 3, ``message`` says that l1 is unreliable here.

    Parameters
    ----------
    problem : Problem
    hopf : HopfPoint or object
        With attributes ``par`` (str), ``p`` (m,), ``x`` (n,), ``omega`` (rad/s),
        ``q`` (complex (n,), ``J q = i omega q``), ``l1`` (float, may be nan).
    amplitude : (str, float) or float, optional
        ``("y_w1", 1e-4)``: the maximum of ``x_i(t) - x_H,i`` over the orbit for the named
        state, in that state's units (exact: the phase condition puts ``x0`` at the
        maximum, ``f_i(x0) = 0``, and the amplitude condition is ``x0_i - x_H,i = A``).
        A bare float is the older measure ``<Re q, x0 - x_H> / |Re q| = A`` with a
        Poincaré section through the predictor: it mixes the units of all states, and is
        kept for results recorded with it.
    dp : float, optional
        Instead of ``amplitude``: the ``eps`` for which l1 predicts ``|p - p_H| = dp``
        (needs a finite ``l1``), then solved as a bare-float amplitude.
    settings : ShootingSettings

    Returns
    -------
    HopfStart
    """
    if (amplitude is None) == (dp is None):
        raise ValueError(f"give exactly one of amplitude or dp (got amplitude={amplitude!r}, dp={dp!r})")
    k = problem.index(hopf.par)
    xH = np.asarray(hopf.x, float).reshape(-1)
    pH = np.asarray(hopf.p, float).reshape(-1)
    omega = float(hopf.omega)
    if not (omega > 0):
        raise ValueError(f"hopf.omega must be > 0, got {omega!r}")
    l1 = float(hopf.l1) if hopf.l1 is not None else np.nan
    q = _normalized_q(hopf.q)
    aprime = _crossing_speed(problem, k, xH, pH, omega, q)
    if not (np.isfinite(aprime) and aprime != 0.0):
        raise ValueError(f"the eigenvalue crossing speed at the Hopf point is {aprime!r}: not a transversal Hopf point")
    state = None
    if isinstance(amplitude, tuple):
        if len(amplitude) != 2:
            raise ValueError(f"amplitude must be (state_name, value), got {amplitude!r}")
        name, size = amplitude
        if name not in problem.state_names:
            raise ValueError(f"amplitude state {name!r} is not a state of the problem; states: {list(problem.state_names)}")
        state = problem.state_names.index(name)
        if not (abs(q[state]) > 1e-6 * np.max(np.abs(q))):
            raise ValueError(f"amplitude state {name!r} does not take part in the Hopf mode (|q_i| = {abs(q[state]):.3g})")
        q = q * (abs(q[state]) / q[state])  # q_i real positive: the predictor has x_i maximal at t = 0
        amplitude = size
    rq = np.linalg.norm(q.real)
    if amplitude is not None:
        if not (isinstance(amplitude, (int, float, np.floating)) and amplitude > 0):
            raise ValueError(f"amplitude must be > 0, got {amplitude!r}")
        eps = amplitude / (2.0 * (abs(q[state]) if state is not None else rq))
    else:
        if not (dp > 0):
            raise ValueError(f"dp must be > 0, got {dp!r}")
        if not np.isfinite(l1) or l1 == 0.0:
            raise ValueError(f"dp needs a finite nonzero l1 (l1={l1!r}); give amplitude")
        eps = np.sqrt(dp * abs(aprime) / abs(l1 * omega))
    pred_dp = -l1 * omega * eps**2 / aprime if np.isfinite(l1) else np.nan
    side_l1 = int(np.sign(pred_dp)) if np.isfinite(pred_dp) and pred_dp != 0 else 1

    sysm = ShootingSystem(problem, settings)
    N, n = sysm.N, sysm.n
    T0 = 2.0 * np.pi / omega
    tn = np.arange(N) * T0 / N
    nodes = xH[None, :] + 2.0 * eps * np.real(q[None, :] * np.exp(1j * omega * tn)[:, None])
    delta = 0.01 * omega / abs(aprime)
    if state is None:
        # the l1 prediction first keeps results recorded with this form reproducible
        tries = ([pH[k] + pred_dp] if np.isfinite(pred_dp) else []) + [pH[k]]
        tries += [pH[k] + side_l1 * delta, pH[k] - side_l1 * delta]
    else:
        tries = [pH[k], pH[k] + side_l1 * delta, pH[k] - side_l1 * delta]

    def params_at(value: float) -> np.ndarray:
        p = pH.copy()
        p[k] = value
        return p

    if state is None:
        arow = np.zeros(N * n + 2)
        arow[:n] = q.real / rq
        aoff = arow[:n] @ xH + 2.0 * eps * rq
    none_phase = (np.zeros(N * n), 0.0)

    def fun_for(p0: float):
        phase = sysm.phase_row(nodes, params_at(p0)) if state is None else none_phase

        def fun(u: np.ndarray):
            p = params_at(u[-1])
            ev = sysm.evaluate(u[:-1], p, phase, par=k)
            if state is None:
                return np.concatenate([ev.residual, [arow @ u - aoff]]), np.vstack([ev.jac, arow]), ev
            # phase: x0 is where x_i is extremal (f_i(x0) = 0); amplitude: x0_i - x_H,i = A
            x0 = u[:n]
            prow = np.zeros(N * n + 2)
            prow[:n] = problem.jac_x(x0, p)[state]
            prow[-1] = problem.jac_p(x0, p)[state, k]
            arow_i = np.zeros(N * n + 2)
            arow_i[state] = 1.0
            r = np.concatenate([ev.residual[:-1], [problem.f(x0, p)[state], x0[state] - xH[state] - amplitude]])
            return r, np.vstack([ev.jac[:-1], prow, arow_i]), ev

        return fun

    notes = []
    for p0 in tries:
        u0 = np.concatenate([nodes.reshape(-1), [T0, p0]])
        out = newton_solve(fun_for(p0), u0, settings.tol, max(settings.max_iterations, 15))
        out_p = float(out.u[-1])
        if out.converged:
            break
        notes.append(f"from {hopf.par}={p0:.6g}: {out.status}")
    orbit = sysm.make_orbit(out.u[:-1], params_at(out_p), out)
    side = int(np.sign(out_p - pH[k])) or 1
    msg = out.message
    if out.converged:
        found = out_p - pH[k]
        if np.isfinite(pred_dp) and np.sign(pred_dp) != side:
            notes.append(f"orbit found at {hopf.par}-{hopf.par}_H = {found:.3g}, on the other side than "
                         f"l1={l1:.3g} predicts ({pred_dp:.3g}): l1 is unreliable here")
        elif np.isfinite(pred_dp) and not (1 / 3 <= found / pred_dp <= 3):
            notes.append(f"orbit found at {hopf.par}-{hopf.par}_H = {found:.3g}, l1={l1:.3g} predicts "
                         f"{pred_dp:.3g}: l1 is unreliable here")
        msg = "; ".join(notes + ([msg] if msg else []))
    else:
        hint = sysm.rk4_hint(nodes, T0, pH)
        msg = "; ".join(([hint] if hint else []) + notes)
    return HopfStart(hopf.par, orbit, float(pH[k]), xH.copy(), T0, float(eps), aprime, float(pred_dp), side,
                     out.converged, out.status, msg)
