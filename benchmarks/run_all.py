"""Run every benchmark script and write ``benchmarks/RESULTS.md``.

    python3 benchmarks/run_all.py [--quick] [--only NAME ...] [--out benchmarks/RESULTS.md]

Each script runs in its own process, one after the other (never two at once: they would
time each other).  The file holds, for the date and machine of this run (CPU count and
model, load average at the start and the end: on a shared machine the absolute times carry
the load of the other users, the ratios measured inside one script much less):

* the figures of issue 14's table, read from the scripts' outputs;
* the last line of every script (its ratio), its wall time and its exit status;
* every script's whole output.

``--quick`` skips the scripts that take minutes (the cold C compile, the brute-force ramp,
the nonlinear diagram, the sweep and both reproductions); their rows say "not run".
Children get ``OPENBLAS_NUM_THREADS=1`` unless it is set, as the CLI does for itself.
"""
from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

HERE = Path(__file__).resolve().parent


@dataclass
class Job:
    """One benchmark script run: ``argv`` after the script name, ``long`` if it takes minutes."""
    name: str
    script: str
    argv: list[str] = field(default_factory=list)
    long: bool = False
    timeout_s: float = 1800.0


def jobs(cold_cache: str) -> list[Job]:
    """Every script of this folder (``cold_cache``: an empty folder for the cold compile)."""
    return [
        Job("codegen_cold", "bench_codegen.py", ["--cache-dir", cold_cache], long=True),
        Job("codegen", "bench_codegen.py"),
        Job("rhs_profile", "bench_rhs_profile.py"),
        Job("linear", "bench_linear.py"),
        Job("blas_threads", "bench_blas_threads.py"),
        Job("contact_tables", "bench_contact_tables.py"),
        Job("vehicle_contact", "bench_vehicle_contact.py"),
        Job("continuation_core", "bench_continuation_core.py"),
        Job("trace_overhead", "bench_trace_overhead.py"),
        Job("shooting_cost", "shooting_cost.py"),
        Job("bifurcation", "bench_bifurcation.py", long=True),
        Job("brute_force", "bench_brute_force.py", ["--steps", "5", "1", "--sub", "290", "330"], long=True,
            timeout_s=3600.0),
        Job("diagram", "bench_diagram.py", long=True),
        Job("sweep", "bench_sweep.py", long=True),
        Job("reproduce_quick", "bench_reproduce.py", ["--quick"], long=True),
        Job("reproduce", "bench_reproduce.py", long=True, timeout_s=3600.0),
    ]


@dataclass
class Outcome:
    job: Job
    status: str  # "ok", "exit N", "timeout", "not run"
    wall_s: float = 0.0
    output: str = ""

    @property
    def last_line(self) -> str:
        lines = [ln for ln in self.output.strip().splitlines() if ln.strip()]
        return lines[-1].strip() if lines else ""


def run(job: Job, env: dict[str, str]) -> Outcome:
    """Run one script; its stdout and stderr together."""
    print(f"[run_all] {job.name}: {job.script} {' '.join(job.argv)}", flush=True)
    t0 = time.perf_counter()
    try:
        proc = subprocess.run([sys.executable, str(HERE / job.script), *job.argv], env=env, cwd=HERE.parent,
                              capture_output=True, text=True, timeout=job.timeout_s)
    except subprocess.TimeoutExpired as err:
        out = (err.stdout or b"").decode() if isinstance(err.stdout, bytes) else (err.stdout or "")
        return Outcome(job, "timeout", time.perf_counter() - t0, out)
    wall = time.perf_counter() - t0
    out = proc.stdout + ("\n" + proc.stderr if proc.returncode and proc.stderr else "")
    status = "ok" if proc.returncode == 0 else f"exit {proc.returncode}"
    print(f"[run_all]   {status} in {wall:.0f} s: {Outcome(job, status, wall, out).last_line}", flush=True)
    return Outcome(job, status, wall, out)


def grab(outcomes: dict[str, Outcome], name: str, pattern: str, fmt: str = "{}") -> str:
    """``fmt`` filled with the groups of ``pattern`` in the output of ``name``, or why not."""
    o = outcomes.get(name)
    if o is None or o.status == "not run":
        return "not run"
    m = re.search(pattern, o.output, re.MULTILINE)
    if not m:
        return f"not found ({o.status})"
    return fmt.format(*m.groups())


def figures(o: dict[str, Outcome]) -> list[tuple[str, str, str]]:
    """Rows (quantity, this run, goal) of issue 14's table."""
    row_d = r"^\(d\) SX VM inside CasADi \(map\)\s+([\d.]+)\s+([\d.]+)"
    row_e = r"^\(e\) C inside CasADi \(map\)\s+([\d.]+)\s+([\d.]+)"

    def per_call(column: int) -> str:
        sx, c = grab(o, "codegen", row_d), grab(o, "codegen", row_e)
        if sx.startswith("not") or c.startswith("not"):
            return sx
        a = float(re.search(row_d, o["codegen"].output, re.MULTILINE).group(column))
        b = float(re.search(row_e, o["codegen"].output, re.MULTILINE).group(column))
        return f"{a:.1f} / {b:.1f} µs, {a / b:.1f}×"

    sweep = grab(o, "sweep", r"scaling 2 workers / 1 worker: warm ([\d.]+)x \(CPU-share corrected ([\d.]+)x\)",
                 "{}× (CPU-share corrected {}×)")
    return [
        ("f per call: SX VM (inside CasADi) / compiled C", per_call(1), "≥ 10×"),
        ("df/dx per call: SX VM / compiled C", per_call(2), "≥ 10×"),
        ("f: a compiled function of f's shape doing nothing, in the same map (CasADi's floor) and the bound it sets",
         grab(o, "codegen", r"floor of \(e\) for f: .* map ([\d.]+) us per call, so SX VM \(map\) / C \(map\) "
                            r"<= ([\d.]+)x", "{} µs per call: f's ratio ≤ {}×"), "—"),
        ("compiled f: instructions per call (callgrind), CasADi's B-spline lookups -> railhunt's piecewise "
         "polynomials (share of f inside the lookups)",
         grab(o, "rhs_profile", r"^tables\s+casadi\s+\d+\s+\d+\s+\d+\s+(\d+)\s+\d+\s+([\d.]+).*\n"
                                r"tables\s+pp\s+\d+\s+\d+\s+\d+\s+(\d+)\s+\d+\s+([\d.]+).*\n"
                                r"elastic\s+casadi\s+\d+\s+\d+\s+\d+\s+(\d+)\s+\d+\s+([\d.]+).*\n"
                                r"elastic\s+pp\s+\d+\s+\d+\s+\d+\s+(\d+)\s+\d+\s+([\d.]+)",
              "rigid {0} -> {2} Ir ({1} -> {3}); elastic {4} -> {6} Ir ({5} -> {7})"), "—"),
        ("compiling the vehicle C, cold", grab(o, "codegen_cold", r"^compiled : .*\(built in ([\d.]+) s\)", "{} s"), "≤ 15 s"),
        ("building the vehicle in a new process, empty / warm disk cache (incl. imports)",
         grab(o, "linear", r"vehicle build in a new process: empty disk cache ([\d.]+) s, warm ([\d.]+) s",
              "{} s / {} s"), "≤ 0.3 s warm"),
        ("cold `railhunt linear --json`, empty / warm disk cache",
         grab(o, "linear", r"cold `railhunt linear --json` \(subprocess\): empty disk cache ([\d.]+) s, warm ([\d.]+) s",
              "{} s / {} s"), "≤ 1.5 s warm"),
        ("same, OpenBLAS 1 thread / 2 threads (best of 3, alternating)",
         grab(o, "blas_threads", r"OPENBLAS_NUM_THREADS=1: ([\d.]+) s\nOPENBLAS_NUM_THREADS=\d+: ([\d.]+) s",
              "{} s / {} s"), "—"),
        ("warm linear critical speed + exact Hopf + l1",
         grab(o, "linear", r"median of \d+\): ([\d.]+) s \(min ([\d.]+)\)", "{} s (min {})"), "≤ 0.05 s"),
        ("full `railhunt reproduce`", grab(o, "reproduce", r"exit status (\d+), ([\d.]+) s wall", "{1} s (exit {0})"),
         "≤ 180 s"),
        ("`railhunt reproduce --quick`",
         grab(o, "reproduce_quick", r"exit status (\d+), ([\d.]+) s wall", "{1} s (exit {0})"), "≤ 60 s"),
        ("sweep, 2 workers / 1 worker", sweep, "≥ 1.8×"),
    ]


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def git_head() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=HERE, capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def report(outcomes: list[Outcome], started: str, load0: tuple[float, ...], quick: bool, env: dict[str, str],
           cold: str) -> str:
    by_name = {x.job.name: x for x in outcomes}
    load1 = os.getloadavg()
    lines = [
        "# Benchmark results",
        "",
        f"Generated by `{' '.join(['python3 benchmarks/run_all.py', *sys.argv[1:]])}` at commit {git_head()}, "
        f"started {started}.",
        "",
        f"Machine: {os.cpu_count()} CPUs ({cpu_model()}), Python {platform.python_version()}, "
        f"OPENBLAS_NUM_THREADS={env.get('OPENBLAS_NUM_THREADS')}. Load average (1/5/15 min) at the start "
        f"{'/'.join(f'{v:.2f}' for v in load0)}, at the end {'/'.join(f'{v:.2f}' for v in load1)}.",
        "",
        "**The machine was shared with other engineers' jobs during this run**: absolute times carry their load "
        "and are upper bounds for a quiet machine; the ratios measured inside one script (alternating repeats, "
        "best of N) are the figures to compare.",
        "",
        "## Issue 14's figures",
        "",
        "| quantity | this run | goal |",
        "|---|---|---|",
    ]
    lines += [f"| {q} | {v} | {g} |" for q, v, g in figures(by_name)]
    lines += ["", "## Every script: its last line (the ratio)", "",
              "| script | arguments | status | wall | last line |", "|---|---|---|---|---|"]
    for x in outcomes:
        wall = f"{x.wall_s:.0f} s" if x.status != "not run" else ""
        argv = " ".join(x.job.argv).replace(cold, "(empty cache)")
        lines.append(f"| {x.job.script} | {argv or '—'} | {x.status} | {wall} | "
                     f"{x.last_line.replace('|', '/') if x.status != 'not run' else ''} |")
    notes = HERE / "NOTES.md"
    if notes.is_file():
        lines += ["", notes.read_text().strip()]
    lines += ["", "## Whole outputs", ""]
    for x in outcomes:
        if x.status == "not run":
            continue
        argv = " ".join(x.job.argv).replace(cold, "(empty cache)")
        lines += [f"### {x.job.name}: `{x.job.script} {argv}`", "", "```",
                  re.sub(r"/tmp/[^\s)]*", "<tmp>", x.output.strip()), "```", ""]
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="skip the scripts that take minutes")
    ap.add_argument("--only", nargs="+", metavar="NAME", help="run only these jobs (names as in jobs())")
    ap.add_argument("--skip", nargs="+", default=[], metavar="NAME", help="do not run these jobs")
    ap.add_argument("--out", default=str(HERE / "RESULTS.md"))
    a = ap.parse_args()
    env = dict(os.environ)
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    started = dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="railhunt-cold-") as cold:
        todo = jobs(cold)
        outcomes = [Outcome(job, "not run") for job in todo]
        for i, job in enumerate(todo):
            skip = (a.quick and job.long) or (a.only is not None and job.name not in a.only) or job.name in a.skip
            if not skip:
                outcomes[i] = run(job, env)
                # after every script, so that an interrupted run keeps what it measured
                Path(a.out).write_text(report(outcomes, started, load0, a.quick, env, cold))
    Path(a.out).write_text(report(outcomes, started, load0, a.quick, env, cold))
    print(f"[run_all] wrote {a.out}")
    return 0 if all(x.status in ("ok", "not run") for x in outcomes) else 1


if __name__ == "__main__":
    sys.exit(main())
