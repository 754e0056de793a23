"""Golden numbers that guard refactors: today's nominal results must not move.

``tests/golden/nominal.json`` was recorded by ``tests/golden/record_golden.py`` on main at
44cb7bb, before the "One house" refactor, with the rigid one-point contact tables
(``contact.model = "tables"``).  These are railhunt's own numbers, not physics checks: they
catch unintended change.  Tolerance 1e-9 relative (the same code path, deterministic), except the ramp's CVODES amplitudes, which
move at the integrator's tolerance from one CPU to another (``BRUTE_FORCE_AMPLITUDE_REL``).
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from railhunt.analysis.studies import brute_force, continuation
from railhunt.analysis.studies.linear import critical_speed
from railhunt.analysis.vehicle_problem import vehicle_problem
from railhunt.model.params import load_params, with_params

GOLDEN = json.loads((Path(__file__).parents[1] / "golden" / "nominal.json").read_text())
REL = 1e-9
#: relative tolerance of the ramp's CVODES amplitudes (see test_brute_force_golden)
BRUTE_FORCE_AMPLITUDE_REL = 1e-3
GYROS = ("none", "both")


def _rigid():
    return with_params(load_params(), {"model": "tables"})


def _close(a, b, rel=REL):
    if b is None:
        return a is None or (isinstance(a, float) and math.isnan(a))
    return a == pytest.approx(b, rel=rel)


@pytest.mark.parametrize("gyro", GYROS)
def test_linear_golden(gyro):
    g = GOLDEN[gyro]
    r = critical_speed(_rigid(), gyro=gyro)
    for key in ("linear_critical_speed_kmh", "hopf_speed_kmh", "frequency_hz", "first_lyapunov"):
        assert _close(r[key], g[key]), (key, r[key], g[key])


@pytest.mark.parametrize("gyro", GYROS)
def test_continuation_golden(gyro):
    g = GOLDEN[gyro]
    settings = continuation.ContinuationStudySettings(vmax_kmh=GOLDEN["continuation_vmax_kmh"])
    r = continuation.study(continuation.vehicle_for(_rigid(), gyro, settings), settings)
    assert _close(r.nonlinear_critical_speed_kmh, g["fold_speed_kmh"])
    kinds = [(s["kind"], s["status"]) for s in r.special_points]
    assert kinds == [(s["kind"], s["status"]) for s in g["special_points"]]
    for got, want in zip(r.special_points, g["special_points"]):
        assert _close(got["speed_kmh"], want["speed_kmh"], rel=1e-7), (got, want)


@pytest.mark.parametrize("gyro", GYROS)
def test_brute_force_golden(gyro):
    g = GOLDEN[gyro]["brute_force"]
    recorded = {k: v for k, v in g["settings"].items() if k != "plot"}  # plot=False: recorded without files
    r = brute_force.study(vehicle_problem(_rigid(), gyro), brute_force.BruteForceSettings(**recorded))
    assert r.status == g["status"]
    assert r.speed_kmh == g["speed_kmh"] and r.state == g["state"] and r.direction == g["direction"]
    # CVODES (rtol 1e-6) amplifies the last bits of f into its step sequence: on another CPU the amplitudes move
    # at the integrator's tolerance, not at 1e-9 (they held to 1e-7 on the Intel Xeon of earlier sessions; on an
    # AMD EPYC the same code gives 0.58079 for 0.58089 mm at 300 km/h, gyro none: 1.8e-4 relative)
    for got, want in zip(r.amplitude_mm, g["amplitude_mm"]):
        assert _close(got, want, rel=BRUTE_FORCE_AMPLITUDE_REL)
