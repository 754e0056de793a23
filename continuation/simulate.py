"""Long time integration of ``x' = f(x, p)`` with output on a fixed sample grid.

:func:`simulate` integrates a :class:`~railhunt.continuation.problem.Problem` from
``x0`` over ``[0, t_end]`` and returns the states at ``t = 0, dt_out, 2 dt_out, ...``.

Methods
-------
``"cvodes"``
    CasADi CVODES (variable-order BDF, Newton with the exact Jacobian from the
    expression graph), outputs on the sample grid.  The default: robust for stiff
    contact models.
``"rk4"``
    Classical fixed-step Runge-Kutta (the seed paper's scheme), built as a CasADi
    Function whose single call advances a whole chunk of samples.
``"rk45"``, ``"dop853"``, ``"bdf"``, ``"lsoda"``, ``"radau"``
    ``scipy.integrate.solve_ivp`` with the right-hand side as a CasADi Function and, for
    the implicit methods, the exact AD Jacobian.  Mainly a cross-check.

Long runs are integrated in chunks of ``chunk`` samples, so the integrator's workspace
stays bounded, ``progress`` is called between chunks, and (with ``keep``) only the tail
of the record is stored.  CasADi integrators are built once per
``(rhs, settings, dt_out, chunk length)`` and cached.

A stop condition (:class:`StateBounds` or any callable) is checked at every sample;
when it triggers the run ends with ``status="stopped"`` and keeps every sample up to and
including the offending one.
"""
from __future__ import annotations

import re
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import casadi as ca
import numpy as np

from railhunt.continuation.integrators import RK4_STABILITY_LIMIT, rk4_stability
from railhunt.continuation.interrupts import casadi_call
from railhunt.continuation.problem import Problem

__all__ = ["SimulationSettings", "StateBounds", "Trajectory", "simulate", "METHODS"]

_CASADI_METHODS = ("cvodes", "rk4")
_SCIPY_METHODS = {"rk45": "RK45", "dop853": "DOP853", "bdf": "BDF", "lsoda": "LSODA", "radau": "Radau"}
METHODS = _CASADI_METHODS + tuple(_SCIPY_METHODS)
_IMPLICIT = ("bdf", "lsoda", "radau")


@dataclass(frozen=True)
class SimulationSettings:
    """How :func:`simulate` integrates.

    Parameters
    ----------
    method : str
        One of :data:`METHODS`.
    rtol, atol : float
        Relative and absolute tolerances of the variable-step methods (atol in state units).
    max_step : float or None, s
        Largest step of the variable-step methods; for ``"rk4"`` the fixed step, rounded
        down so that a whole number of steps fills each sample interval (default: one
        step per sample interval).
    max_num_steps : int
        CVODES step limit per sample interval.
    chunk : int
        Samples per integrator call (bounds memory; progress is reported per chunk).

    With ``"rk4"`` and a problem that carries its right-hand side compiled to C
    (``Problem.compiled_rhs``), the RK4 loop runs in C over it
    (:mod:`railhunt.continuation.native_rk4`) instead of CasADi's virtual machine: the same
    scheme and step.
    """

    method: str = "cvodes"
    rtol: float = 1e-8
    atol: float = 1e-10
    max_step: float | None = None
    max_num_steps: int = 100_000
    chunk: int = 1000

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {self.method!r}")
        if not (0 < self.rtol < 1):
            raise ValueError(f"rtol must be in (0, 1), got {self.rtol!r}")
        if not (self.atol > 0):
            raise ValueError(f"atol must be > 0, got {self.atol!r}")
        if self.max_step is not None and not (self.max_step > 0 and np.isfinite(self.max_step)):
            raise ValueError(f"max_step must be a positive finite time in s or None, got {self.max_step!r}")
        if self.max_num_steps < 1:
            raise ValueError(f"max_num_steps must be >= 1, got {self.max_num_steps!r}")
        if self.chunk < 1:
            raise ValueError(f"chunk must be >= 1 sample, got {self.chunk!r}")


@dataclass(frozen=True)
class StateBounds:
    """Stop when a state leaves its interval.

    Parameters
    ----------
    bounds : mapping {index or state name: (lo, hi)}
        Allowed closed interval per state, in state units; ``-inf``/``inf`` for one side.
    message : str
        What leaving the interval means (e.g. ``"wheelset left the contact table"``);
        the run's message adds the state, its value and the time.
    """

    bounds: Mapping[int | str, tuple[float, float]]
    message: str = "state left its bounds"

    def __post_init__(self) -> None:
        for k, b in self.bounds.items():
            if len(b) != 2 or not (float(b[0]) < float(b[1])):
                raise ValueError(f"bounds[{k!r}] must be (lo, hi) with lo < hi, got {b!r}")

    def resolved(self, problem: Problem) -> list[tuple[int, float, float]]:
        """``[(index, lo, hi)]`` with state names replaced by indices."""
        out = []
        for k, (lo, hi) in self.bounds.items():
            if isinstance(k, str):
                if k not in problem.state_names:
                    raise ValueError(f"unknown state {k!r} in StateBounds; states are {list(problem.state_names)}")
                i = problem.state_names.index(k)
            else:
                i = int(k)
                if not 0 <= i < problem.n:
                    raise ValueError(f"state index {k!r} in StateBounds out of range 0..{problem.n - 1}")
            out.append((i, float(lo), float(hi)))
        return out


#: ``stop(t, x) -> str | None``: a message when the run must stop at sample ``(t, x (n,))``.
StopCallable = Callable[[float, np.ndarray], "str | None"]


@dataclass(frozen=True)
class Trajectory:
    """Result of :func:`simulate`.

    Attributes
    ----------
    t : array (k,), s
        Sample times (all of them, or the kept tail).
    x : array (k, n)
        States at ``t``.
    status : {"finished", "stopped", "failed"}
        Reached ``t_end``; stopped by the stop condition; the integrator failed (the
        samples before the failure are kept).
    message : str
        What happened, naming the state and time when stopped.
    t_end : float, s
        Requested end time.
    x_end : array (n,)
        State at the last computed sample (``x[-1]``).
    method : str
    wall_s : float, s
        Wall-clock time of the run.
    """

    t: np.ndarray
    x: np.ndarray
    status: str
    message: str
    t_end: float
    method: str
    wall_s: float
    x_end: np.ndarray = field(repr=False)

    @property
    def success(self) -> bool:
        """True unless the integrator failed (a stopped run is a valid answer)."""
        return self.status != "failed"

    @property
    def t_last(self) -> float:
        """Time of the last computed sample, s."""
        return float(self.t[-1])


# ---------------------------------------------------------------------- stepping backends
class _Stepper:
    """Advances a state by ``k`` sample intervals: ``(x0 (n,), p (m,)) -> X (k, n)``."""

    def __call__(self, x0: np.ndarray, p: np.ndarray, k: int) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError


class _CasadiStepper(_Stepper):
    def __init__(self, problem: Problem, settings: SimulationSettings, dt: float) -> None:
        self.problem, self.settings, self.dt = problem, settings, dt
        self._funcs: dict[int, ca.Function] = {}
        x, p, f = problem.symbols
        self._x, self._p, self._f = x, p, f
        if settings.method == "rk4":
            h = dt if settings.max_step is None else settings.max_step
            self.sub = max(1, int(np.ceil(dt / h - 1e-9)))
            self._sample = self._rk4_sample(dt / self.sub)

    def _rk4_sample(self, h: float) -> ca.Function:
        x, p, f = self._x, self._p, self._f
        F = ca.Function("f", [x, p], [f])
        k1 = F(x, p)
        k2 = F(x + h / 2 * k1, p)
        k3 = F(x + h / 2 * k2, p)
        k4 = F(x + h * k3, p)
        step = ca.Function("rk4_step", [x, p], [x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])
        if self.sub == 1:
            return step
        # mapaccum keeps the graph size independent of the number of steps per sample
        acc = step.mapaccum("rk4_sub", self.sub)
        xs, ps = ca.MX.sym("x", self.problem.n), ca.MX.sym("p", self.problem.m)
        return ca.Function("rk4_sample", [xs, ps], [acc(xs, ps)[:, -1]])

    def function(self, k: int) -> ca.Function:
        """The cached Function advancing ``k`` samples: ``(x0, p) -> (n, k)``."""
        F = self._funcs.get(k)
        if F is None:
            s = self.settings
            if s.method == "cvodes":
                dae = {"x": self._x, "p": self._p, "ode": self._f}
                opts: dict[str, Any] = {"abstol": s.atol, "reltol": s.rtol, "max_num_steps": s.max_num_steps,
                                         "show_eval_warnings": False, "disable_internal_warnings": True}
                if s.max_step is not None:
                    opts["max_step_size"] = s.max_step
                grid = [self.dt * (i + 1) for i in range(k)]
                F = ca.integrator(f"sim_{k}", "cvodes", dae, 0.0, grid, opts)
            else:
                F = self._sample.mapaccum(f"rk4_chunk_{k}", k)
            self._funcs[k] = F
        return F

    def __call__(self, x0: np.ndarray, p: np.ndarray, k: int) -> np.ndarray:
        F = self.function(k)
        with casadi_call():  # Ctrl-C: KeyboardInterrupt, never a "failed" integration
            if self.settings.method == "cvodes":
                out = F(x0=x0, p=p)["xf"]
            else:
                out = F(x0, p)
        return np.asarray(out, float).reshape(self.problem.n, k).T


class _NativeStepper(_Stepper):
    """Plain RK4 in C over the problem's compiled right-hand side (``Problem.compiled_rhs``)."""

    def __init__(self, problem: Problem, settings: SimulationSettings, dt: float, native: Any) -> None:
        self.problem, self.settings, self.dt, self._native = problem, settings, dt, native
        h = dt if settings.max_step is None else settings.max_step
        self.sub = max(1, int(np.ceil(dt / h - 1e-9)))

    def __call__(self, x0: np.ndarray, p: np.ndarray, k: int) -> np.ndarray:
        X, finished = self._native.samples(x0, p, self.dt / self.sub, self.sub, k)
        if not finished:
            raise _PartialFailure(X, "integration produced non-finite values")
        return X


class _ScipyStepper(_Stepper):
    def __init__(self, problem: Problem, settings: SimulationSettings, dt: float) -> None:
        self.problem, self.settings, self.dt = problem, settings, dt
        x, p, f = problem.symbols
        self._f = ca.Function("f", [x, p], [f])
        self._jac = problem.jac_x_function if settings.method in _IMPLICIT else None

    def __call__(self, x0: np.ndarray, p: np.ndarray, k: int) -> np.ndarray:
        from scipy.integrate import solve_ivp

        s, n = self.settings, self.problem.n
        f, jac = self._f, self._jac
        grid = self.dt * np.arange(1, k + 1)
        kwargs: dict[str, Any] = {"rtol": s.rtol, "atol": s.atol}
        if s.max_step is not None:
            kwargs["max_step"] = s.max_step
        if jac is not None:
            kwargs["jac"] = lambda _t, x: np.asarray(jac(x, p), float)
        sol = solve_ivp(lambda _t, x: np.asarray(f(x, p), float).reshape(n), (0.0, grid[-1]), x0,
                        method=_SCIPY_METHODS[s.method], t_eval=grid, **kwargs)
        X = np.asarray(sol.y, float).T.reshape(-1, n)
        if sol.status < 0:
            raise _PartialFailure(X, sol.message)
        return X


class _PartialFailure(RuntimeError):
    def __init__(self, X: np.ndarray, message: str) -> None:
        super().__init__(message)
        self.X = X


_CACHE_SIZE = 32
_CACHE: "OrderedDict[tuple, tuple[ca.Function, _Stepper]]" = OrderedDict()


def _stepper(problem: Problem, settings: SimulationSettings, dt: float) -> _Stepper:
    if settings.method == "rk4" and problem.compiled_rhs is not None:
        from railhunt.continuation.native_rk4 import load_rhs

        native = load_rhs(problem.compiled_rhs, problem.n, problem.m)
        if native is not None:
            return _NativeStepper(problem, settings, dt, native)
    key = (id(problem.rhs), settings.method, settings.rtol, settings.atol, settings.max_step,
           settings.max_num_steps, float(dt))
    hit = _CACHE.get(key)
    # the stored Function reference guards against id() reuse by another object
    if hit is not None and hit[0] is problem.rhs:
        _CACHE.move_to_end(key)
        return hit[1]
    cls = _CasadiStepper if settings.method in _CASADI_METHODS else _ScipyStepper
    st = cls(problem, settings, dt)
    _CACHE[key] = (problem.rhs, st)
    if len(_CACHE) > _CACHE_SIZE:
        _CACHE.popitem(last=False)
    return st


# ---------------------------------------------------------------------- the driver
def simulate(
    problem: Problem,
    x0: Sequence[float] | np.ndarray | None,
    p: Sequence[float] | np.ndarray | None,
    t_end: float,
    dt_out: float,
    method: str | None = None,
    rtol: float | None = None,
    atol: float | None = None,
    max_step: float | None = None,
    stop: StateBounds | StopCallable | None = None,
    *,
    settings: SimulationSettings | None = None,
    keep: float | None = None,
    progress: Callable[[float, float], None] | None = None,
) -> Trajectory:
    """Integrate ``x' = f(x, p)`` from ``x0`` over ``[0, t_end]`` with output every ``dt_out``.

    Parameters
    ----------
    problem : Problem
    x0 : array (n,) or None
        Initial state (default ``problem.x0``).
    p : array (m,) or None
        Parameters (default ``problem.p0``).
    t_end : float, s
        End time; the last sample is at ``round(t_end / dt_out) * dt_out``.
    dt_out : float, s
        Sample interval of the output.
    method, rtol, atol, max_step
        Shorthand for the fields of :class:`SimulationSettings` (not together with
        ``settings``).
    stop : StateBounds or callable ``(t, x (n,)) -> str | None``, optional
        Checked at every sample; a truthy message (or leaving the bounds) ends the run
        with ``status="stopped"``.
    settings : SimulationSettings, optional
    keep : float or None, s
        Keep only the last ``keep`` seconds of samples (None: all).
    progress : callable ``(t_done, t_end)``, optional
        Called after each chunk; may raise (e.g. KeyboardInterrupt) to abort.

    Returns
    -------
    Trajectory
    """
    settings = _resolve_settings(settings, method=method, rtol=rtol, atol=atol, max_step=max_step)
    if not (dt_out > 0 and np.isfinite(dt_out)):
        raise ValueError(f"dt_out must be a positive finite time in s, got {dt_out!r}")
    if not (t_end >= 0 and np.isfinite(t_end)):
        raise ValueError(f"t_end must be a finite time >= 0 in s, got {t_end!r}")
    if keep is not None and not keep >= 0:
        raise ValueError(f"keep must be >= 0 s or None, got {keep!r}")
    n = problem.n
    x = np.asarray(problem.x0 if x0 is None else x0, float).reshape(-1).copy()
    pv = np.asarray(problem.p0 if p is None else p, float).reshape(-1)
    if x.size != n:
        raise ValueError(f"x0 has {x.size} entries, the problem has {n} states")
    if pv.size != problem.m:
        raise ValueError(f"p has {pv.size} entries, the problem has {problem.m} parameters")
    check = _stop_checker(problem, stop)
    total = int(round(t_end / dt_out))
    max_kept = None if keep is None else int(np.floor(keep / dt_out + 1e-9)) + 1

    wall0 = time.perf_counter()
    stepper = _stepper(problem, settings, dt_out)
    pieces: list[np.ndarray] = [x[None, :]]
    kept = 1
    done = 0
    status, message = "finished", f"reached t = {total * dt_out:.6g} s"
    hit = check(np.zeros(1), x[None, :])
    if hit is not None:
        status, message = "stopped", hit[1]
    elif not np.all(np.isfinite(x)):
        status, message = "failed", "initial state is not finite"
    while status == "finished" and done < total:
        k = min(settings.chunk, total - done)
        X, err = _advance(stepper, x, pv, k)
        X, err = _first_non_finite(X, err)
        if err is not None and settings.method == "rk4":
            err += _rk4_hint(problem, X[-1] if X.shape[0] else x, pv, dt_out / stepper.sub)
        if X.shape[0]:
            tt = dt_out * (done + 1 + np.arange(X.shape[0]))
            hit = check(tt, X)
            if hit is not None:
                X = X[: hit[0] + 1]
                status, message = "stopped", hit[1]
            pieces.append(X)
            kept += X.shape[0]
            done += X.shape[0]
            x = X[-1]
            if max_kept is not None and kept > 2 * max_kept:
                # drop whole pieces only; the final trim happens once at the end
                pieces, kept = _trim(pieces, max_kept)
        if status == "finished" and err is not None:
            status, message = "failed", f"integration failed after t = {done * dt_out:.6g} s: {err}"
        if progress is not None:
            progress(done * dt_out, total * dt_out)

    Xall = np.concatenate(pieces, axis=0)
    first = done + 1 - Xall.shape[0]
    if max_kept is not None and Xall.shape[0] > max_kept:
        first += Xall.shape[0] - max_kept
        Xall = Xall[-max_kept:]
    t = dt_out * (first + np.arange(Xall.shape[0]))
    return Trajectory(t=t, x=Xall, status=status, message=message, t_end=float(t_end),
                      method=settings.method, wall_s=time.perf_counter() - wall0, x_end=Xall[-1].copy())


def _resolve_settings(settings: SimulationSettings | None, **fields: Any) -> SimulationSettings:
    given = {k: v for k, v in fields.items() if v is not None}
    if settings is not None:
        if given:
            raise ValueError(f"give settings or {sorted(given)}, not both")
        return settings
    return SimulationSettings(**given)


def _advance(stepper: _Stepper, x: np.ndarray, p: np.ndarray, k: int) -> tuple[np.ndarray, str | None]:
    """``k`` samples from ``x``; on failure the samples that could be computed and the error."""
    try:
        return stepper(x, p, k), None
    except _PartialFailure as err:
        return err.X, str(err)
    except RuntimeError as err:
        if k == 1:
            return np.empty((0, x.size)), _last_line(err)
    # CasADi discards the whole chunk on failure: redo it sample by sample to keep what works
    out = []
    for _ in range(k):
        try:
            X = stepper(x, p, 1)
        except RuntimeError as err:
            return (np.concatenate(out) if out else np.empty((0, x.size))), _last_line(err)
        out.append(X)
        x = X[-1]
        if not np.all(np.isfinite(x)):
            break
    return np.concatenate(out), None


def _last_line(err: BaseException) -> str:
    lines = [ln.strip() for ln in str(err).strip().splitlines() if ln.strip()]
    # CasADi prefixes its messages with the C++ source location, which means nothing to users
    return re.sub(r"^\S*\.(cpp|hpp):\d+:\s*", "", lines[-1]) if lines else type(err).__name__


def _first_non_finite(X: np.ndarray, err: str | None) -> tuple[np.ndarray, str | None]:
    bad = ~np.all(np.isfinite(X), axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        return X[:i], "the state became non-finite"
    return X, err


def _rk4_hint(problem: Problem, x: np.ndarray, p: np.ndarray, h: float) -> str:
    """``"; the explicit RK4 step is unstable: ..."`` when ``h |lambda|_max`` at ``x`` exceeds the limit, else ""."""
    hl = rk4_stability(problem, x, p, h)
    if not (hl > RK4_STABILITY_LIMIT):
        return ""
    return (f"; the explicit RK4 step is unstable: h*|lambda|max = {hl:.3g} > {RK4_STABILITY_LIMIT} at the last "
            f"finite state with h = {h:.3g} s; use max_step <= {h * RK4_STABILITY_LIMIT / hl / 2:.3g} s or an "
            f"implicit method (cvodes, bdf, radau)")


def _trim(pieces: list[np.ndarray], max_kept: int) -> tuple[list[np.ndarray], int]:
    kept = sum(a.shape[0] for a in pieces)
    while len(pieces) > 1 and kept - pieces[0].shape[0] >= max_kept:
        kept -= pieces.pop(0).shape[0]
    return pieces, kept


def _stop_checker(problem: Problem, stop: StateBounds | StopCallable | None) -> Callable[[np.ndarray, np.ndarray], tuple[int, str] | None]:
    """``check(t (k,), X (k, n)) -> (first offending row, message) | None``."""
    if stop is None:
        return lambda t, X: None
    names = problem.state_names
    if isinstance(stop, StateBounds):
        rules = stop.resolved(problem)
        idx = np.array([r[0] for r in rules], int)
        lo = np.array([r[1] for r in rules])
        hi = np.array([r[2] for r in rules])

        def check_bounds(t: np.ndarray, X: np.ndarray) -> tuple[int, str] | None:
            V = X[:, idx]
            bad = (V < lo) | (V > hi)
            rows = np.flatnonzero(bad.any(axis=1))
            if rows.size == 0:
                return None
            r = int(rows[0])
            j = int(np.flatnonzero(bad[r])[0])
            i = int(idx[j])
            return r, (f"{stop.message}: {names[i]} = {X[r, i]:.6g} outside [{lo[j]:.6g}, {hi[j]:.6g}] "
                       f"at t = {t[r]:.6g} s")

        return check_bounds
    if not callable(stop):
        raise TypeError(f"stop must be StateBounds, a callable (t, x) -> message or None, got {type(stop).__name__}")

    def check_callable(t: np.ndarray, X: np.ndarray) -> tuple[int, str] | None:
        for r in range(X.shape[0]):
            msg = stop(float(t[r]), X[r])
            if msg:
                text = msg if isinstance(msg, str) else "stop condition met"
                return r, f"{text} at t = {t[r]:.6g} s"
        return None

    return check_callable
