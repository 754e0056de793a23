"""Differentiable flow maps of the period-scaled ODE ``z' = tau f(z, p)``, ``s in [0, 1]``.

A periodic orbit of period ``T`` is a fixed point of ``phi_T``; scaling time by the
period makes ``T`` an ordinary unknown.  :class:`FlowMap` gives the end state
``phi_tau(x0; p)`` and its exact sensitivities from CasADi: forward sensitivities
of CVODES (``method="cvodes"``) or AD through a fixed-step RK4 scheme built as a
``mapaccum`` CasADi Function (``method="rk4"``).

CasADi integrators are expensive to construct, so :func:`flow_map` caches one
:class:`FlowMap` per ``(rhs Function, settings)`` and every FlowMap caches its
derived Functions (Jacobians per continuation parameter, sampling grids).

:class:`CompiledRK4Flow` is the same RK4 map with the right-hand side and its Jacobian
compiled to C, for large models; a shooting method uses it when it is given as
``ShootingSettings(flow=...)``.

Both have ``refined()``: the same kind of flow map, finer (RK4 with twice the steps, CVODES
at rtol/100 and atol/100, :func:`refined_settings`).  The continuation evaluates one
residual with it at a located fold to estimate the discretisation error of the fold
(:mod:`railhunt.continuation.branch`); a user-given flow without ``refined`` is shot with
as usual, only that estimate is skipped.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import casadi as ca
import numpy as np

from railhunt.continuation.interrupts import casadi_call
from railhunt.continuation.lru import LRUCache
from railhunt.continuation.problem import Problem

__all__ = ["IntegratorSettings", "FlowMap", "FlowJacobian", "IntegrationError", "CompiledRK4Flow", "flow_map",
           "RK4_STABILITY_LIMIT", "rk4_stability", "refined_settings"]

#: ``|h lambda|`` up to which classical RK4 is stable: 2.785 on the negative real axis,
#: 2.828 on the imaginary axis (Hairer & Wanner, Solving ODEs II, Sec. IV.2, Fig. 2.1)
RK4_STABILITY_LIMIT = 2.8

_METHODS = ("cvodes", "rk4")


class IntegrationError(RuntimeError):
    """The integrator failed (step size underflow, too many steps, non-finite state)."""


@dataclass(frozen=True)
class IntegratorSettings:
    """How the flow map is integrated.

    Parameters
    ----------
    method : {"cvodes", "rk4"}
        Variable-order BDF with forward sensitivities, or fixed-step classical RK4 with AD.
    rtol, atol : float
        CVODES relative and absolute tolerances (also used for the sensitivities).
    max_num_steps : int
        CVODES step limit per call.
    steps : int
        Number of RK4 steps per flow-map call (over ``s in [0, 1]``).
    """

    method: str = "cvodes"
    rtol: float = 1e-10
    atol: float = 1e-12
    max_num_steps: int = 100_000
    steps: int = 200

    def __post_init__(self) -> None:
        if self.method not in _METHODS:
            raise ValueError(f"method must be one of {_METHODS}, got {self.method!r}")
        if not (0 < self.rtol < 1):
            raise ValueError(f"rtol must be in (0, 1), got {self.rtol!r}")
        if not (self.atol > 0):
            raise ValueError(f"atol must be > 0, got {self.atol!r}")
        if self.max_num_steps < 1:
            raise ValueError(f"max_num_steps must be >= 1, got {self.max_num_steps!r}")
        if self.steps < 1:
            raise ValueError(f"steps must be >= 1, got {self.steps!r}")


def refined_settings(settings: IntegratorSettings) -> IntegratorSettings:
    """A finer integration of the same kind: CVODES at ``rtol/100, atol/100``, RK4 with twice the steps.

    Used to estimate integration errors by one comparison (an error of the coarse result
    relative to the fine one; for RK4 the fine one's error is 1/16 of the coarse one's).
    """
    if settings.method == "cvodes":
        return replace(settings, rtol=settings.rtol / 100, atol=settings.atol / 100)
    return replace(settings, steps=2 * settings.steps)


@dataclass(frozen=True)
class FlowJacobian:
    """End state of the flow map and its sensitivities.

    Attributes
    ----------
    xf : array (n,)
        ``phi_tau(x0; p)``.
    dx0 : array (n, n)
        ``d xf / d x0`` (the monodromy matrix when ``tau`` is the period).
    dtau : array (n,)
        ``d xf / d tau`` (1/s).
    dpar : array (n,) or None
        ``d xf / d p[k]`` for the requested parameter index ``k``; None when not requested.
    """

    xf: np.ndarray
    dx0: np.ndarray
    dtau: np.ndarray
    dpar: np.ndarray | None


class FlowMap:
    """Flow map ``phi_tau(x0; p)`` of ``z' = tau f(z, p)`` over ``s in [0, 1]``, with sensitivities.

    Prefer :func:`flow_map`, which returns a cached instance.

    Parameters
    ----------
    problem : Problem
        The ODE ``x' = f(x, p)``; only ``problem.rhs`` is used, so problems that differ
        only in reference values share a flow map.
    settings : IntegratorSettings, optional
    **options
        Fields of :class:`IntegratorSettings` (``method="rk4"``, ``rtol=...``) when
        ``settings`` is not given.
    """

    def __init__(self, problem: Problem, settings: IntegratorSettings | None = None, **options: Any) -> None:
        settings = _settings(settings, options)
        self.problem = problem
        self.settings = settings
        self.n, self.m = problem.n, problem.m
        x, p, f = problem.symbols
        sym = type(x)
        tau = sym.sym("tau")
        self._x, self._p, self._tau = x, p, tau
        self._ode = tau * f
        self._jacs: dict[int | None, ca.Function] = {}
        self._samplers: dict[int, ca.Function] = {}
        self._end = self._build_end()

    # ------------------------------------------------------------------ construction
    def _cvodes(self, name: str, grid: Any) -> ca.Function:
        s = self.settings
        dae = {"x": self._x, "p": ca.vertcat(self._tau, self._p), "ode": self._ode}
        opts = {"abstol": s.atol, "reltol": s.rtol, "max_num_steps": s.max_num_steps,
                "fsens_err_con": True, "print_stats": False,
                # failures come back as IntegrationError; keep stderr quiet
                "disable_internal_warnings": True, "show_eval_warnings": False}
        return ca.integrator(name, "cvodes", dae, 0.0, grid, opts)

    def _rk4_step(self, h: float) -> ca.Function:
        x, p, tau = self._x, self._p, self._tau
        F = ca.Function("tf", [x, tau, p], [self._ode])
        k1 = F(x, tau, p)
        k2 = F(x + h / 2 * k1, tau, p)
        k3 = F(x + h / 2 * k2, tau, p)
        k4 = F(x + h * k3, tau, p)
        return ca.Function("rk4_step", [x, tau, p], [x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])

    def _trajectory(self, x0: ca.MX, tau: ca.MX, p: ca.MX, steps: int) -> ca.MX:
        """States after each of ``steps`` equal RK4 steps, (n, steps)."""
        return self._rk4_step(1.0 / steps).mapaccum("rk4", steps)(x0, tau, p)

    def _build_end(self) -> ca.Function:
        x0, tau, p = ca.MX.sym("x0", self.n), ca.MX.sym("tau"), ca.MX.sym("p", self.m)
        xf = self._end_expr(x0, tau, p)
        return ca.Function("flow", [x0, tau, p], [xf], ["x0", "tau", "p"], ["xf"])

    def _end_expr(self, x0: ca.MX, tau: ca.MX, p: ca.MX) -> ca.MX:
        if self.settings.method == "cvodes":
            if not hasattr(self, "_integ"):
                self._integ = self._cvodes("flow_cvodes", 1.0)
            return self._integ(x0=x0, p=ca.vertcat(tau, p))["xf"]
        traj = self._trajectory(x0, tau, p, self.settings.steps)
        return traj[:, -1]

    def _jac_function(self, k: int | None) -> ca.Function:
        if k not in self._jacs:
            n, m = self.n, self.m
            x0, tau = ca.MX.sym("x0", n), ca.MX.sym("tau")
            p = ca.MX.sym("p", m)
            if k is None:
                wrt = ca.vertcat(x0, tau)
                pp = p
            else:
                # a separate scalar symbol for p[k] keeps the sensitivity system at n+2 directions
                pk = ca.MX.sym("pk")
                pp = ca.vertcat(p[:k], pk, p[k + 1:]) if m > 1 else pk
                wrt = ca.vertcat(x0, tau, pk)
            xf = self._end_expr(x0, tau, pp)
            J = ca.jacobian(xf, wrt)
            ins = [x0, tau, p] if k is None else [x0, tau, p, pk]
            self._jacs[k] = ca.Function(f"flow_jac_{k}", ins, [xf, J])
        return self._jacs[k]

    # ------------------------------------------------------------------ evaluation
    def __call__(self, x0: np.ndarray, tau: float, p: np.ndarray) -> np.ndarray:
        """End state ``phi_tau(x0; p)``.

        Parameters
        ----------
        x0 : array (n,)
            Start state.
        tau : float, s
            Integration time (the period, or a segment of it).
        p : array (m,)
            Parameters.

        Returns
        -------
        array (n,)

        Raises
        ------
        IntegrationError
        """
        out = self._call(self._end, x0, float(tau), p)
        return _finite(np.asarray(out, float).reshape(-1))

    def jacobian(self, x0: np.ndarray, tau: float, p: np.ndarray, par: int | None = None) -> FlowJacobian:
        """End state and sensitivities w.r.t. ``x0``, ``tau`` and (optionally) ``p[par]``.

        Parameters
        ----------
        x0 : array (n,)
        tau : float, s
        p : array (m,)
        par : int, optional
            Index of the parameter whose sensitivity is wanted.

        Returns
        -------
        FlowJacobian

        Raises
        ------
        IntegrationError
        """
        n = self.n
        p = np.asarray(p, float).reshape(-1)
        F = self._jac_function(par)
        if par is None:
            xf, J = self._call(F, x0, float(tau), p)
        else:
            xf, J = self._call(F, x0, float(tau), p, float(p[par]))
        xf = _finite(np.asarray(xf, float).reshape(-1))
        J = _finite(np.asarray(J, float).reshape(n, -1))
        return FlowJacobian(xf, J[:, :n], J[:, n], None if par is None else J[:, n + 1])

    def sample(self, x0: np.ndarray, tau: float, p: np.ndarray, n_samples: int) -> np.ndarray:
        """States at ``n_samples`` equally spaced times in ``[0, tau]`` (both ends included).

        Returns
        -------
        array (n_samples, n)
        """
        if n_samples < 2:
            raise ValueError(f"n_samples must be >= 2, got {n_samples!r}")
        if n_samples not in self._samplers:
            x0s, taus, ps = ca.MX.sym("x0", self.n), ca.MX.sym("tau"), ca.MX.sym("p", self.m)
            if self.settings.method == "cvodes":
                grid = list(np.linspace(0.0, 1.0, n_samples)[1:])
                integ = self._cvodes(f"sample_{n_samples}", grid)
                traj = integ(x0=x0s, p=ca.vertcat(taus, ps))["xf"]
            else:
                # one RK4 step per sampling interval at least, as fine as the flow map otherwise
                sub = max(1, int(np.ceil(self.settings.steps / (n_samples - 1))))
                traj = self._trajectory(x0s, taus, ps, sub * (n_samples - 1))[:, sub - 1::sub]
            self._samplers[n_samples] = ca.Function("sample", [x0s, taus, ps], [ca.horzcat(x0s, traj)])
        out = self._call(self._samplers[n_samples], x0, float(tau), p)
        return _finite(np.asarray(out, float).reshape(self.n, n_samples).T)

    def refined(self) -> FlowMap:
        """The cached flow map of the same problem, finer (:func:`refined_settings`)."""
        return flow_map(self.problem, refined_settings(self.settings))

    @staticmethod
    def _call(F: ca.Function, *args: Any) -> Any:
        try:
            with casadi_call():  # Ctrl-C: KeyboardInterrupt, never an IntegrationError
                return F(*args)
        except RuntimeError as err:
            raise IntegrationError(str(err).strip().splitlines()[-1] if str(err).strip() else "integration failed") from err


class CompiledRK4Flow:
    """Classical RK4 flow map ``phi_tau(x0; p)`` of ``z' = tau f(z, p)`` with exact discrete sensitivities.

    Duck-types :class:`railhunt.continuation.integrators.FlowMap` (``__call__``,
    ``jacobian``, ``sample``, ``refined``) for ``IntegratorSettings(method="rk4", steps=steps)``.

    Parameters
    ----------
    problem : Problem
        The problem whose ``rhs`` the compiled functions reproduce (n states, m parameters).
    settings : IntegratorSettings
        ``method="rk4"``; ``steps`` RK4 steps per call over ``s in [0, 1]``.
    f_c, J_c : compiled functions
        ``f(x[n], p[m]) -> xdot[n]`` and ``df/dx(x, p) -> (n, n)`` (dense, column-major),
        each with numpy buffers ``inputs[0]`` (n,), ``inputs[1]`` (m,), ``outputs[0]`` and a
        ``call()`` method (e.g. ``railhunt.model.codegen.CFunction``).

    The right-hand side and its Jacobian are evaluated by the compiled code and the
    classical RK4 scheme is applied to the state together with its variational equations
    ``Phi' = tau (J Phi + [0, f/tau, f_p])`` in numpy.  For a Runge-Kutta scheme this is
    exactly the derivative of the discrete RK4 map, so Newton converges quadratically and
    the results equal those of ``FlowMap(method="rk4", steps=...)``.  The parameter
    derivative ``f_p`` is a central difference (relative step 1e-6); it only enters the
    parameter column of the Newton matrix and the tangent.
    """

    def __init__(self, problem: Problem, settings: IntegratorSettings, f_c: Any, J_c: Any) -> None:
        if settings.method != "rk4":
            raise ValueError(f"CompiledRK4Flow needs method='rk4', got {settings.method!r}")
        self.problem, self.settings = problem, settings
        self.n, self.m = problem.n, problem.m
        self._f, self._J = f_c, J_c
        self.evaluations = 0  # right-hand-side evaluations with Jacobian (cost counter)
        from railhunt.continuation import native_rk4

        #: the same RK4 loop in C over the compiled functions (None: the numpy loop; see native_rk4)
        self.native = native_rk4.load(f_c, J_c, self.n, self.m)

    # ------------------------------------------------------------------ primitives
    def _rhs(self, x: np.ndarray, p: np.ndarray) -> np.ndarray:
        f = self._f
        f.inputs[0][:] = x
        f.inputs[1][:] = p
        f.call()
        return f.outputs[0].copy()

    def _jac(self, x: np.ndarray, p: np.ndarray) -> np.ndarray:
        J = self._J
        J.inputs[0][:] = x
        J.inputs[1][:] = p
        J.call()
        return J.outputs[0].reshape(self.n, self.n, order="F")

    def _fp(self, x: np.ndarray, p: np.ndarray, k: int) -> np.ndarray:
        h = 1e-6 * max(1.0, abs(p[k]))
        pp, pm = p.copy(), p.copy()
        pp[k] += h
        pm[k] -= h
        return (self._rhs(x, pp) - self._rhs(x, pm)) / (2.0 * h)

    # ------------------------------------------------------------------ FlowMap interface
    def __call__(self, x0: np.ndarray, tau: float, p: np.ndarray) -> np.ndarray:
        """End state ``phi_tau(x0; p)`` (n,); IntegrationError on non-finite values."""
        steps = self.settings.steps
        return self._samples(x0, p, float(tau) / steps, steps, 1)[-1]

    def _samples(self, x0: np.ndarray, p: np.ndarray, h: float, sub: int, k: int) -> np.ndarray:
        """``k`` states of plain RK4, ``sub`` steps of ``h`` apart (k, n): in C when :attr:`native` is
        loaded, else step by step here; IntegrationError on non-finite values."""
        x = np.array(x0, float).reshape(-1)
        p = np.asarray(p, float).reshape(-1)
        if self.native is not None:
            X, finished = self.native.samples(x, p, h, sub, k)
            if not finished:
                raise IntegrationError("integration produced non-finite values")
            return X
        out = []
        for _ in range(k):
            for _ in range(sub):
                x = self._step(x, h, p)
            out.append(x)
        return _finite(np.array(out))

    def _step(self, x: np.ndarray, h: float, p: np.ndarray) -> np.ndarray:
        k1 = self._rhs(x, p)
        k2 = self._rhs(x + 0.5 * h * k1, p)
        k3 = self._rhs(x + 0.5 * h * k2, p)
        k4 = self._rhs(x + h * k3, p)
        return x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)

    def jacobian(self, x0: np.ndarray, tau: float, p: np.ndarray, par: int | None = None) -> FlowJacobian:
        """End state and its sensitivities w.r.t. ``x0`` (n, n), ``tau`` (n,) and ``p[par]`` (n,)."""
        n = self.n
        p = np.asarray(p, float).reshape(-1)
        tau = float(tau)
        S = self.settings.steps
        hs = 1.0 / S  # step in the scaled time s
        x = np.array(x0, float).reshape(-1)
        ncol = n + 1 + (par is not None)
        Phi = np.zeros((n, ncol), order="F")
        Phi[:, :n] = np.eye(n)
        if self.native is not None:
            code = self.native.run(x, Phi, tau, p, par, S)
            if code:
                raise IntegrationError(f"a compiled function failed in the RK4 loop (code {code})")
            self.evaluations += 4 * S
            _finite(x)
            _finite(Phi)
            return FlowJacobian(x, Phi[:, :n], Phi[:, n], None if par is None else Phi[:, n + 1])

        def stage(xs: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            f = self._rhs(xs, p)
            J = self._jac(xs, p)
            dP = tau * (J @ P)
            dP[:, n] += f
            if par is not None:
                dP[:, n + 1] += tau * self._fp(xs, p, par)
            return tau * f, dP

        for _ in range(S):
            k1, K1 = stage(x, Phi)
            k2, K2 = stage(x + 0.5 * hs * k1, Phi + 0.5 * hs * K1)
            k3, K3 = stage(x + 0.5 * hs * k2, Phi + 0.5 * hs * K2)
            k4, K4 = stage(x + hs * k3, Phi + hs * K3)
            x = x + hs / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            Phi = Phi + hs / 6.0 * (K1 + 2.0 * K2 + 2.0 * K3 + K4)
        self.evaluations += 4 * S
        _finite(x)
        _finite(Phi)
        return FlowJacobian(x, Phi[:, :n], Phi[:, n], None if par is None else Phi[:, n + 1])

    def sample(self, x0: np.ndarray, tau: float, p: np.ndarray, n_samples: int) -> np.ndarray:
        """States at ``n_samples`` equally spaced times in ``[0, tau]`` (n_samples, n), as FlowMap's RK4."""
        if n_samples < 2:
            raise ValueError(f"n_samples must be >= 2, got {n_samples!r}")
        sub = max(1, int(np.ceil(self.settings.steps / (n_samples - 1))))
        x = np.array(x0, float).reshape(1, -1)
        return np.vstack([_finite(x), self._samples(x[0], p, float(tau) / (sub * (n_samples - 1)), sub, n_samples - 1)])

    def refined(self) -> CompiledRK4Flow:
        """The same compiled RK4 flow with twice the steps (it shares ``f_c`` and ``J_c``)."""
        return CompiledRK4Flow(self.problem, refined_settings(self.settings), self._f, self._J)


def rk4_stability(problem: Problem, states: np.ndarray, p: np.ndarray, h: float) -> float:
    """``h |lambda|_max`` of an explicit RK4 step ``h`` (s) at the given states.

    ``|lambda|_max`` is the largest eigenvalue modulus of ``df/dx`` over ``states``
    (k, n) at parameters ``p`` (m,).  Above :data:`RK4_STABILITY_LIMIT` the step is
    unstable: the integrated states and every sensitivity are garbage (non-finite in the
    end).  Returns nan when a state or the Jacobian is not finite.
    """
    states = np.atleast_2d(np.asarray(states, float))
    if not (np.all(np.isfinite(states)) and np.isfinite(h)):
        return float("nan")
    lam = 0.0
    for x in states:
        J = problem.jac_x(x, p)
        if not np.all(np.isfinite(J)):
            return float("nan")
        lam = max(lam, float(np.max(np.abs(np.linalg.eigvals(J)))))
    return abs(float(h)) * lam


def _settings(settings: IntegratorSettings | None, options: dict[str, Any]) -> IntegratorSettings:
    if settings is not None and options:
        raise ValueError(f"give settings or options, not both (options={sorted(options)})")
    return settings if settings is not None else IntegratorSettings(**options)


def _finite(a: np.ndarray) -> np.ndarray:
    if not np.all(np.isfinite(a)):
        raise IntegrationError("integration produced non-finite values")
    return a


#: flow maps per (right-hand side, settings); the least recently used go first (a sweep builds one rhs per point)
_CACHE: LRUCache = LRUCache(8)


def flow_map(problem: Problem, settings: IntegratorSettings | None = None, **options: Any) -> FlowMap:
    """The cached :class:`FlowMap` for ``problem.rhs`` and ``settings`` (built on first use).

    Parameters
    ----------
    problem : Problem
    settings : IntegratorSettings, optional
    **options
        Fields of :class:`IntegratorSettings` when ``settings`` is not given.
    """
    settings = _settings(settings, options)
    key = (id(problem.rhs), settings)
    hit = _CACHE.get(key)
    # the stored Function reference keeps id() from being reused by another object
    if hit is not None and hit[0] is problem.rhs:
        return hit[1]
    fm = FlowMap(problem, settings)
    _CACHE[key] = (problem.rhs, fm)
    return fm
