"""The wheel/rail contact interface the vehicle model consumes: geometry and creep coefficients vs y_w.

``build_contact_model(params)`` returns a :class:`ContactModel` whose ``geometry(y)`` gives, for
a scalar wheelset lateral shift y (m, + towards the left rail; a float or a CasADi SX/MX
scalar), expressions for the keys ``model.keys`` (:func:`geometry_keys` of ``model.points``, the
key suffixes of each wheel's contact points: ``("",)`` for the one-point kinds, whose keys are
:data:`GEOMETRY_KEYS`; ``("", "2")`` for the quasi-elastic tables, tread and flange point).  Per
point (suffix k, written for the left side):

* ``r_L, r_R`` (m) rolling radii; ``delta_L, delta_R`` (rad) contact angles (track frame, > 0
  when the normal force on the wheel tilts towards the track centre); ``phi_w`` (rad) wheelset
  roll; ``z_w`` (m) wheelset vertical position; ``dphi_dy`` (rad/m) = d phi_w/d y, the exact
  derivative of the phi_w interpolant; ``ytrack_L, ytrack_R`` (m) contact points from the track
  centre line;
* ``f11_*`` (N), ``f22_*`` (N), ``f23_*`` (N m), ``f33_*`` (N m^2) Kalker creep coefficients
  and ``a_*, b_*`` (m) Hertz semi-axes (rolling, lateral), all at the reference normal load
  ``N_ref`` per wheel.  At another load N they scale as f11, f22 ~ N^(2/3), f23 ~ N,
  f33 ~ N^(4/3) (the ellipse ratio does not depend on N);
* ``share_L{k}`` (-) the point's fraction of the wheel's normal load (1 for one-point kinds; the
  shares of a wheel sum to 1 exactly: the last one is 1 minus the others).

Three kinds, chosen by ``params.contact.model``:

``"tables"``  profiles -> :class:`~railhunt.model.contact_geometry.ContactTable` -> Hertz at
    N_ref -> Kalker -> cubic ``bspline`` interpolants of the columns, stacked into one CasADi
    interpolant with one knot search for all (:func:`to_stacked_interpolant`).
    N_ref = W/(2 cos delta0), delta0 the mean contact angle of the centred wheelset: the static
    normal load whose vertical component carries half the axle load.
    Jumps: a cubic spline through a step overshoots (rings) for a few nodes on each side.
    Contact-point jumps, and steps of the ellipse/creep columns where the contact crosses a
    curvature discontinuity of a profile (arc boundaries), are found per column by
    :func:`jump_intervals` (a step larger than 4x the steps 2..4 intervals away) and
    pre-smoothed by :func:`smooth_jumps`: the branch on each side is continued linearly across
    the jump and the two are blended with the C2 quintic smoothstep 10t^3 - 15t^4 + 6t^5 over
    ``half_width`` (default 3 table steps) beyond the jump on each side; jumps closer than two
    half-widths are merged.  The table's listed contact-point jumps are smoothed in every column
    of their side.  A column is smoothed only where the spline through its raw nodes would leave
    an interval's node envelope by more than 0.2 % of the column's range and smoothing reduces it;
    otherwise the table is interpolated exactly.  The spline then interpolates the smoothed nodes, every node outside
    the windows is reproduced to round-off, and ``meta["smoothing"]`` / ``meta["overshoot_rel"]``
    report the largest change per column and the remaining excursion between nodes.
    Continuous columns with only a kink are left alone (the test does not fire on kinks).
    Outside [y_min, y_max] every quantity is continued linearly with its end slope (CasADi's
    bspline returns 0 outside its grid).

``"elastic"``  profiles -> :class:`~railhunt.model.elastic_contact.ElasticContactTable` (quasi-
    elastic two-point contact through the flange, to a computed flange-climb limit,
    ``meta["climb_limit_m"]``) -> Hertz and Kalker per point with its own curvatures at N_ref ->
    the same smoothing and interpolants as ``"tables"`` (:func:`elastic_contact_model`).

``"conical"``  r = R_0 +- conicity y, delta = delta_0 +- epsilon y/d_0, phi_w = sigma y/d_0,
    z_w = 0, ytrack = +-d_0 + y, constant creep coefficients from ``params.conical``; a = b is the
    circle whose Kalker f11 equals the given f11: sqrt(ab) = sqrt(f11/(G C11(g=1, nu))).

Both kinds evaluate through one SX Function, so the expressions differentiate with ``ca.jacobian``
and generate C code (``CodeGenerator``).
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import time
import warnings
from pathlib import Path
from typing import Any, Mapping, Sequence

import casadi as ca
import numpy as np

from railhunt.model.conical_geometry import conical_kinematics
from railhunt.model.creep import creep_coefficients, kalker_coefficients, shear_modulus, smoothstep
from railhunt.model.hertz import hertz_ellipse, ratio_from_curvatures, wheel_rail_curvature_sums

__all__ = ["GEOMETRY_KEYS", "TABLE_COLUMNS", "POINT_KEYS", "geometry_keys", "ContactModel", "TableContactModel",
           "ElasticContactModel", "ConicalContactModel", "elastic_contact_model",
           "build_contact_model", "ellipse_creep_columns", "csv_extra_columns", "to_interpolants",
           "to_stacked_interpolant", "smooth_jumps", "jump_intervals", "cached_contact_table", "contact_table_key",
           "table_contact_model", "conical_contact_model"]

GEOMETRY_KEYS = ("r_L", "r_R", "delta_L", "delta_R", "phi_w", "z_w", "dphi_dy", "ytrack_L", "ytrack_R",
                 "f11_L", "f22_L", "f23_L", "f33_L", "f11_R", "f22_R", "f23_R", "f33_R",
                 "a_L", "b_L", "a_R", "b_R", "share_L", "share_R")
TABLE_COLUMNS = tuple(k for k in GEOMETRY_KEYS if k not in ("dphi_dy", "share_L", "share_R"))
_SIDE_COLUMNS = ("r", "delta", "ytrack", "f11", "f22", "f23", "f33", "a", "b")
POINT_KEYS = ("r", "delta", "ytrack", "f11", "f22", "f23", "f33", "a", "b", "share")


def geometry_keys(points: Sequence[str] = ("",)) -> tuple[str, ...]:
    """Every key ``geometry(y)`` returns for contact points with key suffixes ``points``.

    For each side S in L, R and suffix k: ``{q}_S{k}`` for q in :data:`POINT_KEYS`; then the
    wheelset keys ``phi_w``, ``z_w``, ``dphi_dy``.  ``geometry_keys(("",))`` holds the same keys
    as :data:`GEOMETRY_KEYS`.
    """
    return tuple(f"{q}_{s}{k}" for s in ("L", "R") for k in points for q in POINT_KEYS) + ("phi_w", "z_w", "dphi_dy")
_CSV_UNITS = {"a": "m", "b": "m", "f11": "N", "f22": "N", "f23": "Nm", "f33": "Nm2"}
_VERSION = "contact-3"  # bump when the construction of the interpolants changes (invalidates cache keys)

# smallest lateral/rolling curvature ratio admitted (ellipse ratio 0.1 = the Kalker table's end)
_RATIO_MIN = float(ratio_from_curvatures(0.1))


def _is_symbolic(y: Any) -> bool:
    return isinstance(y, (ca.SX, ca.MX))


class ContactModel:
    """Contact geometry and creep coefficients as functions of the wheelset lateral shift.

    Attributes
    ----------
    kind : "tables", "elastic" or "conical"
    points : tuple of str, key suffixes of the contact points of each wheel: ("",) for one-point
        models, ("", "2") for the quasi-elastic model ("" tread, field side; "2" flange, gauge side)
    keys : tuple of str, every key of ``geometry(y)`` (:func:`geometry_keys` of ``points``)
    y_min, y_max : float, m, validity range of y
    N_ref : float, N, per-wheel normal load of the creep coefficients and semi-axes
    table : ContactTable or None
    meta : dict, provenance and diagnostics (build times, smoothing, clamping)
    warnings : tuple of str, every clamping or flooring that happened while building
    """

    kind: str = ""

    def __init__(self, *, y_min: float, y_max: float, N_ref: float, table: Any, function: ca.Function,
                 key_material: bytes, meta: dict | None = None, warnings_: Sequence[str] = (),
                 points: Sequence[str] = ("",)) -> None:
        self.points = tuple(points)
        self.keys = geometry_keys(self.points)
        self.y_min = float(y_min)
        self.y_max = float(y_max)
        self.N_ref = float(N_ref)
        self.table = table
        self.function = function  # SX Function y -> self.keys (named outputs)
        self.meta = dict(meta or {})
        self.warnings = tuple(warnings_)
        self._key = hashlib.sha256(key_material).hexdigest()[:16]

    def geometry(self, y: Any) -> dict[str, Any]:
        """Expressions of every key of ``self.keys`` at the lateral shift y.

        Parameters
        ----------
        y : float, m, or a scalar casadi SX/MX expression
        """
        out = self.function.call({"y": y})
        if _is_symbolic(y):
            return {k: out[k] for k in self.keys}
        return {k: float(out[k]) for k in self.keys}

    def evaluate(self, y: np.ndarray) -> dict[str, np.ndarray]:
        """Numeric values of every key at the shifts y (array (k,), m) -> arrays (k,)."""
        y = np.atleast_1d(np.asarray(y, dtype=float))
        out = self.function.map(len(y)).call({"y": ca.DM(y).T})
        return {k: np.asarray(out[k]).ravel() for k in self.keys}

    def cache_key(self) -> str:
        """Short hash of everything that determines the expressions (for caching compiled code)."""
        return self._key

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(kind={self.kind!r}, y=[{self.y_min * 1e3:g}, {self.y_max * 1e3:g}] mm, "
                f"N_ref={self.N_ref:.6g} N, key={self._key})")


class TableContactModel(ContactModel):
    """Contact from profile tables through bspline interpolants (see the module docstring)."""

    kind = "tables"


class ElasticContactModel(ContactModel):
    """Quasi-elastic two-point contact from profile tables (:mod:`railhunt.model.elastic_contact`)."""

    kind = "elastic"


class ConicalContactModel(ContactModel):
    """Linear conical contact (see the module docstring)."""

    kind = "conical"


# ---------------------------------------------------------------------------------------------
# Hertz + Kalker on a ContactTable


def ellipse_creep_columns(table: Any, N: float, E: float, nu: float) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Hertz semi-axes and Kalker creep coefficients per side for every row of a contact table.

    Parameters
    ----------
    table : ContactTable-like with arrays (k,) r_L/R (m), delta_L/R (rad), kappa_wheel_L/R,
        kappa_rail_L/R (1/m, convex positive)
    N : float, N, normal load per wheel;  E : Pa;  nu : -

    Returns ``(columns, diagnostics)``: columns ``a_L, b_L, f11_L .. f33_L`` and the same for R,
    arrays (k,); diagnostics count the rows where the lateral curvature sum was floored (conformal
    or non-Hertzian contact) and where Kalker's table was clamped, with warning texts.
    """
    cols: dict[str, np.ndarray] = {}
    diag: dict[str, Any] = {"warnings": []}
    for s in ("L", "R"):
        A, B = wheel_rail_curvature_sums(getattr(table, f"r_{s}"), getattr(table, f"kappa_wheel_{s}"),
                                         getattr(table, f"kappa_rail_{s}"), getattr(table, f"delta_{s}"))
        A = np.broadcast_to(A, np.shape(B)).astype(float)
        floor = _RATIO_MIN * A
        floored = ~(B >= floor)  # also catches nan
        if floored.any():
            ys = np.asarray(table.y)[floored] * 1e3
            diag["warnings"].append(f"side {s}: lateral curvature sum below {_RATIO_MIN:.4f} x rolling sum "
                                    f"(near-conformal or concave contact) at {int(floored.sum())} row(s), "
                                    f"y = {ys.min():.2f} .. {ys.max():.2f} mm; floored (ellipse ratio 0.1)")
        B = np.where(floored, floor, B)
        h = hertz_ellipse(N, A, B, E, nu)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            c = creep_coefficients(h.a, h.b, E, nu)
        clamped = c.kalker.clamped
        if clamped.any():
            ys = np.asarray(table.y)[clamped] * 1e3
            diag["warnings"].append(f"side {s}: ellipse ratio {c.kalker.g[clamped].min():.3g} below Kalker's table "
                                    f"(0.1) at {int(clamped.sum())} row(s), y = {ys.min():.2f} .. {ys.max():.2f} mm; "
                                    f"coefficients clamped to g = 0.1")
        diag[f"floored_{s}"] = int(floored.sum())
        diag[f"kalker_clamped_{s}"] = int(clamped.sum())
        diag[f"ellipse_ratio_min_{s}"] = float(np.min(c.kalker.g))
        cols.update({f"a_{s}": h.a, f"b_{s}": h.b, f"f11_{s}": c.f11, f"f22_{s}": c.f22,
                     f"f23_{s}": c.f23, f"f33_{s}": c.f33})
    return cols, diag


def csv_extra_columns(columns: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The ellipse/creep columns named with units for ``contact_table_to_csv(..., extra_columns=)``.

    ``a_L`` -> ``a_L_m``, ``f11_L`` -> ``f11_L_N``, ``f23_L`` -> ``f23_L_Nm``, ``f33_L`` -> ``f33_L_Nm2``.
    """
    out = {}
    for s in ("L", "R"):
        for q in ("a", "b", "f11", "f22", "f23", "f33"):
            out[f"{q}_{s}_{_CSV_UNITS[q]}"] = np.asarray(columns[f"{q}_{s}"])
    return out


# ---------------------------------------------------------------------------------------------
# jumps and smoothing


def _jump_positions(jumps: Any) -> list[float]:
    """Shifts y (m) of a table's listed jumps (numbers, dicts with "y", or objects with .y)."""
    out = []
    for it in jumps or ():
        val = it.get("y") if isinstance(it, Mapping) else getattr(it, "y", it)
        try:
            out.append(float(val))
        except (TypeError, ValueError):
            continue
    return out


def jump_intervals(y: np.ndarray, values: np.ndarray, factor: float = 4.0, floor_rel: float = 1e-3) -> list[int]:
    """Intervals i where ``values`` is discontinuous between y[i] and y[i+1].

    A step |v[i+1] - v[i]| counts as a jump when it exceeds ``factor`` times every step two to
    four intervals away on both sides (the immediate neighbours are skipped so that a one-row
    spike, two large steps in a row, is found too) and ``floor_rel`` times the column's range.
    A steep but smooth stretch (steps growing gradually) is not a jump.

    Parameters
    ----------
    y : array (k,), m;  values : array (k,)
    """
    v = np.asarray(values, dtype=float)
    d = np.abs(np.diff(v))
    n = len(d)
    floor = floor_rel * float(np.ptp(v)) if n else 0.0
    out = []
    for i in np.nonzero(d > floor)[0]:
        ref = [d[j] for j in (i - 4, i - 3, i - 2, i + 2, i + 3, i + 4) if 0 <= j < n]
        if d[i] > factor * max(ref, default=0.0):
            out.append(int(i))
    return out


def _clusters(y: np.ndarray, intervals: Sequence[int], half_width: float) -> list[tuple[int, int]]:
    """Group jump intervals closer than 2 half_width into (p, q): last node before, first node after."""
    out: list[tuple[int, int]] = []
    for i in sorted(set(intervals)):
        if out and y[i] - y[out[-1][1]] < 2.0 * half_width:
            out[-1] = (out[-1][0], i + 1)
        else:
            out.append((i, i + 1))
    return out


def smooth_jumps(y: np.ndarray, values: np.ndarray, intervals: Sequence[int], half_width: float) -> np.ndarray:
    """Replace each jump of ``values`` by a C2 blend of the branches on its two sides.

    Jumps closer than 2 half_width are treated as one (the nodes between them, e.g. a one-row
    spike, are dropped).  For a jump from node p to node q each branch is continued linearly
    through the jump from its last two nodes, and the two are blended with the quintic
    smoothstep over [y_p - h, y_q + h], h = half_width (narrowed so that neighbouring windows
    do not overlap).  Nodes outside the windows are unchanged.

    Parameters
    ----------
    y : array (k,), m, increasing;  values : array (k,)
    intervals : jump interval indices i (jump between y[i] and y[i+1])
    half_width : float, m
    """
    v = np.array(values, dtype=float)
    y = np.asarray(y, dtype=float)
    cl = _clusters(y, intervals, half_width)
    for n, (p, q) in enumerate(cl):
        h = half_width
        if n > 0:
            h = min(h, 0.5 * (y[p] - y[cl[n - 1][1]]))
        if n + 1 < len(cl):
            h = min(h, 0.5 * (y[cl[n + 1][0]] - y[q]))
        lo, hi = y[p] - h, y[q] + h
        win = (y >= lo - 1e-15) & (y <= hi + 1e-15)
        slope_l = (v[p] - v[p - 1]) / (y[p] - y[p - 1]) if p > 0 else 0.0
        slope_r = (v[q + 1] - v[q]) / (y[q + 1] - y[q]) if q + 1 < len(y) else 0.0
        left = np.where(y <= y[p], v, v[p] + slope_l * (y - y[p]))
        right = np.where(y >= y[q], v, v[q] + slope_r * (y - y[q]))
        s = smoothstep((y - lo) / (hi - lo))
        v = np.where(win, (1.0 - s) * left + s * right, v)
    return v


# ---------------------------------------------------------------------------------------------
# CasADi


def _grid_and_columns(y: Any, columns: Mapping[str, np.ndarray] | Sequence[str]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The checked grid (k,) and columns {name: array (k,)} of :func:`to_interpolants`."""
    if not isinstance(columns, Mapping):
        columns = {c: np.asarray(getattr(y, c), dtype=float) for c in columns}
    grid = np.asarray(getattr(y, "y", y), dtype=float)
    if grid.ndim != 1 or len(grid) < 4 or np.any(np.diff(grid) <= 0):
        raise ValueError("interpolation grid must be a strictly increasing 1-D array with >= 4 points")
    out = {}
    for name, vals in columns.items():
        vals = np.asarray(vals, dtype=float)
        if vals.shape != grid.shape or not np.all(np.isfinite(vals)):
            raise ValueError(f"column {name!r}: expected {grid.shape} finite values")
        out[name] = vals
    return grid, out


def to_interpolants(y: Any, columns: Mapping[str, np.ndarray] | Sequence[str], prefix: str = "contact_") -> dict[str, ca.Function]:
    """One CasADi ``bspline`` interpolant per column (with :func:`to_stacked_interpolant`, the only
    places that know CasADi's table layout).

    Parameters
    ----------
    y : array (k,), m, strictly increasing grid, or a ContactTable-like object (its ``y`` is used)
    columns : mapping name -> array (k,), or names of attributes of the table object
    prefix : str, prepended to each Function's name

    Returns ``{name: Function(y) -> value}``; each is callable on floats, SX and MX, has exact
    derivatives of any order and generates C code.  It returns 0 outside the grid.
    """
    grid, columns = _grid_and_columns(y, columns)
    # 1-D grid, one output: values in grid order
    return {name: ca.interpolant(f"{prefix}{name}", "bspline", [grid.tolist()], vals.tolist())
            for name, vals in columns.items()}


def to_stacked_interpolant(y: Any, columns: Mapping[str, np.ndarray] | Sequence[str],
                           name: str = "contact_table", degree: int = 3) -> tuple[ca.Function, tuple[str, ...]]:
    """All columns in one multi-output ``bspline`` interpolant: one knot search for every column.

    The same B-splines as separate interpolants of each column on the same grid (degree
    ``degree``; 3, cubic, as :func:`to_interpolants`), evaluated together: in the compiled
    right-hand side the knot search and the basis functions, which dominate a lookup, are
    shared by all columns.

    Returns ``(Function(y) -> vector (m,), names)``, output i being column ``names[i]``; 0 outside
    the grid.
    """
    grid, columns = _grid_and_columns(y, columns)
    names = tuple(columns)
    # several outputs: CasADi wants the output index fastest
    vals = np.column_stack([columns[n] for n in names]).ravel(order="C")
    return ca.interpolant(name, "bspline", [grid.tolist()], vals.tolist(), {"degree": [int(degree)]}), names


def _tables_function(y: np.ndarray, columns: Mapping[str, np.ndarray], points: Sequence[str] = ("",)) -> ca.Function:
    """SX Function y -> geometry_keys(points) from the columns on the grid y, continued linearly outside it.

    One stacked interpolant for all columns and one for their derivatives (two knot searches
    per evaluation).  A one-point model has ``share_S = 1``; with several points the shares of a
    wheel are interpolated for every point but the last, whose share is 1 minus the others
    (they sum to 1 exactly).
    """
    table, names = to_stacked_interpolant(y, columns)
    grid = np.asarray(y, dtype=float)
    ys, t = ca.SX.sym("y"), ca.SX.sym("t")
    yc = ca.fmin(ca.fmax(ys, float(grid[0])), float(grid[-1]))
    d_table = ca.Function(f"d_{table.name()}", [t], [ca.jacobian(table(t), t)])
    val, slope = table(yc), d_table(yc)
    outs = {name: val[i] + slope[i] * (ys - yc) for i, name in enumerate(names)}
    for s in ("L", "R"):
        last = f"share_{s}{points[-1]}"
        outs[last] = 1.0 - sum((outs[f"share_{s}{k}"] for k in points[:-1]), ca.SX(0.0))
    outs["dphi_dy"] = slope[names.index("phi_w")]
    keys = geometry_keys(points)
    return ca.Function("contact_geometry", [ys], [ca.SX(outs[k]) for k in keys], ["y"], list(keys))


def _conical_function(R0: float, d0: float, lam: float, delta0: float, eps: float, sigma: float,
                      f: Mapping[str, float], a: float) -> ca.Function:
    ys = ca.SX.sym("y")
    outs = {**conical_kinematics(ys, R0, d0, lam, delta0, eps, sigma),
            "z_w": 0 * ys, "ytrack_L": d0 + ys, "ytrack_R": -d0 + ys, "share_L": 1 + 0 * ys, "share_R": 1 + 0 * ys}
    for s in ("L", "R"):
        for q in ("f11", "f22", "f23", "f33"):
            outs[f"{q}_{s}"] = f[q] + 0 * ys
        outs[f"a_{s}"] = a + 0 * ys
        outs[f"b_{s}"] = a + 0 * ys
    return ca.Function("contact_geometry", [ys], [ca.SX(outs[k]) for k in GEOMETRY_KEYS], ["y"], list(GEOMETRY_KEYS))


# ---------------------------------------------------------------------------------------------
# builders


def _overshoot(f: ca.Function, y: np.ndarray, v: np.ndarray, sub: int = 8) -> float:
    """Largest excursion of the interpolant f beyond [min, max] of the two nodes of each interval, / range."""
    t = np.linspace(0.0, 1.0, sub + 1)[1:-1]
    yf = (y[:-1, None] + (y[1:] - y[:-1])[:, None] * t[None, :]).ravel()
    vf = np.asarray(f.map(len(yf))(ca.DM(yf).T)).reshape(len(y) - 1, len(t))
    lo = np.minimum(v[:-1], v[1:])[:, None]
    hi = np.maximum(v[:-1], v[1:])[:, None]
    exc = np.maximum(vf - hi, lo - vf).max(initial=0.0)
    return max(float(exc), 0.0) / max(float(np.ptp(v)), 1e-300)


def _hash(*parts: Any) -> bytes:
    h = hashlib.sha256()
    for p in parts:
        if isinstance(p, np.ndarray):
            h.update(np.ascontiguousarray(p, dtype=float).tobytes())
        else:
            h.update(repr(p).encode())
        h.update(b"|")
    return h.digest()


def conical_contact_model(params: Any) -> ConicalContactModel:
    """The linear conical contact of ``params.conical`` (see the module docstring)."""
    c, v, ct = params.conical, params.vehicle, params.contact
    G = shear_modulus(ct.E, ct.nu)
    C11 = float(kalker_coefficients(1.0, 1.0, ct.nu).C11[0])
    a = math.sqrt(c.f11 / (G * C11))
    f = {"f11": c.f11, "f22": c.f22, "f23": c.f23, "f33": c.f33}
    N_ref = v.W / (2.0 * math.cos(c.delta_0))
    fun = _conical_function(v.R_0, v.d_0, c.conicity, c.delta_0, c.epsilon, c.sigma, f, a)
    key = _hash(_VERSION, "conical", v.R_0, v.d_0, c.conicity, c.delta_0, c.epsilon, c.sigma, f, a)
    y_max = float(ct.y_table_max)
    return ConicalContactModel(y_min=-y_max, y_max=y_max, N_ref=N_ref, table=None, function=fun, key_material=key,
                               meta={"kind": "conical", "a_circle_m": a})


def table_contact_model(table: Any, params: Any, half_width: float | None = None,
                        overshoot_tol: float = 2e-3) -> TableContactModel:
    """Contact model from a ContactTable: Hertz at N_ref, Kalker, smoothed jumps, bspline interpolants.

    Parameters
    ----------
    table : ContactTable (arrays (k,) on an increasing y grid, m)
    params : Params (uses vehicle.W, contact.E, contact.nu)
    half_width : float, m, smoothing half-width around jumps (default: 3 table steps)
    overshoot_tol : float, -, a column with jumps is smoothed only if the spline through its raw
        nodes leaves the node envelope of some interval by more than this fraction of its range
        (and smoothing reduces that)
    """
    t0 = time.perf_counter()
    y = np.asarray(table.y, dtype=float)
    dy = float(np.min(np.diff(y)))
    half_width = 3.0 * dy if half_width is None else float(half_width)
    delta0 = 0.5 * (np.interp(0.0, y, table.delta_L) + np.interp(0.0, y, table.delta_R))
    N_ref = params.vehicle.W / (2.0 * math.cos(delta0))
    creep, diag = ellipse_creep_columns(table, N_ref, params.contact.E, params.contact.nu)
    raw = {c: np.asarray(getattr(table, c), dtype=float) for c in TABLE_COLUMNS if hasattr(table, c) and c not in creep}
    raw.update(creep)
    t1 = time.perf_counter()

    smoothed, smoothing, overshoot, overshoot_raw = _smooth_columns(y, raw, getattr(table, "jumps", None),
                                                                    half_width, overshoot_tol)
    fun = _tables_function(y, smoothed)
    t2 = time.perf_counter()

    # check: the assembled Function reproduces the (smoothed) nodes
    at_nodes = fun.map(len(y)).call({"y": ca.DM(y).T})
    node_dev = {name: float(np.max(np.abs(np.asarray(at_nodes[name]).ravel() - smoothed[name])))
                for name in TABLE_COLUMNS}
    meta = {
        "kind": "tables", "N_ref_N": N_ref, "delta0_rad": float(delta0), "half_width_m": half_width,
        "table_jumps_mm": [round(float(y_) * 1e3, 4) for y_ in _jump_positions(getattr(table, "jumps", None))],
        "smoothing": smoothing,
        "max_node_deviation": node_dev,        # |interpolant - smoothed node|, per column
        "overshoot_rel": overshoot,            # excursion between nodes / column range, columns with jumps
        "overshoot_rel_unsmoothed": overshoot_raw,  # the same for a spline through the raw table
        "creep_diagnostics": {k: v for k, v in diag.items() if k != "warnings"},
        "hertz_kalker_time_s": t1 - t0, "interpolant_time_s": t2 - t1,
        "raw_columns": raw,
    }
    key = _hash(_VERSION, "tables", y, *(smoothed[c] for c in TABLE_COLUMNS), N_ref, half_width)
    return TableContactModel(y_min=float(y[0]), y_max=float(y[-1]), N_ref=N_ref, table=table, function=fun,
                             key_material=key, meta=meta, warnings_=diag["warnings"])


def _column_group(name: str) -> str | None:
    """The contact point a column belongs to: ``"L"`` for ``r_L``, ``"R2"`` for ``f11_R2``; None for phi_w, z_w."""
    tail = name.rsplit("_", 1)[-1]
    return tail if tail[:1] in ("L", "R") and tail[1:] in ("", "2") and "_" in name else None


def _smooth_columns(y: np.ndarray, raw: Mapping[str, np.ndarray], jumps: Any, half_width: float,
                    overshoot_tol: float) -> tuple[dict, dict, dict, dict]:
    """Pre-smooth the jumps of every column (see the module docstring); one mechanism for all table kinds.

    ``jumps`` lists contact-point jumps (objects or dicts with ``y`` and ``side``, side = the
    column group "L", "R", "L2", ...): they are smoothed in every column of their point, found
    or not.  Returns (smoothed columns, smoothing report, overshoot, overshoot without smoothing).
    """
    forced: dict[str, list[int]] = {}
    for j in jumps or ():
        side = j.get("side") if isinstance(j, Mapping) else getattr(j, "side", None)
        yj = _jump_positions([j])
        if side and yj:
            forced.setdefault(side, []).append(int(np.clip(np.searchsorted(y, yj[0]) - 1, 0, len(y) - 2)))
    smoothed, smoothing, overshoot, overshoot_raw = {}, {}, {}, {}
    for name, vals in raw.items():
        iv = sorted(set(jump_intervals(y, vals)) | set(forced.get(_column_group(name), [])))
        smoothed[name] = vals
        if not iv:
            continue
        ov_raw = _overshoot(to_interpolants(y, {name: vals})[name], y, vals)
        sm = smooth_jumps(y, vals, iv, half_width)
        ov_sm = _overshoot(to_interpolants(y, {name: sm})[name], y, sm)
        overshoot_raw[name] = ov_raw
        # smooth only where the spline through the raw table rings noticeably, and only if it helps
        if ov_raw > overshoot_tol and ov_sm < ov_raw:
            dev = float(np.max(np.abs(sm - vals)))
            smoothing[name] = {"max_abs_change": dev,
                               "max_rel_change": dev / max(float(np.ptp(vals)), 1e-300),
                               "jumps_mm": [round(float(0.5 * (y[i] + y[i + 1])) * 1e3, 4) for i in iv]}
            smoothed[name] = sm
            overshoot[name] = ov_sm
        else:
            overshoot[name] = ov_raw
    return smoothed, smoothing, overshoot, overshoot_raw


def elastic_contact_model(table: Any, params: Any, half_width: float | None = None,
                          overshoot_tol: float = 2e-3) -> ElasticContactModel:
    """Contact model from an ElasticContactTable: per point Hertz at N_ref and Kalker, smoothed jumps, interpolants.

    Every point's ellipse and creep coefficients use that point's own curvatures and contact
    angle at the reference load N_ref = W/(2 cos delta0) (delta0: the tread contact angle of the
    centred wheelset, as for the rigid tables); the vehicle scales them to N_Sk = share_Sk N_S.
    Columns are smoothed and interpolated exactly as the rigid tables (:func:`_smooth_columns`).
    """
    from types import SimpleNamespace

    t0 = time.perf_counter()
    y = np.asarray(table.y, dtype=float)
    dy = float(np.min(np.diff(y)))
    half_width = 3.0 * dy if half_width is None else float(half_width)
    points = tuple(table.points)
    delta0 = 0.5 * (np.interp(0.0, y, table.delta_L) + np.interp(0.0, y, table.delta_R))
    N_ref = params.vehicle.W / (2.0 * math.cos(delta0))
    raw: dict[str, np.ndarray] = {"phi_w": np.asarray(table.phi_w, float), "z_w": np.asarray(table.z_w, float)}
    warn: list[str] = []
    diags = {}
    for k in points:
        view = SimpleNamespace(y=y, **{f"{q}_{s}": table.columns[f"{q}_{s}{k}"] for s in ("L", "R")
                                       for q in ("r", "delta", "kappa_wheel", "kappa_rail")})
        creep, diag = ellipse_creep_columns(view, N_ref, params.contact.E, params.contact.nu)
        warn += [f"point {k or 'tread'}: {w}" for w in diag["warnings"]]
        diags[k or "tread"] = {n: v for n, v in diag.items() if n != "warnings"}
        for s in ("L", "R"):
            for q in ("r", "delta", "ytrack"):
                raw[f"{q}_{s}{k}"] = np.asarray(table.columns[f"{q}_{s}{k}"], float)
            for q in ("f11", "f22", "f23", "f33", "a", "b"):
                raw[f"{q}_{s}{k}"] = creep[f"{q}_{s}"]
            if k != points[-1]:
                raw[f"share_{s}{k}"] = np.asarray(table.columns[f"share_{s}{k}"], float)
    t1 = time.perf_counter()
    smoothed, smoothing, overshoot, overshoot_raw = _smooth_columns(y, raw, table.jumps, half_width, overshoot_tol)
    fun = _tables_function(y, smoothed, points)
    t2 = time.perf_counter()
    at_nodes = fun.map(len(y)).call({"y": ca.DM(y).T})
    node_dev = {name: float(np.max(np.abs(np.asarray(at_nodes[name]).ravel() - smoothed[name])))
                for name in smoothed}
    meta = {
        "kind": "elastic", "N_ref_N": N_ref, "delta0_rad": float(delta0), "half_width_m": half_width,
        "climb_limit_m": table.meta.get("climb_limit_m"), "climb_limit_reason": table.meta.get("climb_limit_reason"),
        "table_meta": table.meta,
        "table_jumps_mm": [(j.side, round(float(j.y) * 1e3, 4)) for j in table.jumps],
        "smoothing": smoothing, "max_node_deviation": node_dev,
        "overshoot_rel": overshoot, "overshoot_rel_unsmoothed": overshoot_raw,
        "creep_diagnostics": diags,
        "hertz_kalker_time_s": t1 - t0, "interpolant_time_s": t2 - t1,
        "raw_columns": raw,
    }
    key = _hash(_VERSION, "elastic", y, *(smoothed[c] for c in sorted(smoothed)), N_ref, half_width)
    return ElasticContactModel(y_min=float(y[0]), y_max=float(y[-1]), N_ref=N_ref, table=table, function=fun,
                               key_material=key, meta=meta, warnings_=warn, points=points)


_GEOMETRY_KEYS_PARAMS = ("gauge", "gauge_depth", "flange_back", "rail_inclination", "R_0", "y_table_max", "dy_table")
_TABLE_MEMO: dict[str, Any] = {}
_MEMO_SIZE = 8


_ELASTIC_KEYS_PARAMS = ("W", "E", "nu")


def contact_table_key(params: Any, kind: str = "rigid") -> str:
    """Hash of what determines a contact table: profile file bytes, parameters, solver source.

    kind : "rigid" (ContactTable) or "elastic" (ElasticContactTable: also the axle load and the
    elastic constants).  The source of the solver modules is included so that a code change
    invalidates cached tables.
    """
    from railhunt.model import contact_geometry, elastic_contact, hertz, profiles

    h = hashlib.sha256(f"{_VERSION}|{kind}".encode())
    for value in (params.contact.wheel_profile, params.contact.rail_profile):
        path = params.resolve_path(value)
        try:
            h.update(path.read_bytes())
        except OSError:
            h.update(str(path).encode())  # the reader will report the missing file
    h.update(repr([float(params.get(k)) for k in _GEOMETRY_KEYS_PARAMS]).encode())
    mods = [contact_geometry, profiles]
    if kind == "elastic":
        h.update(repr([float(params.get(k)) for k in _ELASTIC_KEYS_PARAMS]).encode())
        h.update(params.contact.elastic_wheel_loads.encode())
        k_rail = float(params.contact.rail_lateral_stiffness)
        if k_rail != 0:     # k = 0 (rigid rails) keeps the key of the tables without it
            h.update(f"rail_lateral_stiffness={k_rail!r}".encode())
        mods += [elastic_contact, hertz]
    for mod in mods:
        h.update(Path(mod.__file__).read_bytes())
    return h.hexdigest()[:24]


def _cache_dir(cache_dir: str | Path | None) -> Path | None:
    if cache_dir is not None:
        return Path(cache_dir)
    env = os.environ.get("RAILHUNT_CACHE")
    return Path(env) / "contact_tables" if env else None


def _save_table(table: Any, path: Path, key: str) -> None:
    from railhunt.model.contact_geometry import ARRAY_FIELDS

    path.parent.mkdir(parents=True, exist_ok=True)
    extra = {"jumps": [dataclasses.asdict(j) if dataclasses.is_dataclass(j) else j for j in table.jumps],
             "meta": table.meta, "key": key}
    tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
    np.savez(tmp, **{k: np.asarray(getattr(table, k)) for k in ARRAY_FIELDS},
             _json=np.array(json.dumps(extra, default=_json_default)))
    os.replace(tmp, path)


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    return str(obj)


def _load_table(path: Path, key: str) -> Any:
    """The table stored in ``path``; ValueError unless it was stored under ``key`` (the content hash)."""
    from railhunt.model.contact_geometry import ARRAY_FIELDS, ContactJump, ContactTable

    with np.load(path, allow_pickle=False) as z:
        extra = json.loads(str(z["_json"]))
        if extra.get("key") != key:  # e.g. a file copied over from another profile pair
            raise ValueError(f"{path} holds the table of key {extra.get('key')!r}, expected {key!r}")
        arrays = {k: np.array(z[k]) for k in ARRAY_FIELDS}
    jumps = tuple(ContactJump(**j) for j in extra["jumps"])
    return ContactTable(**arrays, jumps=jumps, meta=extra["meta"])


def cached_contact_table(params: Any, cache_dir: str | Path | None = None, kind: str = "rigid") -> tuple[Any, str]:
    """The contact table of ``params``, from memory, from the disk cache, or built.

    kind : "rigid" (:class:`~railhunt.model.contact_geometry.ContactTable`) or "elastic"
    (:class:`~railhunt.model.elastic_contact.ElasticContactTable`, built on the rigid one,
    which is cached too).

    The disk cache is used only when ``cache_dir`` is given or ``$RAILHUNT_CACHE`` is set
    (tables are stored in ``<dir>/contact_tables/<key>.npz``, no pickle); an in-process memo
    always applies.  Returns ``(table, source)`` with source "memory", "disk" or "built".
    """
    from railhunt.model.contact_geometry import build_contact_table
    from railhunt.model.elastic_contact import build_elastic_contact_table, load_elastic_table, save_elastic_table

    if kind not in ("rigid", "elastic"):
        raise ValueError(f"kind must be 'rigid' or 'elastic', got {kind!r}")
    key = contact_table_key(params, kind)
    if key in _TABLE_MEMO:
        return _TABLE_MEMO[key], "memory"
    folder = _cache_dir(cache_dir)
    path = folder / f"{key}.npz" if folder is not None else None
    table, source = None, "built"
    if path is not None and path.is_file():
        try:
            table, source = (_load_table if kind == "rigid" else load_elastic_table)(path, key), "disk"
        except Exception:  # a corrupt or outdated cache file is rebuilt, never fatal
            table = None
    if table is None:
        if kind == "rigid":
            table = build_contact_table(params)
        else:
            table = build_elastic_contact_table(params, rigid=cached_contact_table(params, cache_dir)[0])
        if path is not None:
            try:
                (_save_table if kind == "rigid" else save_elastic_table)(table, path, key)
            except OSError:
                pass
    if len(_TABLE_MEMO) >= _MEMO_SIZE:
        _TABLE_MEMO.pop(next(iter(_TABLE_MEMO)))
    _TABLE_MEMO[key] = table
    return table, source


def build_contact_model(params: Any, table: Any = None, half_width: float | None = None,
                        cache_dir: str | Path | None = None) -> ContactModel:
    """The contact model chosen by ``params.contact.model`` ("tables", "elastic" or "conical").

    Parameters
    ----------
    params : Params
    table : ContactTable to use instead of building one from the profiles ("tables" only)
    half_width : float, m, jump-smoothing half-width ("tables" only; default 3 table steps)
    cache_dir : folder of the on-disk table cache (default: ``$RAILHUNT_CACHE``, else none);
        see :func:`cached_contact_table`
    """
    if params.contact.model == "conical":
        return conical_contact_model(params)
    elastic = params.contact.model == "elastic"
    t0 = time.perf_counter()
    source = "given"
    if table is None:
        table, source = cached_contact_table(params, cache_dir, "elastic" if elastic else "rigid")
    t1 = time.perf_counter()
    model = (elastic_contact_model if elastic else table_contact_model)(table, params, half_width)
    model.meta["table_time_s"] = t1 - t0
    model.meta["table_source"] = source
    model.meta["build_time_s"] = time.perf_counter() - t0
    return model
