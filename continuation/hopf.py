"""Hopf points: exact location by Newton on the augmented system, first Lyapunov coefficient, curves.

Augmented system (real form), unknowns ``z = (x (n), alpha, omega, v_re (n), v_im (n))``::

    f(x, p(alpha))                  = 0      (n)   equilibrium
    J v_re + omega v_im             = 0      (n)   J (v_re + i v_im) = i omega (v_re + i v_im)
    J v_im - omega v_re             = 0      (n)
    Re(w^H v) - 1 = w_re.v_re + w_im.v_im - 1 = 0
    Im(w^H v)     = w_re.v_im - w_im.v_re     = 0

with ``J = df/dx (x, p)``, ``alpha`` the entry ``par`` of ``p`` and ``w`` a fixed complex
reference vector (the unit eigenvector of the initial guess), which fixes the length and
the phase of ``v``.  The ``3n + 2`` equations are regular at a nondegenerate Hopf point
(simple pair ``+-i omega``, ``omega > 0``, transversal crossing), so Newton converges
quadratically.  Its Jacobian is exact: ``J v`` is a CasADi forward directional derivative
of ``f`` and differentiating it again gives the second derivatives symbolically.  Unlike
test functions on the bialternate product, this system has no spurious solutions at
neutral saddles (real pairs ``+-k``).

Normalisations of :class:`HopfPoint` (Kuznetsov, *Elements of Applied Bifurcation Theory*,
3rd ed., Sections 3.5 and 5.4)::

    J q = i omega q,            q^H q = 1,   largest-modulus entry of q real positive
    J^T p = -i omega p,         <p, q> = p^H q = 1   (<a, b> = sum conj(a_i) b_i)

First Lyapunov coefficient (Kuznetsov eq. (3.20) / (5.39))::

    l1 = 1/(2 omega) Re[ <p, C(q, q, conj q)> - 2 <p, B(q, J^-1 B(q, conj q))>
                         + <p, B(conj q, (2 i omega I - J)^-1 B(q, q))> ]

with ``B``, ``C`` the second and third derivatives of ``f`` in ``x`` as symmetric multilinear
forms.  ``l1 < 0``: supercritical (stable cycles born on the unstable side); ``l1 > 0``:
subcritical.  Scaling: replacing ``q`` by ``s q`` (and ``p`` by ``p / conj s``) multiplies
the value by ``|s|**2``.  With ``q^H q = 1`` this is Kuznetsov's value; for the planar normal
form ``x' = -omega y + sigma (x^2 + y^2) x, y' = omega x + sigma (x^2 + y^2) y`` it is
``2 sigma / omega`` (in the complex coordinate ``z = x + i y``, ``z' = i omega z + sigma |z|^2 z``,
the eigenvector of unit length is ``q = (1, -i)/sqrt 2`` and ``z = sqrt 2 * w`` with ``w`` the
coordinate along ``q``; the "Re(c)/omega" form corresponds to ``q = (1, -i)/2``).
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass, replace
from typing import Sequence

import casadi as ca
import numpy as np

from railhunt.continuation.eigen import Crossing, EigenSweep, first_crossing
from railhunt.continuation.jsonable import fields_json, json_ready
from railhunt.continuation.lru import LRUCache
from railhunt.continuation.newton import NewtonSettings, newton
from railhunt.continuation.problem import Problem

__all__ = ["HopfPoint", "HopfCurve", "hopf_system", "solve_hopf", "locate_hopf", "first_lyapunov", "first_lyapunov_at",
           "continue_hopf"]

#: compiled augmented/multilinear Functions per right-hand side: they depend on ``rhs`` only,
#: so problems that differ in reference values (``with_params``) share them; the least recently used
#: right-hand sides go first (a sweep builds one per point)
_FUNCTIONS: LRUCache = LRUCache(8)


@dataclass(frozen=True, eq=False)
class HopfPoint:
    """A Hopf point of ``x' = f(x, p)`` located in parameter ``par``.

    Attributes
    ----------
    par : str
        Name of the parameter that was solved for.
    p : array (m,)
        Full parameter vector at the Hopf point.
    value : float
        ``p[par]``.
    x : array (n,)
        Equilibrium.
    omega : float, rad / time unit, > 0
        Frequency of the critical pair ``+-i omega``.
    q : array (n,) complex
        Right eigenvector, ``J q = i omega q``, ``q^H q = 1``, largest entry real positive.
    p_adjoint : array (n,) complex
        Adjoint eigenvector, ``J^T p = -i omega p``, ``p^H q = 1``.
    l1 : float
        First Lyapunov coefficient for this normalisation (NaN if not computed).
    crossing_speed : float, 1 / (time unit * unit of par)
        ``d Re(lambda) / d par`` along the equilibrium branch (transversality; > 0 means
        the pair becomes unstable as ``par`` increases).  The same name is used on
        :class:`~railhunt.continuation.branch.HopfStart`.
    period : float, time unit (property)
        ``2 pi / omega``, the period of the cycles born here.
    converged : bool
    status : str
        Newton status (``"converged"``, ``"max_iter"``, ...), ``"zero_frequency"``
        (converged to ``omega ~ 0``: Bogdanov-Takens point), or ``"no_crossing"``.
    message : str
    iterations : int
        Newton steps on the augmented system.
    residual_norm : float
        ``max|G(z)|`` of the augmented system at the returned point.
    history : array
        Residual norms of the Newton iteration.
    """

    par: str
    p: np.ndarray
    value: float
    x: np.ndarray
    omega: float
    q: np.ndarray
    p_adjoint: np.ndarray
    l1: float
    crossing_speed: float
    converged: bool
    status: str
    message: str
    iterations: int
    residual_norm: float
    history: np.ndarray

    @property
    def period(self) -> float:
        """``2 pi / omega`` (time unit of the ODE; NaN when not converged)."""
        return float(2.0 * np.pi / self.omega) if self.omega > 0 else float("nan")

    def to_json(self) -> dict:
        """All fields and ``period`` as plain JSON values (nan -> None, complex -> [re, im])."""
        return {**fields_json(self), "period": json_ready(self.period)}


@dataclass(frozen=True, eq=False)
class HopfCurve:
    """Hopf points continued in a second parameter.

    Attributes
    ----------
    par : str
        Parameter solved for at each point (the Hopf parameter).
    par2 : str
        Parameter prescribed along the curve.
    par2_values : array (k,)
    par_values : array (k,)
        Hopf value of ``par`` at each ``par2_values`` (NaN where the solve failed).
    omega : array (k,)
        Hopf frequency (rad / time unit).
    l1 : array (k,)
        First Lyapunov coefficient (NaN if not computed or failed).
    x : array (k, n)
        Equilibria.
    converged : array (k,) bool
    status : array (k,) of str
    iterations : array (k,) int
    points : tuple of HopfPoint, length k
    """

    par: str
    par2: str
    par2_values: np.ndarray
    par_values: np.ndarray
    omega: np.ndarray
    l1: np.ndarray
    x: np.ndarray
    converged: np.ndarray
    status: np.ndarray
    iterations: np.ndarray
    points: tuple[HopfPoint, ...]


# ---------------------------------------------------------------------------- symbolics
def _cache(problem: Problem) -> dict:
    key = (id(problem.rhs), _sym_type(problem))
    hit = _FUNCTIONS.get(key)
    if hit is None or hit[0] is not problem.rhs:  # the stored reference keeps id() from being reused
        hit = _FUNCTIONS[key] = (problem.rhs, {})
    return hit[1]


def _sym_type(problem: Problem) -> type:
    return ca.SX if isinstance(problem.symbols[0], ca.SX) else ca.MX


class _Buffered:
    """A CasADi Function called on numpy arrays through ``Function.buffer``: dense numpy results, no DM.

    The same evaluation (the same numbers) as ``np.asarray(fun(*args))`` for each output, without
    the conversions to and from DM, which cost about as much as evaluating the small functions of
    the Hopf system.  Inputs are dense; results are fresh arrays of each output's shape.  One
    set of buffers per Function: not for concurrent calls from several threads (railhunt's
    parallel sweeps use processes).
    """

    def __init__(self, fun: ca.Function) -> None:
        self.fun = fun
        self._args = [np.zeros(fun.nnz_in(i)) for i in range(fun.n_in())]
        self._res = [np.zeros(fun.nnz_out(i)) for i in range(fun.n_out())]
        for i in range(fun.n_in()):
            if fun.nnz_in(i) != fun.numel_in(i):
                raise ValueError(f"{fun.name()}: input {i} is sparse")
        self._buffer, self._evaluate = fun.buffer()
        for i, a in enumerate(self._args):
            self._buffer.set_arg(i, memoryview(a))
        for i, r in enumerate(self._res):
            self._buffer.set_res(i, memoryview(r))
        self._shapes = [fun.size_out(i) for i in range(fun.n_out())]
        self._where = []
        for i in range(fun.n_out()):
            sp = fun.sparsity_out(i)
            self._where.append(None if sp.is_dense() else sp.get_triplet())

    def __call__(self, *args: np.ndarray) -> list[np.ndarray]:
        for dst, a in zip(self._args, args):
            dst[:] = np.asarray(a, dtype=float).reshape(-1, order="F")
        self._evaluate()
        out = []
        for r, shape, where in zip(self._res, self._shapes, self._where):
            if where is None:
                out.append(r.reshape(shape, order="F").copy())
            else:
                dense = np.zeros(shape)
                dense[where[0], where[1]] = r
                out.append(dense)
        return out


#: _Buffered per Function (the stored Function keeps id() from being reused); at most
#: _MAX_CACHED entries, the oldest dropped first, so that it does not keep every vehicle alive
_MAX_CACHED = 64
_BUFFERED: LRUCache = LRUCache(_MAX_CACHED)


def _buffered(fun: ca.Function) -> _Buffered:
    hit = _BUFFERED.get(id(fun))
    if hit is None or hit.fun is not fun:
        hit = _BUFFERED[id(fun)] = _Buffered(fun)
    return hit


def _augmented_functions(problem: Problem, idx: int) -> tuple[ca.Function, ca.Function, ca.Function]:
    """Compiled pieces of the augmented Hopf system: ``G(z, p, w)`` and the blocks of ``dG/dz``.

    ``J_a(y, p) = df/d(x, alpha)`` (n, n+1) and ``H(y, p, v) = d(J v)/d(x, alpha)`` (n, n+1), with
    ``y = (x, alpha)`` and ``J = df/dx``; :func:`_augmented_jacobian` assembles ``dG/dz`` from
    them.  Differentiating the n directional derivatives ``J v`` once for a symbolic ``v``,
    instead of the whole ``3n + 2`` system, costs a seventh of the build time and a third of
    the evaluation time for the 52-state vehicle.
    """
    cache = _cache(problem)
    key = ("augmented", idx)
    if key not in cache:
        S = _sym_type(problem)
        n, m = problem.n, problem.m
        z = S.sym("z", 3 * n + 2)
        pb = S.sym("p", m)
        w = S.sym("w", 2 * n)
        x, alpha, om = z[:n], z[n], z[n + 1]
        vr, vi = z[n + 2:2 * n + 2], z[2 * n + 2:]
        # element by element: CasADi slices a 1-vector into 1x0 pieces that vertcat mishandles
        f = problem.rhs(x, ca.vertcat(*[alpha if k == idx else pb[k] for k in range(m)]))
        # J v as a forward directional derivative w.r.t. the whole of z with seed (v, 0, ...):
        # z is the only symbolic primitive, and the derivative stays exact when differentiated again.
        pad = S.zeros(2 * n + 2, 1)
        jvr = ca.jtimes(f, z, ca.vertcat(vr, pad))
        jvi = ca.jtimes(f, z, ca.vertcat(vi, pad))
        wr, wi = w[:n], w[n:]
        g = ca.vertcat(f, jvr + om * vi, jvi - om * vr,
                       ca.dot(wr, vr) + ca.dot(wi, vi) - 1, ca.dot(wr, vi) - ca.dot(wi, vr))
        y, v = S.sym("y", n + 1), S.sym("v", n)
        fy = problem.rhs(y[:n], ca.vertcat(*[y[n] if k == idx else pb[k] for k in range(m)]))
        jv = ca.jtimes(fy, y, ca.vertcat(v, S.zeros(1, 1)))
        cache[key] = (ca.Function("hopf_G", [z, pb, w], [g]),
                      ca.Function("hopf_J_a", [y, pb], [ca.jacobian(fy, y)]),
                      ca.Function("hopf_H", [y, pb, v], [ca.jacobian(jv, y)]))
    return cache[key]


def _jv_direction(problem: Problem, idx: int) -> ca.Function:
    """``D(y, p, V, t) = d(J V)/d(x, alpha) t`` (n, 2) for two vectors ``V`` (n, 2): the derivative of
    the eigenvector rows of the Hopf system along the branch direction ``t`` (n + 1), as one forward
    directional derivative of ``J v`` (about a seventh of the arithmetic of the two blocks H)."""
    cache = _cache(problem)
    key = ("jv_direction", idx)
    if key not in cache:
        S = _sym_type(problem)
        n, m = problem.n, problem.m
        y, pb, vs, t = S.sym("y", n + 1), S.sym("p", m), S.sym("V", n, 2), S.sym("t", n + 1)
        fy = problem.rhs(y[:n], ca.vertcat(*[y[n] if k == idx else pb[k] for k in range(m)]))
        jv = ca.jtimes(fy, y, ca.vertcat(vs, S.zeros(1, 2)))
        cache[key] = ca.Function("hopf_dJv", [y, pb, vs, t], [ca.jtimes(jv, y, t)])
    return cache[key]


def _augmented_jacobian(j_a: ca.Function, h: ca.Function, z: np.ndarray, p: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Dense ``dG/dz`` (3n+2, 3n+2) at ``z`` from the blocks of :func:`_augmented_functions`.

    Rows ``f``: ``[J, f_alpha, 0, 0, 0]``; rows ``J v_re + omega v_im``: ``[d(J v_re)/d(x, alpha),
    v_im, J, omega I]``; rows ``J v_im - omega v_re``: ``[d(J v_im)/d(x, alpha), -v_re, -omega I, J]``;
    the two normalisation rows ``[0, 0, 0, w_re, w_im]`` and ``[0, 0, 0, -w_im, w_re]``
    (``w`` = (w_re, w_im), length 2n).
    """
    n = (z.size - 2) // 3
    y, om = z[:n + 1], z[n + 1]
    vr, vi = z[n + 2:2 * n + 2], z[2 * n + 2:]
    ja = _buffered(j_a)(y, p)[0]
    jac = ja[:, :n]
    eye = np.eye(n)
    out = np.zeros((3 * n + 2, 3 * n + 2))
    out[:n, :n + 1] = ja
    h_b = _buffered(h)
    out[n:2 * n, :n + 1] = h_b(y, p, vr)[0]
    out[n:2 * n, n + 1] = vi
    out[n:2 * n, n + 2:2 * n + 2] = jac
    out[n:2 * n, 2 * n + 2:] = om * eye
    out[2 * n:3 * n, :n + 1] = h_b(y, p, vi)[0]
    out[2 * n:3 * n, n + 1] = -vr
    out[2 * n:3 * n, n + 2:2 * n + 2] = -om * eye
    out[2 * n:3 * n, 2 * n + 2:] = jac
    wr, wi = w[:n], w[n:]
    out[3 * n, n + 2:2 * n + 2], out[3 * n, 2 * n + 2:] = wr, wi
    out[3 * n + 1, n + 2:2 * n + 2], out[3 * n + 1, 2 * n + 2:] = -wi, wr
    return out


def _multilinear_functions(problem: Problem) -> tuple[ca.Function, ca.Function]:
    """Compiled ``B(x, p, u, v)`` and ``C(x, p, u, v, w)``: 2nd / 3rd derivatives of f by nested jtimes."""
    cache = _cache(problem)
    if "multilinear" not in cache:
        S = _sym_type(problem)
        n, m = problem.n, problem.m
        x, p = S.sym("x", n), S.sym("p", m)
        u, v, w = S.sym("u", n), S.sym("v", n), S.sym("w", n)
        f = problem.rhs(x, p)
        b = ca.jtimes(ca.jtimes(f, x, u), x, v)
        c = ca.jtimes(b, x, w)
        cache["multilinear"] = (ca.Function("B", [x, p, u, v], [b]), ca.Function("C", [x, p, u, v, w], [c]))
    return cache["multilinear"]


def _complex_form(fun: ca.Function, x: np.ndarray, p: np.ndarray, *args: np.ndarray) -> np.ndarray:
    """Evaluate a real symmetric multilinear form at complex arguments by multilinearity.

    The ``2**k`` real evaluations (real or imaginary part of each of the k arguments) are one
    call of ``fun`` mapped over them (CasADi's call overhead, not the arithmetic, dominated
    the separate calls), summed in the same order as one by one.
    """
    combos = list(itertools.product((0, 1), repeat=len(args)))
    columns = [np.column_stack([a.imag if parts[k] else a.real for parts in combos]) for k, a in enumerate(args)]
    vals = np.asarray(_mapped(fun, len(combos))(x, p, *columns), dtype=float)
    out = np.zeros(x.size, dtype=complex)
    for c, parts in enumerate(combos):
        out += (1j ** sum(parts)) * vals[:, c]
    return out


#: ``fun.map(k)`` per (Function, k): building a map costs more than evaluating it
_MAPS: LRUCache = LRUCache(_MAX_CACHED)


def _mapped(fun: ca.Function, k: int) -> ca.Function:
    """``fun`` mapped over k columns of its direction arguments, its first two (x, p) repeated."""
    hit = _MAPS.get((id(fun), k))
    if hit is None or hit[0] is not fun:  # the stored reference keeps id() from being reused
        repeated = [fun.sparsity_in(i).size2() == 1 and i < 2 for i in range(fun.n_in())]
        mapped = fun.map(f"{fun.name()}_map{k}", "serial", k, [i for i, r in enumerate(repeated) if r], [])
        hit = _MAPS[(id(fun), k)] = (fun, mapped)
    return hit[1]


# ---------------------------------------------------------------------------- helpers
def _left_null(jac: np.ndarray, omega: float) -> np.ndarray:
    """Unit ``u`` with ``J^T u = -i omega u`` (i.e. ``u^H J = i omega u^H``), from the SVD."""
    n = jac.shape[0]
    _, _, vh = np.linalg.svd(jac.T + 1j * omega * np.eye(n))
    return vh[-1].conj()


def _fix_phase(q: np.ndarray) -> np.ndarray:
    q = q / np.linalg.norm(q)
    k = int(np.argmax(np.abs(q)))
    return q * (abs(q[k]) / q[k])


def _failed(par: str, p: np.ndarray, n: int, status: str, message: str) -> HopfPoint:
    nan_c = np.full(n, np.nan + 0j)
    return HopfPoint(par, np.asarray(p, float), float("nan"), np.full(n, np.nan), float("nan"), nan_c, nan_c,
                     float("nan"), float("nan"), False, status, message, 0, float("nan"), np.zeros(0))


def hopf_system(problem: Problem, par: str, p: np.ndarray, w: np.ndarray):
    """Residual and exact Jacobian of the augmented Hopf system as numpy callables.

    Parameters
    ----------
    problem : Problem
    par : str
        Hopf parameter (``alpha`` in ``z``).
    p : array (m,)
        Parameter vector; its entry ``par`` is ignored (taken from ``z``).
    w : array (n,) complex
        Reference vector of the normalisation ``w^H v = 1``.

    Returns
    -------
    residual, jacobian : callables ``z (3n+2,) -> (3n+2,)`` and ``-> (3n+2, 3n+2)``
        with ``z = (x, alpha, omega, v_re, v_im)``.
    """
    g_fun, j_a, h = _augmented_functions(problem, problem.index(par))
    pv = np.asarray(p, dtype=float).reshape(-1)
    wv = np.asarray(w, dtype=complex).reshape(-1)
    wr = np.concatenate([wv.real, wv.imag])

    g_b = _buffered(g_fun)

    def residual(z: np.ndarray) -> np.ndarray:
        return g_b(z, pv, wr)[0].reshape(-1)

    def jacobian(z: np.ndarray) -> np.ndarray:
        return _augmented_jacobian(j_a, h, np.asarray(z, dtype=float).reshape(-1), pv, wr)

    return residual, jacobian


# ---------------------------------------------------------------------------- Hopf point
def solve_hopf(
    problem: Problem,
    par: str,
    p: np.ndarray,
    x: np.ndarray,
    omega: float,
    q: np.ndarray | None = None,
    settings: NewtonSettings = NewtonSettings(),
    compute_l1: bool = True,
) -> HopfPoint:
    """Newton on the augmented system from a guess of a Hopf point.

    Parameters
    ----------
    problem : Problem
    par : str
        Parameter to solve for; its initial guess is ``p[par]``.
    p : array (m,)
        Parameter vector (the other entries stay fixed).
    x : array (n,)
        Guess of the equilibrium.
    omega : float, rad / time unit
        Guess of the frequency.
    q : array (n,) complex, optional
        Guess of the eigenvector; default: the eigenvector of ``df/dx(x, p)`` whose
        eigenvalue is nearest ``i omega``.
    settings : NewtonSettings
    compute_l1 : bool
        Also compute the first Lyapunov coefficient.

    Returns
    -------
    HopfPoint
        Failures are a status, not an exception.
    """
    idx = problem.index(par)
    n = problem.n
    pv = np.asarray(p, dtype=float).reshape(-1).copy()
    x = np.asarray(x, dtype=float).reshape(-1)
    if q is None:
        lam, vecs = np.linalg.eig(_buffered(problem.jac_x_function)(x, pv)[0])
        k = int(np.argmin(np.abs(lam - 1j * abs(omega))))
        q = vecs[:, k]
        omega = abs(lam[k].imag) if lam[k].imag != 0 else omega
    w = np.asarray(q, dtype=complex) / np.linalg.norm(q)
    residual, jacobian = hopf_system(problem, par, pv, w)
    z0 = np.concatenate([x, [pv[idx], omega], w.real, w.imag])
    res = newton(residual, jacobian, z0, settings)

    z = res.z
    pv[idx] = z[n]
    x_h, om = z[:n], float(z[n + 1])
    v = z[n + 2:2 * n + 2] + 1j * z[2 * n + 2:]
    status, message, converged = res.status, res.message, res.converged
    jac = _buffered(problem.jac_x_function)(x_h, pv)[0] if np.all(np.isfinite(z)) else np.full((n, n), np.nan)
    if converged and abs(om) <= 1e-8 * (1.0 + np.max(np.abs(jac))):
        status, converged = "zero_frequency", False
        message = f"converged to omega = {om:.3e} ~ 0 (Bogdanov-Takens point?); {res.message}"

    speed = float("nan")
    u = None
    if converged:
        # d lambda / d alpha = u^H (dJ/dalpha_total) v / (u^H v), dJ/dalpha along the branch
        # (x_alpha = -J^-1 f_alpha)
        # (f_alpha: column alpha of J_a; d(J v)/d(x, alpha) (x_alpha, 1): one directional derivative
        # per v_re, v_im instead of the two full blocks H)
        _, j_a, _ = _augmented_functions(problem, idx)
        y = z[:n + 1]
        f_alpha = _buffered(j_a)(y, pv)[0][:, n]
        x_alpha = -np.linalg.solve(jac, f_alpha)
        d_jv_t = _buffered(_jv_direction(problem, idx))(y, pv, np.column_stack([z[n + 2:2 * n + 2], z[2 * n + 2:]]),
                                                         np.append(x_alpha, 1.0))[0]
        u = _left_null(jac, om)
        speed = float((np.vdot(u, d_jv_t[:, 0] + 1j * d_jv_t[:, 1]) / np.vdot(u, v)).real)
    if om < 0:  # the same Hopf point seen through the conjugate eigenvector
        om, v = -om, v.conj()
        u = None
    if converged:
        q_h = _fix_phase(v)
        pa = _left_null(jac, om) if u is None else u  # the same SVD when omega kept its sign
        pa = pa / np.conj(np.vdot(pa, q_h))
    else:
        q_h = v / np.linalg.norm(v) if np.all(np.isfinite(v)) and np.any(v) else np.full(n, np.nan + 0j)
        pa = np.full(n, np.nan + 0j)
    hp = HopfPoint(par, pv, float(pv[idx]), x_h, om, q_h, pa, float("nan"), speed, converged, status,
                   message, res.iterations, res.residual_norm, res.history)
    if converged and compute_l1:
        hp = replace(hp, l1=first_lyapunov(problem, hp))
    return hp


def locate_hopf(
    problem: Problem,
    start: Crossing | EigenSweep,
    settings: NewtonSettings = NewtonSettings(),
    compute_l1: bool = True,
) -> HopfPoint:
    """Exact Hopf point from the first eigenvalue crossing of a sweep.

    Parameters
    ----------
    problem : Problem
    start : Crossing or EigenSweep
        A crossing from :func:`~railhunt.continuation.eigen.first_crossing`, or a sweep
        (its first crossing is used).  The guess is the interpolated crossing: parameter,
        equilibrium, and the eigenvector of the eigenvalue nearest ``i omega`` there.
    settings : NewtonSettings
    compute_l1 : bool

    Returns
    -------
    HopfPoint
        ``status="no_crossing"`` if there is no complex crossing to start from;
        ``status="outside_bracket"`` (not converged) when Newton converged to a Hopf point
        outside the crossing's bracket: another crossing, not the one that was found.
    """
    crossing = first_crossing(start) if isinstance(start, EigenSweep) else start
    if not crossing.found or crossing.kind != "complex":
        why = (f"{crossing.status}: {crossing.message}" if not crossing.found
               else f"the crossing is real ({crossing.message})")
        return _failed(crossing.par, crossing.p, problem.n, "no_crossing", why)
    hopf = solve_hopf(problem, crossing.par, crossing.p, crossing.x, crossing.omega, None, settings, compute_l1)
    lo, hi = sorted(float(b) for b in crossing.bracket)
    slack = 1e-9 * max(abs(lo), abs(hi), 1.0)
    if hopf.converged and not lo - slack <= hopf.value <= hi + slack:
        return replace(hopf, converged=False, status="outside_bracket",
                       message=f"Newton converged to {crossing.par} = {hopf.value:.10g}, outside the bracket "
                               f"[{lo:.10g}, {hi:.10g}] of the eigenvalue crossing it started from")
    return hopf


def first_lyapunov(problem: Problem, hopf: HopfPoint) -> float:
    """First Lyapunov coefficient ``l1`` at a Hopf point (Kuznetsov eq. (3.20) / (5.39)).

    Parameters
    ----------
    problem : Problem
    hopf : HopfPoint
        Uses ``x``, ``p``, ``omega``, ``q`` and ``p_adjoint`` with the normalisations of
        :class:`HopfPoint`.

    Returns
    -------
    float
        ``l1`` (units: 1 / (time unit * unit of x**2)); < 0 supercritical, > 0 subcritical.

    Notes
    -----
    Convention: Kuznetsov's invariant formula (5.39) with ``q^H q = 1`` and
    ``<p, q> = 1``, i.e. ``l1 = Re(c1) / omega`` where ``c1`` is the cubic coefficient of
    the complex normal form ``w' = i omega w + c1 w |w|^2`` in the coordinate ``w`` along
    ``q``.  MatCont's ``nf_H`` uses the same normalisation of ``q`` and ``p`` but prints
    ``Re(c1)`` without the division by ``omega``, so

        l1_MatCont = omega * l1_railhunt.

    Rescaling ``q -> s q`` multiplies the value by ``|s|**2`` (module docstring), so
    tools that normalise ``q`` differently (e.g. the "Re(c)/omega" textbook form with
    ``q = (1, -i)/2`` for ``z' = i omega z + sigma |z|^2 z``) differ by that factor too.
    """
    return float(first_lyapunov_at(problem, hopf, [hopf.x])[0])


def first_lyapunov_at(problem: Problem, hopf: HopfPoint, states) -> np.ndarray:
    """:func:`first_lyapunov` of ``hopf`` with its equilibrium replaced by each of ``states`` (k, n).

    With ``q = a + i b`` and the symmetry of ``B`` and ``C``, the multilinear forms of the
    formula come from two Functions of :func:`_lyapunov_functions`, each mapped over all states
    in one call: ``B(a, a)``, ``B(b, b)``, ``B(a, b)`` and ``E(w) = C(a, a, w) + C(b, b, w)`` at
    ``w = a, b`` (``C(q, q, conj q) = E(a) + i E(b)``; one derivative of ``B(a, a) + B(b, b)`` in
    two directions), then ``B(a, .)`` and ``B(b, .)`` at ``h11``, ``Re h20``, ``Im h20``.  This is
    about a quarter of the arithmetic of the 16 real evaluations of ``B`` and 8 of ``C`` of the
    complex forms taken term by term (:func:`_complex_form`); the two agree to rounding (relative
    1e-13 for the vehicle).
    """
    s1, s2 = _lyapunov_functions(problem)
    xs = np.atleast_2d(np.asarray(states, dtype=float))
    k, n = xs.shape
    p, om = np.asarray(hopf.p, dtype=float), hopf.omega
    q, pa = hopf.q, hopf.p_adjoint
    a, b = np.tile(q.real[:, None], (1, k)), np.tile(q.imag[:, None], (1, k))
    jacs = _buffered(_mapped_states(problem.jac_x_function, k))(xs.T, p)[0].reshape(n, k, n)
    # stage 1, columns per state: B(a, a), B(b, b), B(a, b), E(a), E(b)
    v1 = _buffered(_mapped_states(s1, k))(xs.T, p, a, b)[0].reshape(n, k, 5)
    h = np.empty((n, k, 3))
    c_qqqb = []
    for s in range(k):
        baa, bbb, bab, ea, eb = v1[:, s].T
        h11 = np.linalg.solve(jacs[:, s], baa + bbb)                             # B(q, conj q) is real
        h20 = np.linalg.solve(2j * om * np.eye(n) - jacs[:, s], (baa - bbb) + 2j * bab)  # B(q, q)
        h[:, s] = np.column_stack([h11, h20.real, h20.imag])
        c_qqqb.append(ea + 1j * eb)
    # stage 2, columns per state: B(a, h11), B(a, Re h20), B(a, Im h20), the same with b
    v2 = _buffered(_mapped_states(s2, k))(xs.T, p, a, b, h.reshape(n, 3 * k))[0].reshape(n, k, 6)
    out = np.empty(k)
    for s in range(k):
        a_h11, a_hr, a_hi, b_h11, b_hr, b_hi = v2[:, s].T
        b_q_h11 = a_h11 + 1j * b_h11                          # B(q, h11)
        b_qb_h20 = (a_hr + b_hi) + 1j * (a_hi - b_hr)         # B(conj q, h20)
        total = np.vdot(pa, c_qqqb[s]) - 2.0 * np.vdot(pa, b_q_h11) + np.vdot(pa, b_qb_h20)
        out[s] = float(total.real / (2.0 * om))
    return out


def _lyapunov_functions(problem: Problem) -> tuple[ca.Function, ca.Function]:
    """The two stages of :func:`first_lyapunov_at` as Functions (built once per right-hand side).

    ``S1(x, p, a, b) -> [B(a, a), B(b, b), B(a, b), E(a), E(b)]`` (n, 5) with
    ``E(w) = d/dx (B(a, a) + B(b, b)) w = C(a, a, w) + C(b, b, w)``, and
    ``S2(x, p, a, b, H) -> [B(a, H), B(b, H)]`` (n, 6) for three directions ``H`` (n, 3); all
    by nested forward derivatives (``jtimes``) of ``f``.
    """
    cache = _cache(problem)
    if "lyapunov" not in cache:
        S = _sym_type(problem)
        n, m = problem.n, problem.m
        x, p = S.sym("x", n), S.sym("p", m)
        a, b, hs = S.sym("a", n), S.sym("b", n), S.sym("h", n, 3)
        f = problem.rhs(x, p)
        ja, jb = ca.jtimes(f, x, a), ca.jtimes(f, x, b)
        baa, bab, bbb = ca.jtimes(ja, x, a), ca.jtimes(ja, x, b), ca.jtimes(jb, x, b)
        e = ca.jtimes(baa + bbb, x, ca.horzcat(a, b))
        cache["lyapunov"] = (ca.Function("l1_stage1", [x, p, a, b], [ca.horzcat(baa, bbb, bab, e)]),
                             ca.Function("l1_stage2", [x, p, a, b, hs],
                                         [ca.horzcat(ca.jtimes(ja, x, hs), ca.jtimes(jb, x, hs))]))
    return cache["lyapunov"]


#: ``fun.map(k)`` over every input but the parameter vector, per (Function, k)
_STATE_MAPS: LRUCache = LRUCache(_MAX_CACHED)


def _mapped_states(fun: ca.Function, k: int) -> ca.Function:
    """``fun`` mapped over k columns of every input except the second (the parameter vector, repeated)."""
    if k == 1:
        return fun
    hit = _STATE_MAPS.get((id(fun), k))
    if hit is None or hit[0] is not fun:  # the stored reference keeps id() from being reused
        hit = _STATE_MAPS[(id(fun), k)] = (fun, fun.map(f"{fun.name()}_smap{k}", "serial", k, [1], []))
    return hit[1]


# ---------------------------------------------------------------------------- curve
def continue_hopf(
    problem: Problem,
    hopf: HopfPoint,
    par2: str,
    values: Sequence[float] | np.ndarray | tuple[float, float, int],
    settings: NewtonSettings = NewtonSettings(),
    compute_l1: bool = True,
) -> HopfCurve:
    """Follow a Hopf point in a second parameter by natural-parameter continuation.

    At each prescribed ``par2`` value the augmented system is re-solved for
    ``(x, par, omega, v)`` from a secant prediction through the last two converged points
    (eigenvectors phase-aligned first).  A failed point is recorded with its status and
    the next point is predicted from the last converged ones.

    Parameters
    ----------
    problem : Problem
    hopf : HopfPoint
        A converged Hopf point (in parameter ``hopf.par``) to start from.
    par2 : str
        Second parameter, prescribed along the curve (must differ from ``hopf.par``).
    values : array (k,) or tuple ``(start, stop, n)`` with int ``n``
        ``par2`` values in continuation order (a tuple ``(start, stop, n)`` means
        ``numpy.linspace(start, stop, n)``).  Keep steps small compared to the scale on
        which the Hopf point moves.
    settings : NewtonSettings
    compute_l1 : bool

    Returns
    -------
    HopfCurve
    """
    idx2 = problem.index(par2)
    if par2 == hopf.par:
        raise ValueError(f"par2 must differ from the Hopf parameter {hopf.par!r}")
    if not hopf.converged:
        raise ValueError(f"the starting Hopf point is not converged (status {hopf.status!r})")
    if isinstance(values, tuple) and len(values) == 3 and isinstance(values[2], (int, np.integer)):
        vals = np.linspace(float(values[0]), float(values[1]), int(values[2]))
    else:
        vals = np.asarray(values, dtype=float).reshape(-1)
    n = problem.n

    # each entry: (par2 value, x, par value, omega, q, p)
    done: list[tuple[float, np.ndarray, float, float, np.ndarray, np.ndarray]] = [
        (float(hopf.p[idx2]), hopf.x, hopf.value, hopf.omega, hopf.q, hopf.p)]
    points: list[HopfPoint] = []
    for s in vals:
        s1, x1, a1, om1, q1, p1 = done[-1]
        x_g, a_g, om_g, q_g = x1, a1, om1, q1
        if len(done) >= 2 and s1 != done[-2][0]:
            s0, x0, a0, om0, q0, _ = done[-2]
            t = (s - s1) / (s1 - s0)
            q0 = q0 * np.exp(1j * np.angle(np.vdot(q0, q1)))  # align phase with q1
            x_g, a_g, om_g, q_g = x1 + t * (x1 - x0), a1 + t * (a1 - a0), om1 + t * (om1 - om0), q1 + t * (q1 - q0)
        pv = p1.copy()
        pv[idx2] = s
        pv[problem.index(hopf.par)] = a_g
        hp = solve_hopf(problem, hopf.par, pv, x_g, om_g, q_g, settings, compute_l1)
        points.append(hp)
        if hp.converged:
            done.append((float(s), hp.x, hp.value, hp.omega, hp.q, hp.p))

    def col(name: str, dtype: type = float) -> np.ndarray:
        return np.array([getattr(h, name) for h in points], dtype=dtype)

    x = np.array([h.x for h in points]).reshape(len(points), n)
    return HopfCurve(hopf.par, par2, vals, col("value"), col("omega"), col("l1"), x,
                     col("converged", bool), col("status", object), col("iterations", int), tuple(points))
