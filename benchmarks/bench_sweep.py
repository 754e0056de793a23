"""Sweep throughput on 1 and 2 local dask workers: points per minute of the ``linear`` analysis.

Runs the same grid (``--points`` values of k_px, gyro "none") on a LocalCluster of 1 and then
2 worker processes (one thread each) and prints, per cluster size, the points per minute

* ``warm``: the sweep alone, after each worker has built the vehicle once (imports, contact
  tables in its per-process cache) -- the steady-state rate of a long sweep;
* ``cold``: cluster start + the same sweep on fresh workers -- what a short sweep costs;

the mean seconds per point, the workers' CPU share (CPU seconds / (workers x wall); below 1
when other jobs use the cores), and the scaling ratio 2 workers / 1 worker measured in this
run, also divided by the CPU-share ratio (the scaling the sweep machinery itself allows).  Absolute rates depend on
the machine; the ratio shows how well points spread over cores (ideal: 2.0 on >= 2 cores).

Before the table, what could keep two workers from scaling: the workers' thread and cache
settings (BLAS threads, malloc trim threshold, the contact-table disk cache), the pickled
size and time of one task and of one result (what the scheduler ships), and the share of a
warm point spent building its vehicle (a new k_px is a new vehicle: per point, per worker);
after it, the workers' CPU seconds per point with 2 workers over 1 (above 1: contention
between the workers; about 1 with a CPU share below 1: other jobs on the cores).

The grid has 24 points by default (before: 8): with n points on 2 workers the last round leaves one worker
idle for up to one point, about 1/n of the run (12 % at 8 points, 4 % at 24), which is the sweep's length,
not its scaling; 24 points (about 8 s per warm run on 1 worker) is still a short sweep.  The parent's CPU
seconds per point (client, scheduler and nannies, which share the two cores with the workers) are printed too.

    python benchmarks/bench_sweep.py [--points 24] [--repeat 2]
"""
from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path


def _warm_worker() -> float:
    """One linear point on this worker at the nominal k_px (not on the grid): imports, contact
    tables and CasADi set-up land in the worker's per-process caches; seconds."""
    t0 = time.perf_counter()
    from railhunt.analysis.sweep import ANALYSES
    from railhunt.model.params import load_params

    ANALYSES["linear"].fn(load_params(), "none")
    return time.perf_counter() - t0


def _worker_facts() -> dict[str, str]:
    """This worker's thread and cache settings (environment variables that dask or railhunt set)."""
    return {k: os.environ.get(k, "-") for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MALLOC_TRIM_THRESHOLD_",
                                                "RAILHUNT_CACHE")}


def _point_split(k_px: float) -> tuple[float, float]:
    """(s building the vehicle, s of the whole linear point) at a k_px this worker has not built yet."""
    from railhunt.analysis.sweep import ANALYSES
    from railhunt.analysis.vehicle_problem import vehicle_problem
    from railhunt.model.params import load_params, with_param

    params = with_param(load_params(), "k_px", k_px)
    t0 = time.perf_counter()
    vehicle_problem(params, "none")
    t1 = time.perf_counter()
    ANALYSES["linear"].fn(params, "none")   # the set-up is now cached: the analysis alone
    return t1 - t0, time.perf_counter() - t0


def _shipping() -> str:
    """Pickled size and time of one task (analysis + point) and of one result record."""
    import pickle

    from railhunt.analysis.sweep import ANALYSES, define_sweep
    from railhunt.analysis.sweep.core import _run_point

    point = next(define_sweep("linear", ["k_px=1.2e7:1.2e7:1"], ["none"]).points())
    t0 = time.perf_counter()
    task = pickle.dumps((_run_point, ANALYSES["linear"], point))
    t_task = time.perf_counter() - t0
    record = {"k_px": 1.2e7, "gyro": "none", "analysis": "linear", "linear_critical_speed_kmh": 300.0,
              "hopf_speed_kmh": 300.0, "frequency_hz": 1.5, "first_lyapunov": 1.0, "mode": "x" * 40,
              "status": "finished", "message": "y" * 80, "elapsed_s": 1.0}
    return (f"one task pickles to {len(task) / 1e3:.1f} kB in {t_task * 1e3:.2f} ms, one result to "
            f"{len(pickle.dumps(record)) / 1e3:.2f} kB")


def _cpu_s() -> float:
    """CPU seconds used so far by this worker process."""
    return time.process_time()


def cold(n_workers: int, n_points: int, folder: Path) -> float:
    """Seconds for cluster start + the sweep on fresh workers (run_sweep's own LocalCluster)."""
    from railhunt.analysis.sweep import define_sweep, run_sweep

    definition = define_sweep("linear", [f"k_px=1.096e7:1.644e7:{n_points}"], ["none"])
    t0 = time.perf_counter()
    res = run_sweep(definition, folder / f"cold{n_workers}.jsonl", n_workers=n_workers, progress_bar=False)
    assert res.n_failed == 0, res.records
    return time.perf_counter() - t0


def warm(client, n_workers: int, n_points: int, folder: Path, tag: int) -> tuple[float, float, float, float, float]:
    """(wall s, mean s per point, CPU share, workers' CPU s per point, this process's CPU s per point) of the
    sweep on warmed workers.

    The CPU share is the workers' CPU seconds over ``n_workers x wall``: 1.0 means each
    worker had a core to itself; less means the machine was busy with something else.
    """
    from railhunt.analysis.sweep import define_sweep, run_sweep

    # a grid of its own per run (shifted by tag N/m): railhunt.analysis.vehicle_problem caches the
    # vehicle per parameter set, and a repeated grid would time cache hits
    definition = define_sweep("linear", [f"k_px={1.096e7 + tag}:{1.644e7 + tag}:{n_points}"], ["none"])
    cpu0 = sum(client.run(_cpu_s).values())
    parent0 = time.process_time()
    t0 = time.perf_counter()
    res = run_sweep(definition, folder / f"warm{n_workers}{tag}.jsonl", client=client, progress_bar=False)
    wall = time.perf_counter() - t0
    parent = time.process_time() - parent0
    cpu = sum(client.run(_cpu_s).values()) - cpu0
    assert res.n_failed == 0, res.records
    return (wall, sum(r["elapsed_s"] for r in res.records) / n_points, cpu / (n_workers * wall), cpu / n_points,
            parent / n_points)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--points", type=int, default=24, help="k_px values in the grid (default 24)")
    ap.add_argument("--repeat", type=int, default=2, help="warm runs per cluster size, alternating (default 2)")
    args = ap.parse_args()
    load0 = os.getloadavg()[0]  # other jobs on the machine skew the ratio: say so
    from railhunt.analysis.sweep.pool import TaskPool

    ppm = {1: [], 2: []}
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for n in (1, 2):
            rows[n] = {"cold_s": cold(n, args.points, folder)}
        pools = {n: TaskPool(n_workers=n) for n in (1, 2)}   # the clusters run_sweep starts, kept open
        try:
            clients = {n: pool.client for n, pool in pools.items()}
            for c in clients.values():
                c.run(_warm_worker)
            facts = set(tuple(sorted(f.items())) for f in clients[2].run(_worker_facts).values())
            split = clients[1].submit(_point_split, 1.2345e7, pure=False).result()
            # alternate 1, 2, 2, 1, ... so a change in the machine's other load hits both alike
            order = [n for i in range(args.repeat) for n in ((1, 2) if i % 2 == 0 else (2, 1))]
            for i, n in enumerate(order):
                wall, per_point, share, cpu_point, parent_point = warm(clients[n], n, args.points, folder, i + 1)
                ppm[n].append(60.0 * args.points / wall)
                rows[n].setdefault("point_s", []).append(per_point)
                rows[n].setdefault("share", []).append(share)
                rows[n].setdefault("cpu_point", []).append(cpu_point)
                rows[n].setdefault("parent_point", []).append(parent_point)
        finally:
            for pool in pools.values():
                pool.close()
    print("workers' settings: " + "; ".join(", ".join(f"{k}={v}" for k, v in f) for f in facts))
    print(_shipping())
    print(f"a warm point at a new k_px: {split[1]:.2f} s, of which building its vehicle {split[0]:.2f} s "
          f"({split[0] / split[1]:.0%})")
    print(f"linear analysis, {args.points} points of k_px, gyro none; {os.cpu_count()} CPUs, "
          f"load average before/after {load0:.2f}/{os.getloadavg()[0]:.2f}; warm runs: {args.repeat} each")
    print(f"{'workers':>7}  {'cold s':>7}  {'cold pt/min':>11}  {'warm pt/min':>11}  {'s/point':>7}  {'CPU share':>9}"
          f"  {'CPU s/point':>11}")
    for n in (1, 2):
        r = rows[n]
        print(f"{n:>7}  {r['cold_s']:7.1f}  {60 * args.points / r['cold_s']:11.1f}  {statistics.mean(ppm[n]):11.1f}  "
              f"{statistics.mean(r['point_s']):7.2f}  {statistics.mean(r['share']):9.2f}"
              f"  {statistics.mean(r['cpu_point']):11.2f}")
    # CPU seconds per point that grow with the workers would mean contention (memory, caches, locks); equal ones
    # with a lower CPU share mean the second core was partly taken by other jobs
    print("this process (client, scheduler, nannies), CPU s per point: "
          + ", ".join(f"{n} worker{'s' * (n > 1)} {statistics.mean(rows[n]['parent_point']) * 1e3:.1f} ms" for n in (1, 2)))
    print(f"CPU per point, 2 workers / 1 worker: "
          f"{statistics.mean(rows[2]['cpu_point']) / statistics.mean(rows[1]['cpu_point']):.2f}")
    print(f"scaling 2 workers / 1 worker: warm {statistics.mean(ppm[2]) / statistics.mean(ppm[1]):.2f}x "
          f"(CPU-share corrected {statistics.mean(ppm[2]) / statistics.mean(ppm[1]) * statistics.mean(rows[1]['share']) / statistics.mean(rows[2]['share']):.2f}x), "
          f"cold {rows[1]['cold_s'] / rows[2]['cold_s']:.2f}x")


if __name__ == "__main__":
    main()
