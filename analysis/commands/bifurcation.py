"""``railhunt bifurcation``: the nonlinear critical speed by brute force (True's ramp) or continuation.

``--method brute-force`` steps the speed up from ``--vmin`` to ``--vmax`` by ``--step`` km/h
(each run started from the previous end state, disturbed by y_w1 = 0.5 mm when at rest),
then down from the highest periodic state: v_b is the first periodic speed on the way up,
v_n the first speed on the way down that returns to rest.  With ``--out DIR`` the branch
(``brute_force_branch.csv``), the ramp store (for ``--resume``) and the Figure-8 plot are
written there.  ``--method continuation`` traces the equilibrium, Hopf point and periodic
branch with :mod:`railhunt.analysis.studies.continuation`; with ``--out DIR`` the branch is
appended to ``continuation_branch.csv`` point by point (fsynced) and drawn in
``bifurcation_continuation.png`` (overlaid with ``brute_force_branch.csv`` when present).
"""
from __future__ import annotations

import argparse
import csv
import math
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from railhunt.analysis.commands.common import add_output_options, add_param_options, load_params_from_args, out_dir
from railhunt.analysis.io import DurableLines, csv_line, dump_json, run_metadata, write_atomic
from railhunt.model.errors import InputError

__all__ = ["register", "run", "summary", "brute_force_run", "continuation_run", "read_branch", "write_branch",
           "BRUTE_FORCE_BRANCH", "BRUTE_FORCE_PLOT", "BRUTE_FORCE_SUMMARY", "CONTINUATION_BRANCH",
           "CONTINUATION_PLOT", "LARGE_BRANCH"]

BRUTE_FORCE_BRANCH = "brute_force_branch.csv"
BRUTE_FORCE_PLOT = "brute_force.png"
BRUTE_FORCE_SUMMARY = "brute_force.json"
CONTINUATION_BRANCH = "continuation_branch.csv"
CONTINUATION_PLOT = "bifurcation_continuation.png"
LARGE_BRANCH = "large_amplitude_branch.csv"

GYROS = ("none", "x", "z", "both")


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``bifurcation`` sub-command."""
    p = subparsers.add_parser("bifurcation", help="bifurcation diagram: v_b and v_n by brute force or continuation",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("--method", choices=("brute-force", "continuation"), default="brute-force",
                   help="True's ramp method (default) or numerical continuation")
    p.add_argument("--gyro", choices=GYROS, default="both", help="wheelset gyroscopic moments (default both)")
    p.add_argument("--vmin", type=float, default=250.0, metavar="KMH", help="lowest speed (km/h, default 250)")
    p.add_argument("--vmax", type=float, default=550.0, metavar="KMH", help="highest speed (km/h, default 550)")
    p.add_argument("--step", type=float, default=5.0, metavar="KMH", help="speed step (km/h, default 5; brute force)")
    p.add_argument("--t-settle", type=float, default=None, metavar="S",
                   help="simulated time per speed step (s, default 20; brute force)")
    p.add_argument("--window", type=float, default=None, metavar="S",
                   help="classified tail of each step (s, default 8; brute force)")
    p.add_argument("--resume", action="store_true", help="continue the ramp stored under --out (brute force)")
    p.add_argument("--large-speed", type=float, default=600.0, metavar="KMH",
                   help="speed of the simulation that finds the large-amplitude (flange-contact) cycle, whose branch "
                        "is then traced through its fold (km/h, default 600; continuation)")
    p.add_argument("--large-y0", type=float, default=6.0, metavar="MM",
                   help="lateral disturbance of wheelset 1 for that simulation (mm, default 6; continuation)")
    p.add_argument("--no-large-branch", action="store_true",
                   help="trace only the branch from the Hopf point (continuation)")
    add_param_options(p)
    add_output_options(p)
    p.set_defaults(run=run, summary=summary)


def _validate(args: argparse.Namespace) -> None:
    for flag, v in (("--vmin", args.vmin), ("--vmax", args.vmax), ("--step", args.step)):
        if not math.isfinite(v):
            raise InputError(flag, None, f"must be finite, got {v!r}")
    if not args.vmin > 0:
        raise InputError("--vmin", None, f"must be > 0 km/h, got {args.vmin!r}")
    if not args.vmax > args.vmin:
        raise InputError("--vmax", None, f"must be > --vmin = {args.vmin!r} km/h, got {args.vmax!r}")
    if not args.step > 0:
        raise InputError("--step", None, f"must be > 0 km/h, got {args.step!r}")
    for flag, v in (("--t-settle", args.t_settle), ("--window", args.window)):
        if v is not None and not (math.isfinite(v) and v > 0):
            raise InputError(flag, None, f"must be a positive time in s, got {v!r}")
    if args.resume and not args.out:
        raise InputError("--resume", None, "needs --out DIR holding the stored ramp")


def run(args: argparse.Namespace) -> dict:
    """Run the chosen method; return the results (and write files under --out)."""
    t0 = time.perf_counter()
    _validate(args)
    params = load_params_from_args(args)
    folder = out_dir(args)
    args.interrupt_note = _interrupt_note(args.method, folder)
    if args.method == "brute-force":
        from railhunt.analysis.studies.brute_force import BruteForceSettings, integration_method

        opts: dict[str, Any] = {"method": integration_method(params)}
        if args.t_settle is not None:
            opts["t_settle"] = args.t_settle
        if args.window is not None:
            opts["window"] = args.window
        settings = BruteForceSettings(vmin_kmh=args.vmin, vmax_kmh=args.vmax, step_kmh=args.step, **opts)
        res = brute_force_run(params, args.gyro, settings, folder, resume=args.resume, progress=not args.json)
    else:
        from railhunt.analysis.studies.continuation import ContinuationStudySettings

        large = None
        if not args.no_large_branch:
            from railhunt.analysis.studies.diagram import DiagramSettings

            large = DiagramSettings(small=ContinuationStudySettings(vmax_kmh=args.vmax),
                                    large_speed_kmh=args.large_speed, large_y0_mm=args.large_y0)
        res = continuation_run(params, args.gyro, ContinuationStudySettings(vmax_kmh=args.vmax), folder,
                               progress=not args.json, large=large)
    res["method"] = args.method
    res.setdefault("gyro", args.gyro)
    res["command_s"] = time.perf_counter() - t0
    return res


def _interrupt_note(method: str, folder: Path | None) -> Callable[[], str]:
    """The line printed on Ctrl-C: what is stored and how to continue."""
    from railhunt.analysis.studies.brute_force import STORE_FILE

    def note() -> str:
        if folder is None:
            return "interrupted; nothing was written (with --out DIR finished steps are kept for --resume)"
        if method != "brute-force":
            path = folder / CONTINUATION_BRANCH
            return (f"interrupted; the branch points found so far are in {path} (continuation cannot be resumed: "
                    "rerunning recomputes the branch)" if path.is_file() else "interrupted; nothing was written")
        store = folder / STORE_FILE
        try:
            with open(store, newline="") as fh:
                n = max(sum(1 for _ in csv.reader(fh)) - 1, 0)
        except OSError:
            n = 0
        if not n:
            return f"interrupted; no speed step had finished, nothing is stored in {folder}"
        return (f"interrupted; {n} finished speed step{'s' if n != 1 else ''} kept in {store}; run the same "
                "command with --resume to continue")
    return note


# ---------------------------------------------------------------------------- brute force
def brute_force_run(params: Any, gyro: str, settings: Any, folder: Path | None = None, *, resume: bool = False,
                    progress: bool = False, on_step: Callable[[int, int, Any], None] | None = None,
                    plot: bool = True) -> dict[str, Any]:
    """True's ramp method (:mod:`railhunt.analysis.studies.brute_force`) with its files under ``folder``.

    Files: the ramp store ``brute_force_ramp.csv``/``.json`` (every step fsynced; ``resume``
    continues it), :data:`BRUTE_FORCE_BRANCH`, :data:`BRUTE_FORCE_PLOT` (with ``plot``) and
    :data:`BRUTE_FORCE_SUMMARY`.  Returns the result's JSON with ``branch``, ``plot`` and
    ``store`` (paths or None).
    """
    from railhunt.analysis.studies import brute_force
    from railhunt.analysis.studies.simulation import resolve_backend
    from railhunt.analysis.vehicle_problem import vehicle_problem
    from railhunt.continuation.ramp import RampStore

    wall0 = time.perf_counter()
    setup = vehicle_problem(params, gyro, backend=resolve_backend("auto", settings.method))
    if folder is not None:
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
    store = RampStore(folder / brute_force.STORE_FILE) if folder is not None else None
    res = brute_force.study(setup, settings, store=store, resume=resume, progress=progress, on_step=on_step)
    out = res.to_json()
    out.update(branch=None, plot=None, store=None if store is None else str(store.path),
               run=run_metadata(setup.params, {**res.settings, "gyro": gyro}))
    if folder is not None:
        out["branch"] = str(write_branch(res.rows, folder / BRUTE_FORCE_BRANCH))
        if plot:
            from railhunt.analysis.plots.bifurcation import plot_bifurcation
            from railhunt.analysis.plots.common import save

            ax = plot_bifurcation(brute_force=out, title=f"True's ramp method, gyro {gyro}")
            out["plot"] = str(save(ax, folder / BRUTE_FORCE_PLOT))
    out["wall_s"] = time.perf_counter() - wall0
    if folder is not None:
        write_atomic(folder / BRUTE_FORCE_SUMMARY, dump_json(out, indent=1))
    return out


def write_branch(rows: list[dict[str, Any]], path: Path) -> Path:
    """Write brute-force branch rows as CSV with its ``BRANCH_COLUMNS`` (NaN written as empty)."""
    from railhunt.analysis.studies.brute_force import BRANCH_COLUMNS

    text = csv_line(BRANCH_COLUMNS) + "".join(csv_line([_cell(r.get(k)) for k in BRANCH_COLUMNS]) for r in rows)
    return write_atomic(path, text)


def _cell(v: Any) -> str:
    if isinstance(v, float):
        return "" if math.isnan(v) else repr(v)
    return "" if v is None else str(v)


def read_branch(path: str | Path) -> dict[str, np.ndarray]:
    """Read ``brute_force_branch.csv`` back: column name -> array (floats; NaN for empty)."""
    from railhunt.analysis.studies.brute_force import BRANCH_COLUMNS

    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    out: dict[str, np.ndarray] = {}
    for k in BRANCH_COLUMNS:
        vals = [r.get(k, "") for r in rows]
        if k in ("direction", "state", "run_status", "message"):
            out[k] = np.array(vals, dtype=object)
        else:
            out[k] = np.array([float(v) if v != "" else math.nan for v in vals])
    return out


# ---------------------------------------------------------------------------- continuation
def continuation_run(params: Any, gyro: str, settings: Any, folder: Path | None = None, *,
                     progress: bool = False, plot: bool = True, large: Any = None) -> dict[str, Any]:
    """Periodic-orbit continuation (:mod:`railhunt.analysis.studies.continuation`) with its files under ``folder``.

    Every branch point is appended to :data:`CONTINUATION_BRANCH` as it is found (one fsynced
    line each: an interrupted run keeps every finished point); the diagram goes to
    :data:`CONTINUATION_PLOT`, overlaid with the brute-force branch when the folder has one.
    With ``large`` (:class:`~railhunt.analysis.studies.diagram.DiagramSettings`, whose ``small``
    then replaces ``settings``) the whole diagram is computed
    (:mod:`railhunt.analysis.studies.diagram`): the large-amplitude branch goes to
    :data:`LARGE_BRANCH` point by point as well, and the result gets ``large_amplitude_fold_kmh``,
    ``large_fold``, ``large_fold_seed`` (that fold with its orbit and mesh), ``neimark_sacker_kmh``,
    ``branches`` and ``diagram`` (status, message, simulation start, timings).
    Returns the small branch's JSON with ``branch``, ``large_branch`` and ``plot`` (paths or None).
    """
    from railhunt.analysis.studies import continuation

    settings = settings if large is None else large.small
    setup = continuation.vehicle_for(params, gyro, settings)
    folder = None if folder is None else Path(folder)
    stores: dict[str, list[Any]] = {}
    if folder is not None:
        stores["small_amplitude"] = [DurableLines(folder / CONTINUATION_BRANCH), continuation.BRANCH_COLUMNS, False]
        if large is not None:
            from railhunt.analysis.studies.diagram import LARGE_COLUMNS

            stores["large_amplitude"] = [DurableLines(folder / LARGE_BRANCH), LARGE_COLUMNS, False]

    def on_point(kind: str, row: dict[str, Any]) -> None:
        store = stores[kind]
        if not store[2]:
            store[0].start(csv_line(store[1]))
            store[2] = True
        store[0].append(csv_line([_branch_cell(row.get(c, "")) for c in store[1]]))

    if large is None:
        res = continuation.study(setup, settings, progress=progress,
                                 on_point=(lambda r: on_point("small_amplitude", r)) if stores else None)
        out = res.to_json()
    else:
        from railhunt.analysis.studies import diagram

        whole = diagram.study(setup, large, on_point=on_point if stores else None, progress=progress)
        out = dict(whole.small)
        d = whole.to_json()
        out.update(large_amplitude_fold_kmh=whole.large_amplitude_fold_kmh, large_fold=whole.large_fold,
                   large_fold_seed=whole.large_fold_seed,
                   neimark_sacker_kmh=whole.neimark_sacker_kmh, branches=whole.branches,
                   diagram={k: d[k] for k in ("status", "message", "large_start", "timings", "elapsed_s",
                                              "large_points", "options")})
    small = stores.get("small_amplitude")
    if small is not None and not small[2] and out.get("status") != "no_hopf":
        small[0].start(csv_line(small[1]))  # the branch has no point, but the file says which columns it would have
        small[2] = True
    big = stores.get("large_amplitude")
    out.update(branch=str(small[0].path) if small and small[2] else None,
               large_branch=str(big[0].path) if big and big[2] else None, plot=None,
               run=run_metadata(setup.params, {**out["options"], "gyro": gyro}))
    if folder is not None and plot and out.get("status") not in ("no_hopf", "start_failed"):
        from railhunt.analysis.plots.bifurcation import plot_bifurcation
        from railhunt.analysis.plots.common import save

        bf = folder / BRUTE_FORCE_BRANCH
        folds = list(out.get("folds") or []) + ([out["large_fold"]] if out.get("large_fold") else [])
        ax = plot_bifurcation(out["branch"], bf if bf.is_file() else None, folds=folds,
                              hopf_speed_kmh=out.get("hopf_speed_kmh"), title=f"railhunt continuation, gyro = {gyro}",
                              large_amplitude=out["large_branch"])
        out["plot"] = str(save(ax, folder / CONTINUATION_PLOT))
    return out


def _branch_cell(v: Any) -> str:
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:.10g}"
    return str(v)


# ---------------------------------------------------------------------------- text
def _f(v: Any, fmt: str = "g") -> str:
    return "n/a" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, fmt)


def summary(result: dict) -> str:
    """Human-readable summary of a ``bifurcation`` result."""
    lines = [f"{result['method']}, gyro {result['gyro']}: v_b = {_f(result.get('hopf_speed_kmh'))} km/h, "
             f"v_n = {_f(result.get('nonlinear_critical_speed_kmh'))} km/h"]
    if "hopf_bracket_kmh" in result:
        lo, hi = result["hopf_bracket_kmh"]
        nlo, nhi = result["nonlinear_critical_bracket_kmh"]
        lines.append(f"brackets: onset in ({_f(lo)}, {_f(hi)}] km/h, return to rest in [{_f(nlo)}, {_f(nhi)}) km/h; "
                     f"{result.get('steps', 0)} steps ({result.get('resumed_steps', 0)} resumed)")
    if result.get("folds") is not None:
        lines.append(f"folds: {result['folds']}")
    if "branches" in result:
        lines.append(f"large-amplitude (flange) branch: fold {_f(result.get('large_amplitude_fold_kmh'), '.2f')} km/h; "
                     f"{result['diagram']['status']}: {result['diagram']['message']}")
        for b in result["branches"]:
            lines.append(f"  {b['kind']:16s} {'stable  ' if b['stable'] else 'unstable'} "
                         f"{b['speed_min_kmh']:.2f}-{b['speed_max_kmh']:.2f} km/h, amplitude "
                         f"{b['amplitude_min_mm']:.3g}-{b['amplitude_max_mm']:.3g} mm")
    if result.get("status"):
        lines.append(f"status {result['status']}: {result.get('message', '')}")
    lines.append(f"elapsed {_f(result.get('elapsed_s'), '.1f')} s")
    lines.append(f"branch written to {result['branch']}" if result.get("branch") else "no files written (use --out DIR)")
    return "\n".join(lines)
