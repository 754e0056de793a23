"""Uniform-grid piecewise-polynomial lookups in place of CasADi's generic B-spline evaluation in generated C.

CasADi writes every evaluation of a B-spline (``casadi.interpolant(..., "bspline", ...)``,
``Function.bspline`` and the lower-degree B-splines of their derivatives) into generated C as
one call of its generic n-D routine::

    casadi_clear(w1, 20);
    CASADI_PREFIX(nd_boor_eval)(w1,1,casadi_c0,casadi_s0,casadi_s1,casadi_s2,casadi_c1,20,(&w0),casadi_s3, iw, w);

(arguments: output, number of dimensions, knots, knot offsets, degrees, strides, coefficients,
number of outputs m, the point, the knot lookup mode, integer and real work), with the knots,
degrees and coefficients as ``static const`` arrays of the same file printed to 17 significant
digits.  That routine searches the knot interval (binary search), builds the basis by the
Cox-de Boor recursion (divisions) and contracts it with the coefficients through a recursive
tensor product, for every call.

:func:`specialise_bspline_calls` rewrites such a source: every 1-D call whose knot vector is
clamped (first and last knot repeated degree + 1 times) and whose distinct knots lie on a
uniform lattice (CasADi's 'not-a-knot' interpolants: uniform in the interior, the two end
pieces two lattice steps long) is replaced by a call of a small C function specialised to the
degree d and the number of outputs m.  It reads the piecewise polynomial of the lattice
interval found by one multiplication, ``i = (int)((x - base) * (1 / h))`` clamped to the first
and last interval, and evaluates it by Horner's rule about the interval's midpoint, all m
outputs in one loop the compiler vectorises.  The coefficients
(:func:`uniform_piecewise_polynomial`: the Taylor coefficients of the spline at every lattice
interval's midpoint, computed by ``scipy.interpolate.BSpline``; an end piece spanning two lattice
intervals, or 1.5 as the not-a-knot end pieces of even degrees do, is simply expanded about each
one's midpoint) go into one ``static const`` array per spline, the midpoint and then the
coefficients of t^d, ..., t^0 for all m outputs contiguous per interval.

The semantics are CasADi's: the values are added to the output (which CasADi's generated code
clears just before), the value is exactly 0 outside [first knot, last knot], the last knot is
inside, and a NaN or infinite point gives NaN (CasADi's recursion multiplies it by 0).  The
results agree with CasADi's to round-off (the monomial form about the midpoint, |t| <= h/2, is
well conditioned for the low degrees of tables).  At an interior knot a degree-0 spline takes
one of the two neighbouring values (CasADi itself writes out of bounds there).  Calls of any
other form (n-D, non-uniform or unclamped knots, coefficients that are not constant arrays,
arrays that do not parse) are left as they were; :class:`SplineRewrite` lists why.

The rewrite is switched off for a process by ``RAILHUNT_SPLINE_LOOKUP=casadi`` in the
environment (default ``pp``), e.g. to measure CasADi's own lookups; :func:`generation_tag` names
the active mode and this module's source for the caches of compiled libraries.
"""
from __future__ import annotations

import hashlib
import os
import re
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["ENV_SWITCH", "MODES", "SplineRewrite", "UniformPiecewisePolynomial", "enabled", "generation_tag",
           "specialise_bspline_calls", "uniform_piecewise_polynomial", "parse_static_arrays"]

#: environment variable choosing the lookups of generated C: "pp" (default, this module) or "casadi"
ENV_SWITCH = "RAILHUNT_SPLINE_LOOKUP"
MODES = ("pp", "casadi")

#: largest accepted deviation of a distinct knot from the uniform lattice, in lattice steps: a point
#: on the wrong side of a knot by at most that is evaluated by the neighbouring polynomial piece,
#: off by (deviation)^d relative to the coefficients (round-off level for every degree >= 1)
LATTICE_TOLERANCE = 1e-12
#: largest accepted distance between two distinct knots, in lattice steps (not-a-knot end pieces: 2 for odd
#: degrees, 1.5 for even ones); wider gaps mean a table mostly of repeated polynomials, left to CasADi
MAX_STEPS_PER_PIECE = 4
#: largest accepted difference between the piecewise polynomial and the B-spline (scipy) at the ends and at three
#: points of every lattice interval, relative to the largest coefficient of each output (a failed check keeps
#: CasADi's call)
SELF_CHECK_TOLERANCE = 1e-12

_MARKER = "railhunt_pp_eval"


def enabled() -> bool:
    """True unless ``RAILHUNT_SPLINE_LOOKUP=casadi`` (raises on any value other than the two modes)."""
    mode = os.environ.get(ENV_SWITCH, "pp").strip().lower() or "pp"
    if mode not in MODES:
        raise ValueError(f"{ENV_SWITCH} must be one of {MODES}, got {mode!r}")
    return mode == "pp"


_SOURCE_DIGEST = hashlib.sha256(Path(__file__).read_bytes()).hexdigest()


def generation_tag() -> str:
    """Text naming how B-spline calls are emitted now: the mode and, for "pp", this module's SHA-256."""
    return f"pp:{_SOURCE_DIGEST}" if enabled() else "casadi"


@dataclass(frozen=True)
class UniformPiecewisePolynomial:
    """A clamped B-spline of one variable as polynomials on a uniform lattice.

    Attributes
    ----------
    lo, hi : float
        First and last knot (the spline's domain, units of x).
    base : float
        Start of the first lattice interval (<= lo, units of x): interval i is [base + i h, base + (i + 1) h].
    h : float
        Lattice step (units of x).
    inv_h : float
        ``1 / h`` as the C code multiplies by it.
    degree : int
    n_outputs : int
    table : ndarray, shape (n_intervals, 1 + (degree + 1) * n_outputs)
        Per lattice interval: its midpoint, then the coefficients of t^degree of every output,
        ..., then those of t^0, t = x - midpoint (units of output / x^power).
    """

    lo: float
    hi: float
    base: float
    h: float
    inv_h: float
    degree: int
    n_outputs: int
    table: np.ndarray

    @property
    def n_intervals(self) -> int:
        return self.table.shape[0]

    def __call__(self, x) -> np.ndarray:
        """The m values at each point of x, computed the way the emitted C computes them (for checks).

        Returns shape (m,) for a scalar x, (len(x), m) for an array.
        """
        xs = np.asarray(x, dtype=float)
        flat = xs.reshape(-1)
        m, d = self.n_outputs, self.degree
        inside = (flat >= self.lo) & (flat <= self.hi)
        with np.errstate(invalid="ignore"):
            i = np.clip(np.where(inside, (flat - self.base) * self.inv_h, 0.0).astype(np.int64), 0, self.n_intervals - 1)
        rows = self.table[i]
        t = (flat - rows[:, 0])[:, None]
        value = rows[:, 1:1 + m].copy()
        for k in range(1, d + 1):
            value = value * t + rows[:, 1 + k * m:1 + (k + 1) * m]
        with np.errstate(invalid="ignore"):
            value = np.where(inside[:, None], value, (flat - flat)[:, None])
        return value[0] if xs.ndim == 0 else value


def uniform_piecewise_polynomial(knots, coefficients, degree: int) -> UniformPiecewisePolynomial | None:
    """The spline ``sum_i coefficients[i] B_{i,degree}(x)`` on a uniform lattice, or None when it has none.

    Parameters
    ----------
    knots : array (n_knots,)
        Non-decreasing, clamped: the first and the last knot repeated ``degree + 1`` times, the
        others distinct.
    coefficients : array (n_knots - degree - 1, m)
        One row per basis function, one column per output.
    degree : int
        0 to 7.

    Returns None (the caller keeps the generic evaluation) when the knots are not clamped, the
    distinct knots are not on a uniform lattice to ``LATTICE_TOLERANCE`` steps, two of them are
    more than ``MAX_STEPS_PER_PIECE`` steps apart, or the result fails its self-check.
    """
    from scipy.interpolate import BSpline

    t = np.asarray(knots, dtype=float)
    c = np.asarray(coefficients, dtype=float)
    d = int(degree)
    if not 0 <= d <= 7 or t.ndim != 1 or c.ndim != 2 or c.shape[0] != t.size - d - 1 or c.shape[0] < 1:
        return None
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(c))):
        return None
    if np.any(t[:d + 1] != t[0]) or np.any(t[t.size - d - 1:] != t[-1]):
        return None
    breaks = t[d:t.size - d]
    gaps = np.diff(breaks)
    if breaks.size < 2 or np.any(gaps <= 0):
        return None
    lo, hi = float(breaks[0]), float(breaks[-1])
    # the lattice: through the interior knots (the end knots may fall inside a lattice interval, as the
    # not-a-knot knots of even degrees do, 1.5 steps from their neighbours)
    inner = breaks[1:-1]
    if inner.size >= 2:
        inner_gaps = np.diff(inner)
        steps = np.rint(inner_gaps / inner_gaps.min())
        if np.any(steps > MAX_STEPS_PER_PIECE) or np.any(np.abs(inner_gaps - steps * inner_gaps.min())
                                                         > 1e-6 * inner_gaps.min()):
            return None
        nodes = np.concatenate([[0], np.cumsum(steps)])
        h = float((inner[-1] - inner[0]) / nodes[-1])
        if np.max(np.abs(inner - (inner[0] + nodes * h))) > LATTICE_TOLERANCE * h:
            return None
        origin = float(inner[0])
    else:  # one or two polynomial pieces
        h = float(gaps.max())
        origin = float(inner[0]) if inner.size else lo
    if max(gaps[0], gaps[-1]) > MAX_STEPS_PER_PIECE * h * (1 + 1e-9):
        return None
    below = np.ceil((origin - lo) / h - 1e-9)  # lattice intervals below the first interior knot
    base = origin - below * h
    n_intervals = int(below + np.ceil((hi - origin) / h - 1e-9))
    mids = base + (np.arange(n_intervals) + 0.5) * h
    spline = BSpline(t, c, d, extrapolate=True)  # a midpoint may lie outside [lo, hi]: the end piece continued
    m = c.shape[1]
    table = np.empty((n_intervals, 1 + (d + 1) * m))
    table[:, 0] = mids
    factorial = 1.0
    for k in range(d + 1):  # Taylor coefficient of t^k is the k-th derivative / k!
        if k:
            factorial *= k
        column = d - k  # the highest power first (Horner)
        table[:, 1 + column * m:1 + (column + 1) * m] = spline(mids, nu=k) / factorial
    pp = UniformPiecewisePolynomial(lo=lo, hi=hi, base=base, h=h, inv_h=1.0 / h, degree=d, n_outputs=m, table=table)
    # self-check against the B-spline itself: the two ends and three points inside every lattice interval
    # (not the interior nodes, where a degree-0 spline jumps)
    fractions = np.array([1e-3, 0.5, 1 - 1e-3])
    points = np.concatenate([[lo, hi], (base + (np.arange(n_intervals)[:, None] + fractions) * h).ravel()])
    points = points[(points >= lo) & (points <= hi)]
    reference = BSpline(t, c, d, extrapolate=True)(points)
    scale = np.maximum(np.max(np.abs(c), axis=0), np.finfo(float).tiny)
    if np.max(np.abs(pp(points) - reference) / scale) > SELF_CHECK_TOLERANCE:
        return None
    return pp


# ---------------------------------------------------------------------------------- C text
_ARRAY = re.compile(r"^static const casadi_(real|int) (casadi_[a-z]+\d+)\[(\d+)\] = \s*\{([^}]*)\};", re.M)
_CALL = re.compile(r"^(?P<indent>[ \t]*)(?:CASADI_PREFIX\(nd_boor_eval\)|casadi_nd_boor_eval)\((?P<args>[^;]*)\);[ \t]*$",
                   re.M)


def parse_static_arrays(source: str) -> dict[str, np.ndarray]:
    """Name -> values of every ``static const casadi_real|casadi_int NAME[N] = {...};`` in CasADi's C.

    An array whose text does not parse as N numbers (e.g. a ``nan`` CasADi printed) is left out.
    """
    arrays = {}
    for kind, name, size, body in _ARRAY.findall(source):
        items = [item.strip() for item in body.split(",") if item.strip()]
        try:
            values = np.array([float(v) for v in items]) if kind == "real" else np.array([int(v) for v in items],
                                                                                         dtype=np.int64)
        except ValueError:
            continue
        if values.size == int(size):
            arrays[name] = values
    return arrays


def _split_arguments(text: str) -> list[str]:
    """Top-level comma-separated arguments of a C call (parentheses nest)."""
    args, depth, start = [], 0, 0
    for i, ch in enumerate(text):
        depth += ch == "("
        depth -= ch == ")"
        if ch == "," and depth == 0:
            args.append(text[start:i].strip())
            start = i + 1
    args.append(text[start:].strip())
    return args


def _c_double(value: float) -> str:
    """A C double literal that parses back to exactly ``value`` (Python's shortest round-trip text)."""
    if not np.isfinite(value):
        raise ValueError(f"no C literal for {value!r}")
    return repr(float(value))


def _evaluator_c(degree: int, m: int) -> str:
    """C text of ``railhunt_pp_eval_d{degree}_m{m}``: one lookup of m outputs of a degree-d table."""
    block = 1 + (degree + 1) * m
    horner = "c[j]"
    for k in range(1, degree + 1):
        horner = f"({horner} * t + c[{k * m} + j])" if k < degree else f"{horner} * t + c[{k * m} + j]"
    return f"""
/* {m} outputs of a degree-{degree} spline on a uniform lattice: ret[j] += p_j(x), 0 outside [lo, hi] (railhunt.model.spline_c) */
static RAILHUNT_PP_NOINLINE void {_MARKER}_d{degree}_m{m}(casadi_real* ret, casadi_real x, const casadi_real* table, casadi_int n_intervals,
    casadi_real lo, casadi_real hi, casadi_real base, casadi_real inv_h) {{
  casadi_int i, j;
  const casadi_real* c;
  casadi_real t;
  if (x >= lo && x <= hi) {{
    i = (casadi_int) ((x - base) * inv_h);
    if (i > n_intervals - 1) i = n_intervals - 1;
    if (i < 0) i = 0;
    c = table + i * {block};
    t = x - c[0];
    c += 1;
    for (j = 0; j < {m}; ++j) ret[j] += {horner};
  }} else {{
    t = x - x; /* 0 for a finite x, NaN for NaN or +-inf (as casadi_nd_boor_eval) */
    for (j = 0; j < {m}; ++j) ret[j] += t;
  }}
}}
"""


#: the evaluators are not inlined (GCC, Clang): profilers see each lookup, and the vehicle's f takes
#: slightly fewer instructions so (callgrind, rigid tables: 10827 Ir per call against 10919 inlined)
_NOINLINE_C = """#ifndef RAILHUNT_PP_NOINLINE
#if defined(__GNUC__) || defined(__clang__)
#define RAILHUNT_PP_NOINLINE __attribute__((noinline))
#else
#define RAILHUNT_PP_NOINLINE
#endif
#endif
"""


def _table_c(name: str, pp: UniformPiecewisePolynomial) -> str:
    """C text of the coefficient array, one lattice interval per line."""
    rows = ",\n  ".join(", ".join(_c_double(v) for v in row) for row in pp.table)
    return (f"/* domain [{_c_double(pp.lo)}, {_c_double(pp.hi)}], lattice from {_c_double(pp.base)}, step "
            f"{_c_double(pp.h)}, {pp.n_intervals} intervals: "
            f"midpoint, then t^{pp.degree} .. t^0 of {pp.n_outputs} outputs */\n"
            f"static const casadi_real {name}[{pp.table.size}] = {{\n  {rows}}};\n")


@dataclass
class SplineRewrite:
    """Result of :func:`specialise_bspline_calls`.

    Attributes
    ----------
    source : str
        The rewritten C (the input itself when nothing was replaced).
    replaced : int
        Calls replaced by piecewise-polynomial lookups.
    kept : list of str
        One line per call left to CasADi's generic routine, saying why.
    tables : dict
        Coefficient array name -> its :class:`UniformPiecewisePolynomial`.
    """

    source: str
    replaced: int = 0
    kept: list[str] = field(default_factory=list)
    tables: dict[str, UniformPiecewisePolynomial] = field(default_factory=dict)


def specialise_bspline_calls(source: str) -> SplineRewrite:
    """Replace every 1-D, uniform-lattice ``nd_boor_eval`` call of CasADi-generated C (see the module doc).

    Idempotent: a source already rewritten (it holds the evaluators) is returned unchanged.
    """
    if _MARKER in source or "nd_boor_eval)(" not in source and "casadi_nd_boor_eval(" not in source:
        return SplineRewrite(source=source)
    arrays = parse_static_arrays(source)
    result = SplineRewrite(source=source)
    by_spline: dict[tuple, str | None] = {}
    evaluators: dict[tuple[int, int], str] = {}
    table_text: list[str] = []
    released: set[str] = set()  # CasADi's arrays a replaced call passed (knots, offsets, degrees, strides, ...)

    def replacement(match: re.Match) -> str:
        args = _split_arguments(match.group("args"))
        call = match.group(0).strip()
        if len(args) != 12:
            result.kept.append(f"{call}: {len(args)} arguments, expected 12")
            return match.group(0)
        ret, n_dims, knots, offsets, degrees, _strides, coefs, m_text, x, _lookup, _iw, _w = args
        if n_dims != "1":
            result.kept.append(f"{call}: {n_dims}-D")
            return match.group(0)
        if not m_text.isdigit() or any(a not in arrays for a in (knots, offsets, degrees, coefs)):
            result.kept.append(f"{call}: outputs or arrays not constant")
            return match.group(0)
        key = (knots, offsets, degrees, coefs, m_text)
        if key not in by_spline:
            m, off, deg = int(m_text), arrays[offsets], arrays[degrees]
            pp = None
            if off.size == 2 and deg.size >= 1 and 0 <= off[0] < off[1] <= arrays[knots].size:
                knot_values, d = arrays[knots][off[0]:off[1]], int(deg[0])
                n_basis = knot_values.size - d - 1
                if n_basis >= 1 and arrays[coefs].size == n_basis * m:
                    pp = uniform_piecewise_polynomial(knot_values, arrays[coefs].reshape(n_basis, m), d)
            if pp is None:
                by_spline[key] = None
            else:
                name = f"{_MARKER}_table{len(result.tables)}"
                result.tables[name] = pp
                evaluators.setdefault((pp.degree, pp.n_outputs), _evaluator_c(pp.degree, pp.n_outputs))
                table_text.append(_table_c(name, pp))
                by_spline[key] = name
        name = by_spline[key]
        if name is None:
            result.kept.append(f"{call}: knots not clamped on a uniform lattice")
            return match.group(0)
        pp = result.tables[name]
        result.replaced += 1
        released.update(a for a in args if a in arrays)
        return (f"{match.group('indent')}{_MARKER}_d{pp.degree}_m{pp.n_outputs}({ret}, ({x})[0], {name}, "
                f"{pp.n_intervals}, {_c_double(pp.lo)}, {_c_double(pp.hi)}, {_c_double(pp.base)}, {_c_double(pp.inv_h)});")

    rewritten = _CALL.sub(replacement, source)
    if not result.replaced:
        return result
    at = _ARRAY.search(rewritten).start()  # before CasADi's constants, after its prelude (a replaced call had arrays)
    block = ("/* Piecewise-polynomial lookups on uniform lattices, in place of casadi_nd_boor_eval "
             "(railhunt.model.spline_c) */\n" + _NOINLINE_C + "".join(evaluators.values()) + "\n"
             + "\n".join(table_text) + "\n")
    rewritten = rewritten[:at] + block + rewritten[at:]
    # CasADi's arrays only the replaced calls used (knots, coefficients, ...) go: less for the compiler to read
    mentions = Counter(re.findall(r"\bcasadi_[a-z]+\d+\b", rewritten))
    defines = Counter(re.findall(r"^#define (casadi_[a-z]+\d+)\b", rewritten, re.M))
    unused = {array for array in released if mentions[array] - defines[array] == 1}  # its definition alone
    rewritten = _ARRAY.sub(lambda a: "" if a.group(2) in unused else a.group(0), rewritten)
    rewritten = re.sub(r"\n(?=\n\n)", "", rewritten)  # the blank lines they leave
    result.source = rewritten
    return result
