"""Eigenvalues of ``df/dx`` along a parameter sweep, with modes tracked by eigenvector continuity.

Column ``j`` of :attr:`EigenSweep.eigenvalues` is one mode followed through the sweep: the
modes at consecutive parameter values are matched by an optimal assignment
(SciPy's ``linear_sum_assignment`` algorithm, or directly when every mode's best match is
unique and distinct) on the cost

    1 - |v_old^H v_new|  +  tie_weight * |lam_pred - lam_new| / (|lam_pred| + |lam_new|)

with unit eigenvectors ``v`` and ``lam_pred`` the eigenvalue extrapolated linearly from the
two previous values.  The eigenvector term dominates; the eigenvalue term only separates
near-ties (conjugate pairs of almost real modes, nearly repeated eigenvalues).  Sorting by
real part would swap columns whenever two modes cross in real part, which is exactly
where a stability study needs to know *which* mode goes unstable.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from railhunt.continuation.equilibria import find_equilibrium
from railhunt.continuation.newton import NewtonSettings
from railhunt.continuation.problem import Problem
from railhunt.continuation.roots import brentq

__all__ = ["EigenSweep", "Crossing", "eigen_sweep", "first_crossing"]


@dataclass(frozen=True, eq=False)
class EigenSweep:
    """Eigenvalues (and optionally eigenvectors) of the Jacobian along a sweep of one parameter.

    Attributes
    ----------
    par : str
        Name of the swept parameter.
    par_index : int
        Its position in ``p``.
    p : array (m,)
        Parameter vector of the sweep; entry ``par`` is replaced by each of ``values``.
    values : array (k,)
        Parameter values, in sweep order (units of ``par``).
    x : array (k, n)
        Equilibrium (or given state) at which ``df/dx`` was evaluated.
    converged : array (k,) bool
        Equilibrium solve succeeded (always True for given states).  Rows that failed hold NaN.
    eigenvalues : array (k, n) complex
        ``eigenvalues[i, j]``: mode ``j`` at ``values[i]`` (1 / time unit of the ODE).
        At ``values[0]`` the modes are ordered by decreasing real part, then decreasing
        imaginary part; afterwards each column follows one mode.
    eigenvectors : array (k, n, n) complex or None
        ``eigenvectors[i, :, j]``: unit right eigenvector of mode ``j``, phase-aligned with
        the previous value (``v_old^H v_new`` real positive).  None when not kept.
    row_status : array (k,) of str
        ``"ok"``, ``"no_equilibrium"`` (the Newton solve failed), ``"non_finite_jacobian"``
        (NaN or inf in ``df/dx``: the row holds NaN) or ``"branch_jump"`` (``x_eq="track"``:
        the equilibrium found is not the continuation of the previous one, see
        :func:`eigen_sweep`; the row holds the data of the equilibrium found).
    message : str
        One line per row that is not ``"ok"``, naming the parameter value.
    """

    par: str
    par_index: int
    p: np.ndarray
    values: np.ndarray
    x: np.ndarray
    converged: np.ndarray
    eigenvalues: np.ndarray
    eigenvectors: np.ndarray | None
    row_status: np.ndarray | None = None
    message: str = ""

    def __post_init__(self) -> None:
        if self.row_status is None:
            object.__setattr__(self, "row_status",
                               np.where(np.asarray(self.converged, bool), "ok", "no_equilibrium").astype(object))

    def params_at(self, value: float) -> np.ndarray:
        """Full parameter vector (m,) with ``par = value``."""
        p = self.p.copy()
        p[self.par_index] = value
        return p

    @property
    def max_real(self) -> np.ndarray:
        """Largest real part of the eigenvalues at each value, array (k,)."""
        return np.max(self.eigenvalues.real, axis=1)


@dataclass(frozen=True, eq=False)
class Crossing:
    """Where the largest real part of the eigenvalues first crosses zero (in the requested direction).

    Attributes
    ----------
    found : bool
    status : str
        ``"found"``, ``"always_stable"``, ``"always_unstable"``, ``"no_crossing"`` (changes
        of sign only in the other direction), ``"failed_rows"`` (the first sign change
        spans rows without data: the crossing cannot be bracketed), ``"branch_jump"`` (the
        tracked equilibrium jumped onto another branch before the crossing) or
        ``"invalid"`` (fewer than two usable rows).
    message : str
        Names the parameter values concerned for every failure.
    par : str
    index : int
        Row of ``sweep.values`` at the first end of the bracket (in sweep order); -1 if
        not found.
    bracket : tuple of float
        ``(lo, hi)``: the sweep values at the two ends in sweep order, the stable end
        first for an upward crossing and the unstable end first for a downward one
        (``lo > hi`` for a decreasing sweep); NaNs if not found.
    value : float
        Interpolated parameter value of the crossing (cubic through up to four tracked
        points of the crossing mode, linear if fewer are available).
    p : array (m,)
        Full parameter vector at ``value``.
    x : array (n,)
        Equilibrium interpolated linearly to ``value``.
    mode : int
        Column of the crossing mode in the sweep (the member of a conjugate pair with
        positive imaginary part).
    eigenvalue : complex
        Eigenvalue of that mode at ``value``: real part 0 by construction, imaginary part
        interpolated like the real part.
    omega : float
        ``|Im eigenvalue|`` (rad / time unit); ~0 for a real crossing.
    kind : str
        ``"complex"`` (Hopf candidate) or ``"real"`` (fold / branch point candidate).
    eigenvector : array (n,) complex or None
        Unit eigenvector of the mode at the bracket end nearest ``value`` (None if the sweep
        did not keep eigenvectors).
    direction : {"up", "down"}
        ``"up"``: stable to unstable in sweep order; ``"down"``: unstable to stable.
    """

    found: bool
    status: str
    message: str
    par: str
    index: int
    bracket: tuple[float, float]
    value: float
    p: np.ndarray
    x: np.ndarray
    mode: int
    eigenvalue: complex
    omega: float
    kind: str
    eigenvector: np.ndarray | None
    direction: str = "up"


# ---------------------------------------------------------------------------- sweep
def _unit_columns(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=0, keepdims=True)


def _match(lam_pred: np.ndarray, v_ref: np.ndarray, lam: np.ndarray, v: np.ndarray,
           tie_weight: float) -> np.ndarray:
    """Permutation ``perm`` such that new mode ``perm[j]`` continues reference mode ``j``."""
    cos = np.abs(v_ref.conj().T @ v)
    dist = np.abs(lam_pred[:, None] - lam[None, :])
    scale = np.abs(lam_pred)[:, None] + np.abs(lam)[None, :]
    dist = np.divide(dist, scale, out=np.zeros_like(dist), where=scale > 0)
    cost = (1.0 - cos) + tie_weight * dist
    perm = _unique_row_minima(cost)
    return _shortest_augmenting_path(cost) if perm is None else perm


def _unique_row_minima(cost: np.ndarray) -> np.ndarray | None:
    """The optimal assignment when every row's strict minimum is in another column, else None.

    The sum of the row minima bounds every assignment's cost from below; when the rows' argmins
    form a permutation, it attains the bound, and with strict minima no other assignment does,
    so it is the one ``linear_sum_assignment`` returns.  Along a sweep with small steps this is
    the usual case and costs microseconds.
    """
    if cost.shape[1] < 2:
        return np.zeros(cost.shape[0], dtype=int)
    two = np.argpartition(cost, 1, axis=1)[:, :2]  # column 0: the row's minimum, column 1: the next
    rows = np.arange(cost.shape[0])
    perm = two[:, 0]
    if not np.all(cost[rows, perm] < cost[rows, two[:, 1]]) or np.unique(perm).size != perm.size:
        return None
    return perm


def _shortest_augmenting_path(cost: np.ndarray) -> np.ndarray:
    """``scipy.optimize.linear_sum_assignment(cost)[1]`` for a square finite ``cost``, without scipy.optimize.

    The same algorithm as SciPy's ``rectangular_lsap.cpp`` (Crouse 2016: shortest augmenting
    paths with dual variables, the unassigned-sink preference on ties and the swap-remove of the
    remaining columns), with the same floating-point operations, so that ties between equally
    good assignments are broken the same way (``tests/continuation/test_eigen_assignment.py``).
    Importing ``scipy.optimize`` costs 0.4-1 s of a cold command; this costs about 1 ms for 52 modes.
    """
    n = cost.shape[0]
    u, v = np.zeros(n), np.zeros(n)
    path = np.full(n, -1)
    col4row, row4col = np.full(n, -1), np.full(n, -1)
    for cur_row in range(n):
        remaining = list(range(n - 1, -1, -1))  # reverse order: a constant matrix gives the identity
        shortest = np.full(n, np.inf)
        in_sr, in_sc = np.zeros(n, bool), np.zeros(n, bool)
        min_val, i, sink = 0.0, cur_row, -1
        while sink == -1:
            in_sr[i] = True
            rem = np.array(remaining)
            r = ((min_val + cost[i, rem]) - u[i]) - v[rem]
            better = r < shortest[rem]
            path[rem[better]] = i
            shortest[rem[better]] = r[better]
            sp = shortest[rem]
            lowest = sp.min()
            at_min = np.flatnonzero(sp == lowest)
            free = at_min[row4col[rem[at_min]] == -1]
            index = int(free[-1]) if free.size else int(at_min[0])
            min_val = float(lowest)
            j = remaining[index]
            if row4col[j] == -1:
                sink = j
            else:
                i = row4col[j]
            in_sc[j] = True
            remaining[index] = remaining[-1]
            remaining.pop()
        u[cur_row] += min_val
        others = in_sr.copy()
        others[cur_row] = False
        u[others] += min_val - shortest[col4row[others]]
        v[in_sc] -= min_val - shortest[in_sc]
        j = sink
        while True:
            i = path[j]
            row4col[j] = i
            col4row[i], j = j, col4row[i]
            if i == cur_row:
                break
    return col4row


def eigen_sweep(
    problem: Problem,
    par: str,
    values: Sequence[float] | np.ndarray,
    x_eq: None | np.ndarray | Callable[[float], np.ndarray] | str = None,
    *,
    p: np.ndarray | None = None,
    keep_vectors: bool = True,
    tie_weight: float = 0.1,
    settings: NewtonSettings = NewtonSettings(),
    jump_tol: float = 1e-6,
    jacobians: np.ndarray | None = None,
) -> EigenSweep:
    """Eigenvalues of ``df/dx`` at equilibria along a sweep of parameter ``par``.

    Parameters
    ----------
    problem : Problem
    par : str
        Parameter to sweep.
    values : array (k,)
        Parameter values in sweep order; steps should be small enough that eigenvectors
        change little between neighbours (mode tracking relies on it).
    x_eq : None, array (n,) or (k, n), callable, or ``"track"``
        State at which the Jacobian is evaluated: ``None`` uses ``problem.x0`` everywhere
        (an equilibrium independent of ``par``, e.g. the trivial one); an array gives it
        explicitly; ``callable(value) -> x (n,)``; ``"track"`` solves ``f(x, p) = 0`` by
        Newton at each value, starting from a secant extrapolation of the previous two.
    p : array (m,), optional
        Base parameter vector (default ``problem.p0``).
    keep_vectors : bool
        Store eigenvectors (k, n, n); ``False`` saves memory (tracking still uses them).
    tie_weight : float
        Weight of the relative eigenvalue distance in the matching cost.
    settings : NewtonSettings
        For ``x_eq="track"``.
    jump_tol : float
        For ``x_eq="track"``: a row is a ``"branch_jump"`` when its equilibrium differs
        from the tangent prediction ``x_prev - f_x^-1 f_p dp`` by more than
        ``max(jump_tol, |x_prediction - x_prev|)`` (max-norm, state units).  On a smooth
        branch the difference is second order in the step, so it is far below the
        first-order change; a jump onto another equilibrium is not.
    jacobians : array (k, n, n), optional
        ``df/dx`` at each value, already evaluated by the caller (e.g. a scan that computed
        them in one batch), used instead of ``problem.jac_x``; only with ``x_eq`` None or an
        array, and they must be the Jacobians at those states.

    Returns
    -------
    EigenSweep
        Failed equilibrium solves are flagged in ``converged`` and filled with NaN; every
        row that is not ``"ok"`` is named in ``row_status`` and ``message``.
    """
    idx = problem.index(par)
    vals = np.asarray(values, dtype=float).reshape(-1)
    if vals.size < 1:
        raise ValueError("values must contain at least one parameter value")
    if tie_weight < 0:
        raise ValueError(f"tie_weight must be >= 0, got {tie_weight!r}")
    base = problem.p0.copy() if p is None else np.asarray(p, dtype=float).reshape(-1).copy()
    n, k = problem.n, vals.size
    track = isinstance(x_eq, str)
    if track and x_eq != "track":
        raise ValueError(f"x_eq must be None, an array, a callable or 'track', got {x_eq!r}")
    if jacobians is not None:
        jacobians = np.asarray(jacobians, dtype=float)
        if jacobians.shape != (k, n, n):
            raise ValueError(f"jacobians must have shape ({k}, {n}, {n}), got {jacobians.shape}")
        if track or callable(x_eq):
            raise ValueError("jacobians can only be given with x_eq None or an array of states")
    if x_eq is None:
        xs_given = np.tile(problem.x0, (k, 1))
    elif track or callable(x_eq):
        xs_given = None
    else:
        arr = np.asarray(x_eq, dtype=float)
        if arr.shape == (n,):
            xs_given = np.tile(arr, (k, 1))
        elif arr.shape == (k, n):
            xs_given = arr.copy()
        else:
            raise ValueError(f"x_eq array must have shape ({n},) or ({k}, {n}), got {arr.shape}")

    xs = np.full((k, n), np.nan)
    ok = np.zeros(k, dtype=bool)
    lams = np.full((k, n), np.nan + 0j)
    vecs = np.full((k, n, n), np.nan + 0j) if keep_vectors else None
    lam_hist: list[tuple[float, np.ndarray]] = []  # (value, eigenvalues) of the last two good rows
    v_ref: np.ndarray | None = None
    good: list[int] = []
    row_status = np.full(k, "ok", dtype=object)
    notes: list[str] = []

    for i, val in enumerate(vals):
        pv = base.copy()
        pv[idx] = val
        jump = ""
        if track:
            guess = problem.x0 if not good else xs[good[-1]]
            if len(good) >= 2:
                i1, i0 = good[-1], good[-2]
                guess = xs[i1] + (xs[i1] - xs[i0]) * (val - vals[i1]) / (vals[i1] - vals[i0])
            eq = find_equilibrium(problem, pv, guess, settings)
            if not eq.converged:
                row_status[i] = "no_equilibrium"
                notes.append(f"{par}={val:.10g}: no equilibrium ({eq.status}: {eq.message})")
                continue
            x = eq.x
            if good:
                jump = _jump(problem, idx, xs[good[-1]], base, vals[good[-1]], val, x, jump_tol)
        elif xs_given is None:
            x = np.asarray(x_eq(val), dtype=float).reshape(-1)  # type: ignore[operator]
        else:
            x = xs_given[i]
        jac = problem.jac_x(x, pv) if jacobians is None else jacobians[i]
        if not np.all(np.isfinite(jac)):
            bad = np.argwhere(~np.isfinite(jac))
            row_status[i] = "non_finite_jacobian"
            notes.append(f"{par}={val:.10g}: df/dx has {len(bad)} non-finite entries (first at row {bad[0][0]}, "
                         f"column {bad[0][1]}) at max|x| = {np.max(np.abs(x)):.3g}; the row is left empty")
            continue
        if jump:
            row_status[i] = "branch_jump"
            notes.append(f"{par}={val:.10g}: {jump}")
        lam, v = np.linalg.eig(jac)
        v = _unit_columns(v)
        if v_ref is None:
            order = np.lexsort((-lam.imag, -lam.real))
        else:
            if len(lam_hist) == 2:
                (s0, l0), (s1, l1) = lam_hist
                lam_pred = l1 + (l1 - l0) * (val - s1) / (s1 - s0)
            else:
                lam_pred = lam_hist[-1][1]
            order = _match(lam_pred, v_ref, lam, v, tie_weight)
        lam, v = lam[order], v[:, order]
        if v_ref is not None:
            ph = np.sum(v_ref.conj() * v, axis=0)
            v = v * np.where(np.abs(ph) > 0, np.abs(ph) / np.where(ph == 0, 1, ph), 1.0)
        v_ref = v
        lam_hist = (lam_hist + [(float(val), lam)])[-2:]
        xs[i], ok[i], lams[i] = x, True, lam
        if vecs is not None:
            vecs[i] = v
        good.append(i)

    return EigenSweep(par, idx, base, vals, xs, ok, lams, vecs, row_status, "\n".join(notes))


def _jump(problem: Problem, idx: int, x_prev: np.ndarray, base: np.ndarray, v_prev: float, val: float,
          x: np.ndarray, jump_tol: float) -> str:
    """A message when ``x`` (at ``val``) is not the continuation of ``x_prev`` (at ``v_prev``), else ""."""
    p_prev = base.copy()
    p_prev[idx] = v_prev
    try:
        dxdp = -np.linalg.solve(problem.jac_x(x_prev, p_prev), problem.jac_p(x_prev, p_prev)[:, idx])
    except np.linalg.LinAlgError:
        return ""  # singular at the previous row (a fold or branch point): no prediction to compare with
    pred = x_prev + dxdp * (val - v_prev)
    first_order = float(np.max(np.abs(pred - x_prev)))
    miss = float(np.max(np.abs(x - pred)))
    if np.isfinite(miss) and miss > max(jump_tol, first_order):
        return (f"branch jump: the equilibrium moved by {np.max(np.abs(x - x_prev)):.3g} where the branch "
                f"tangent predicts {first_order:.3g} (off by {miss:.3g}); it is another equilibrium")
    return ""


# ---------------------------------------------------------------------------- crossing
def _interp_root(s: np.ndarray, y: np.ndarray, lo: float, hi: float, ylo: float, yhi: float) -> float:
    """Root in the bracket ``lo..hi`` (either order) of the polynomial through ``(s, y)``.

    ``ylo < 0 <= yhi`` are the data at the bracket ends; falls back to linear interpolation
    if the polynomial does not change sign there.
    """
    lin = lo - ylo * (hi - lo) / (yhi - ylo)
    if s.size < 3:
        return float(lin)
    c = np.polyfit(s - lo, y, s.size - 1)
    g = lambda t: float(np.polyval(c, t - lo))  # noqa: E731
    a, b = min(lo, hi), max(lo, hi)
    ga, gb = g(a), g(b)
    if ga == 0:
        return a
    if gb == 0:
        return b
    if ga * gb > 0:
        return float(lin)
    return float(brentq(g, a, b, xtol=1e-15 * (1 + abs(a) + abs(b)), rtol=4 * np.finfo(float).eps))


def first_crossing(sweep: EigenSweep, direction: str = "up") -> Crossing:
    """First zero crossing of the largest real part of the eigenvalues in a sweep.

    Parameters
    ----------
    sweep : EigenSweep
    direction : {"up", "down", "either"}
        ``"up"``: from stable to unstable in sweep order; ``"down"``: from unstable to
        stable (e.g. a sweep of decreasing speed from above the critical speed);
        ``"either"``: whichever comes first.

    Returns
    -------
    Crossing
        ``found=False`` with a status when there is no such crossing, when the first sign
        change spans rows without data (``"failed_rows"``: a crossing there could be
        anywhere between the neighbouring good rows, or several) or when the tracked
        equilibrium jumped onto another branch at or before it (``"branch_jump"``).
    """
    if direction not in ("up", "down", "either"):
        raise ValueError(f"direction must be 'up', 'down' or 'either', got {direction!r}")
    rows = np.flatnonzero(sweep.converged)
    nanc = Crossing(False, "invalid", "", sweep.par, -1, (np.nan, np.nan), np.nan,
                    np.full_like(sweep.p, np.nan), np.full(sweep.x.shape[1], np.nan), -1,
                    complex(np.nan, np.nan), np.nan, "", None)

    def fail(status: str, message: str) -> Crossing:
        return Crossing(**{**nanc.__dict__, "status": status, "message": message})

    if rows.size < 2:
        why = f"; {sweep.message}" if sweep.message else ""
        return fail("invalid", f"only {rows.size} usable points in the sweep{why}")
    mr = sweep.max_real[rows]
    up = (mr[:-1] < 0) & (mr[1:] >= 0)
    down = (mr[:-1] >= 0) & (mr[1:] < 0)
    hits = np.flatnonzero({"up": up, "down": down, "either": up | down}[direction])
    if hits.size == 0:
        if np.all(mr < 0):
            return fail("always_stable", f"max Re(lambda) < 0 over the sweep (max {mr.max():.3e})")
        if np.all(mr >= 0):
            return fail("always_unstable", f"max Re(lambda) >= 0 over the sweep (min {mr.min():.3e})")
        other = "downwards" if direction == "up" else "upwards"
        return fail("no_crossing", f"max Re(lambda) changes sign only {other}")
    c = int(hits[0])
    i0, i1 = int(rows[c]), int(rows[c + 1])
    if i1 > i0 + 1:
        gap = ", ".join(f"{sweep.values[i]:.10g} ({sweep.row_status[i]})" for i in range(i0 + 1, i1))
        return fail("failed_rows", f"max Re(lambda) changes sign between {sweep.par}={sweep.values[i0]:.10g} and "
                                   f"{sweep.values[i1]:.10g}, across rows without data at {sweep.par}={gap}")
    jumps = [i for i in range(i1 + 1) if sweep.row_status[i] == "branch_jump"]
    if jumps:
        return fail("branch_jump", f"the tracked equilibrium jumped onto another branch at {sweep.par}="
                                   f"{sweep.values[jumps[0]]:.10g}, at or before the sign change between "
                                   f"{sweep.values[i0]:.10g} and {sweep.values[i1]:.10g}")
    rising = bool(up[c])
    sign = 1.0 if rising else -1.0
    unstable = i1 if rising else i0
    lam1 = sweep.eigenvalues[unstable]
    j = int(np.argmax(lam1.real))
    if lam1[j].imag < 0:
        partner = int(np.argmin(np.abs(lam1 - np.conj(lam1[j]))))
        if abs(lam1[partner] - np.conj(lam1[j])) <= 1e-8 * (1 + abs(lam1[j])):
            j = partner
    lo, hi = float(sweep.values[i0]), float(sweep.values[i1])
    window = rows[max(c - 1, 0): c + 3]
    s = sweep.values[window]
    lam_w = sweep.eigenvalues[window, j]
    l0, l1 = sweep.eigenvalues[i0, j], sweep.eigenvalues[i1, j]
    value = _interp_root(s, sign * lam_w.real, lo, hi, sign * l0.real, sign * l1.real)
    t = (value - lo) / (hi - lo)
    if s.size >= 3:
        im = float(np.polyval(np.polyfit(s - lo, lam_w.imag, s.size - 1), value - lo))
    else:
        im = float((1 - t) * l0.imag + t * l1.imag)
    x = (1 - t) * sweep.x[i0] + t * sweep.x[i1]
    omega = abs(im)
    scale = 1.0 + np.max(np.abs(sweep.eigenvalues[[i0, i1]]))
    kind = "complex" if omega > 1e-8 * scale else "real"
    vec = None
    if sweep.eigenvectors is not None:
        vec = sweep.eigenvectors[i0 if t < 0.5 else i1, :, j].copy()
    return Crossing(True, "found",
                    f"{kind} crossing of mode {j} at {sweep.par} = {value:.10g} in [{lo:.6g}, {hi:.6g}]",
                    sweep.par, i0, (lo, hi), value, sweep.params_at(value), x, j,
                    complex(0.0, im), omega, kind, vec, "up" if rising else "down")
