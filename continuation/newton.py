"""The one Newton loop of railhunt.continuation: square nonlinear systems ``F(z) = 0``.

:func:`solve` takes ``evaluate(z) -> (F (N,), dF/dz, data)``, where ``dF/dz`` is an
array (N, N) or a zero-argument callable returning it (evaluated only when a step is
taken; it may return ``(dF/dz, data)`` to replace ``data`` with what the Jacobian's
evaluation produced) and ``data`` is anything the caller wants back with the last iterate
(e.g. the monodromy matrix of a shooting evaluation).  :func:`newton` is the same loop for a
separate residual and Jacobian.  Equilibria, Hopf points, shooting and the
pseudo-arclength correctors all use it.

With ``NewtonSettings(chord=True)`` it is the Newton-chord method: the last Jacobian (or
the caller's ``jacobian0``) is kept for further steps as long as each step reduces
``max|F|`` at least by the factor ``chord_contraction``, and refreshed at the current
iterate otherwise.  Worth it when a residual costs much less than its Jacobian (a shooting
residual is one integration; its Jacobian integrates the variational equations as well:
about 20 times the cost on the vehicle); convergence is then linear, with the rate the
staleness of the Jacobian allows (Deuflhard, *Newton Methods for Nonlinear Problems*,
Springer 2004, Sec. 2.1.4: simplified Newton).

Stops, each with its own ``status``:

* ``"converged"``: ``max|F| <= tol``;
* ``"converged_step"``: a full step below ``step_tol`` (the residual's round-off floor);
* ``"noise_floor"``: with ``floor_factor > 0``, a full step no longer halves the
  residual while it lies in ``(tol, floor_factor * tol]``: the evaluation noise (e.g. the
  integration error of a flow map) does not let any step get under ``tol``.  The point
  is usable (``converged`` is True) but only to the residual reached, and the status
  says so;
* ``"integration_failed"``: ``evaluate`` raised
  :class:`~railhunt.continuation.integrators.IntegrationError`;
* ``"diverged"``: ``max|F|`` grew above ``divergence_factor`` times its start value;
* ``"max_iter"`` (also: more than ``max_jacobians`` Jacobian evaluations),
  ``"singular_jacobian"``, ``"line_search_failed"``, ``"non_finite"``.

Failure is reported through ``converged`` / ``status`` / ``message``; callers that
prefer an exception call :meth:`NewtonResult.raise_if_failed`, which raises
:class:`ConvergenceError`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from railhunt.continuation.integrators import IntegrationError

__all__ = ["ConvergenceError", "NewtonSettings", "NewtonResult", "newton", "solve", "CONVERGED"]

#: Armijo constant of the backtracking line search (sufficient decrease of ||F||).
_ARMIJO = 1e-4
#: statuses with ``converged`` True
CONVERGED = ("converged", "converged_step", "noise_floor")


class ConvergenceError(RuntimeError):
    """A Newton iteration did not converge; ``err.result`` holds the :class:`NewtonResult`."""

    def __init__(self, result: "NewtonResult") -> None:
        self.result = result
        super().__init__(f"Newton {result.status} after {result.iterations} iterations: {result.message}")


@dataclass(frozen=True)
class NewtonSettings:
    """Settings of :func:`newton`.

    Parameters
    ----------
    tol : float
        Converged when ``max|F(z)| <= tol`` (absolute, in the units of ``F``).
    max_iter : int
        Maximum number of Newton steps (Jacobian factorisations).
    damping : bool
        Backtracking line search on ``||F||``: halve the step until the residual norm
        decreases sufficiently (Armijo).  ``False`` gives the pure Newton method.
    min_step : float, in (0, 1]
        Smallest step fraction the line search tries before giving up.
    step_tol : float
        Also converged when a full step satisfies ``max|dz| <= step_tol * (1 + max|z|)``,
        i.e. the residual has reached its round-off floor.  ``0`` disables this test.
    floor_factor : float
        Noise floor: a residual in ``(tol, floor_factor * tol]`` that a full step fails to
        halve ends the iteration with status ``"noise_floor"``.  ``0`` disables it; use it
        when ``F`` carries evaluation noise (integrated flow maps).
    divergence_factor : float
        Stop with ``"diverged"`` when ``max|F| > divergence_factor * max(|F(z0)|, tol)``.
    chord : bool
        Newton-chord (module docstring): keep the last Jacobian while it contracts the
        residual by ``chord_contraction`` per step.  A step with a kept Jacobian that does
        not reduce ``max|F|`` at all is discarded and retried with a fresh one.
    chord_contraction : float, in (0, 1)
        Largest ``max|F_new| / max|F|`` of a step with a kept Jacobian before it is refreshed.
    max_jacobians : int or None
        With ``chord``: at most this many Jacobian evaluations (the one at the solution,
        see ``jacobian_at_solution``, not counted); None: no limit besides ``max_iter``.
    jacobian_at_solution : bool
        With a lazy Jacobian, evaluate it once more at the returned iterate, so that the
        result's ``jacobian`` and ``data`` belong to the solution (a chord iteration usually
        ends with a residual-only evaluation).
    """

    tol: float = 1e-10
    max_iter: int = 20
    damping: bool = True
    min_step: float = 2.0**-10
    step_tol: float = 1e-13
    floor_factor: float = 0.0
    divergence_factor: float = math.inf
    chord: bool = False
    chord_contraction: float = 0.5
    max_jacobians: int | None = None
    jacobian_at_solution: bool = False

    def __post_init__(self) -> None:
        if not (isinstance(self.tol, (int, float)) and math.isfinite(self.tol) and self.tol > 0):
            raise ValueError(f"NewtonSettings.tol must be a finite float > 0, got {self.tol!r}")
        if isinstance(self.max_iter, bool) or not isinstance(self.max_iter, (int, np.integer)) or self.max_iter < 1:
            raise ValueError(f"NewtonSettings.max_iter must be an int >= 1, got {self.max_iter!r}")
        if not isinstance(self.damping, (bool, np.bool_)):
            raise ValueError(f"NewtonSettings.damping must be True or False, got {self.damping!r}")
        if not (isinstance(self.min_step, (int, float)) and 0 < self.min_step <= 1):
            raise ValueError(f"NewtonSettings.min_step must be in (0, 1], got {self.min_step!r}")
        if not (isinstance(self.step_tol, (int, float)) and math.isfinite(self.step_tol) and self.step_tol >= 0):
            raise ValueError(f"NewtonSettings.step_tol must be a finite float >= 0, got {self.step_tol!r}")
        if not (isinstance(self.floor_factor, (int, float)) and math.isfinite(self.floor_factor)
                and (self.floor_factor == 0 or self.floor_factor >= 1)):
            raise ValueError(f"NewtonSettings.floor_factor must be 0 (off) or a finite float >= 1, got {self.floor_factor!r}")
        if not (isinstance(self.divergence_factor, (int, float)) and self.divergence_factor > 1):
            raise ValueError(f"NewtonSettings.divergence_factor must be > 1, got {self.divergence_factor!r}")
        for name in ("chord", "jacobian_at_solution"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"NewtonSettings.{name} must be True or False, got {getattr(self, name)!r}")
        if not (isinstance(self.chord_contraction, (int, float)) and 0 < self.chord_contraction < 1):
            raise ValueError(f"NewtonSettings.chord_contraction must be in (0, 1), got {self.chord_contraction!r}")
        if self.max_jacobians is not None and (isinstance(self.max_jacobians, bool)
                                               or not isinstance(self.max_jacobians, (int, np.integer))
                                               or self.max_jacobians < 1):
            raise ValueError(f"NewtonSettings.max_jacobians must be None or an int >= 1, got {self.max_jacobians!r}")


@dataclass(frozen=True, eq=False)
class NewtonResult:
    """Outcome of :func:`newton`.

    Attributes
    ----------
    z : array (N,)
        Last iterate (the solution when ``converged``; the last good iterate on failure).
    converged : bool
        ``status in CONVERGED``.
    status : str
        See the module docstring.
    message : str
        One human-readable line.
    iterations : int
        Newton steps taken (linear solves).
    residual_norm : float
        ``max|F(z)|`` at the returned ``z`` (inf when no evaluation succeeded).
    history : array (iterations + 1,)
        ``max|F|`` at the start and after each step (for convergence-order checks).
    jacobian : array (N, N) or None
        The last ``dF/dz`` computed: at the returned ``z`` when ``evaluate`` returns arrays;
        with a lazy Jacobian (a callable) it is the one of the last Newton step, taken at
        the iterate before ``z`` (None when no step was taken).
    data : object
        The ``data`` that ``evaluate`` returned at ``z`` (None with :func:`newton`), or the
        data a lazy Jacobian returned with it.
    jacobians : int
        Jacobian evaluations (with a lazy Jacobian; equals ``iterations`` without ``chord``,
        plus one with ``jacobian_at_solution``).
    refreshed : int
        Chord steps whose kept Jacobian was too stale and had to be evaluated anew (0
        without ``chord``): a measure of how hard the correction was.
    """

    z: np.ndarray
    converged: bool
    status: str
    message: str
    iterations: int
    residual_norm: float
    history: np.ndarray
    jacobian: np.ndarray | None = None
    data: Any = None
    jacobians: int = 0
    refreshed: int = 0

    def raise_if_failed(self) -> "NewtonResult":
        """Return ``self`` if converged, else raise :class:`ConvergenceError`."""
        if not self.converged:
            raise ConvergenceError(self)
        return self


def _norm(r: np.ndarray) -> float:
    return float(np.max(np.abs(r))) if r.size else 0.0


Evaluation = Callable[[np.ndarray], "tuple[np.ndarray, np.ndarray | Callable[[], np.ndarray], Any]"]


def newton(
    residual: Callable[[np.ndarray], np.ndarray],
    jacobian: Callable[[np.ndarray], np.ndarray],
    z0: np.ndarray,
    settings: NewtonSettings = NewtonSettings(),
) -> NewtonResult:
    """Solve ``residual(z) = 0`` by (damped) Newton iteration (:func:`solve` with a lazy Jacobian).

    Parameters
    ----------
    residual : callable ``z (N,) -> F (N,)``
    jacobian : callable ``z (N,) -> dF/dz (N, N)``
    z0 : array (N,)
        Initial guess.
    settings : NewtonSettings

    Returns
    -------
    NewtonResult
        Never raises for a failed iteration; see ``status``.
    """
    return solve(lambda z: (residual(z), lambda: jacobian(z), None), z0, settings)


def solve(evaluate: Evaluation, z0: np.ndarray, settings: NewtonSettings = NewtonSettings(),
          jacobian0: np.ndarray | None = None) -> NewtonResult:
    """Solve ``F(z) = 0`` with ``evaluate(z) -> (F, dF/dz or a callable giving it, data)``.

    Parameters
    ----------
    evaluate : callable
        See the module docstring; may raise ``IntegrationError``.
    z0 : array (N,)
        Initial guess.
    settings : NewtonSettings
    jacobian0 : array (N, N), optional
        With ``settings.chord``: the Jacobian for the first steps (e.g. the one at the
        previous point of a continuation), kept while it contracts the residual.

    Returns
    -------
    NewtonResult
        Never raises for a failed iteration; see ``status``.
    """
    z = np.array(z0, dtype=float).reshape(-1)
    history: list[float] = []
    state: dict[str, Any] = {"jac": None, "data": None, "rn": math.inf, "last_computed": None,
                             "jacobians": 0, "refreshed": 0}
    held = None if jacobian0 is None or not settings.chord else np.asarray(jacobian0, dtype=float)

    def computed(jac: Any) -> np.ndarray:
        """The Jacobian of the current iterate (evaluated when lazy); its data replaces ``data``."""
        J = jac() if callable(jac) else jac
        if isinstance(J, tuple):
            J, state["data"] = J
        J = np.asarray(J, dtype=float)
        state["jac"] = state["last_computed"] = J
        state["jacobians"] += 1
        return J

    def done(status: str, message: str, k: int) -> NewtonResult:
        if settings.jacobian_at_solution and callable(state["jac"]) and status in CONVERGED:
            try:
                computed(state["jac"])
            except IntegrationError as err:
                status, message = "integration_failed", f"the Jacobian at the solution: {err}"
        jac = state["jac"] if not callable(state["jac"]) else state["last_computed"]
        return NewtonResult(z.copy(), status in CONVERGED, status, message, k, state["rn"],
                            np.asarray(history, float), jac, state["data"], state["jacobians"], state["refreshed"])

    def evaluated(zz: np.ndarray) -> tuple[np.ndarray, Any, Any, float]:
        r, jac, data = evaluate(zz)
        r = np.asarray(r, dtype=float).reshape(-1)
        if r.shape != zz.shape:
            raise ValueError(f"residual returned shape {r.shape} for z of shape {zz.shape}; the system must be square")
        return r, jac, data, _norm(r)

    try:
        r, jac, data, rn = evaluated(z)
    except IntegrationError as err:
        return done("integration_failed", f"at the initial guess: {err}", 0)
    state.update(jac=jac, data=data, rn=rn)
    history.append(rn)
    r_start = rn
    if not np.isfinite(rn):
        return done("non_finite", "residual is not finite at the initial guess", 0)
    if rn <= settings.tol:
        return done("converged", f"|F| = {rn:.3e} <= tol at the initial guess", 0)

    for k in range(1, settings.max_iter + 1):
        fresh = held is None
        if fresh:
            if settings.max_jacobians is not None and state["jacobians"] >= settings.max_jacobians:
                return done("max_iter", f"|F| = {rn:.3e} > tol = {settings.tol:g} after {settings.max_jacobians} "
                                        f"Jacobian evaluations", k - 1)
            try:
                J = computed(jac)
            except IntegrationError as err:
                return done("integration_failed", f"the Jacobian at iteration {k}: {err}", k - 1)
        else:
            J = held
        if J.shape != (z.size, z.size):
            raise ValueError(f"jacobian returned shape {J.shape}, expected {(z.size, z.size)}")
        if not np.all(np.isfinite(J)):
            return done("non_finite", f"Jacobian is not finite at iteration {k}", k - 1)
        try:
            dz = -np.linalg.solve(J, r)
        except np.linalg.LinAlgError:
            return done("singular_jacobian", f"Jacobian is singular at iteration {k}", k - 1)
        if not np.all(np.isfinite(dz)):
            return done("singular_jacobian", f"Newton step is not finite at iteration {k}", k - 1)

        search = settings.damping and fresh  # a kept chord Jacobian that fails is refreshed, not line-searched
        lam = 1.0
        while True:
            z_try = z + lam * dz
            try:
                r_try, jac_try, data_try, rn_try = evaluated(z_try)
            except IntegrationError as err:
                if not search and fresh:
                    return done("integration_failed", f"step {k}: {err}", k - 1)
                r_try, jac_try, data_try, rn_try = None, None, None, math.inf
            if not search:
                break
            if np.isfinite(rn_try) and rn_try <= (1.0 - _ARMIJO * lam) * rn:
                break
            lam *= 0.5
            if lam < settings.min_step:
                return done("line_search_failed",
                            f"no decrease of |F| = {rn:.3e} with steps down to {settings.min_step:g} at iteration {k}",
                            k - 1)
        if settings.chord:
            if not fresh and not (rn_try < rn):
                held = None  # the kept Jacobian is too stale to make progress: retry from z with a fresh one
                state["refreshed"] += 1
                continue
            if not rn_try <= settings.chord_contraction * rn:
                state["refreshed"] += 0 if fresh else 1
                held = None
            else:
                held = J
        small_step = lam == 1.0 and _norm(dz) <= settings.step_tol * (1.0 + _norm(z))
        previous = rn
        z, r, jac, data, rn = z_try, r_try, jac_try, data_try, rn_try
        state.update(jac=jac, data=data, rn=rn)
        history.append(rn)
        if not np.isfinite(rn):
            return done("non_finite", f"residual is not finite after step {k}", k)
        if rn <= settings.tol:
            return done("converged", f"|F| = {rn:.3e} <= tol = {settings.tol:g} after {k} steps", k)
        if (fresh and lam == 1.0 and settings.floor_factor > 0 and rn <= settings.floor_factor * settings.tol
                and rn > 0.5 * previous):
            return done("noise_floor",
                        f"|F| = {rn:.3e} stopped falling above tol = {settings.tol:g} (from {previous:.3e}): "
                        f"the evaluation noise, e.g. the integration error, limits the tolerance", k)
        if rn > settings.divergence_factor * max(r_start, settings.tol):
            return done("diverged", f"|F| grew from {r_start:.3g} to {rn:.3g} in {k} steps", k)
        if small_step:
            return done("converged_step", f"step below step_tol with |F| = {rn:.3e} after {k} steps", k)
    return done("max_iter", f"|F| = {rn:.3e} > tol = {settings.tol:g} after {settings.max_iter} steps",
                settings.max_iter)
