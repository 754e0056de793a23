"""Vehicle periodic-orbit continuation: compiled flow map, fold speed, branch files, invariants.

Default (fast) tests use the nominal vehicle without gyroscopic moments (compiled C
right-hand side, cached on disk; the first compile takes ~30 s on an idle machine).
Tests marked ``slow`` compare with brute-force ramps and long simulations.
"""
from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from railhunt.analysis.commands.bifurcation import continuation_run
from railhunt.analysis.studies.continuation import (BRANCH_COLUMNS, ContinuationStudySettings, fold_speed,
                                                    locate_vehicle_hopf, vehicle_for)
from railhunt.continuation import CompiledRK4Flow, FlowMap, IntegratorSettings
from railhunt.continuation.events import LOCATED
from railhunt.model.units import kmh_to_ms, ms_to_kmh


@pytest.fixture(scope="module")
def fv():
    return vehicle_for(None, "none")


def test_compiled_flow_equals_casadi_rk4(fv):
    """The numpy variational RK4 is the exact derivative of the same RK4 map as FlowMap(method='rk4')."""
    st = IntegratorSettings(method="rk4", steps=60)  # h = 5 ms: inside RK4 stability (|lambda| <= 240 1/s)
    fast = CompiledRK4Flow(fv.problem, st, fv.f_c, fv.J_c)
    ref = FlowMap(fv.problem, st)
    x0 = np.zeros(fv.problem.n)
    x0[fv.index("y_w1")] = 2e-3
    x0[fv.index("y_t1_dot")] = 1e-2
    p = fv.p(320.0)
    a, b = fast.jacobian(x0, 0.3, p, par=0), ref.jacobian(x0, 0.3, p, par=0)
    assert np.allclose(a.xf, b.xf, rtol=0, atol=1e-13)
    # round-off level on the state block (entries up to O(10))
    assert np.max(np.abs(a.dx0 - b.dx0)) <= 1e-10 * max(1.0, np.max(np.abs(b.dx0)))
    assert np.max(np.abs(a.dtau - b.dtau)) <= 1e-10 * np.max(np.abs(b.dtau))
    # the speed column is a central difference (relative step 1e-6)
    assert np.max(np.abs(a.dpar - b.dpar)) <= 1e-6 * np.max(np.abs(b.dpar))
    assert np.allclose(fast.sample(x0, 0.3, p, 6), ref.sample(x0, 0.3, p, 6), rtol=0, atol=1e-13)


def test_native_rk4_loop_equals_the_numpy_loop(fv):
    """The C loop over the compiled f and df/dx (continuation/native_rk4.py) is the numpy loop's scheme."""
    fast = CompiledRK4Flow(fv.problem, IntegratorSettings(method="rk4", steps=80), fv.f_c, fv.J_c)
    assert fast.native is not None  # the vehicle's compiled functions are loop-compatible
    x0 = np.zeros(fv.problem.n)
    x0[fv.index("y_w1")] = 3e-3
    x0[fv.index("psi_w2_dot")] = 5e-2
    p = fv.p(400.0)
    in_c = fast.jacobian(x0, 0.4, p, par=0)
    fast.native = None
    in_numpy = fast.jacobian(x0, 0.4, p, par=0)
    for name in ("xf", "dx0", "dtau", "dpar"):
        a, b = getattr(in_c, name), getattr(in_numpy, name)
        assert np.max(np.abs(a - b)) <= 1e-13 * max(1.0, np.max(np.abs(b))), name


def test_native_rk4_simulation_equals_casadi_rk4(fv):
    """simulate(method='rk4') with the compiled f (Problem.compiled_rhs: the C loop) and with CasADi's
    RK4 graph on the SX virtual machine: the same scheme and step, so the same samples."""
    from dataclasses import replace

    from railhunt.continuation.simulate import SimulationSettings, simulate
    assert fv.problem.compiled_rhs is fv.f_c
    x0 = np.zeros(fv.problem.n)
    x0[fv.index("y_w1")] = 3e-3
    p = fv.p(350.0)
    rk4 = SimulationSettings(method="rk4", max_step=2.5e-4)
    casadi_run = simulate(replace(fv.problem, compiled_rhs=None), x0, p, 0.2, 0.01, settings=rk4)
    c_run = simulate(fv.problem, x0, p, 0.2, 0.01, settings=rk4)
    assert c_run.status == casadi_run.status == "finished"
    np.testing.assert_allclose(c_run.t, casadi_run.t, rtol=0, atol=0)
    assert np.max(np.abs(c_run.x - casadi_run.x)) <= 1e-13 * np.max(np.abs(casadi_run.x))


def test_fold_speed_nominal(fv):
    """v_n from continuation: converged fold just below the Hopf point (subcritical, l1 > 0)."""
    r = fold_speed(gyro="none")
    assert r["status"] == "ok", r["message"]
    h = r["hopf_speed_kmh"]
    # linear result of the same model (eigen sweep + Newton), ~310.3 km/h
    assert 305.0 < h < 316.0
    assert r["first_lyapunov"] > 0
    vn = r["nonlinear_critical_speed_kmh"]
    assert vn <= h + 1e-6
    assert r["precision_kmh"] < 0.05
    assert 0 < r["amplitude_mm"] < 1.0
    assert set(("nonlinear_critical_speed_kmh", "hopf_speed_kmh", "status")) <= set(r)


def test_status_text_spells_out_limited():
    from railhunt.analysis.studies.continuation import status_text

    assert status_text("limited", 0.0123) == "limited by the integration error, +-0.012 km/h"
    assert status_text("limited", 0.0123, precision=False) == "limited by the integration error, +-0.012 km/h"
    assert status_text("converged", 0.0123) == "converged, +-0.012 km/h"
    assert status_text("suspect", 0.5, precision=False) == "suspect"


def test_short_branch_files_and_invariants(tmp_path, fv):
    """A branch to 330 km/h: CSV columns, true/false stability, trivial multiplier at 1, plot with overlay."""
    with open(tmp_path / "brute_force_branch.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["speed_kmh", "amplitude_mm", "direction", "state"])
        w.writerow([309, 0.0, "up", "stationary"])
        w.writerow([312, 1.2, "down", "periodic"])
    r = continuation_run(None, "none", ContinuationStudySettings(vmax_kmh=330.0), tmp_path)
    assert r["status"] == "ok", r["message"]
    assert r["folds"] and all(f["status"] in LOCATED for f in r["folds"])  # converged or limited
    with open(r["branch"], newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert set(("speed_kmh", "period_s", "amplitude_mm", "stable", "max_multiplier")) <= set(rows[0])
    assert list(rows[0]) == list(BRANCH_COLUMNS)
    assert {row["stable"] for row in rows} <= {"true", "false"}
    assert len(rows) == r["n_points"]
    # the trivial Floquet multiplier stays at 1 along the branch (RK4 map: round-off + Newton tol)
    assert max(float(row["trivial_error"]) for row in rows) < 1e-4
    v = np.array([float(row["speed_kmh"]) for row in rows])
    assert v.max() <= 330.0 and v.min() >= r["nonlinear_critical_speed_kmh"] - 0.05
    # past the fold the cycles are stable (subcritical Hopf, stable upper branch)
    assert rows[-1]["stable"] == "true"
    assert (tmp_path / "bifurcation_continuation.png").stat().st_size > 1000
    assert r["hopf"]["frequency_hz"] == pytest.approx(1.54, abs=0.05)
    # the end of the branch in km/h, as everything at the interface (the core's bound is in m/s)
    assert r["branch_end"]["status"] == "p_bound"
    assert r["branch_end"]["message"].startswith("the next step left the speeds [20, 330] km/h (last point at ")
    assert float(r["branch_end"]["message"].split("at ")[-1].split(" km/h")[0]) == pytest.approx(v.max(), abs=0.05)


def test_interrupt_keeps_finished_points(tmp_path, fv, monkeypatch):
    """KeyboardInterrupt during the trace propagates and the CSV keeps the rows written so far."""
    from railhunt.analysis.io import DurableLines

    orig = DurableLines.append
    count = {"n": 0}

    def append(self, line):
        orig(self, line)
        count["n"] += 1
        if count["n"] == 3:
            raise KeyboardInterrupt

    monkeypatch.setattr(DurableLines, "append", append)
    with pytest.raises(KeyboardInterrupt):
        continuation_run(None, "none", ContinuationStudySettings(vmax_kmh=400.0), tmp_path)
    with open(tmp_path / "continuation_branch.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 3


def test_plot_bifurcation_from_dicts():
    from railhunt.analysis.plots.bifurcation import plot_bifurcation

    cont = {"speed_kmh": [310.0, 309.0, 312.0, 320.0], "amplitude_mm": [0.0, 0.1, 0.5, 1.0],
            "stable": [False, False, True, True]}
    bf = {"speed_kmh": [305, 311], "amplitude_mm": [0.0, 0.8], "direction": ["up", "down"]}
    ax = plot_bifurcation(cont, bf)
    styles = {ln.get_linestyle() for ln in ax.get_lines()}
    assert "-" in styles and "--" in styles
    labels = ax.get_legend_handles_labels()[1]
    assert any("fold" in s for s in labels) and any("brute force" in s for s in labels)


# ----------------------------------------------------------------------------- slow
@pytest.mark.slow
def test_fold_agrees_with_brute_force_ramp(fv):
    """Continuation v_n vs True's ramp at 1 km/h (RK4 2.5 ms, 60 s runs, strict classification).

    The fold lies only ~0.004 km/h below the Hopf point, where the rest state decays with a
    time constant of ~400 s per 0.34 km/h below it (Re lambda' = 0.0255 1/s per m/s), so no
    finite run classifies the step just below v_n as stationary: with the vehicle's default
    criteria (10 % decay over 6 periods, 20 s runs) the ramp even calls 307-309 km/h
    periodic.  With 60 s runs and 2 % / 6 periods the ramp's v_n may be one step low;
    tolerance: the fold lies in [v_n_bf, v_n_bf + 2 steps].
    """
    from railhunt.continuation.ramp import ramp
    from railhunt.continuation import OscillationCriteria, SimulationSettings

    c = fold_speed(gyro="none")
    vn = c["nonlinear_critical_speed_kmh"]
    iy = fv.index("y_w1")
    d = np.zeros(fv.problem.n)
    d[iy] = 0.5e-3
    lo, hi = math.floor(vn) - 2.0, math.ceil(c["hopf_speed_kmh"]) + 2.0
    crit = OscillationCriteria(zero_tol=5e-6, n_periods=6, decay_tol=0.02, growth_tol=0.02, periodic_tol=0.01)
    r = ramp(fv.problem, "speed", kmh_to_ms(lo), kmh_to_ms(hi), kmh_to_ms(1.0), d, iy, 60.0, 0.005, window=15.0,
             settings=SimulationSettings(method="rk4", max_step=2.5e-3), criteria=crit, max_extend=2)
    assert r.status == "finished", r.message
    v_bf = ms_to_kmh(r.v_n)
    assert v_bf - 1e-6 <= vn <= v_bf + 2.0 + 1e-6


@pytest.mark.slow
def test_long_simulation_stays_on_stable_orbit_and_leaves_unstable(fv):
    """From a computed stable orbit a 60 s CVODES run stays on it; from an unstable one it leaves.

    Stable: the branch point nearest 330 km/h; tolerances 1 % in max |y_w1| over the last
    10 s and 0.5 % in the period (the orbit is an RK4 orbit with T/200 steps, the simulation
    an independent CVODES run at rtol 1e-8).  Unstable: the symmetric cycle past the
    Neimark-Sacker point near 395 km/h (largest multiplier modulus > 1.03; the unstable
    cycles between the fold and the Hopf point have multipliers 1 + O(1e-5) and would need
    hours of simulated time to visibly depart); the run must depart from the orbit by more
    than 10 % of its amplitude within 90 s of a 1 um perturbation.
    """
    from railhunt.analysis.studies.continuation import _trace_branch
    from railhunt.continuation import simulate

    h = locate_vehicle_hopf(fv)
    tb = _trace_branch(fv, h, ContinuationStudySettings(vmax_kmh=440.0))
    br = tb["branch"]
    v = ms_to_kmh(br.p)
    iy = fv.index("y_w1")
    iw = [fv.index(f"y_w{i}") for i in (1, 2, 3, 4)]
    # stable point nearest 330 km/h
    k = int(np.argmin(np.abs(v - 330.0) + 1e3 * (~br.stable)))
    assert br.stable[k]
    p = fv.problem.params(speed=br.p[k])
    T, amp = br.period[k], br.amplitude[k]
    tr = simulate(fv.problem, br.x0[k], p, 60.0, 0.002, method="cvodes", rtol=1e-8, atol=1e-11)
    assert tr.status == "finished", tr.message
    tail = tr.x[tr.t > 50.0, iy]
    assert np.max(np.abs(tail)) == pytest.approx(amp, rel=0.01)
    tt = tr.t[tr.t > 50.0]
    up = tt[1:][(tail[:-1] < 0) & (tail[1:] >= 0)]
    assert np.mean(np.diff(up)) == pytest.approx(T, rel=0.005)
    # unstable point: last one, beyond the Neimark-Sacker point
    j = len(br) - 1
    assert not br.stable[j] and np.max(np.abs(br.multipliers[j])) > 1.03
    assert any(sp.kind == "neimark_sacker" for sp in br.special_points)
    pj = fv.problem.params(speed=br.p[j])
    # a 1 um (0.05 % of the amplitude) asymmetric perturbation: started exactly on the
    # symmetric orbit, only round-off would excite the unstable (antisymmetric) direction
    xj = br.x0[j].copy()
    xj[fv.index("y_w1")] += 1e-6
    tr = simulate(fv.problem, xj, pj, 90.0, 0.002, method="cvodes", rtol=1e-8, atol=1e-11)
    amp_j = br.amplitude[j]
    late = tr.x[tr.t > tr.t[-1] - 5.0]
    dev = abs(np.max(np.abs(late[:, iy])) - amp_j) / amp_j
    left_table = tr.status == "stopped" or np.max(np.abs(tr.x[:, iw])) > 9e-3
    assert left_table or dev > 0.10
