"""Curves of folds of cycles in two parameters: shooting plus a minimally augmented fold condition.

Unknowns ``u = (y, par, par2)`` with ``y = (nodes, T)`` of the shooting discretisation
(:class:`~railhunt.continuation.shooting.ShootingSystem`, phase condition referred to the
start orbit).  Equations: the shooting equations ``G(y; par, par2) = 0`` and the fold
condition ``g(y; par, par2) = 0``, where ``g`` comes from the bordered system

    [G_y  b] [v]   [0]
    [c^T  0] [g] = [1]

(``G_y`` the Jacobian in the nodes and the period, ``b`` and ``c`` its left and right
singular vectors of the smallest singular value at the start), divided by the weighted
norm of its gradient at the start, so that it measures the distance to the curve in the
metric of the continuation.  ``g = 0`` exactly where
``G_y`` is singular: a fold of the branch of cycles in ``par`` at fixed ``par2``
(Govaerts, *Numerical Methods for Bifurcations of Dynamical Equilibria*, SIAM 2000,
Ch. 3: minimally augmented systems).  The curve is traced by
:func:`~railhunt.continuation.curve.trace_curve`, so it is followed where it turns.

Derivatives: ``G_y`` and ``G_par`` are the exact flow-map sensitivities; ``G_par2`` is a
central difference of the shooting residual; the gradient of ``g`` is
``-psi^T d(G_u v)`` with ``psi`` from the transposed bordered system, and ``d(G_u v)`` a
central difference of the sensitivities along ``v`` (second derivatives of the flow map
are not available; a forward difference from the Jacobian at the point, one more shooting
Jacobian per Newton step).  Newton then converges linearly near the curve; give the
corrector a few more iterations and a noise floor (``CurveSettings(max_corrector_iterations=15,
floor_factor=100)``).
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from railhunt.continuation.curve import CurveProblem, trace_curve
from railhunt.continuation.problem import Problem
from railhunt.continuation.shooting import ShootingSettings, ShootingSystem
from railhunt.continuation.two_parameter import Codim2Curve, Codim2Settings, _readings

__all__ = ["fold_of_cycles_curve"]


def fold_of_cycles_curve(problem: Problem, start: Any, par: str, par2: str,
                         settings: Codim2Settings = Codim2Settings(),
                         shooting: ShootingSettings = ShootingSettings(), *, direction: int = 1,
                         at_values2: Any = ()) -> Codim2Curve:
    """Curve of folds of cycles through (or near) ``start`` in ``(par, par2)``.

    Parameters
    ----------
    problem : Problem
    start : PeriodicOrbit or SpecialPoint
        An orbit at or near a fold of cycles in ``par``: needs ``x0`` (n,), ``period`` (s)
        and the parameter vector as ``params`` (a SpecialPoint of kind ``"fold"``) or ``p``
        (m,) (a PeriodicOrbit).  It is corrected onto the curve at fixed ``par2``.
    par, par2 : str
        The parameter of the fold and the second free parameter.
    settings : Codim2Settings
        ``x_scale`` for the nodes, ``p_scale`` / ``p2_scale``, bounds; the period is scaled
        by the start period.
    shooting : ShootingSettings
        Discretisation and integrator (its ``tol`` is not used: ``settings.curve.tol`` is).
    direction : {+1, -1}
        Initial sense of ``par2``.
    at_values2 : sequence of float
        Values of ``par2`` at which to read the curve by a corrector solve with ``par2``
        held there (:attr:`Codim2Curve.readings`: ``value`` the fold's ``par``, ``x`` the
        first node, ``period``).

    Returns
    -------
    Codim2Curve
        ``kind="fold_of_cycles"``; ``x`` holds the first node, ``period`` the period.

    Notes
    -----
    The phase condition and the borders ``b``, ``c`` are those of the start; start at or
    close to a fold (e.g. a located fold of :func:`~railhunt.continuation.branch.trace`):
    from far away the first correction may converge to the equilibrium seen as a
    "cycle" on the Poincaré section.  Near a Hopf point this matters even from close by:
    the small cycles there have ``par`` quadratic in their amplitude, so the Hopf point
    itself solves the fold system, and a start whose amplitude is off by tens of per cent
    (a fold located on a branch only to a tolerance in ``par``, where ``par`` is flat) can
    slide onto it; compare the amplitude of the curve's cycles with the start's.
    """
    if par2 == par:
        raise ValueError(f"par2 must differ from the fold parameter {par!r}")
    k1, k2 = problem.index(par), problem.index(par2)
    params_vec = getattr(start, "params", None)
    base = np.asarray(params_vec if params_vec is not None else start.p, float).reshape(-1).copy()
    if base.size != problem.m:
        raise ValueError(f"start has {base.size} parameters, the problem {problem.m}")
    sysm = ShootingSystem(problem, shooting)
    n, N = sysm.n, sysm.N
    ny = N * n + 1
    T0 = float(start.period)
    nodes = getattr(start, "nodes", None)
    if nodes is None or np.atleast_2d(nodes).shape != (N, n):
        nodes = sysm.initial_nodes(np.asarray(start.x0, float), T0, base)
    nodes = np.atleast_2d(np.asarray(nodes, float))
    phase = sysm.phase_row(nodes, base)
    y0 = sysm.pack(nodes, T0)

    def params(u: np.ndarray) -> np.ndarray:
        pv = base.copy()
        pv[k1], pv[k2] = u[ny], u[ny + 1]
        return pv

    def residual(y: np.ndarray, pv: np.ndarray) -> np.ndarray:
        nd, T = sysm.unpack(y)
        R = np.array([sysm.flow(nd[i], T / N, pv) - nd[(i + 1) % N] for i in range(N)]).reshape(-1)
        c, off = phase
        return np.append(R, c @ y[:-1] - off)

    def h_par2(u: np.ndarray) -> float:
        return 1e-6 * max(abs(u[ny + 1]), settings.p2_scale * 1e-3)

    # G_par2: a central difference of the residual on a fixed-step flow, a smooth function of par2.  An adaptive
    # flow (CVODES) is not: its step control puts noise of about rtol / h into that difference (1e-4 at rtol
    # 1e-10), and the fold row's difference of Jacobians divides it by h once more (the curve's tangents then
    # jumped by 35 degrees between neighbouring points); there the column comes from the integrator's
    # sensitivities, at the cost of a second shooting Jacobian
    adaptive_flow = getattr(getattr(sysm.flow, "settings", None), "method", "rk4") != "rk4"

    def full_jacobian(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, Any]:
        """Residual (ny,), [G_y, G_par, G_par2] (ny, ny + 2) and the shooting evaluation at ``u``."""
        pv = params(u)
        ev = sysm.evaluate(u[:ny], pv, phase, par=k1)
        if adaptive_flow:
            col = sysm.evaluate(u[:ny], pv, phase, par=k2).jac[:, -1]
        else:
            h = h_par2(u)
            pp, pm = pv.copy(), pv.copy()
            pp[k2] += h
            pm[k2] -= h
            col = (residual(u[:ny], pp) - residual(u[:ny], pm)) / (2 * h)
        return ev.residual, np.hstack([ev.jac, col[:, None]]), ev

    _, J0, _ = full_jacobian(np.concatenate([y0, [base[k1], base[k2]]]))
    U, _, Vt = np.linalg.svd(J0[:, :ny])
    b_border, c_border = U[:, -1], Vt[-1]

    def bordered(M: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
        A = np.block([[M, b_border[:, None]], [c_border[None, :], np.zeros((1, 1))]])
        e = np.zeros(ny + 1)
        e[-1] = 1.0
        sol = np.linalg.solve(A, e)
        psi = np.linalg.solve(A.T, e)[:ny]
        return sol[:ny], float(sol[-1]), psi

    s = settings
    th = s.theta
    xs = np.broadcast_to(np.asarray(s.x_scale, float), (n,))

    g_scale = [1.0]

    def evaluate(u: np.ndarray):
        R, J, ev = full_jacobian(u)
        v, g, psi = bordered(J[:, :ny])

        def jacobian() -> np.ndarray:
            # forward difference from the Jacobian at u (one more shooting Jacobian per Newton step, not two):
            # its O(h) error only slows the already linear convergence
            # relative step 1e-5: the parameter columns are themselves differences (of the rhs in the compiled
            # flows), whose round-off a much smaller step would amplify (1e-7 gave 30 % errors on the vehicle)
            h = 1e-5 * (1.0 + float(np.max(np.abs(u[:ny])))) / max(float(np.max(np.abs(v))), 1e-300)
            du = np.zeros_like(u)
            du[:ny] = h * v
            dJv = (full_jacobian(u + du)[1] - J) / h
            return np.vstack([J, -(psi @ dJv) / g_scale[0]])

        return np.append(R, g / g_scale[0]), jacobian, ev

    weights = np.concatenate([np.tile(th / ny / xs**2, N), [th / ny / T0**2],
                              [(1 - th) / 2 / s.p_scale**2, (1 - th) / 2 / s.p2_scale**2]])

    def stop(u: np.ndarray) -> str | None:
        if not (s.p_min <= u[ny] <= s.p_max):
            return f"p_bound: {par}={u[ny]:.6g} left [{s.p_min:g}, {s.p_max:g}]"
        if not (s.p2_min <= u[ny + 1] <= s.p2_max):
            return f"p2_bound: {par2}={u[ny + 1]:.6g} left [{s.p2_min:g}, {s.p2_max:g}]"
        if not (u[ny - 1] > 0):
            return f"period_bound: the period became non-positive (T={u[ny - 1]:.6g} s)"
        return None

    u0 = np.concatenate([y0, [base[k1], base[k2]]])
    # g in units of its own gradient: g / |grad g| (dual weighted norm) is the weighted distance to the fold,
    # so the corrector's tol means the same for it as for the shooting residual.  Near a Hopf point g is of
    # the order of the cycle's amplitude squared, and unscaled the noise floor of the corrector would leave
    # the fold uncertain by a sizeable part of the cycle
    row0 = evaluate(u0)[1]()[-1]
    g_scale[0] = float(np.sqrt(np.sum(row0**2 / weights))) or 1.0
    curve = CurveProblem(evaluate, weights, {}, stop, lambda u: f"{par}={u[ny]:.10g}, {par2}={u[ny + 1]:.10g}")
    trace = trace_curve(curve, u0, s.curve, direction=direction)
    status, message = trace.status, trace.message
    if status == "bound":
        status, message = message.split(": ", 1)
    pts = trace.points
    readings = _readings(curve, pts, ny + 1, par2, at_values2, s.curve,
                         lambda q: {"value": float(q.u[ny]), "x": q.u[:n].copy(), "period": float(q.u[ny - 1])})
    if pts and stop(pts[-1].u):
        pts = pts[:-1]
    k = len(pts)
    nan = np.full(k, math.nan)
    return Codim2Curve("fold_of_cycles", par, par2, np.array([q.u[ny] for q in pts]),
                       np.array([q.u[ny + 1] for q in pts]), np.array([q.u[:n] for q in pts]).reshape(k, n),
                       nan, nan.copy(), np.array([q.u[ny - 1] for q in pts]),
                       np.array([q.iterations for q in pts], int), (), status, message, readings)
