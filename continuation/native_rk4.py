"""The RK4 scheme (with its variational equations, or alone) as one C loop over compiled CasADi functions.

:class:`~railhunt.continuation.integrators.CompiledRK4Flow` evaluates the right-hand side
``f`` and its Jacobian ``df/dx`` through compiled C (CasADi's calling convention
``int fn(const double** arg, double** res, long long* iw, double* w, int mem)``) and applies
classical RK4 to the state and the sensitivities ``Phi' = tau (J Phi + [0, f/tau, f_p])``.
In Python each of the ``4 steps`` stages costs two or four ctypes calls, a dense
``n x n`` by ``n x (n+2)`` product and a dozen temporaries; here the whole loop runs in C,
the product over the Jacobian's nonzeros only (the vehicle's 52x52 Jacobian has about 270).
Same scheme, same stage order, same central difference for ``f_p``: the results agree with the
Python loop to round-off (tests/analysis/test_vehicle_continuation.py).  The plain RK4 loop
(:meth:`NativeRK4.samples`) serves :func:`railhunt.continuation.simulate.simulate` given a compiled
right-hand side (``SimulationSettings.compiled_rhs``).

The C source is compiled once per machine with ``cc -O2`` into the directory of the compiled
functions' own library, under a name carrying the hash of the source; :func:`load` returns
None when that is not possible (no compiler, read-only directory), and the flow keeps its
Python loop.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import subprocess
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["NativeRK4", "load", "load_rhs", "C_SOURCE"]

C_SOURCE = r"""
#include <math.h>
#include <stdlib.h>
#include <string.h>

typedef int (*casadi_fn)(const double**, double**, long long*, double*, int);

/* one compiled function: its entry point, argument/result pointer arrays and work vectors, and
   the numpy buffers behind arg[0] (x), arg[1] (p) and res[0] */
typedef struct {
    casadi_fn fn;
    const double** arg;
    double** res;
    long long* iw;
    double* w;
    double* x_in;
    double* p_in;
    double* out;
} railhunt_call;

static int evaluate(railhunt_call* c, const double* x, const double* p, int n, int m) {
    memcpy(c->x_in, x, (size_t)n * sizeof(double));
    memcpy(c->p_in, p, (size_t)m * sizeof(double));
    return c->fn(c->arg, c->res, c->iw, c->w, 0);
}

/* k = tau f(x), K = tau J P + [0, f, tau f_p] for the columns of P (n x ncol, column-major) */
static int stage(railhunt_call* f, railhunt_call* J, int n, int m, int ncol, int par, double tau,
                 const double* x, const double* P, double* pp, double* k, double* K, double* fpm) {
    int i, j, c;
    if (evaluate(f, x, pp, n, m)) return 1;
    for (i = 0; i < n; i++) k[i] = tau * f->out[i];
    if (evaluate(J, x, pp, n, m)) return 2;
    memset(K, 0, (size_t)n * ncol * sizeof(double));
    for (j = 0; j < n; j++) {
        for (i = 0; i < n; i++) {
            double a = J->out[i + (size_t)n * j];
            if (a == 0.0) continue;
            a *= tau;
            for (c = 0; c < ncol; c++) K[i + (size_t)n * c] += a * P[j + (size_t)n * c];
        }
    }
    for (i = 0; i < n; i++) K[i + (size_t)n * n] += f->out[i];  /* f(x) still: J has its own buffers */
    if (par >= 0) {
        double p0 = pp[par];
        double h = 1e-6 * (fabs(p0) > 1.0 ? fabs(p0) : 1.0);
        pp[par] = p0 + h;
        if (evaluate(f, x, pp, n, m)) { pp[par] = p0; return 1; }
        memcpy(fpm, f->out, (size_t)n * sizeof(double));
        pp[par] = p0 - h;
        if (evaluate(f, x, pp, n, m)) { pp[par] = p0; return 1; }
        pp[par] = p0;
        for (i = 0; i < n; i++) K[i + (size_t)n * (n + 1)] += tau * (fpm[i] - f->out[i]) / (2.0 * h);
    }
    return 0;
}

/* steps RK4 steps of s in [0, 1] for z' = tau f(z, p) and its sensitivities; x (n) and Phi
   (n x ncol, column-major, ncol = n + 1 (+1 with par >= 0)) hold the start and get the end */
int railhunt_rk4_variational(railhunt_call* f, railhunt_call* J, int n, int m, int steps, double tau,
                             const double* p, int par, double* x, double* Phi) {
    int ncol = n + 1 + (par >= 0), s, q, i;
    size_t nP = (size_t)n * ncol;
    double hs = 1.0 / steps;
    static const double a[4] = {0.0, 0.5, 0.5, 1.0}, b[4] = {1.0, 2.0, 2.0, 1.0};
    double* mem = (double*)malloc(sizeof(double) * (4 * (size_t)n + 3 * nP + (size_t)m));
    if (!mem) return 3;
    double *xs = mem, *k = xs + n, *accx = k + n, *fpm = accx + n;
    double *Ps = fpm + n, *K = Ps + nP, *accP = K + nP, *pp = accP + nP;
    int err = 0;
    memcpy(pp, p, (size_t)m * sizeof(double));
    for (s = 0; s < steps && !err; s++) {
        memset(accx, 0, (size_t)n * sizeof(double));
        memset(accP, 0, nP * sizeof(double));
        for (q = 0; q < 4; q++) {
            if (q == 0) {
                memcpy(xs, x, (size_t)n * sizeof(double));
                memcpy(Ps, Phi, nP * sizeof(double));
            } else {
                double c = a[q] * hs;
                for (i = 0; i < n; i++) xs[i] = x[i] + c * k[i];
                for (i = 0; i < (int)nP; i++) Ps[i] = Phi[i] + c * K[i];
            }
            if ((err = stage(f, J, n, m, ncol, par, tau, xs, Ps, pp, k, K, fpm))) break;
            for (i = 0; i < n; i++) accx[i] += b[q] * k[i];
            for (i = 0; i < (int)nP; i++) accP[i] += b[q] * K[i];
        }
        if (err) break;
        for (i = 0; i < n; i++) x[i] += hs / 6.0 * accx[i];
        for (i = 0; i < (int)nP; i++) Phi[i] += hs / 6.0 * accP[i];
    }
    free(mem);
    return err;
}

/* k output samples of plain RK4 (sub steps of h each) from x: out (k x n, sample by sample) gets
   them and x the last; returns the samples done (k, or fewer when a state became non-finite, which
   is not written), or -1 when f failed, -3 without memory */
int railhunt_rk4_samples(railhunt_call* f, int n, int m, const double* p, double h, int sub, int k,
                         double* x, double* out) {
    int i, s, q, j, done = 0;
    static const double a[4] = {0.0, 0.5, 0.5, 1.0}, b[4] = {1.0, 2.0, 2.0, 1.0};
    double* mem = (double*)malloc(sizeof(double) * 3 * (size_t)n);
    if (!mem) return -3;
    double *xs = mem, *acc = xs + n, *k_ = acc + n;
    for (i = 0; i < k; i++) {
        for (s = 0; s < sub; s++) {
            memset(acc, 0, (size_t)n * sizeof(double));
            for (q = 0; q < 4; q++) {
                if (q == 0) memcpy(xs, x, (size_t)n * sizeof(double));
                else for (j = 0; j < n; j++) xs[j] = x[j] + (a[q] * h) * k_[j];
                if (evaluate(f, xs, p, n, m)) { free(mem); return -1; }
                memcpy(k_, f->out, (size_t)n * sizeof(double));
                for (j = 0; j < n; j++) acc[j] += b[q] * k_[j];
            }
            for (j = 0; j < n; j++) x[j] += h / 6.0 * acc[j];
        }
        for (j = 0; j < n; j++) if (!isfinite(x[j])) { free(mem); return done; }
        memcpy(out + (size_t)i * n, x, (size_t)n * sizeof(double));
        done++;
    }
    free(mem);
    return done;
}
"""

_REAL_P = ctypes.POINTER(ctypes.c_double)


class _Call(ctypes.Structure):
    _fields_ = [("fn", ctypes.c_void_p), ("arg", ctypes.c_void_p), ("res", ctypes.c_void_p),
                ("iw", ctypes.c_void_p), ("w", ctypes.c_void_p), ("x_in", _REAL_P), ("p_in", _REAL_P),
                ("out", _REAL_P)]


class NativeRK4:
    """The C loops bound to compiled functions: ``f`` and, for :meth:`run`, ``df/dx`` (see :func:`load`)."""

    def __init__(self, lib: ctypes.CDLL, f_c: Any, J_c: Any, n: int, m: int) -> None:
        self._fn = lib.railhunt_rk4_variational
        self._fn.restype = ctypes.c_int
        self._fn.argtypes = [ctypes.POINTER(_Call), ctypes.POINTER(_Call), ctypes.c_int, ctypes.c_int, ctypes.c_int,
                             ctypes.c_double, _REAL_P, ctypes.c_int, _REAL_P, _REAL_P]
        self._samples = lib.railhunt_rk4_samples
        self._samples.restype = ctypes.c_int
        self._samples.argtypes = [ctypes.POINTER(_Call), ctypes.c_int, ctypes.c_int, _REAL_P, ctypes.c_double,
                                  ctypes.c_int, ctypes.c_int, _REAL_P, _REAL_P]
        self._keep = (f_c, J_c)  # the buffers the structures point into
        self._f = _call(f_c)
        self._J = None if J_c is None else _call(J_c)
        self.n, self.m = n, m

    def run(self, x: np.ndarray, Phi: np.ndarray, tau: float, p: np.ndarray, par: int | None, steps: int) -> int:
        """Integrate ``x`` (n,) and ``Phi`` (n, ncol, Fortran order) in place; the C error code (0 = ok)."""
        if self._J is None:
            raise ValueError("this NativeRK4 has no Jacobian (load_rhs); use load")
        p = np.ascontiguousarray(p, dtype=float)
        return int(self._fn(ctypes.byref(self._f), ctypes.byref(self._J), self.n, self.m, int(steps), float(tau),
                            p.ctypes.data_as(_REAL_P), -1 if par is None else int(par),
                            x.ctypes.data_as(_REAL_P), Phi.ctypes.data_as(_REAL_P)))

    def samples(self, x0: np.ndarray, p: np.ndarray, h: float, sub: int, k: int) -> tuple[np.ndarray, bool]:
        """``k`` samples of plain RK4, ``sub`` steps of ``h`` (s) apart: ``(X (done, n), finished)``.

        ``finished`` is False when a state became non-finite (X holds the samples before it).
        Raises RuntimeError when the compiled f failed.
        """
        x = np.array(x0, dtype=float).reshape(-1)
        p = np.ascontiguousarray(p, dtype=float)
        out = np.empty((int(k), self.n))
        done = int(self._samples(ctypes.byref(self._f), self.n, self.m, p.ctypes.data_as(_REAL_P), float(h), int(sub),
                                 int(k), x.ctypes.data_as(_REAL_P), out.ctypes.data_as(_REAL_P)))
        if done < 0:
            raise RuntimeError(f"the compiled right-hand side failed in the RK4 loop (code {done})")
        return out[:done], done == k


def _call(fc: Any) -> _Call:
    return _Call(ctypes.cast(fc._f, ctypes.c_void_p), ctypes.cast(fc._arg, ctypes.c_void_p),
                 ctypes.cast(fc._res, ctypes.c_void_p), ctypes.cast(fc._iw_p, ctypes.c_void_p),
                 ctypes.cast(fc._w_p, ctypes.c_void_p), fc.inputs[0].ctypes.data_as(_REAL_P),
                 fc.inputs[1].ctypes.data_as(_REAL_P), fc.outputs[0].ctypes.data_as(_REAL_P))


_LIBS: dict[str, ctypes.CDLL] = {}


def _library(directory: Path) -> ctypes.CDLL | None:
    digest = hashlib.sha256(C_SOURCE.encode()).hexdigest()[:16]
    so = directory / f"railhunt_rk4_variational_{digest}.so"
    if str(so) in _LIBS:
        return _LIBS[str(so)]
    if not so.exists():
        try:
            with tempfile.TemporaryDirectory(dir=directory) as tmp:
                c_file = Path(tmp) / "rk4_variational.c"
                c_file.write_text(C_SOURCE)
                out = Path(tmp) / so.name
                proc = subprocess.run([os.environ.get("CC", "cc"), "-O2", "-shared", "-fPIC", str(c_file), "-o",
                                       str(out), "-lm"], capture_output=True, text=True, timeout=120)
                if proc.returncode != 0:
                    return None
                os.replace(out, so)  # atomic: a concurrent process sees the whole library or none
        except (OSError, subprocess.SubprocessError):
            return None
    try:
        lib = ctypes.CDLL(str(so))
    except OSError:
        return None
    _LIBS[str(so)] = lib
    return lib


def load_rhs(f_c: Any, n: int, m: int) -> NativeRK4 | None:
    """The plain RK4 loop (:meth:`NativeRK4.samples`) for a compiled ``f_c`` (x, p -> xdot), or None (as :func:`load`)."""
    if not _compatible(f_c) or f_c.outputs[0].size != n or len(f_c.inputs) != 2:
        return None
    lib = _library(Path(f_c.lib._name).resolve().parent)
    return None if lib is None else NativeRK4(lib, f_c, None, n, m)


def _compatible(fc: Any) -> bool:
    return all(hasattr(fc, a) for a in ("_f", "_arg", "_res", "_iw_p", "_w_p", "inputs", "outputs", "lib"))


def load(f_c: Any, J_c: Any, n: int, m: int) -> NativeRK4 | None:
    """The C loop for compiled ``f_c`` (x, p -> xdot) and ``J_c`` (x, p -> dense df/dx, column-major), or None.

    Both must be compiled CasADi functions as :class:`railhunt.model.codegen.CFunction` wraps them
    (entry point ``_f``, ``_arg``, ``_res``, ``_iw_p``, ``_w_p``, numpy ``inputs``/``outputs``, a
    ``lib`` whose file names the directory to compile into); anything else gives None.
    """
    if not (_compatible(f_c) and _compatible(J_c)):
        return None
    if J_c.outputs[0].size != n * n or f_c.outputs[0].size != n or len(f_c.inputs) != 2 or len(J_c.inputs) != 2:
        return None
    lib = _library(Path(f_c.lib._name).resolve().parent)
    return None if lib is None else NativeRK4(lib, f_c, J_c, n, m)
