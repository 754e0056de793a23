"""Ways to begin a branch of periodic orbits other than a Hopf point.

* :func:`start_from_orbit`: from any guess of an orbit (a state on it, its period and the
  parameters), e.g. the settled end of a long simulation; shooting makes it exact.
* :func:`switch_branch`: onto the branch that crosses a traced one at a branch point of
  cycles (a real multiplier through +1 without a fold: symmetry breaking), or onto the
  period-doubled branch at a period doubling (a multiplier through -1).

Both bifurcations are one mechanism.  A period-doubling point of the cycle of period
``T`` is a branch point of the same cycle seen as an orbit of period ``2 T`` (its
monodromy is ``M^2``, and the multiplier -1 becomes +1).  At a simple branch point the
Jacobian ``G_u`` of the shooting equations in ``u = [nodes, T, p]`` has a two-dimensional
kernel: the tangent of the traced branch and the direction of the crossing branch.  The
latter is taken as the kernel vector orthogonal (in the branch's weighted inner product)
to the traced branch's tangent, as AUTO does; for a pitchfork of cycles (Z2 symmetry,
or the half-period shift of the doubled orbit) that is exactly the symmetry-breaking
direction.  The first orbit of the new branch is then corrected on the hyperplane
orthogonal to that direction at distance ``ds`` from the bifurcation.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from railhunt.continuation.branch import BranchStart, ContinuationSettings, PseudoArclength, _Tracer
from railhunt.continuation.events import SpecialPoint
from railhunt.continuation.integrators import IntegrationError
from railhunt.continuation.problem import Problem
from railhunt.continuation.shooting import PeriodicOrbit, ShootingSettings, find_periodic_orbit

__all__ = ["start_from_orbit", "switch_branch"]

_SWITCHABLE = ("branch_point", "period_doubling")


def start_from_orbit(problem: Problem, x0: np.ndarray, period: float, p: np.ndarray | None, par: str,
                     settings: ShootingSettings = ShootingSettings(), direction: int = 1) -> BranchStart:
    """Begin a branch from a guess of a periodic orbit.

    Parameters
    ----------
    problem : Problem
    x0 : array (n,)
        A state on (or near) the orbit, e.g. the last sample of a settled simulation.
    period : float, s
        Its period (guess).
    p : array (m,) or None
        Parameters (default ``problem.p0``).
    par : str
        The continuation parameter of the branch.
    settings : ShootingSettings
        How the orbit is solved (use the same as the branch's ``ContinuationSettings.shooting``).
    direction : {+1, -1}
        Initial sense of ``par`` along the branch.

    Returns
    -------
    BranchStart
        ``converged`` False, with the shooting status and message, when Newton failed.
    """
    problem.index(par)
    if direction not in (1, -1):
        raise ValueError(f"direction must be +1 or -1, got {direction!r}")
    orbit = find_periodic_orbit(problem, x0, period, p, settings)
    return BranchStart(par, orbit, direction, None, None, orbit.converged, orbit.status, orbit.message)


def _failed(sp: SpecialPoint, orbit: PeriodicOrbit, status: str, message: str) -> BranchStart:
    return BranchStart(sp.par, orbit, 1, orbit, sp, False, status, message)


def switch_branch(problem: Problem, special_point: SpecialPoint,
                  settings: ContinuationSettings = ContinuationSettings(),
                  method: PseudoArclength = PseudoArclength(), ds: float | None = None,
                  side: int = 1) -> BranchStart:
    """First orbit of the branch that bifurcates at a branch point of cycles or a period doubling.

    Parameters
    ----------
    problem : Problem
    special_point : SpecialPoint
        Of kind ``"branch_point"`` or ``"period_doubling"``, from a :class:`~railhunt.continuation.branch.Branch` traced
        with the same ``settings.shooting`` and ``method`` (it carries the parameters and
        the tangent there).
    settings : ContinuationSettings
        The branch's settings; ``settings.shooting`` solves the new orbit.
    method : PseudoArclength
        The branch's metric (the tangent of the special point is unit in it).
    ds : float, optional
        Distance of the first orbit from the bifurcation in the weighted norm
        (default ``settings.ds``).
    side : {+1, -1}
        Which way along the new direction.  For a symmetric pitchfork both sides give
        mirror images of one branch.

    Returns
    -------
    BranchStart
        For :func:`~railhunt.continuation.branch.trace`.  For a period doubling the orbit
        has twice the period.  ``converged`` False with the reason when the point is not
        trustworthy (status ``"suspect"`` or ``"guess"``; ``"converged"`` and ``"limited"``
        are switched from), the kernel is not
        two-dimensional, or the corrector fails.
    """
    sp = special_point
    if sp.kind not in _SWITCHABLE:
        raise ValueError(f"can switch at {_SWITCHABLE}, got a special point of kind {sp.kind!r}")
    if sp.params is None or sp.tangent is None or not sp.par:
        raise ValueError("the special point lacks par, params or tangent: take it from a Branch made by trace")
    if side not in (1, -1):
        raise ValueError(f"side must be +1 or -1, got {side!r}")
    ds = settings.ds if ds is None else float(ds)
    if not (ds > 0):
        raise ValueError(f"ds must be > 0, got {ds!r}")
    k = problem.index(sp.par)
    params = np.array(sp.params, float)
    N, n = settings.shooting.segments, problem.n
    old_t = np.asarray(sp.tangent, float)
    if old_t.size != N * n + 2:
        raise ValueError(f"the special point's tangent has {old_t.size} entries, these settings need "
                         f"{N * n + 2} ({N} segments): use the branch's shooting settings")
    period = sp.period
    if sp.kind == "period_doubling":
        # the doubled orbit, shot with twice the segments so each keeps its length
        settings = replace(settings, shooting=replace(settings.shooting, segments=2 * N))
        old_nodes, old_T, old_p = old_t[:N * n].reshape(N, n), old_t[N * n], old_t[-1]
        old_t = np.concatenate([np.tile(old_nodes, (2, 1)).reshape(-1), [2.0 * old_T, old_p]])
        period = 2.0 * sp.period
    tr = _Tracer(problem, k, method, settings, period)
    try:
        nodes = tr.sys.initial_nodes(sp.x0, period, params)
        u0 = np.concatenate([nodes.reshape(-1), [period, params[k]]])
        phase = tr.phase(nodes, params)
        ev = tr.sys.evaluate(u0[:-1], params, phase, par=k)
    except IntegrationError as err:
        dummy = PeriodicOrbit(sp.x0, period, params, np.full((n, n), np.nan), np.full(n, np.nan, complex),
                              False, "integration_failed", 0, np.inf, np.atleast_2d(sp.x0))
        return _failed(sp, dummy, "integration_failed", str(err))
    origin = PeriodicOrbit(nodes[0].copy(), period, params, ev.monodromy, np.full(n, np.nan, complex), True,
                           "converged", 0, float(np.max(np.abs(ev.residual))), nodes.copy(), None, "",
                           settings.shooting.integrator)
    if not sp.located:  # "converged" or "limited" (to the integration error): a usable location
        return _failed(sp, origin, "not_converged",
                       f"the {sp.kind} at {sp.par}={sp.p:.6g} is {sp.status!r} ({sp.message}): no switch from it")
    # kernel of G_u in the weighted coordinates y = sqrt(w) u, where the tangent is unit
    sw = np.sqrt(tr.w)
    _, sigma, Vt = np.linalg.svd(ev.jac / sw[None, :])
    # G_u has one column more than rows: Vt[-1] is always in the kernel, Vt[-2] (singular
    # value sigma[-1]) is the second kernel direction at a branch point
    kernel = Vt[-2:].T
    ratio = sigma[-1] / sigma[-2] if sigma.size >= 2 else 0.0
    if ratio > 0.1:
        return _failed(sp, origin, "not_a_branch_point",
                       f"the Jacobian's kernel is not two-dimensional here (sigma[-1]/sigma[-2] = {ratio:.3g})")
    t_y = sw * old_t
    t_in = kernel @ (kernel.T @ t_y)
    if np.linalg.norm(t_in) < 0.5 * np.linalg.norm(t_y):
        return _failed(sp, origin, "not_a_branch_point",
                       "the traced branch's tangent is not in the Jacobian's kernel: the point is not on that branch")
    c = kernel.T @ t_in                                  # the old tangent in the kernel basis
    phi = side * (kernel @ np.array([-c[1], c[0]])) / np.linalg.norm(c) / sw  # the kernel direction orthogonal to it
    pred = u0 + ds * phi
    out = tr.correct(pred, params, phi, pred, phase)
    if not out.converged:
        return _failed(sp, origin, out.status, f"corrector at distance ds={ds:g} from the {sp.kind}: {out.message}")
    new_p = tr.params(params, out.u)
    orbit = tr.sys.make_orbit(out.u[:-1], new_p, out)
    away = tr.norm(out.u - u0)
    msg = f"new branch {away:.3g} (weighted) from the {sp.kind} at {sp.par}={sp.p:.8g}"
    return BranchStart(sp.par, orbit, 1, origin, sp, True, "converged", msg)
