"""Time per call of f and df/dx: CasADi's SX virtual machine vs the compiled C.

    python benchmarks/bench_codegen.py [--n-calls N] [--synthetic] [--cache-dir DIR] [--cold-compile]

Function: the vehicle rhs when ``railhunt.model.vehicle.build_vehicle`` is importable and
builds, else (or with ``--synthetic``) a 50-state synthetic nonlinear chain with a bspline
table (``railhunt.model.codegen.synthetic_rhs``).  Rows, all measured in this one run:

  (a) SX VM from Python      ``F(x, v)`` with numpy inputs (CasADi Function call overhead)
  (b) C via casadi.external  the same call on the compiled library
  (c) C via ctypes           direct call of the generated C with preallocated buffers (raw)
  (d) SX VM inside CasADi    ``F.map(100)`` over 100 states (outputs summed), time / 100
  (e) C inside CasADi        the same map of the ``casadi.external`` Function

and the floor of (e) for f: a compiled function of f's shape that does one multiplication per output, in
the same map (CasADi's own cost per mapped call of a compiled function), which bounds the ratio (d)/(e).

Absolute times depend on the machine; the ratios are the point.  Each timing is the best
of ``--repeat`` runs of N calls.

``--cold-compile`` first compiles the function from scratch three ways, in this one run, into
temporary folders: one source with every function and one compiler (before issue 14), one
source per function compiled in parallel (:func:`railhunt.model.codegen.compiled`), and the
same without the separate Jacobian (what the ``"c"`` backend asks for).
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

from railhunt.model.codegen import CFunction, compile_shared, compiled, export_c, synthetic_rhs


def _load_function(synthetic: bool) -> tuple[ca.Function, tuple[str, ...] | None, str, str]:
    """(rhs, state names, description, cache key); the vehicle when available."""
    if not synthetic:
        try:
            from railhunt.model.vehicle import build_vehicle

            t0 = time.perf_counter()
            veh = build_vehicle()
            dt = time.perf_counter() - t0
            return veh.rhs, tuple(veh.state_names), f"vehicle rhs, gyro=both (built in {dt:.1f} s)", "bench:vehicle:nominal:both"
        except Exception as err:  # noqa: BLE001 - any failure falls back to the synthetic system
            print(f"(vehicle not available: {type(err).__name__}: {str(err).splitlines()[0][:120]}; using synthetic)")
    return synthetic_rhs(50), None, "synthetic 50-state chain with a bspline table", "bench:synthetic:50"


def _best(fn, n: int, repeat: int) -> float:
    """Best time per call (s) of ``fn()`` run ``n`` times, over ``repeat`` runs."""
    fn()
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n-calls", type=int, default=2000, help="calls per timing (default 2000)")
    ap.add_argument("--repeat", type=int, default=5, help="timings per row, best kept (default 5)")
    ap.add_argument("--synthetic", action="store_true", help="use the synthetic system even if the vehicle exists")
    ap.add_argument("--cache-dir", help="compiled-library cache (default: railhunt's cache folder)")
    ap.add_argument("--cold-compile", action="store_true",
                    help="also time compiling from scratch: one source and one compiler vs one source per function "
                         "in parallel (and without the separate Jacobian)")
    args = ap.parse_args(argv)
    n, rep = args.n_calls, args.repeat

    F, _, what, key = _load_function(args.synthetic)
    nx = F.size1_in(0)
    x_sym, v_sym = ca.SX.sym("x", nx), ca.SX.sym("v")
    f_sym = F(x_sym, v_sym)
    J = ca.Function("J", [x_sym, v_sym], [ca.densify(ca.jacobian(f_sym, x_sym))])
    F = ca.Function("F", [x_sym, v_sym], [f_sym])
    print(f"function : {what}; {nx} states; {F.n_instructions()} SX instructions (f), {J.n_instructions()} (df/dx)")

    compile_ratio = cold_compile(F, key) if args.cold_compile else None

    t0 = time.perf_counter()
    lib = compiled(F, key, cache_dir=args.cache_dir)
    t_build = time.perf_counter() - t0
    print(f"compiled : {lib.so_path} ({'built' if lib.built else 'reused from cache'} in {t_build:.1f} s)")
    Fe, Je = lib["rhs"], lib["jacobian"]
    fc, jc = CFunction(lib.so_path, Fe.name()), CFunction(lib.so_path, Je.name())

    rng = np.random.default_rng(0)
    speed = 80.0  # m/s
    x = rng.uniform(-1e-3, 1e-3, nx)  # small states: inside any contact table
    fc.inputs[0][:], fc.inputs[1][:] = x, speed
    jc.inputs[0][:], jc.inputs[1][:] = x, speed
    fc.call()
    jc.call()
    f_ref, J_ref = np.asarray(F(x, speed)).ravel(), np.asarray(J(x, speed))
    err_f = np.max(np.abs(fc.outputs[0] - f_ref)) / max(np.max(np.abs(f_ref)), 1e-300)
    err_J = np.max(np.abs(jc.outputs[0].reshape(nx, nx, order="F") - J_ref)) / max(np.max(np.abs(J_ref)), 1e-300)
    print(f"check    : max rel. difference C vs SX: f {err_f:.1e}, df/dx {err_J:.1e}")

    # maps over batches of <= 100 states: larger batches time cache misses on the
    # (nx, batch) inputs rather than the evaluation
    batch = min(n, 100)
    X = x[:, None] + rng.uniform(-1e-4, 1e-4, (nx, batch))
    V = np.full((1, batch), speed)
    n_batches = max(1, n // batch)
    rows = {}
    for label, fun, cfun, ext, sx in (("f", F, fc, Fe, F), ("df/dx", J, jc, Je, J)):
        # reduce_out sums the n outputs inside the map: no (nx, nx*n) result to allocate,
        # which for df/dx would time memory traffic instead of evaluation
        fmap = sx.map("sx_map", "serial", batch, [], [0])
        emap = ext.map("c_map", "serial", batch, [], [0])
        rows[label] = {
            "a": _best(lambda: fun(x, speed), n, rep),
            "b": _best(lambda: ext(x, speed), n, rep),
            "c": _best(cfun.call, n, rep),
            "d": _best(lambda: fmap(X, V), n_batches, rep) / batch,
            "e": _best(lambda: emap(X, V), n_batches, rep) / batch,
        }

    names = {"a": "(a) SX VM from Python", "b": "(b) C via casadi.external", "c": "(c) C via ctypes (raw)",
             "d": "(d) SX VM inside CasADi (map)", "e": "(e) C inside CasADi (map)"}
    print(f"\ntime per call, best of {rep} x {n} calls (microseconds)")
    print(f"{'':32s}{'f':>12s}{'df/dx':>12s}")
    for k, label in names.items():
        print(f"{label:32s}{rows['f'][k] * 1e6:12.2f}{rows['df/dx'][k] * 1e6:12.2f}")
    print("\nratios")
    for num, den, meaning in (("a", "c", "SX VM from Python / raw C"), ("b", "c", "external from Python / raw C"),
                              ("a", "b", "SX VM from Python / external from Python"),
                              ("d", "c", "SX VM (no Python) / raw C"), ("d", "e", "SX VM (map) / C (map)"),
                              ("b", "e", "Python call overhead: external / external map")):
        print(f"{meaning:45s}{rows['f'][num] / rows['f'][den]:10.1f}{rows['df/dx'][num] / rows['df/dx'][den]:10.1f}")
    # what a map costs per call whatever the function does: a compiled function of the same shape that does
    # (almost) nothing, x * speed, in the same map; no compiled f can be faster than that in (e)
    floor = _map_floor(nx, batch, n_batches, rep, args.cache_dir)
    print(f"\nfloor of (e) for f: a compiled x -> x * speed ({nx} inputs and outputs, as f) in the same map "
          f"{floor * 1e6:.2f} us per call, so SX VM (map) / C (map) <= {rows['f']['d'] / floor:.1f}x for f however "
          f"fast the compiled f")
    tail = f"; cold compile one source / split parallel {compile_ratio:.2f}x" if compile_ratio else ""
    print(f"ratio SX VM / compiled C inside CasADi (map): f {rows['f']['d'] / rows['f']['e']:.1f}x, "
          f"df/dx {rows['df/dx']['d'] / rows['df/dx']['e']:.1f}x (goal >= 10x){tail}")
    return 0


def _map_floor(nx: int, batch: int, n_batches: int, rep: int, cache_dir) -> float:
    """Seconds per call of a compiled ``x -> x * speed`` (nx states) in the serial map of ``batch`` that
    (e) uses: CasADi's own cost of a map call of a compiled function with these inputs and outputs."""
    x, v = ca.SX.sym("x", nx), ca.SX.sym("speed")
    trivial = ca.Function("map_floor", [x, v], [x * v])
    ext = compiled(trivial, f"bench:map_floor:{nx}", cache_dir=cache_dir, jacobian=False)["rhs"]
    emap = ext.map("floor_map", "serial", batch, [], [0])
    X, V = np.zeros((nx, batch)), np.full((1, batch), 80.0)
    return _best(lambda: emap(X, V), n_batches, rep) / batch


def _children_cpu_s() -> float:
    """CPU seconds (user + system) of every finished child process so far (the compilers)."""
    import resource

    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def cold_compile(F: ca.Function, key: str) -> float:
    """Wall (and compiler CPU) seconds to build the library from scratch three ways; returns one source / split.

    On a shared machine the parallel build gains only the cores that are free: the compilers'
    CPU seconds show that splitting adds no work, the wall times what it gained in this run.
    """
    import os

    def timed(build) -> tuple[float, float, object]:
        t0, c0 = time.perf_counter(), _children_cpu_s()
        out = build()
        return time.perf_counter() - t0, _children_cpu_s() - c0, out

    with tempfile.TemporaryDirectory(prefix="railhunt-bench-compile-") as tmp:
        def single():
            exp = export_c(F, Path(tmp, "single"), basename="railhunt_rhs", input_names=None, derivatives="first")
            return compile_shared(exp.c_file, exp.c_file.with_suffix(".so"))

        t_single, c_single, _ = timed(single)
        t_split, c_split, split = timed(lambda: compiled(F, key, cache_dir=Path(tmp, "split")))
        t_rhs, c_rhs, _ = timed(lambda: compiled(F, key, cache_dir=Path(tmp, "rhs_only"), jacobian=False))
    print(f"cold compile (rhs, jac_, fwd1_, adj1_ and the Jacobian; -O2; load average {os.getloadavg()[0]:.1f} on "
          f"{os.cpu_count()} CPUs), wall / compiler CPU: one source, one compiler {t_single:.1f} / {c_single:.1f} s; "
          f"{len(split.c_files)} sources in parallel {t_split:.1f} / {c_split:.1f} s; without the separate Jacobian "
          f"(backend 'c') {t_rhs:.1f} / {c_rhs:.1f} s")
    return t_single / t_split


if __name__ == "__main__":
    sys.exit(main())
