"""Cost of the linear stability study, cold and warm, and of its parts before and after issue 14.

    python3 benchmarks/bench_linear.py [--repeat R] [--skip-table]

Prints (one run, wall-clock seconds; the machine may be shared, so compare the ratios):

* the vehicle built in a new process (subprocess) with an empty disk cache (contact tables,
  equations: the "before") and again with the cache this made (the Functions deserialised);
* cold ``railhunt linear --json`` (subprocess) with that empty cache and with the warm one;
* warm, in-process: nominal critical speed (scan + Brent) + exact Hopf (Newton) + l1, with
  the vehicle already built (median and min of R);
* its parts, old and new way alternating in this process (best of R): the scan of
  ``max Re lambda`` one Jacobian and one eigenvalue call per speed vs chunked (mapped
  Jacobians at the substituted reference state with common subexpressions eliminated, into
  numpy buffers; one eigenvalue call per speed up to the crossing); l1 at the three states
  of the study (the two one-sided nudges and the exact equilibrium) with its multilinear forms
  one call per real evaluation (16 of B and 8 of C per state) vs ``first_lyapunov_at`` (the
  symmetric forms from two Functions, each one mapped call for all three states); the Hopf
  system's Jacobian as
  CasADi's Jacobian of the whole system vs assembled from its blocks (build and one evaluation);
* the paper's Table 2 (11 values of k_px x 2 gyro cases = 22 critical speeds with l1,
  including the two builds of the vehicle with symbolic k_px), unless ``--skip-table``.

The subprocesses use a private cache folder (``RAILHUNT_CACHE`` in a temporary directory), so
the shared default cache is neither read nor changed.  The last line gives the ratios.
"""
from __future__ import annotations

import argparse
import itertools
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
import warnings

import numpy as np

_BUILD = ("import time; t0 = time.perf_counter(); "
          "from railhunt.analysis.vehicle_problem import vehicle_problem; vehicle_problem(None, 'both'); "
          "print(time.perf_counter() - t0)")


def _subprocess_s(args: list[str], cache: str) -> tuple[float, str]:
    """Wall time (s) and stdout of ``python3 args`` with ``RAILHUNT_CACHE=cache``."""
    env = {**os.environ, "RAILHUNT_CACHE": cache, "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS", "1")}
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, *args], capture_output=True, text=True, check=True, env=env)
    return time.perf_counter() - t0, proc.stdout


def _best(fn, repeat: int) -> float:
    """Best wall time (s) of ``fn()`` over ``repeat`` calls."""
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _scan_one_by_one(setup, p, v_ms) -> list[float]:
    """The scan before issue 14: one Jacobian and one eigenvalue call per speed, to the crossing."""
    pr, mr = setup.problem, []
    for v in v_ms:
        pv = p.copy()
        pv[0] = v
        mr.append(float(np.max(np.linalg.eigvals(pr.jac_x(pr.x0, pv)).real)))
        if len(mr) > 1 and mr[-2] < 0 <= mr[-1]:
            break
    return mr


def _complex_form_one_by_one(fun, x, p, *args) -> np.ndarray:
    """l1's multilinear forms before issue 14: one CasADi call per real evaluation."""
    out = np.zeros(x.size, dtype=complex)
    for parts in itertools.product((0, 1), repeat=len(args)):
        real_args = [a.imag if k else a.real for a, k in zip(args, parts)]
        out += (1j ** sum(parts)) * np.asarray(fun(x, p, *real_args), dtype=float).reshape(-1)
    return out


def _first_lyapunov_one_by_one(problem, hp, x) -> float:
    """l1 at state ``x`` before issue 14: five complex forms, one CasADi call per real evaluation (16 of B, 8 of C)."""
    from railhunt.continuation.hopf import _multilinear_functions

    b_fun, c_fun = _multilinear_functions(problem)
    p, om, q, pa = hp.p, hp.omega, hp.q, hp.p_adjoint
    a = problem.jac_x(x, p)
    qb = q.conj()
    h11 = np.linalg.solve(a, _complex_form_one_by_one(b_fun, x, p, q, qb).real)
    h20 = np.linalg.solve(2j * om * np.eye(problem.n) - a, _complex_form_one_by_one(b_fun, x, p, q, q))
    total = (np.vdot(pa, _complex_form_one_by_one(c_fun, x, p, q, q, qb))
             - 2.0 * np.vdot(pa, _complex_form_one_by_one(b_fun, x, p, q, h11.astype(complex)))
             + np.vdot(pa, _complex_form_one_by_one(b_fun, x, p, qb, h20)))
    return float(total.real / (2.0 * om))


def _full_hopf_jacobian(problem):
    """The Hopf system's Jacobian before issue 14: CasADi's Jacobian of the whole 3n+2 system."""
    import casadi as ca

    from railhunt.continuation.hopf import _augmented_functions

    g = _augmented_functions(problem, 0)[0]
    n = problem.n
    z, p, w = ca.SX.sym("z", 3 * n + 2), ca.SX.sym("p", problem.m), ca.SX.sym("w", 2 * n)
    return ca.Function("hopf_dG", [z, p, w], [ca.jacobian(g(z, p, w), z)])


def parts(repeat: int) -> dict[str, tuple[float, float]]:
    """(old, new) best seconds of the scan, the three l1 evaluations and the Hopf Jacobian; checks equality."""
    from railhunt.analysis.studies import linear
    from railhunt.analysis.vehicle_problem import vehicle_problem
    from railhunt.continuation import hopf
    from railhunt.model.units import kmh_to_ms

    setup = vehicle_problem(None, "both")
    pr = setup.problem
    v_ms = kmh_to_ms(linear._speed_grid(20.0, 1200.0, step_kmh=5.0))
    p = pr.p0.copy()
    mr_new, _ = linear._scan_to_crossing(setup, p, v_ms)
    assert np.array_equal(mr_new, _scan_one_by_one(setup, p, v_ms)), "the chunked scan must give the same values"
    out = {"scan": (_best(lambda: _scan_one_by_one(setup, p, v_ms), repeat),
                    _best(lambda: linear._scan_to_crossing(setup, p, v_ms), repeat))}

    hp = linear._critical_on(setup, p, linear._speed_grid(20.0, 1200.0, step_kmh=5.0))["_hopf"]
    b_fun, _ = hopf._multilinear_functions(pr)
    q = hp.q
    args = (hp.x, hp.p, q, q.conj())
    assert np.array_equal(hopf._complex_form(b_fun, *args), _complex_form_one_by_one(b_fun, *args))
    states = [hp.x + linear._L1_NUDGE, hp.x - linear._L1_NUDGE, hp.x]   # l1_robust's two sides and the exact one
    old_l1 = [_first_lyapunov_one_by_one(pr, hp, x) for x in states]
    assert np.allclose(hopf.first_lyapunov_at(pr, hp, states), old_l1, rtol=1e-10, atol=0), "l1 must not move"
    out["l1 (3 evaluations)"] = (_best(lambda: [_first_lyapunov_one_by_one(pr, hp, x) for x in states], repeat),
                                 _best(lambda: hopf.first_lyapunov_at(pr, hp, states), repeat))

    t0 = time.perf_counter()
    full = _full_hopf_jacobian(pr)
    t_full = time.perf_counter() - t0
    hopf._FUNCTIONS.clear()
    t0 = time.perf_counter()
    _, j_a, h = hopf._augmented_functions(pr, 0)
    t_blocks = time.perf_counter() - t0
    z = np.concatenate([hp.x, [hp.value, hp.omega], hp.q.real, hp.q.imag])
    w = np.concatenate([hp.q.real, hp.q.imag])
    want = full(z, hp.p, w).full()
    got = hopf._augmented_jacobian(j_a, h, z, hp.p, w)
    assert np.allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max()), "blocks must equal the full Jacobian"
    out["Hopf Jacobian: build"] = (t_full, t_blocks)
    out["Hopf Jacobian: one evaluation"] = (_best(lambda: full(z, hp.p, w).full(), repeat),
                                            _best(lambda: hopf._augmented_jacobian(j_a, h, z, hp.p, w), repeat))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--skip-table", action="store_true", help="skip the paper's Table 2 (22 cases)")
    args = ap.parse_args()
    warnings.simplefilter("ignore", FutureWarning)
    with tempfile.TemporaryDirectory(prefix="railhunt-bench-linear-") as cache:
        os.environ["RAILHUNT_CACHE"] = cache   # this process too: the shared cache stays untouched
        run(args, cache)


def run(args, cache: str) -> None:
    """Every measurement, with the private cache folder ``cache``."""
    t_build_cold, _ = _subprocess_s(["-c", _BUILD], cache)
    t_build_warm, _ = _subprocess_s(["-c", _BUILD], cache)
    print(f"vehicle build in a new process: empty disk cache {t_build_cold:.2f} s, warm {t_build_warm:.2f} s "
          f"(incl. imports)")
    linear_cmd = ["-m", "railhunt.analysis.cli", "linear", "--json"]
    fresh_cache = os.path.join(cache, "fresh")
    t_cold_empty, _ = _subprocess_s(linear_cmd, fresh_cache)
    t_cold, stdout = _subprocess_s(linear_cmd, fresh_cache)
    res = json.loads(stdout.strip().splitlines()[-1])
    print(f"cold `railhunt linear --json` (subprocess): empty disk cache {t_cold_empty:.2f} s, warm {t_cold:.2f} s "
          f"-> {res['linear_critical_speed_kmh']:.3f} km/h, mode {res['mode']!r}")

    from railhunt.analysis.studies.linear import critical_speed
    from railhunt.analysis.vehicle_problem import vehicle_problem

    t0 = time.perf_counter()
    vehicle_problem(None, "both")
    t_build = time.perf_counter() - t0
    critical_speed(None, "both")  # builds the Hopf system's functions once
    times = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        r = critical_speed(None, "both")
        times.append(time.perf_counter() - t0)
    print(f"vehicle build in this process (warm disk cache): {t_build:.2f} s")
    print(f"warm critical speed + exact Hopf + l1 (median of {args.repeat}): {statistics.median(times):.3f} s "
          f"(min {min(times):.3f}) -> {r['hopf_speed_kmh']:.4f} km/h, {r['frequency_hz']:.3f} Hz, "
          f"l1 {r['first_lyapunov']:.3f}, {r['newton_iterations']} Newton steps")

    print(f"\nparts, old / new way in this process (best of {args.repeat}; equal results checked):")
    ratios = {}
    for label, (old, new) in parts(args.repeat).items():
        ratios[label] = old / new
        print(f"  {label:32s} {old * 1e3:9.2f} ms  {new * 1e3:9.2f} ms  {old / new:6.2f}x")

    if not args.skip_table:
        from railhunt.analysis.paper.tables import tables_2_3

        t0 = time.perf_counter()
        tabs = tables_2_3(which=("k_px",))
        t_tab = time.perf_counter() - t0
        n = sum(1 for row in tabs["table2"]["rows"] for g in ("none", "both") if f"linear_{g}_kmh" in row)
        print(f"Table 2 ({n} cases, incl. 2 symbolic builds): {t_tab:.2f} s ({t_tab / n:.2f} s per case)")
    print(f"ratios: vehicle build empty / warm disk cache {t_build_cold / t_build_warm:.1f}x; cold linear empty / warm "
          f"cache {t_cold_empty / t_cold:.1f}x; scan old / new {ratios['scan']:.2f}x, l1 {ratios['l1 (3 evaluations)']:.2f}x; "
          f"to the goals: cold linear {t_cold / 1.5:.2f} (goal 1.5 s with a warm disk cache), "
          f"warm linear {min(times) / 0.05:.2f} (goal 0.05 s)")


if __name__ == "__main__":
    main()
