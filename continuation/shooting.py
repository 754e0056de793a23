"""Periodic orbits by single and multiple shooting.

Unknowns are the nodes ``x_0 … x_{N-1}`` (one for single shooting) and the period
``T``; the equations are the matching conditions ``phi_{T/N}(x_i) - x_{i+1} = 0``
(``x_N = x_0``) plus one phase condition that removes the time-shift freedom:

* ``"poincare"``: ``<f(r_0), x_0 - r_0> = 0``, a hyperplane through the reference
  point ``r_0`` normal to the flow there;
* ``"integral"``: ``sum_i <f(r_i), x_i - r_i> / N = 0`` over the reference nodes, the
  rectangle-rule discretisation of the integral phase condition ``∫ <f(r), x - r> dt = 0``
  (it equals ``"poincare"`` for one segment).

Newton uses the exact block Jacobian built from the flow-map sensitivities.  The same
:class:`ShootingSystem` serves the continuation corrector (with the parameter free).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Callable

import numpy as np

from railhunt.continuation.floquet import Floquet, floquet
from railhunt.continuation.integrators import (RK4_STABILITY_LIMIT, FlowMap, IntegrationError, IntegratorSettings,
                                               flow_map, rk4_stability)
from railhunt.continuation.jsonable import fields_json
from railhunt.continuation.newton import NewtonSettings, solve
from railhunt.continuation.problem import Problem

__all__ = ["ShootingSettings", "PeriodicOrbit", "ShootingSystem", "NewtonOutcome",
           "find_periodic_orbit", "sample_orbit", "sample_nodes", "newton_solve"]

_PHASES = ("poincare", "integral")
#: stability bound of classical RK4 along the negative real and the imaginary axis (~2.785, 2.828)
_RK4_STABLE = RK4_STABILITY_LIMIT


@dataclass(frozen=True)
class ShootingSettings:
    """Discretisation and Newton settings for periodic orbits.

    Parameters
    ----------
    segments : int
        Number of shooting segments ``N`` (1 = single shooting).
    phase : {"poincare", "integral"}
        Phase condition (see module docstring).
    tol : float
        Newton converges when the max-norm of the residual (state units) is <= tol.
    max_iterations : int
        Newton iteration limit.
    integrator : IntegratorSettings
        How the built-in CasADi flow map integrates (ignored, and replaced by
        ``flow.settings``, when ``flow`` is given).
    flow : FlowMap-like, optional
        The flow map to shoot with instead of the built-in one: any object with the
        :class:`~railhunt.continuation.integrators.FlowMap` interface (``__call__``,
        ``jacobian``, ``sample``, ``settings``) for the same ODE, e.g. a
        :class:`~railhunt.continuation.integrators.CompiledRK4Flow`.  Optionally
        ``refined()``, the same flow finer (RK4: twice the steps), with which the
        continuation estimates the discretisation error of a fold; without it that
        estimate is skipped, and the fold's message says so.
    chord : bool
        Newton-chord corrections (:mod:`railhunt.continuation.newton`): residuals are
        integrated without sensitivities and the Jacobian of the previous point (in a
        continuation) or of the first iterate is kept while it contracts the residual by
        ``chord_contraction`` per step.  ``max_iterations`` then limits the Jacobian
        evaluations and ``4 max_iterations`` the steps.  Pays off when the sensitivities
        dominate the cost (a compiled RK4 flow of the vehicle: a residual costs about 1/20
        of a Jacobian); the solution and its monodromy matrix are the same.
    chord_contraction : float, in (0, 1)
        Largest residual ratio per chord step before the Jacobian is refreshed.
    """

    segments: int = 1
    phase: str = "poincare"
    tol: float = 1e-9
    max_iterations: int = 10
    integrator: IntegratorSettings = field(default_factory=IntegratorSettings)
    flow: Any = None
    chord: bool = False
    chord_contraction: float = 0.3

    def __post_init__(self) -> None:
        if not isinstance(self.chord, (bool, np.bool_)):
            raise ValueError(f"chord must be True or False, got {self.chord!r}")
        if not (isinstance(self.chord_contraction, (int, float)) and 0 < self.chord_contraction < 1):
            raise ValueError(f"chord_contraction must be in (0, 1), got {self.chord_contraction!r}")
        if self.flow is not None:
            missing = [a for a in ("__call__", "jacobian", "sample", "settings") if not hasattr(self.flow, a)]
            if missing:
                raise ValueError(f"flow must have the FlowMap interface; {type(self.flow).__name__} lacks {missing}")
            if not isinstance(self.flow.settings, IntegratorSettings):
                raise ValueError(f"flow.settings must be IntegratorSettings, got {self.flow.settings!r}")
            object.__setattr__(self, "integrator", self.flow.settings)
        if self.segments < 1:
            raise ValueError(f"segments must be >= 1, got {self.segments!r}")
        if self.phase not in _PHASES:
            raise ValueError(f"phase must be one of {_PHASES}, got {self.phase!r}")
        if not (self.tol > 0):
            raise ValueError(f"tol must be > 0, got {self.tol!r}")
        if self.max_iterations < 1:
            raise ValueError(f"max_iterations must be >= 1, got {self.max_iterations!r}")

    def flow_map(self, problem: Problem) -> FlowMap:
        """The flow map these settings shoot ``problem`` with: ``flow``, or the cached built-in one."""
        return self.flow if self.flow is not None else flow_map(problem, self.integrator)


@dataclass(frozen=True)
class PeriodicOrbit:
    """A periodic orbit found by shooting.

    Attributes
    ----------
    x0 : array (n,)
        A point on the orbit (the first shooting node).
    period : float, s
    p : array (m,)
        Parameters.
    monodromy : array (n, n)
        ``d phi_T / d x0`` at ``x0``.
    multipliers : complex array (n,)
        Floquet multipliers, largest modulus first.
    converged : bool
    status : str
        A status of :mod:`railhunt.continuation.newton`: ``"converged"``, ``"noise_floor"``
        (converged to the integration noise floor above ``tol``), ``"max_iter"``,
        ``"diverged"``, ``"non_finite"``, ``"singular_jacobian"`` or ``"integration_failed"``.
    iterations : int
        Newton iterations (linear solves).
    residual_norm : float
        Max-norm of the shooting residual at the returned point (state units).
    nodes : array (N, n)
        All shooting nodes, ``nodes[0] == x0``.
    floquet : Floquet or None
        Trivial multiplier identification and stability (None if not converged).
    message : str
    integrator : IntegratorSettings
        How the orbit was integrated (used by :func:`sample_orbit`).
    """

    x0: np.ndarray
    period: float
    p: np.ndarray
    monodromy: np.ndarray
    multipliers: np.ndarray
    converged: bool
    status: str
    iterations: int
    residual_norm: float
    nodes: np.ndarray
    floquet: Floquet | None = None
    message: str = ""
    integrator: IntegratorSettings = field(default_factory=IntegratorSettings)

    @property
    def stable(self) -> bool:
        """All nontrivial multipliers inside the unit circle (False if unknown)."""
        return bool(self.floquet is not None and self.floquet.stable)

    def to_json(self) -> dict:
        """All fields as plain JSON values (nan -> None, complex -> [re, im])."""
        return fields_json(self)


@dataclass(frozen=True)
class NewtonOutcome:
    """Result of :func:`newton_solve` on a square system."""

    u: np.ndarray
    residual_norm: float
    iterations: int
    converged: bool
    status: str
    message: str
    jacobian: np.ndarray | None
    data: object
    jacobians: int = 0
    refreshed: int = 0


def newton_solve(fun: Callable[[np.ndarray], tuple[np.ndarray, Any, object]],
                 u0: np.ndarray, tol: float, max_iterations: int,
                 floor_factor: float = 100.0, chord: float | None = None,
                 jacobian0: np.ndarray | None = None) -> NewtonOutcome:
    """Newton's method for ``r(u) = 0`` with ``fun(u) -> (r, dr/du, data)``: the one loop of
    :func:`railhunt.continuation.newton.solve`, undamped, with its noise-floor stop.

    With ``chord`` (the contraction factor, see :class:`ShootingSettings`) it is the
    Newton-chord method: ``fun`` returns ``(r, lazy, None)`` with ``lazy() -> (dr/du,
    data)``, ``jacobian0`` (optional) serves the first steps, ``max_iterations`` limits the
    Jacobian evaluations and ``4 max_iterations`` the steps, and the Jacobian and data of
    the solution are evaluated once at the end.

    Converged when ``max|r| <= tol`` (status ``"converged"``), or with status
    ``"noise_floor"`` when ``max|r| <= floor_factor * tol`` and the residual stopped
    decreasing (by half) from one iteration to the next: the integrator's noise floor,
    which no further Newton step can get under.  Fails with status ``"max_iter"``,
    ``"diverged"`` (residual grew 1e4-fold), ``"non_finite"``, ``"singular_jacobian"`` or
    ``"integration_failed"``.  ``iterations`` counts linear solves.  ``message`` is empty
    for a plain convergence and explains every other stop.
    """
    if chord is None:
        settings = NewtonSettings(tol=tol, max_iter=max_iterations, damping=False, step_tol=0.0,
                                  floor_factor=floor_factor, divergence_factor=1e4)
    else:
        settings = NewtonSettings(tol=tol, max_iter=4 * max_iterations, damping=False, step_tol=0.0,
                                  floor_factor=floor_factor, divergence_factor=1e4, chord=True,
                                  chord_contraction=chord, max_jacobians=max_iterations, jacobian_at_solution=True)
    res = solve(fun, u0, settings, jacobian0)
    message = "" if res.status == "converged" else res.message
    return NewtonOutcome(res.z, res.residual_norm, res.iterations, res.converged, res.status, message,
                         res.jacobian, res.data, res.jacobians, res.refreshed)


@dataclass(frozen=True)
class _Eval:
    """One evaluation of the shooting equations (internal)."""

    residual: np.ndarray        # (N n + 1,)
    jac: np.ndarray             # (N n + 1, N n + 1 [+1])
    segment_jacobians: list     # N arrays (n, n)
    monodromy: np.ndarray       # (n, n)


class ShootingSystem:
    """Shooting equations for one problem and discretisation.

    The unknown vector is ``u = [nodes.ravel(), T]`` (length ``N n + 1``), extended by
    the free parameter value ``p[par]`` in continuation.

    Parameters
    ----------
    problem : Problem
    settings : ShootingSettings
    """

    def __init__(self, problem: Problem, settings: ShootingSettings = ShootingSettings()) -> None:
        self.problem = problem
        self.settings = settings
        self.flow = settings.flow_map(problem)
        self.n = problem.n
        self.N = settings.segments

    @property
    def size(self) -> int:
        """Number of shooting unknowns ``N n + 1`` (without the parameter)."""
        return self.N * self.n + 1

    def pack(self, nodes: np.ndarray, period: float) -> np.ndarray:
        """``[nodes.ravel(), T]``."""
        return np.concatenate([np.asarray(nodes, float).reshape(-1), [float(period)]])

    def unpack(self, u: np.ndarray) -> tuple[np.ndarray, float]:
        """``(nodes (N, n), T)`` from ``u``."""
        return u[: self.N * self.n].reshape(self.N, self.n), float(u[self.N * self.n])

    def initial_nodes(self, x0: np.ndarray, period: float, p: np.ndarray) -> np.ndarray:
        """Nodes ``(N, n)`` obtained by integrating from ``x0`` over the segments."""
        nodes = [np.asarray(x0, float).reshape(-1)]
        for _ in range(self.N - 1):
            nodes.append(self.flow(nodes[-1], period / self.N, p))
        return np.array(nodes)

    def phase_row(self, ref_nodes: np.ndarray, p: np.ndarray,
                  state_scale: np.ndarray | None = None) -> tuple[np.ndarray, float]:
        """Coefficients ``c`` (N n,) and offset ``c·r`` of the linear phase condition ``c·x = c·r``.

        With ``state_scale`` (n,) (typical size of each state, state units) the section is
        orthogonal to the flow in the scaled coordinates ``x_i / scale_i``, i.e.
        ``c_i ∝ f_i / scale_i^2``.  In raw units a state with large numbers tilts the
        section, and along a branch the orbit then slides along itself.
        """
        ref = np.asarray(ref_nodes, float).reshape(self.N, self.n)
        F = np.array([self.problem.f(r, p) for r in ref])
        if state_scale is not None:
            F = F / np.broadcast_to(np.asarray(state_scale, float), (self.n,))[None, :] ** 2
        if self.settings.phase == "poincare":
            F[1:] = 0.0
        else:
            F /= self.N
        scale = np.linalg.norm(F)
        if scale == 0.0:
            raise ValueError("phase reference is an equilibrium (f = 0 there)")
        c = (F / scale).reshape(-1)
        return c, float(c @ ref.reshape(-1))

    def evaluate(self, u: np.ndarray, p: np.ndarray, phase: tuple[np.ndarray, float],
                 par: int | None = None) -> _Eval:
        """Residual and Jacobian at ``u``; with ``par`` the last column is ``d/dp[par]``.

        Parameters
        ----------
        u : array (N n + 1,)
        p : array (m,)
        phase : (array (N n,), float)
            From :meth:`phase_row`.
        par : int, optional
        """
        n, N = self.n, self.N
        nodes, T = self.unpack(u)
        if not (T > 0):
            raise IntegrationError(f"the period became non-positive (T={T:.6g} s)")
        ncol = N * n + 1 + (par is not None)
        R = np.empty(N * n + 1)
        J = np.zeros((N * n + 1, ncol))
        Ms = []
        for i in range(N):
            fj = self.flow.jacobian(nodes[i], T / N, p, par)
            j = (i + 1) % N
            rows = slice(i * n, (i + 1) * n)
            R[rows] = fj.xf - nodes[j]
            J[rows, i * n:(i + 1) * n] += fj.dx0
            J[rows, j * n:(j + 1) * n] -= np.eye(n)
            J[rows, N * n] = fj.dtau / N
            if par is not None:
                J[rows, N * n + 1] = fj.dpar
            Ms.append(fj.dx0)
        c, off = phase
        R[-1] = c @ u[: N * n] - off
        J[-1, : N * n] = c
        M = Ms[0]
        for Mi in Ms[1:]:
            M = Mi @ M
        return _Eval(R, J, Ms, M)

    def residual(self, u: np.ndarray, p: np.ndarray, phase: tuple[np.ndarray, float]) -> np.ndarray:
        """The residual of :meth:`evaluate` alone: one integration per segment, no sensitivities."""
        n, N = self.n, self.N
        nodes, T = self.unpack(u)
        if not (T > 0):
            raise IntegrationError(f"the period became non-positive (T={T:.6g} s)")
        R = np.empty(N * n + 1)
        for i in range(N):
            R[i * n:(i + 1) * n] = self.flow(nodes[i], T / N, p) - nodes[(i + 1) % N]
        c, off = phase
        R[-1] = c @ u[: N * n] - off
        return R

    def equations(self, p: np.ndarray, phase: tuple[np.ndarray, float], extra: Callable | None = None,
                  par: int | None = None) -> Callable[[np.ndarray], tuple[np.ndarray, Any, Any]]:
        """``fun(u) -> (r, dr/du, _Eval)`` for :func:`newton_solve`, lazy when ``settings.chord``.

        Parameters
        ----------
        p : array (m,) or callable ``u -> p``
            Parameters, or how they follow from the unknowns (continuation).
        phase : (array (N n,), float)
        extra : callable ``u -> (rows (k,), row Jacobians (k, len(u)))``, optional
            Equations appended to the shooting equations (e.g. the pseudo-arclength condition).
        par : int, optional
            Free parameter: ``u`` ends with it and the Jacobian gets its column.
        """
        size = self.size

        def params(u: np.ndarray) -> np.ndarray:
            return p(u) if callable(p) else p

        def full(u: np.ndarray) -> tuple[np.ndarray, _Eval]:
            ev = self.evaluate(u[:size], params(u), phase, par=par)
            if extra is None:
                return ev.jac, ev
            return np.vstack([ev.jac, extra(u)[1]]), ev

        def with_extra(u: np.ndarray, r: np.ndarray) -> np.ndarray:
            return r if extra is None else np.concatenate([r, extra(u)[0]])

        if self.settings.chord:
            def fun(u: np.ndarray):
                return with_extra(u, self.residual(u[:size], params(u), phase)), (lambda: full(u)), None
        else:
            def fun(u: np.ndarray):
                J, ev = full(u)
                return with_extra(u, ev.residual), J, ev
        return fun

    def solve(self, fun: Callable, u0: np.ndarray, max_iterations: int,
              jacobian0: np.ndarray | None = None) -> NewtonOutcome:
        """:func:`newton_solve` of ``fun`` (from :meth:`equations`) with these settings' tolerance and chord."""
        s = self.settings
        return newton_solve(fun, u0, s.tol, max_iterations, chord=s.chord_contraction if s.chord else None,
                            jacobian0=jacobian0)

    def rk4_stability(self, nodes: np.ndarray, period: float, p: np.ndarray) -> float:
        """``h |lambda|_max`` of an explicit RK4 flow at ``nodes`` (nan for other integrators).

        ``h = T / (N steps)`` is the RK4 step and ``|lambda|_max`` the largest eigenvalue
        modulus of ``df/dx`` over the nodes (1/s).  Classical RK4 is stable for real
        negative ``h lambda`` down to -2.785 and on the imaginary axis up to 2.828, so
        values above about 2.8 mean the flow map (and its Jacobian) is garbage.
        """
        integ = self.settings.integrator
        if integ.method != "rk4":
            return float("nan")
        return rk4_stability(self.problem, nodes, p, abs(period) / (self.N * integ.steps))

    def rk4_hint(self, nodes: np.ndarray, period: float, p: np.ndarray) -> str:
        """A sentence naming an unstable explicit RK4 step at ``nodes`` ("" when stable or not RK4)."""
        hl = self.rk4_stability(nodes, period, p)
        if not (hl > _RK4_STABLE):
            return ""
        steps = self.settings.integrator.steps
        need = int(np.ceil(steps * hl / (0.5 * _RK4_STABLE)))
        return (f"the explicit RK4 step is unstable: h*|lambda|max = {hl:.3g} > {_RK4_STABLE} with "
                f"h = T/(segments*steps) = {abs(period) / (self.N * steps):.3g} s ({self.N} segment(s) of {steps} "
                f"steps); use about {need} steps per segment or more segments")

    def make_orbit(self, u: np.ndarray, p: np.ndarray, outcome: NewtonOutcome) -> PeriodicOrbit:
        """Package a Newton result as a :class:`PeriodicOrbit`."""
        nodes, T = self.unpack(u)
        n = self.n
        ev = outcome.data if isinstance(outcome.data, _Eval) else None
        if ev is None:
            M = np.full((n, n), np.nan)
            return PeriodicOrbit(nodes[0].copy(), T, np.array(p, float), M, np.full(n, np.nan, complex),
                                 False, outcome.status, outcome.iterations, outcome.residual_norm,
                                 nodes.copy(), None, outcome.message, self.settings.integrator)
        fl = floquet(ev.monodromy, self.problem.f(nodes[0], p))
        return PeriodicOrbit(nodes[0].copy(), T, np.array(p, float), ev.monodromy, fl.multipliers,
                             outcome.converged, outcome.status, outcome.iterations, outcome.residual_norm,
                             nodes.copy(), fl, outcome.message, self.settings.integrator)


def find_periodic_orbit(problem: Problem, x0: np.ndarray, period: float, p: np.ndarray | None = None,
                        settings: ShootingSettings = ShootingSettings(),
                        nodes: np.ndarray | None = None) -> PeriodicOrbit:
    """Periodic orbit near the guess ``(x0, period)`` at fixed parameters, by shooting.

    The phase condition is referred to the initial guess, so ``x0`` of the result lies on
    the hyperplane through the guess normal to the flow.

    Parameters
    ----------
    problem : Problem
    x0 : array (n,)
        A state near the orbit.
    period : float, s
        Period guess.
    p : array (m,), optional
        Parameters (default ``problem.p0``).
    settings : ShootingSettings
    nodes : array (N, n), optional
        Initial nodes for multiple shooting (default: integrate from ``x0``).

    Returns
    -------
    PeriodicOrbit
        ``converged`` False and a failure ``status`` instead of an exception.
    """
    sysm = ShootingSystem(problem, settings)
    p = problem.p0.copy() if p is None else np.asarray(p, float).reshape(-1)
    if not (np.isfinite(period) and period > 0):
        raise ValueError(f"period must be a positive finite number, got {period!r}")
    try:
        guess = sysm.initial_nodes(x0, period, p) if nodes is None else np.asarray(nodes, float).reshape(sysm.N, sysm.n)
    except IntegrationError as err:
        out = NewtonOutcome(np.zeros(sysm.size), np.inf, 0, False, "integration_failed", str(err), None, None)
        return sysm.make_orbit(sysm.pack(np.tile(np.asarray(x0, float), (sysm.N, 1)), period), p, out)
    phase = sysm.phase_row(guess, p)
    out = sysm.solve(sysm.equations(p, phase), sysm.pack(guess, period), settings.max_iterations)
    if not out.converged:
        hint = sysm.rk4_hint(guess, period, p)
        if hint:
            out = replace(out, message=f"{hint} ({out.message})")
    return sysm.make_orbit(out.u, p, out)


def sample_orbit(problem: Problem, orbit: PeriodicOrbit, n_samples: int = 101,
                 flow: Any = None) -> tuple[np.ndarray, np.ndarray]:
    """States over one period of ``orbit``, integrated segment by segment from its nodes.

    Parameters
    ----------
    problem : Problem
    orbit : PeriodicOrbit
    n_samples : int
        Approximate number of samples over the period (at least 2 per segment).
    flow : FlowMap-like, optional
        The flow map the orbit was found with (``ShootingSettings.flow``); default the
        built-in one for ``orbit.integrator``.

    Returns
    -------
    t : array (k,), s
        Times in ``[0, T]``.
    x : array (k, n)
        States.
    """
    flow = flow if flow is not None else flow_map(problem, orbit.integrator)
    return sample_nodes(flow, orbit.nodes, orbit.period, orbit.p, n_samples)


def sample_nodes(flow, nodes: np.ndarray, period: float, p: np.ndarray, n_samples: int) -> tuple[np.ndarray, np.ndarray]:
    """Like :func:`sample_orbit` from a FlowMap, nodes (N, n), period (s) and parameters (m,)."""
    nodes = np.atleast_2d(nodes)
    N = nodes.shape[0]
    per = max(2, int(np.ceil((n_samples - 1) / N)) + 1)
    ts, xs = [], []
    for i, node in enumerate(nodes):
        x = flow.sample(node, period / N, p, per)
        t = (i + np.linspace(0.0, 1.0, per)) * period / N
        keep = slice(None) if i == N - 1 else slice(0, per - 1)
        ts.append(t[keep])
        xs.append(x[keep])
    return np.concatenate(ts), np.vstack(xs)
