"""``railhunt reproduce``: the paper's Tables 2-5 and Figures 4-15 recomputed, with a report."""
from __future__ import annotations

import argparse
import sys

from pathlib import Path

from railhunt.analysis.commands.common import add_param_options, load_params_from_args, out_dir
from railhunt.analysis.paper.reproduce import SECTIONS
from railhunt.model.errors import InputError

__all__ = ["register", "run", "summary"]


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "reproduce", help="recompute the paper's tables and figures; report.md/.html beside the paper's values",
        description="Recompute the Tables 2-5 and Figures 4-15 of the study railhunt started from, 'The effect of "
                    "wheel set gyroscopic action on the hunting stability of high-speed trains', and write report.md "
                    "and report.html "
                    "(figures embedded) under --out, railhunt's values beside the paper's. Finished sections are "
                    "kept under --out/sections and reused when the same command is run again. Independent parts of "
                    "the sections run in parallel on a local dask cluster (--workers).")
    p.add_argument("--out", metavar="DIR", required=True, help="folder for the report, figures and section data")
    p.add_argument("--quick", action="store_true", help="coarse grids and short runs (fewer values, speeds and seconds per section)")
    p.add_argument("--json", action="store_true", help="print the results as one JSON object on stdout")
    p.add_argument("--workers", metavar="N", type=int, default=None,
                   help="worker processes of the local dask cluster (default: the number of cores); 1 runs the "
                        "sections one after another in this process, with the same results")
    p.add_argument("--sections", metavar="NAME", nargs="+", choices=SECTIONS, default=list(SECTIONS),
                   help=f"run only these sections (default all: {' '.join(SECTIONS)})")
    add_param_options(p)
    p.set_defaults(run=run, summary=summary)


def run(args: argparse.Namespace) -> dict:
    from railhunt.analysis.paper.reproduce import reproduce

    if args.workers is not None and args.workers < 1:
        raise InputError("--workers", str(args.workers), "expected an integer >= 1")
    params = load_params_from_args(args)
    folder = out_dir(args)
    finished: list[str] = []
    args.interrupt_note = lambda: interrupt_note(folder / "sections", finished)
    log = (lambda s: None) if args.json else (lambda s: print(f"reproduce: {s}", file=sys.stderr, flush=True))
    sections = tuple(name for name in SECTIONS if name in args.sections)
    return reproduce(folder, quick=args.quick, params=params, log=log, sections=sections, workers=args.workers,
                     on_section=lambda name, sec: finished.append(name) if sec["status"] == "ok" else None)


def interrupt_note(folder: Path, finished: list[str]) -> str:
    """The line printed on Ctrl-C: which sections are complete, where the finished parts are kept."""
    kept = f"the finished sections ({', '.join(finished)}) and" if finished else "no section had finished;"
    return (f"interrupted; {kept} every finished part are kept in {folder}; run the same command to reuse them "
            "and continue")


def summary(result: dict) -> str:
    lines = [f"report: {result['report']}", f"html:   {result['html']}",
             f"elapsed: {result['elapsed_s']:.0f} s" + (" (quick)" if result.get("quick") else "")
             + f" on {result['workers']} worker(s); per section, seconds of computing summed over its parts:"]
    for name, s in result["sections"].items():
        lines.append(f"  {name:12s} {s['status']:7s} {s['elapsed_s']:7.0f} s  {s['message']}")
    h = result["headline"]
    lines.append(f"linear critical speed (km/h): {h['linear_critical_speed_kmh']}  mode: {h['mode']}")
    lines.append(f"Hopf / fold (km/h): {h['hopf_speed_kmh']} / {h['nonlinear_critical_speed_kmh']}")
    return "\n".join(lines)
