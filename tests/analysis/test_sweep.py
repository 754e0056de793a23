"""Parameter sweeps on dask.distributed: grid, resume, failures, CLI errors, a real scheduler + worker.

Most tests use an injected analysis whose result is an analytic function of the parameters
(so every value is checkable exactly); one test runs a real ``linear`` point on the vehicle.
"""
from __future__ import annotations

import json
import logging
import math
import socket
import subprocess
import sys
import time
from pathlib import Path

import cloudpickle
import pytest

from railhunt.analysis.cli import main
from railhunt.analysis.sweep import (ANALYSES, RESULTS_FILE, Analysis, ParamRange, SweepResumeError, define_sweep,
                                     parse_param_spec, point_key, run_sweep)
from railhunt.model.errors import InputError
from railhunt.model.params import load_params, with_params

# Workers are other processes: ship this module's analysis functions by value, since the
# workers cannot import a test module.
cloudpickle.register_pickle_by_value(sys.modules[__name__])

GYRO_FACTOR = {"none": 1.0, "x": 2.0, "z": 3.0, "both": 4.0}
K_FAIL = 1.5e7  # N/m: the analytic analysis fails here


def analytic(params, gyro):
    """k_px / 1e6 * factor(gyro) + c_sx / 1e5; fails (multi-line message) at k_px = K_FAIL."""
    v = params.vehicle
    if v.k_px == K_FAIL:
        raise ValueError("no convergence at this stiffness\nsecond line that must not be recorded")
    return {"value": v.k_px / 1e6 * GYRO_FACTOR[gyro] + v.c_sx / 1e5, "status": "ok", "message": "analytic"}


def expected(k_px, c_sx, gyro):
    return k_px / 1e6 * GYRO_FACTOR[gyro] + c_sx / 1e5


@pytest.fixture
def registry(monkeypatch):
    """The analytic analysis, registered as "analytic" for this test only."""
    monkeypatch.setitem(ANALYSES, "analytic", Analysis("analytic", analytic, {"value": "value", "own_status": "status"},
                                                       description="test: analytic in k_px, c_sx, gyro"))
    return ANALYSES


@pytest.fixture(scope="module")
def client():
    """A local dask cluster of two worker processes, shared by this module's tests."""
    from distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                           silence_logs=logging.ERROR)
    c = Client(cluster)
    try:
        yield c
    finally:
        c.close()
        cluster.close()


def _strip(records):
    """Records without their wall times (which differ between runs)."""
    return [{k: v for k, v in r.items() if k != "elapsed_s"} for r in records]


def _file_records(path: Path):
    lines = path.read_text().splitlines()
    return json.loads(lines[0]), [json.loads(s) for s in lines[1:]]


# ---------------------------------------------------------------------- (5) the grid
def test_param_spec_includes_both_ends_and_gives_clean_values():
    r = parse_param_spec("k_px=1.096e7:1.644e7:5")
    assert r == ParamRange("k_px", 1.096e7, 1.644e7, 5)
    assert r.values[0] == 1.096e7 and r.values[-1] == 1.644e7 and len(r.values) == 5
    # 12 significant digits: 0.1 + 0.1 is exactly the float 0.2, not 0.20000000000000004
    assert parse_param_spec("mu=0.1:0.3:3").values == [0.1, 0.2, 0.3]
    assert parse_param_spec("mu = 0.3 : 0.1 : 3").values == [0.3, 0.2, 0.1]  # decreasing is fine
    assert parse_param_spec("mu=0.2:0.2:1").values == [0.2]


def test_grid_is_the_cartesian_product_times_gyro_modes(registry):
    d = define_sweep("analytic", ["k_px=1e7:2e7:3", "c_sx=2e5:3e5:2"], ["none", "both", "none"])
    assert d.gyros == ("none", "both")  # duplicates dropped, order kept
    pts = list(d.points())
    assert d.n_points == len(pts) == 3 * 2 * 2
    got = [(p.parameters["k_px"], p.parameters["c_sx"], p.gyro) for p in pts]
    want = [(k, c, g) for k in (1e7, 1.5e7, 2e7) for c in (2e5, 3e5) for g in ("none", "both")]
    assert got == want  # first axis slowest, gyro fastest
    assert len({p.key for p in pts}) == len(pts)
    # each point carries its validated parameters; the rest stay the base values
    base = load_params()
    p = pts[5]
    assert (p.params.vehicle.k_px, p.params.vehicle.c_sx) == (p.parameters["k_px"], p.parameters["c_sx"])
    assert p.params.vehicle.m_w == base.vehicle.m_w
    # the key does not depend on dict order and changes with any of its parts
    assert point_key("a", "x", {"k_px": 1.0, "c_sx": 2.0}) == point_key("a", "x", {"c_sx": 2.0, "k_px": 1.0})
    assert point_key("a", "x", {"k_px": 1.0}) != point_key("a", "z", {"k_px": 1.0})


def test_gyro_modes_are_the_vehicle_models():
    from railhunt.analysis.sweep import GYRO_MODES
    from railhunt.model.vehicle import GYRO_OPTIONS

    assert tuple(GYRO_MODES) == tuple(GYRO_OPTIONS)


# ---------------------------------------------------------------------- (4) bad input
@pytest.mark.parametrize("argv, fragment", [
    (["--param", "k_px"], "expected NAME=START:STOP:N"),
    (["--param", "k_px=1e7:2e7"], "expected START:STOP:N"),
    (["--param", "k_px=1e7:2e7:0"], "N must be an integer >= 1"),
    (["--param", "k_px=1e7:2e7:2.5"], "N must be an integer >= 1"),
    (["--param", "k_px=abc:2e7:3"], "START must be a number"),
    (["--param", "k_px=1e7:inf:3"], "STOP must be a number"),
    (["--param", "k_px=1e7:2e7:1"], "give START == STOP"),
    (["--param", "kpx=1e7:2e7:3"], "kpx: unknown parameter"),
    (["--param", "k_px=-1e7:2e7:3"], "k_px: expected a positive number in N/m, got -10000000.0"),
    (["--param", "k_px=1e7:2e7:3", "--param", "k_px=1e7:2e7:3"], "given more than once"),
    (["--param", "gauge=1.3:1.4:2"], "expected gauge > flange_back"),  # a cross-parameter check
    (["--param", "k_px=1e7:2e7:3", "--gyro", "sideways"], "--gyro: sideways: expected one of"),
    (["--param", "k_px=1e7:2e7:3", "--workers", "0"], "--workers: 0: expected an integer >= 1"),
    (["--param", "k_px=1e7:2e7:3", "--scheduler", "localhost"], "expected a scheduler address"),
    ([], "give at least one NAME=START:STOP:N"),
])
def test_bad_specs_give_one_line_error_exit_2_before_any_work(registry, tmp_path, capsys, argv, fragment):
    out = tmp_path / "out"
    rc = main(["sweep", "--analysis", "analytic", "--out", str(out)] + argv)
    err = capsys.readouterr().err
    assert rc == 2
    assert err.startswith("railhunt sweep: error: ") and err.count("\n") == 1, err
    assert fragment in err
    assert not (out / RESULTS_FILE).exists()


def test_unknown_analysis_is_an_input_error(capsys):
    assert main(["sweep", "--analysis", "nosuch", "--param", "k_px=1e7:2e7:2"]) == 2
    assert "--analysis: nosuch: unknown analysis; known: linear" in capsys.readouterr().err


# ---------------------------------------------------------------------- results, (3) failures
def test_sweep_results_are_the_analytic_values(registry, client, tmp_path):
    d = define_sweep("analytic", ["k_px=1e7:2e7:3", "c_sx=2e5:3e5:2"], ["none", "z"])
    res = run_sweep(d, tmp_path / RESULTS_FILE, client=client, progress_bar=False)
    assert (res.n_points, res.n_computed, res.n_resumed) == (12, 12, 0)
    by_key = {(r["k_px"], r["c_sx"], r["gyro"]): r for r in res.records}
    assert len(by_key) == 12
    for (k, c, g), r in by_key.items():
        if k == K_FAIL:
            continue
        assert r["status"] == "finished" and r["analysis"] == "analytic" and r["own_status"] == "ok"
        assert r["value"] == pytest.approx(expected(k, c, g), rel=1e-15)
        assert r["message"] == "analytic" and r["elapsed_s"] >= 0
    # the file holds the definition and exactly the returned records
    header, recs = _file_records(tmp_path / RESULTS_FILE)
    assert header["format"] == "railhunt.sweep/1" and header["sweep"]["gyro"] == ["none", "z"]
    assert header["sweep"]["parameters"][0] == {"name": "k_px", "start": 1e7, "stop": 2e7, "n": 3}
    assert sorted(_strip(recs), key=json.dumps) == sorted(_strip(res.records), key=json.dumps)
    assert res.as_dict()["results"] == res.records


def test_failed_point_is_recorded_and_the_others_finish(registry, tmp_path, capsys):
    # through the CLI, so this also starts (and stops) its own one-worker LocalCluster
    rc = main(["sweep", "--analysis", "analytic", "--param", "k_px=1e7:2e7:5", "--gyro", "none",
               "--workers", "1", "--out", str(tmp_path), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 1  # some point failed
    assert out["n_failed"] == 1 and out["status"] == "failed_points"
    recs = {r["k_px"]: r for r in out["results"]}
    assert sorted(recs) == [1e7, 1.25e7, 1.5e7, 1.75e7, 2e7]
    bad = recs.pop(K_FAIL)
    assert bad["status"] == "failed" and bad["value"] is None
    assert bad["message"] == "ValueError: no convergence at this stiffness"  # one line
    c_sx = load_params().vehicle.c_sx
    for k, r in recs.items():
        assert r["status"] == "finished" and r["value"] == pytest.approx(expected(k, c_sx, "none"), rel=1e-15)
    # the failure is on disk as well; a rerun keeps it and computes nothing
    _, stored = _file_records(tmp_path / RESULTS_FILE)
    assert [r["status"] for r in stored].count("failed") == 1
    assert main(["sweep", "--analysis", "analytic", "--param", "k_px=1e7:2e7:5", "--gyro", "none",
                 "--out", str(tmp_path), "--json"]) == 1
    again = json.loads(capsys.readouterr().out)
    assert (again["n_computed"], again["n_resumed"]) == (0, 5)
    assert _strip(again["results"]) == _strip(out["results"])


# ---------------------------------------------------------------------- (2) interrupt + resume
def test_interrupted_sweep_resumes_without_losing_or_repeating_points(registry, client, tmp_path):
    specs, gyros = ["k_px=1e7:2e7:3", "c_sx=2e5:3e5:2"], ["none", "both"]
    d = define_sweep("analytic", specs, gyros)
    full = run_sweep(d, tmp_path / "full.jsonl", client=client, progress_bar=False)

    path = tmp_path / "interrupted.jsonl"
    k_stop = 4

    def stop_after_k(record, done, total):
        assert total == 12
        if done == k_stop:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(d, path, client=client, progress_bar=False, on_record=stop_after_k)
    _, part = _file_records(path)
    assert len(part) == k_stop
    # a crash in the middle of writing a line leaves half a line: it is dropped on resume
    with open(path, "a") as fh:
        fh.write('{"k_px": 10000000.0, "gyro": "no')

    seen = []
    res = run_sweep(d, path, client=client, progress_bar=False, on_record=lambda r, i, n: seen.append(r))
    assert (res.n_resumed, res.n_computed, len(seen)) == (k_stop, 12 - k_stop, 12 - k_stop)
    _, recs = _file_records(path)
    keys = [point_key(r["analysis"], r["gyro"], {"k_px": r["k_px"], "c_sx": r["c_sx"]}) for r in recs]
    assert len(keys) == len(set(keys)) == 12  # every point exactly once on disk
    assert _strip(res.records) == _strip(full.records)  # same results, same (grid) order

    # a third run computes nothing
    again = run_sweep(d, path, client=client, progress_bar=False)
    assert (again.n_resumed, again.n_computed) == (12, 0)
    assert len(_file_records(path)[1]) == 12


def test_other_sweep_in_the_results_file_is_refused_unless_forced(registry, client, tmp_path):
    path = tmp_path / RESULTS_FILE
    run_sweep(define_sweep("analytic", ["k_px=1e7:2e7:2"], ["none"]), path, client=client, progress_bar=False)
    other = define_sweep("analytic", ["k_px=1e7:2e7:3"], ["none"])
    with pytest.raises(SweepResumeError, match=r"sweep_results.jsonl: holds a different sweep "
                                               r"\(parameters.0.n: file has 2, this sweep 3\)"):
        run_sweep(other, path, client=client, progress_bar=False)
    base = load_params()
    from railhunt.model.params import with_param
    with pytest.raises(SweepResumeError, match=r"base_parameters.c_sx: file has"):
        run_sweep(define_sweep("analytic", ["k_px=1e7:2e7:2"], ["none"], with_param(base, "c_sx", 2e5)), path,
                  client=client, progress_bar=False)
    res = run_sweep(other, path, client=client, force=True, progress_bar=False)
    assert (res.n_computed, res.n_resumed) == (3, 0)
    header, recs = _file_records(path)
    assert header["sweep"]["parameters"][0]["n"] == 3 and len(recs) == 3
    # a file that is not a sweep file is never overwritten silently
    junk = tmp_path / "junk.jsonl"
    junk.write_text("hello\n")
    with pytest.raises(SweepResumeError, match="not a railhunt sweep file"):
        run_sweep(other, junk, client=client, progress_bar=False)
    assert isinstance(SweepResumeError(junk, "x"), InputError)  # the CLI reports it in one line


# ---------------------------------------------------------------------- (1) a real scheduler + worker
def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def dask_cluster(tmp_path):
    """``dask scheduler`` + ``dask worker --nworkers 1 --nthreads 1`` on loopback; yields the address."""
    from distributed import Client

    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    logs = {name: open(tmp_path / f"{name}.log", "w") for name in ("scheduler", "worker")}
    procs = []
    try:
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port", str(port),
             "--no-dashboard"], stdout=logs["scheduler"], stderr=subprocess.STDOUT))
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "dask", "worker", address, "--nworkers", "1", "--nthreads", "1",
             "--no-dashboard", "--host", "127.0.0.1"], stdout=logs["worker"], stderr=subprocess.STDOUT))
        deadline = time.monotonic() + 60
        c = None
        while c is None:  # the scheduler needs a moment before it accepts connections
            try:
                c = Client(address, timeout="5s")
            except (OSError, TimeoutError):
                if time.monotonic() > deadline or any(p.poll() is not None for p in procs):
                    raise RuntimeError("dask scheduler did not start:\n" + (tmp_path / "scheduler.log").read_text())
        try:
            c.wait_for_workers(1, timeout=max(1.0, deadline - time.monotonic()))
        except TimeoutError:
            raise RuntimeError("dask worker did not register:\n" + (tmp_path / "worker.log").read_text()) from None
        finally:
            c.close()
        yield address
    finally:
        for p in reversed(procs):  # the worker first (it says goodbye to the scheduler), then the scheduler
            p.terminate()
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        for fh in logs.values():
            fh.close()


def test_sweep_through_a_real_dask_scheduler_and_worker(registry, dask_cluster, tmp_path, capsys):
    # the analytic analysis through the CLI, on the external cluster
    rc = main(["sweep", "--analysis", "analytic", "--param", "k_px=1e7:2e7:3", "--param", "c_sx=2e5:2.5e5:2",
               "--gyro", "x", "both", "--scheduler", dask_cluster, "--out", str(tmp_path / "a"), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 1 and out["n_points"] == 12 and out["n_failed"] == 4  # k_px = K_FAIL: 2 c_sx x 2 gyros
    for r in out["results"]:
        if r["k_px"] != K_FAIL:
            assert r["value"] == pytest.approx(expected(r["k_px"], r["c_sx"], r["gyro"]), rel=1e-15)
    assert len(_file_records(tmp_path / "a" / RESULTS_FILE)[1]) == 12

    # one real linear point on the vehicle: the worker builds it for its own parameters
    rc = main(["sweep", "--analysis", "linear", "--param", "k_px=1.37e7:1.37e7:1", "--gyro", "none",
               "--scheduler", dask_cluster, "--out", str(tmp_path / "b"), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0, out
    (r,) = out["results"]
    assert r["status"] == "finished" and r["k_px"] == 1.37e7 and r["gyro"] == "none"
    v_lin, v_hopf, f = r["linear_critical_speed_kmh"], r["hopf_speed_kmh"], r["frequency_hz"]
    assert 100 < v_lin < 1000 and 0.1 < f < 10  # km/h, Hz: a hunting-type instability
    # the eigenvalue crossing and the exact Hopf point are one instability (issue 4: 0.01 km/h)
    assert math.isclose(v_lin, v_hopf, abs_tol=0.01)
    assert math.isfinite(r["first_lyapunov"]) and r["mode"]
    assert "crossing_status=found" in r["message"]


def test_analysis_whose_module_is_missing_is_refused_before_any_work(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(ANALYSES, "future", Analysis("future", analytic, {"value": "value"},
                                                     requires="railhunt.analysis.no_such_module"))
    assert main(["sweep", "--analysis", "future", "--param", "k_px=1e7:2e7:2", "--out", str(tmp_path)]) == 2
    assert "not available in this build (railhunt.analysis.no_such_module is missing)" in capsys.readouterr().err
    assert not (tmp_path / RESULTS_FILE).exists()


# ---------------------------------------------------------------------- the task pool (sweeps and reproduce)
def _record_order(log_path: str, tag: str) -> str:
    """Append ``tag`` to the file ``log_path`` (the order tasks ran in) and return it."""
    with open(log_path, "a") as fh:
        fh.write(tag + "\n")
    return tag


def _fails(message: str):
    raise RuntimeError(message)


def test_inline_pool_runs_by_priority_then_submission_and_reports_a_task_error(tmp_path):
    from railhunt.analysis.sweep.pool import TaskPool

    log = str(tmp_path / "order.txt")
    seen = []
    with TaskPool(n_workers=1, inline=True) as pool:
        assert pool.inline and pool.client is None
        pool.submit("low", _record_order, log, "low", priority=1)
        pool.submit("high", _record_order, log, "high", priority=5)
        pool.submit("bad", _fails, "no convergence", priority=3)
        pool.submit("low2", _record_order, log, "low2", priority=1)
        for tag, value, err in pool:
            seen.append((tag, value, None if err is None else str(err)))
            if tag == "high":  # a task submitted while iterating runs too
                pool.submit("late", _record_order, log, "late", priority=0)
    assert seen == [("high", "high", None), ("bad", None, "no convergence"), ("low", "low", None),
                    ("low2", "low2", None), ("late", "late", None)]
    assert (tmp_path / "order.txt").read_text().split() == ["high", "low", "low2", "late"]


def test_cluster_pool_waits_for_the_tasks_named_in_after(client, tmp_path):
    from railhunt.analysis.sweep.pool import TaskPool

    log = str(tmp_path / "order.txt")
    with TaskPool(client=client) as pool:
        assert not pool.inline
        pool.submit("first", _record_order, log, "first", priority=0)
        # highest priority, but it must wait for "first"
        pool.submit("second", _record_order, log, "second", priority=10, after=("first",))
        pool.submit("bad", _fails, "worker-side failure")
        results = {tag: (value, err) for tag, value, err in pool}
    assert results["first"] == ("first", None) and results["second"] == ("second", None)
    assert isinstance(results["bad"][1], RuntimeError) and "worker-side failure" in str(results["bad"][1])
    order = (tmp_path / "order.txt").read_text().split()
    assert order.index("first") < order.index("second")


def _joined(prefix: str, *inputs: str) -> str:
    return prefix + ":" + "+".join(inputs)


def test_inline_pool_passes_the_inputs_results_and_runs_a_task_after_them(tmp_path):
    from railhunt.analysis.sweep.pool import InputFailed, TaskPool

    with TaskPool(n_workers=1, inline=True) as pool:
        pool.submit("a", _joined, "a", priority=1)
        pool.submit("bad", _fails, "no fold", priority=0)
        # the highest priorities, but each waits for its inputs
        pool.submit("b", _joined, "b", priority=9, inputs=("a",))
        pool.submit("c", _joined, "c", priority=8, inputs=("b", "a"))
        pool.submit("d", _joined, "d", priority=7, inputs=("bad",))
        seen = [(tag, value, err) for tag, value, err in pool]
    assert [t for t, _, _ in seen] == ["a", "b", "c", "bad", "d"]
    values = {t: v for t, v, _ in seen}
    assert values["b"] == "b:a:" and values["c"] == "c:b:a:+a:"
    err = dict((t, e) for t, _, e in seen)["d"]
    assert isinstance(err, InputFailed) and "'bad'" in str(err) and "no fold" in str(err)


def test_a_task_cannot_wait_for_one_never_submitted():
    from railhunt.analysis.sweep.pool import TaskPool

    with TaskPool(n_workers=1, inline=True) as pool, pytest.raises(ValueError, match="never submitted: ghost"):
        pool.submit("b", _joined, "b", inputs=("ghost",))


def test_cluster_pool_passes_the_inputs_results(client):
    from railhunt.analysis.sweep.pool import TaskPool

    with TaskPool(client=client) as pool:
        pool.submit("a", _joined, "a")
        pool.submit("b", _joined, "b", priority=10, inputs=("a",))
        pool.submit("c", _joined, "c", priority=10, inputs=("b", "a"), after=("a",))
        results = {tag: (value, err) for tag, value, err in pool}
    assert results["b"] == ("b:a:", None) and results["c"] == ("c:b:a:+a:", None)


def test_pool_with_no_workers_is_an_input_error():
    from railhunt.analysis.sweep.pool import TaskPool

    with pytest.raises(InputError, match="--workers"):
        TaskPool(n_workers=0)


def test_fold_analysis_reports_the_folds_own_status_and_precision():
    """The ``fold`` sweep's ``fold_status`` column is the location status of the fold it reports (its
    precision beside it), not the study's overall status, which goes to the point's message."""
    from railhunt.continuation.events import LOCATED

    analysis = ANALYSES["fold"]
    out = analysis.fn(with_params(load_params(), {"model": "tables"}), "none")
    assert set(analysis.columns.values()) <= set(out)
    assert out["status"] == "ok" and out["fold_status"] in LOCATED
    assert 0 < out["precision_kmh"] < 0.05
    assert abs(out["nonlinear_critical_speed_kmh"] - out["hopf_speed_kmh"]) < 1.0  # subcritical: a fold just below
