"""``railhunt simulate``: time integration of the nonlinear vehicle at one speed (Figures 9-15).

Disturbs wheelset 1 laterally by ``--y0`` mm, integrates for ``--t-end`` s and classifies
``y_w1`` over the last seconds (stationary / periodic, amplitude, frequency).  With
``--out DIR`` it writes ``simulation.csv`` (time, every state in SI units, M_gz and the
total yaw moment of wheelset 1 in N m) and the plots ``y_w1.png``, ``psi_w1.png``,
``phase_y_w1.png`` and ``yaw_moments_w1.png`` there; without it, nothing is written.
The CSV also has Y/Q and Nadal's limit of every wheel (``Y_over_Q_w1L`` ... ``nadal_limit_w4R``),
drawn for the worst wheelset in ``derailment_Y_over_Q.png``.  A run stops, with a message naming
the criterion, when a wheel's Y/Q stays above its Nadal limit for longer than ``--derail-time``
(default 0.05 s, :mod:`railhunt.analysis.studies.derailment`) or a wheelset passes the contact's
flange-climb limit (or the end of the contact table); the samples up to that moment are kept
(and written).
"""
from __future__ import annotations

import argparse
import csv
import math
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from railhunt.analysis.commands.common import add_output_options, add_param_options, load_params_from_args, out_dir
from railhunt.analysis.io import run_metadata
from railhunt.analysis.studies.derailment import DERAIL_TIME_S, wheel_labels
from railhunt.analysis.studies.simulation import RK4_STEP
from railhunt.model.errors import InputError

__all__ = ["register", "run", "summary", "write_csv", "PLOTS"]

PLOTS = ("y_w1.png", "psi_w1.png", "phase_y_w1.png", "yaw_moments_w1.png", "derailment_Y_over_Q.png")
GYROS = ("none", "x", "z", "both")


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``simulate`` sub-command."""
    p = subparsers.add_parser("simulate", help="time integration of the nonlinear vehicle at one speed",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("--speed", type=float, required=True, metavar="KMH", help="vehicle speed (km/h)")
    p.add_argument("--y0", type=float, default=0.5, metavar="MM",
                   help="initial lateral displacement of wheelset 1 (mm, default 0.5)")
    p.add_argument("--t-end", type=float, default=20.0, metavar="S", help="simulated time (s, default 20)")
    p.add_argument("--dt-out", type=float, default=0.005, metavar="S", help="sample interval (s, default 0.005)")
    p.add_argument("--gyro", choices=GYROS, default="both", help="wheelset gyroscopic moments (default both)")
    p.add_argument("--method", choices=("cvodes", "rk4"), default="cvodes",
                   help=f"stiff BDF (CVODES, default) or fixed-step RK4 (the paper's scheme; h = {RK4_STEP:g} s)")
    p.add_argument("--derail-time", type=float, default=DERAIL_TIME_S, metavar="S",
                   help="stop when a wheel's Y/Q stays above its Nadal limit for longer than this (s, default "
                        f"{DERAIL_TIME_S:g}: the 50 ms duration criterion of AAR M-1001 Ch. XI; 0 or less: never)")
    p.add_argument("--backend", choices=("auto", "sx", "c"), default="auto",
                   help="CasADi SX or compiled C right-hand side (default auto: the faster for the method)")
    add_param_options(p)
    add_output_options(p)
    p.set_defaults(run=run, summary=summary)


def _validate(args: argparse.Namespace) -> None:
    if not (math.isfinite(args.speed) and args.speed > 0):
        raise InputError("--speed", None, f"must be a positive speed in km/h, got {args.speed!r}")
    if not math.isfinite(args.y0):
        raise InputError("--y0", None, f"must be a finite displacement in mm, got {args.y0!r}")
    if not (math.isfinite(args.t_end) and args.t_end > 0):
        raise InputError("--t-end", None, f"must be a positive time in s, got {args.t_end!r}")
    if not (math.isfinite(args.dt_out) and 0 < args.dt_out <= args.t_end):
        raise InputError("--dt-out", None, f"must be a time in (0, --t-end] s, got {args.dt_out!r}")
    if not math.isfinite(args.derail_time):
        raise InputError("--derail-time", None, f"must be a finite time in s (0 or less: no derailment stop), "
                                                f"got {args.derail_time!r}")


def run(args: argparse.Namespace) -> dict:
    """Integrate; return the results (and write files under --out)."""
    from railhunt.analysis.studies import simulation
    from railhunt.analysis.vehicle_problem import vehicle_problem

    t0 = time.perf_counter()
    _validate(args)
    params = load_params_from_args(args)
    folder = out_dir(args)
    settings = simulation.SimulationSettings(speed_kmh=args.speed, y0_mm=args.y0, t_end=args.t_end,
                                             dt_out=args.dt_out, method=args.method,
                                             derail_time_s=args.derail_time if args.derail_time > 0 else None)
    setup = vehicle_problem(params, args.gyro, backend=simulation.resolve_backend(args.backend, args.method))
    sim = simulation.study(setup, settings)
    result: dict[str, Any] = sim.to_json()
    result["run"] = run_metadata(setup.params, {**settings.to_json(), "gyro": args.gyro, "backend": setup.backend})
    result.update(csv=None, plots=[])
    if folder is not None:
        result["csv"] = str(write_csv(sim, folder / "simulation.csv"))
        result["plots"] = [str(p) for p in _write_plots(sim, folder)]
    result["elapsed_s"] = time.perf_counter() - t0
    return result


def write_csv(sim: Any, path: Path) -> Path:
    """Time histories: ``t`` (s), every state (SI), ``M_gz_w1`` and ``yaw_moment_total_w1`` (N m),
    ``Y_over_Q_<wheel>`` and ``nadal_limit_<wheel>`` (-) for the wheels ``w1L, w1R, ..., w4R``."""
    wheels = wheel_labels(sim.Y_over_Q.shape[1] // 2)
    header = (["t"] + list(sim.state_names) + ["M_gz_w1", "yaw_moment_total_w1"]
              + [f"Y_over_Q_{w}" for w in wheels] + [f"nadal_limit_{w}" for w in wheels])
    data = np.column_stack([sim.t, sim.x, sim.M_gz, sim.yaw_moment_total, sim.Y_over_Q, sim.nadal_limit])
    # streamed row by row into a temporary name, then renamed: bounded memory, and a failure
    # (full disk) leaves no partial file
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh, lineterminator="\n")
            w.writerow(header)
            w.writerows([f"{v:.10g}" for v in row] for row in data)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def _write_plots(sim: Any, folder: Path) -> list[Path]:
    from railhunt.analysis.plots import simulation as sp

    return [sp.save(sp.plot_time_history(sim, "y_w1"), folder / PLOTS[0]),
            sp.save(sp.plot_time_history(sim, "psi_w1"), folder / PLOTS[1]),
            sp.save(sp.plot_phase_portrait(sim, "y_w1"), folder / PLOTS[2]),
            sp.save(sp.plot_yaw_moments(sim), folder / PLOTS[3]),
            sp.save(sp.plot_derailment(sim), folder / PLOTS[4])]


def _f(v: float | None, fmt: str = ".4g") -> str:
    return "n/a" if v is None or not math.isfinite(v) else format(v, fmt)


def summary(result: dict) -> str:
    """Human-readable summary of a ``simulate`` result."""
    lines = [f"{result['speed_kmh']:g} km/h, gyro {result['gyro']}, {result['method']} ({result['backend']}), "
             f"y0 = {result['y0_mm']:g} mm, {result['t_last']:g} of {result['t_end']:g} s in {result['wall_s']:.2f} s",
             f"y_w1 over the last {result['window_s']:g} s: {result['state']}, amplitude {_f(result['amplitude_mm'])} mm, "
             f"frequency {_f(result['oscillation_frequency_hz'])} Hz ({result['classification']})",
             f"run {result['status']}: {result['message']}"]
    d = result.get("derailment")
    if d:
        lines.append(f"largest Y/Q {d['max_Y_over_Q']:.3f} at wheel {d['wheel']} (t = {d['t_s']:.3g} s, Nadal limit "
                     f"{d['nadal_limit']:.3f}); longest time above the limit {d['longest_above_s']:.3g} s")
    lines.append(f"written: {result['csv']} and {len(result['plots'])} plots" if result["csv"]
                 else "no files written (use --out DIR)")
    return "\n".join(lines)
