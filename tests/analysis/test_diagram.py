"""The whole bifurcation diagram: the large-amplitude (flange-contact) branch against independent methods.

* A large-amplitude cycle at the paper's 600 km/h: a 30 s time integration from a perturbed
  rest state (RK4, h = 1e-4 s, the paper's scheme; the period from zero crossings) and single
  shooting (a Newton solve of the periodicity condition with 1600 RK4 steps per period through
  the compiled variational flow) must agree on the period and the amplitude max |y_w1| within
  1 % (issue 11).
* True's ramp (brute force, the paper's method) ramped down from that flange-hunting cycle
  returns to rest at a v_n within one ramp step of the continuation's fold of the large branch.
* The diagram's bookkeeping: segments of one stability, validated settings.

The vehicle uses the quasi-elastic two-point contact (``model=elastic``) with laterally
flexible rails (4.5e7 N/m per rail): the large cycle needs the flange, and on rigid rails the
LMA/60E1 flange is climbed (the last test) before any cycle settles.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from railhunt.analysis.studies.diagram import DiagramSettings, branch_segments
from railhunt.model.errors import InputError

#: the profile pair and contact of the large-branch tests: quasi-elastic tables, flexible rails
SETS = ("model=elastic", "rail_lateral_stiffness=4.5e7")
SPEED_KMH = 600.0
Y0_MM = 6.0


def test_branch_segments_split_where_the_stability_changes():
    rows = [{"speed_kmh": v, "amplitude_mm": a, "stable": s, "max_multiplier": m}
            for v, a, s, m in ((500, 1.0, False, 1.2), (490, 2.0, False, 1.1), (495, 3.0, True, 0.9),
                               (520, 4.0, True, 0.8), (560, 5.0, False, 1.05))]
    segs = branch_segments("large_amplitude", rows)
    assert [s["stable"] for s in segs] == [False, True, False]
    assert segs[0]["speed_min_kmh"] == 490 and segs[0]["speed_max_kmh"] == 500 and segs[0]["max_multiplier"] == 1.2
    assert segs[1]["amplitude_min_mm"] == 3.0 and segs[1]["amplitude_max_mm"] == 4.0 and segs[1]["n_points"] == 2
    assert all(s["kind"] == "large_amplitude" for s in segs)


@pytest.mark.parametrize("field, value, flag", [("large_speed_kmh", 900.0, "--large-speed"),
                                                ("large_y0_mm", math.nan, "--large-y0"),
                                                ("large_steps", 0, "--large-steps")])
def test_bad_diagram_settings_name_the_field(field, value, flag):
    with pytest.raises(InputError, match=flag):
        DiagramSettings(**{field: value})


# ---------------------------------------------------------------------------------- slow
@pytest.fixture(scope="module")
def elastic_setup():
    from railhunt.analysis.studies.continuation import vehicle_for
    from railhunt.model.params import load_params

    return vehicle_for(load_params(sets=SETS), "none")


def _large_cycle(setup):
    from railhunt.analysis.studies import simulation

    # without the derailment rule: the cycle's Y/Q exceeds Nadal's limit for ~60 ms per flange impact (the
    # question here is the cycle, as in the diagram's own simulation)
    sim = simulation.study(setup, simulation.SimulationSettings(speed_kmh=SPEED_KMH, y0_mm=Y0_MM, t_end=30.0,
                                                                dt_out=0.001, window=8.0, method="rk4",
                                                                derail_time_s=None))
    assert sim.status == "finished" and sim.state == "periodic", sim.message or sim.classification
    return sim


@pytest.fixture(scope="module")
def large_cycle(elastic_setup):
    return _large_cycle(elastic_setup)


@pytest.mark.slow
def test_a_large_amplitude_cycle_at_600_kmh_agrees_between_simulation_and_shooting(elastic_setup, large_cycle):
    from railhunt.continuation import ShootingSettings
    from railhunt.continuation.switching import start_from_orbit

    sim = large_cycle
    iy = elastic_setup.index("y_w1")
    # the simulated cycle reaches the flange: larger than any tread-only motion (flange root 8.7 mm)
    assert sim.amplitude_mm > 7.0
    flow = elastic_setup.flow(1600)
    start = start_from_orbit(elastic_setup.problem, sim.x_end, 1.0 / sim.frequency_hz, elastic_setup.p(SPEED_KMH),
                             "speed", ShootingSettings(tol=1e-9, max_iterations=15, flow=flow))
    assert start.converged, start.message
    orbit = start.orbit
    xs = flow.sample(orbit.x0, orbit.period, orbit.p, 801)
    amplitude_mm = 1e3 * float(np.max(np.abs(xs[:, iy])))
    # period of the simulation from its upward zero crossings over the last 8 s (independent of classify)
    t, y = sim.t, sim["y_w1"] - np.mean(sim["y_w1"][sim.t > sim.t[-1] - 8.0])
    sel = t > t[-1] - 8.0
    t, y = t[sel], y[sel]
    k = np.flatnonzero((y[:-1] < 0) & (y[1:] >= 0))
    crossings = t[k] - y[k] * (t[k + 1] - t[k]) / (y[k + 1] - y[k])
    period_sim = float(np.mean(np.diff(crossings)))
    assert orbit.period == pytest.approx(period_sim, rel=0.01)
    assert amplitude_mm == pytest.approx(sim.amplitude_mm, rel=0.01)


@pytest.fixture(scope="module")
def whole_diagram(elastic_setup):
    from railhunt.analysis.studies import diagram
    from railhunt.analysis.studies.continuation import ContinuationStudySettings

    settings = diagram.DiagramSettings(small=ContinuationStudySettings(vmax_kmh=650.0), large_speed_kmh=SPEED_KMH,
                                       large_y0_mm=Y0_MM)
    return diagram.study(elastic_setup, settings)


@pytest.mark.slow
def test_the_ramp_goes_up_into_flange_hunting_and_back_down_out_of_it(elastic_setup, whole_diagram):
    # True's ramp from rest, the paper's small disturbance, 20 km/h steps (RK4, as the bifurcation command picks it
    # for this contact): up through the small cycles into flange hunting without a table exit, then down in flange
    # hunting until rest; both ends against the continuation (Hopf point, fold of the large branch), within a step
    from railhunt.analysis.studies import brute_force
    from railhunt.model.params import load_params

    step = 20.0
    method = brute_force.integration_method(load_params(sets=SETS))
    assert method == "rk4"
    ramp = brute_force.study(elastic_setup, brute_force.BruteForceSettings(
        vmin_kmh=250.0, vmax_kmh=470.0, step_kmh=step, method=method))
    assert ramp.status == "finished", ramp.message  # no table exit, no flange climb
    up = [i for i, d in enumerate(ramp.direction) if d == "up"]
    down = [i for i, d in enumerate(ramp.direction) if d == "down"]
    assert max(ramp.amplitude_mm[i] for i in up) > 7.0  # flange hunting reached (the small cycles stay near 2 mm)
    assert all(ramp.amplitude_mm[i] > 7.0 for i in down if ramp.state[i] == "periodic")
    assert abs(ramp.hopf_speed_kmh - whole_diagram.hopf_speed_kmh) <= step
    v_fold = whole_diagram.large_amplitude_fold_kmh
    assert v_fold - step <= ramp.nonlinear_critical_speed_kmh <= v_fold + 1e-9


@pytest.mark.slow
def test_the_ramp_returns_to_rest_within_one_step_of_the_large_branch_fold(elastic_setup, large_cycle, whole_diagram):
    from railhunt.analysis.studies import brute_force

    r = whole_diagram
    assert r.status == "ok", r.message
    v_fold = r.large_amplitude_fold_kmh
    assert r.large_fold["status"] in ("converged", "limited"), r.large_fold  # events.LOCATED
    # the large branch is stable from its fold upwards and its fold is the lowest speed of flange hunting
    stable_large = [b for b in r.branches if b["kind"] == "large_amplitude" and b["stable"]]
    assert stable_large and min(b["speed_min_kmh"] for b in stable_large) == pytest.approx(v_fold, abs=1.0)
    # True's ramp down from the flange-hunting cycle (the paper's large disturbance): the 600 km/h cycle's end
    # state starts the first run at the top speed, 10 km/h steps down; the first speed that returns to rest is v_n.
    # The grid is offset by half a step from the fold: just below a fold of cycles the motion lingers near the
    # vanished cycle for a time ~ 1/sqrt(v_fold - v) (measured: at 0.33 km/h below it still "periodic" after
    # 60 s), which no finite run resolves (as in tests/continuation/test_ramp.py)
    step = 10.0
    top = v_fold + 4.5 * step
    ramp = brute_force.study(elastic_setup, brute_force.BruteForceSettings(
        vmin_kmh=top - 10 * step, vmax_kmh=top, step_kmh=step, method="rk4", amplitude_max_mm=None),
        start_state=large_cycle.x_end)
    assert ramp.status == "finished", ramp.message
    assert ramp.state[0] == "periodic" and ramp.amplitude_mm[0] > 7.0
    assert abs(ramp.nonlinear_critical_speed_kmh - v_fold) <= step, (ramp.nonlinear_critical_speed_kmh, v_fold)


@pytest.mark.slow
def test_bifurcation_continuation_reports_every_branch_and_why_the_large_one_is_missing(tmp_path, monkeypatch):
    # the command end to end on LMA/60E1 with the elastic contact on rigid rails: the branch list covers the equilibrium
    # (stable up to the Hopf speed) and the small branch (unstable from the Hopf point down to its fold, then
    # stable), and the large-disturbance run ends on a stated criterion (flange climb), never at a table edge
    import contextlib
    import io
    import json

    from railhunt.analysis.cli import main

    monkeypatch.chdir(tmp_path)
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["bifurcation", "--method", "continuation", "--gyro", "none", "--set", "model=elastic",
                     "--vmax", "320", "--out", "bif", "--json"])
    assert code == 0, err.getvalue()
    res = json.loads(out.getvalue())
    kinds = [(b["kind"], b["stable"]) for b in res["branches"]]
    assert kinds[:2] == [("equilibrium", True), ("equilibrium", False)]
    assert ("small_amplitude", False) in kinds and ("small_amplitude", True) in kinds
    hopf = res["hopf_speed_kmh"]
    assert res["branches"][0]["speed_max_kmh"] == pytest.approx(hopf)
    small_unstable = next(b for b in res["branches"] if b["kind"] == "small_amplitude" and not b["stable"])
    assert small_unstable["speed_min_kmh"] <= hopf and small_unstable["max_multiplier"] > 1.0
    assert "large_amplitude_fold_kmh" in res
    d = res["diagram"]
    if d["status"] == "no_large_cycle":
        assert res["large_amplitude_fold_kmh"] is None
        assert d["large_start"]["status"] in ("stopped", "finished")
        assert "contact table" not in d["message"]
        if d["large_start"]["status"] == "stopped":
            assert "flange climb" in d["message"] or "derailment criterion" in d["message"]
    else:
        assert d["status"] == "ok" and res["large_amplitude_fold_kmh"] > 0
    assert {"bifurcation_continuation.png", "continuation_branch.csv"} <= {p.name for p in (tmp_path / "bif").iterdir()}
