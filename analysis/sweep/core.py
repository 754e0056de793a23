"""Parameter sweeps on dask.distributed: any parameter grid x gyro modes x one analysis.

A sweep is a :class:`SweepDefinition`: an analysis name from :data:`ANALYSES`, one or more
parameter ranges ``NAME=START:STOP:N`` (the full cartesian grid, endpoints included), one or
more gyroscopic modes, and the base parameters.  :func:`run_sweep` runs every point of the
grid as one dask task -- on a ``LocalCluster`` of this machine by default (processes, one
thread each), or on an existing cluster given by its scheduler address -- and appends each
finished point to a JSON-lines results file as it completes.

The registry
------------
:data:`ANALYSES` is the one place that knows analysis names.  Each entry says which function
a worker calls (``fn(params, gyro) -> dict``) and which of its keys are reported under which
column name.  The analysis modules are imported lazily inside the worker.

The results file
----------------
Line 1 is a header ``{"format": "railhunt.sweep/1", "sweep": {definition}, ...}``; every
further line is one finished point, flat: ``{<parameter>: value, ..., "gyro": ..., "analysis":
..., <result columns>, "status": "finished"|"failed", "message": ..., "elapsed_s": ...}``.
Each line is flushed and fsynced before the next point is handled, so a killed sweep loses at
most the point being written (a partly written last line is dropped on resume).

Resume
------
Running the same definition again on the same file skips the points already in it (a point is
identified by :func:`point_key`: analysis + gyro + parameter values) and computes only the
rest, so every point appears exactly once.  A file that holds a different sweep raises
:class:`SweepResumeError` naming the file and the first difference; ``force=True`` replaces
it.  Failed points are kept as failed (the error is recorded); start afresh with ``force`` to
retry them.
"""
from __future__ import annotations

import hashlib
import importlib.util
import itertools
import json
import math
import os
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping, Sequence

from railhunt.analysis.io import DurableLines, run_metadata, to_jsonable
from railhunt.analysis.sweep.pool import TaskPool, one_line_error
from railhunt.model.errors import InputError
from railhunt.model.params import Params, with_params

__all__ = [
    "Analysis", "ANALYSES", "register_analysis", "ParamRange", "parse_param_spec", "SweepDefinition",
    "SweepPoint", "define_sweep", "point_key", "SweepStore", "SweepResumeError", "SweepResult", "run_sweep",
    "GYRO_MODES", "RESULTS_FILE",
]

_FORMAT = "railhunt.sweep/1"
RESULTS_FILE = "sweep_results.jsonl"
#: the vehicle model's gyroscopic options (railhunt.model.vehicle.GYRO_OPTIONS; repeated here
#: so that defining a sweep does not import CasADi)
GYRO_MODES = ("none", "x", "z", "both")
_RESERVED = ("gyro", "analysis", "status", "message", "elapsed_s")


# ---------------------------------------------------------------------- the registry
@dataclass(frozen=True)
class Analysis:
    """One analysis a sweep point can run.

    Parameters
    ----------
    name : str
        The ``--analysis`` name.
    fn : callable ``(params: Params, gyro: str) -> Mapping``
        Runs on a worker; must be picklable (a module-level function).
    columns : mapping ``{column: key of fn's result}``
        What is reported, under which name (a result's own ``status`` must be renamed, since
        ``status`` is the point's status).
    requires : str or None
        Module that must be importable for this analysis (checked before any work starts).
    description : str
        One line for ``--help``.
    notes : tuple of str
        Keys of fn's result (statuses) summarised as ``key=value, ...`` in the record's
        ``message`` when present, so a point without a speed says why; a result's own
        ``message`` comes first.
    """

    name: str
    fn: Callable[[Params, str], Mapping[str, Any]]
    columns: Mapping[str, str]
    requires: str | None = None
    description: str = ""
    notes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        clash = [c for c in self.columns if c in _RESERVED]
        if clash:
            raise ValueError(f"analysis {self.name!r}: columns {clash} clash with the point's own fields {_RESERVED}")


def _critical_speed(params: Params, gyro: str) -> Mapping[str, Any]:
    """Linear critical speed, exact Hopf point, l1 and unstable mode (railhunt.analysis.studies.linear)."""
    from railhunt.analysis.studies.linear import critical_speed

    return critical_speed(params, gyro)


def _fold_speed(params: Params, gyro: str) -> Mapping[str, Any]:
    """Nonlinear critical speed (fold of the periodic branch), railhunt.analysis.studies.continuation."""
    from railhunt.analysis.studies.continuation import fold_speed

    return fold_speed(params, gyro)


ANALYSES: dict[str, Analysis] = {}


def register_analysis(analysis: Analysis) -> None:
    """Add (or replace) an analysis in :data:`ANALYSES`."""
    ANALYSES[analysis.name] = analysis


register_analysis(Analysis(
    "linear", _critical_speed,
    {"linear_critical_speed_kmh": "linear_critical_speed_kmh", "hopf_speed_kmh": "hopf_speed_kmh",
     "frequency_hz": "frequency_hz", "first_lyapunov": "first_lyapunov", "mode": "mode"},
    notes=("crossing_status", "hopf_status", "criticality"),
    description="linear critical speed (eigenvalue crossing), exact Hopf point, l1, unstable mode"))
register_analysis(Analysis(
    "hopf", _critical_speed,
    {"hopf_speed_kmh": "hopf_speed_kmh", "frequency_hz": "frequency_hz", "first_lyapunov": "first_lyapunov"},
    notes=("crossing_status", "hopf_status", "criticality"),
    description="exact Hopf speed, frequency and first Lyapunov coefficient"))
register_analysis(Analysis(
    "fold", _fold_speed,
    {"nonlinear_critical_speed_kmh": "nonlinear_critical_speed_kmh", "hopf_speed_kmh": "hopf_speed_kmh",
     "fold_status": "fold_status", "precision_kmh": "precision_kmh"},
    notes=("status",),
    requires="railhunt.analysis.studies.continuation",
    description="nonlinear critical speed (fold of the periodic-orbit branch)"))


# ---------------------------------------------------------------------- the grid
@dataclass(frozen=True)
class ParamRange:
    """``n`` equally spaced values of parameter ``name`` from ``start`` to ``stop``, both included.

    Parameters
    ----------
    name : str
        Parameter name (see :func:`railhunt.model.params.param_names`).
    start, stop : float, SI units of the parameter
    n : int, >= 1
        Number of values; ``n = 1`` needs ``start == stop``.
    """

    name: str
    start: float
    stop: float
    n: int

    @property
    def values(self) -> list[float]:
        """The grid values; 12 significant digits drop last-bit noise so keys are stable."""
        if self.n == 1:
            return [self.start]
        step = (self.stop - self.start) / (self.n - 1)
        inner = [float(f"{self.start + i * step:.12g}") for i in range(1, self.n - 1)]
        return [self.start] + inner + [self.stop]

    def as_dict(self) -> dict[str, Any]:
        """``{"name", "start", "stop", "n"}``."""
        return {"name": self.name, "start": self.start, "stop": self.stop, "n": self.n}


_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
#: largest number of values of one axis, and of points of a whole sweep
MAX_POINTS = 10_000


def parse_param_spec(text: str) -> ParamRange:
    """Parse ``NAME=START:STOP:N`` (command-line ``--param``) into a :class:`ParamRange`.

    The name is checked by :func:`define_sweep` (with the values); here only the form.
    """
    def bad(why: str) -> InputError:
        return InputError("--param", text, why)

    if "=" not in text:
        raise bad("expected NAME=START:STOP:N")
    name, raw = (s.strip() for s in text.split("=", 1))
    if not name:
        raise bad("expected NAME=START:STOP:N with a parameter name")
    parts = [s.strip() for s in raw.split(":")]
    if len(parts) != 3:
        raise bad(f"expected START:STOP:N after '{name}=', got {len(parts)} field(s)")
    nums = []
    for label, s in zip(("START", "STOP"), parts[:2]):
        if not re.fullmatch(_NUMBER, s):
            raise bad(f"{label} must be a number, got {s!r}")
        nums.append(float(s))
    if not re.fullmatch(r"\+?\d+", parts[2]) or int(parts[2]) < 1:
        raise bad(f"N must be an integer >= 1, got {parts[2]!r}")
    n = int(parts[2])
    if n > MAX_POINTS:
        raise bad(f"N must be at most {MAX_POINTS:,} (a grid that size takes days per analysis), got {n:,}")
    if not all(math.isfinite(v) for v in nums):
        raise bad("START and STOP must be finite")
    if n == 1 and nums[0] != nums[1]:
        raise bad("N = 1 is a single value: give START == STOP")
    return ParamRange(name, nums[0], nums[1], n)


def point_key(analysis: str, gyro: str, parameters: Mapping[str, float]) -> str:
    """Stable identity of a sweep point: sha1 of the canonical JSON of analysis, gyro, parameters."""
    text = json.dumps({"analysis": analysis, "gyro": gyro, "parameters": dict(parameters)}, sort_keys=True)
    return hashlib.sha1(text.encode()).hexdigest()[:20]


@dataclass(frozen=True)
class SweepPoint:
    """One point of a sweep: the swept ``parameters`` (SI units), ``gyro``, ``analysis``, its ``key``
    and the full validated ``params``."""

    parameters: dict[str, float]
    gyro: str
    analysis: str
    key: str
    params: Params = field(repr=False)


@dataclass(frozen=True)
class SweepDefinition:
    """Everything that determines a sweep's results (stored in the results file's header).

    Build it with :func:`define_sweep`, which validates every point.

    Parameters
    ----------
    analysis : str
        Name in :data:`ANALYSES`.
    ranges : tuple of ParamRange
        The grid axes; the first varies slowest.
    gyros : tuple of str
        Gyroscopic modes (innermost loop).
    base : Params
        Parameters of every point apart from the swept ones.
    """

    analysis: str
    ranges: tuple[ParamRange, ...]
    gyros: tuple[str, ...]
    base: Params = field(repr=False)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready form (what is compared on resume), with the run identity of the base parameters
        (units, and the profiles by content: a profile edited in place is another sweep)."""
        from railhunt.analysis.run_identity import run_identity, run_key

        identity = run_identity(self.base)
        return {"analysis": self.analysis, "parameters": [r.as_dict() for r in self.ranges],
                "gyro": list(self.gyros), "base_parameters": self.base.as_dict(), "identity": identity,
                "run_key": run_key(identity)}

    @property
    def n_points(self) -> int:
        """Number of grid points times gyro modes."""
        return math.prod(r.n for r in self.ranges) * len(self.gyros)

    def points(self) -> Iterator[SweepPoint]:
        """The points in grid order (first range slowest, gyro fastest), each validated."""
        names = [r.name for r in self.ranges]
        spec = " ".join(f"{r.name}={r.start:.12g}:{r.stop:.12g}:{r.n}" for r in self.ranges)
        for combo in itertools.product(*(r.values for r in self.ranges)):
            values = dict(zip(names, combo))
            params = with_params(self.base, values, source=f"--param {spec}")
            for g in self.gyros:
                yield SweepPoint(values, g, self.analysis, point_key(self.analysis, g, values), params)


def define_sweep(analysis: str, ranges: Sequence[ParamRange | str], gyros: Sequence[str] = ("both",),
                 base: Params | None = None) -> SweepDefinition:
    """A validated sweep definition: a bad analysis, gyro, name or value raises InputError now.

    Parameters
    ----------
    analysis : str
        Name in :data:`ANALYSES`; its ``requires`` module must be importable.
    ranges : ParamRange or ``"NAME=START:STOP:N"`` strings
        At least one; each name at most once.
    gyros : str
        Modes from :data:`GYRO_MODES`; duplicates are dropped (order kept).
    base : Params, optional
        Default: the nominal parameters.
    """
    from railhunt.model.params import load_params

    if analysis not in ANALYSES:
        raise InputError("--analysis", analysis, f"unknown analysis; known: {', '.join(ANALYSES)}")
    req = ANALYSES[analysis].requires
    if req is not None and importlib.util.find_spec(req) is None:
        raise InputError("--analysis", analysis, f"not available in this build ({req} is missing)")
    rs = tuple(parse_param_spec(r) if isinstance(r, str) else r for r in ranges)
    if not rs:
        raise InputError("--param", None, "give at least one NAME=START:STOP:N")
    seen: set[str] = set()
    for r in rs:
        if r.name in seen:
            raise InputError("--param", r.name, "given more than once")
        seen.add(r.name)
    gs = tuple(dict.fromkeys(gyros))
    if not gs:
        raise InputError("--gyro", None, f"give at least one of {', '.join(GYRO_MODES)}")
    total = math.prod(r.n for r in rs) * len(gs)
    if total > MAX_POINTS:
        raise InputError("--param", None, f"the grid has {total:,} points (axes x gyro modes); at most "
                                          f"{MAX_POINTS:,}: use fewer values")
    for g in gs:
        if g not in GYRO_MODES:
            raise InputError("--gyro", g, f"expected one of {', '.join(GYRO_MODES)}")
    d = SweepDefinition(analysis, rs, gs, base if base is not None else load_params())
    # each value of each axis first, so the message names the one --param at fault ...
    for r in rs:
        for v in r.values:
            with_params(d.base, {r.name: v}, source=f"--param {r.name}={r.start:.12g}:{r.stop:.12g}:{r.n}")
    # ... then every combination (cross-parameter checks such as gauge > flange_back)
    for _ in d.points():
        pass
    return d


# ---------------------------------------------------------------------- the store
class SweepResumeError(InputError):
    """The results file holds another sweep, or is not a sweep file (one line, names the file)."""

    def __init__(self, path: Path, what: str) -> None:
        super().__init__(str(path), None, what)


def _first_difference(old: Any, new: Any, where: str = "") -> str | None:
    if isinstance(old, dict) and isinstance(new, dict):
        for k in list(old) + [k for k in new if k not in old]:
            if k not in old or k not in new:
                return f"{where}{k}: {'missing in the file' if k not in old else 'not in this sweep'}"
            d = _first_difference(old[k], new[k], f"{where}{k}.")
            if d:
                return d
        return None
    if isinstance(old, list) and isinstance(new, list) and len(old) == len(new):
        for i, (a, b) in enumerate(zip(old, new)):
            d = _first_difference(a, b, f"{where}{i}.")
            if d:
                return d
        return None
    return None if old == new else f"{where.rstrip('.')}: file has {old!r}, this sweep {new!r}"


class SweepStore:
    """A sweep's results on disk: JSON lines, header first (see the module docstring).

    Parameters
    ----------
    path : str or Path
        The ``.jsonl`` file; its folder is created when the sweep starts.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self._lines = DurableLines(self.path)

    def __repr__(self) -> str:
        return f"SweepStore({str(self.path)!r})"

    def read(self) -> tuple[dict[str, Any] | None, list[dict[str, Any]]]:
        """``(header or None, records)``; a partly written last line is dropped from the file."""
        lines = self._lines.read().splitlines()
        if not lines:
            return None, []
        try:
            header = json.loads(lines[0])
        except ValueError:
            header = None
        if not isinstance(header, dict) or header.get("format") != _FORMAT or "sweep" not in header:
            raise SweepResumeError(self.path, f"not a railhunt sweep file (expected a {_FORMAT} header on line 1)")
        records = []
        for i, line in enumerate(lines[1:], start=2):
            try:
                rec = json.loads(line)
            except ValueError as err:
                raise SweepResumeError(self.path, f"line {i} is not valid JSON ({err})") from None
            records.append(rec)
        return header, records

    def start(self, definition: SweepDefinition) -> None:
        """Write a new file holding only the header (replacing any old one atomically)."""
        meta = run_metadata(definition.base, {"sweep": definition.as_dict()})
        header = {"format": _FORMAT, "sweep": definition.as_dict(), "railhunt_version": meta["railhunt_version"],
                  "created_utc": meta["created_utc"], "versions": meta["versions"], "parameters": meta["parameters"]}
        self._lines.start(json.dumps(_jsonable(header)) + "\n")

    def append(self, record: Mapping[str, Any]) -> None:
        """Append one finished point and force it to disk."""
        self._lines.append(json.dumps(_jsonable(dict(record))))


def _jsonable(obj: Any) -> Any:
    return to_jsonable(obj)


# ---------------------------------------------------------------------- one point (on a worker)
def _run_point(analysis: Analysis, point: SweepPoint) -> dict[str, Any]:
    """Run one point; never raises (a failure becomes ``status="failed"`` with its message)."""
    t0 = time.perf_counter()
    record: dict[str, Any] = {**point.parameters, "gyro": point.gyro, "analysis": point.analysis}
    try:
        out = analysis.fn(point.params, point.gyro)
        if not isinstance(out, Mapping):
            raise TypeError(f"analysis {analysis.name!r} returned {type(out).__name__}, expected a mapping")
        missing = [k for k in analysis.columns.values() if k not in out]
        if missing:
            raise KeyError(f"analysis {analysis.name!r} result lacks {missing}")
        record.update({col: out[k] for col, k in analysis.columns.items()})
        notes = [str(out["message"])] if out.get("message") else []
        notes += [f"{k}={out[k]}" for k in analysis.notes if k in out]
        record.update(status="finished", message="; ".join(notes))
    except Exception as err:  # any failure of one point is recorded; the sweep goes on
        record.update({col: None for col in analysis.columns})
        record.update(status="failed", message=one_line_error(err))
    record["elapsed_s"] = time.perf_counter() - t0
    return _jsonable(record)


# ---------------------------------------------------------------------- the sweep
@dataclass(frozen=True)
class SweepResult:
    """Outcome of :func:`run_sweep`.

    Attributes
    ----------
    records : list of dict
        One flat record per point, in grid order (see the module docstring).
    definition : SweepDefinition
    path : Path or None
        The results file (None when run without one).
    n_points, n_computed, n_resumed, n_failed : int
        Grid size; points computed in this call; points read from the file; failed points.
    wall_s : float, s
        Wall time of this call (cluster start included).
    status : {"finished", "failed_points"}
        ``"failed_points"`` when at least one point failed (the others are complete).
    """

    records: list[dict[str, Any]]
    definition: SweepDefinition = field(repr=False)
    path: Path | None
    n_points: int
    n_computed: int
    n_resumed: int
    n_failed: int
    wall_s: float
    status: str

    def as_dict(self) -> dict[str, Any]:
        """``{"results": records, ...}`` with the counts and the file (JSON-ready)."""
        return {"results": self.records, "status": self.status, "analysis": self.definition.analysis,
                "parameters": [r.name for r in self.definition.ranges], "gyro": list(self.definition.gyros),
                "file": str(self.path) if self.path else None, "n_points": self.n_points,
                "n_computed": self.n_computed, "n_resumed": self.n_resumed, "n_failed": self.n_failed,
                "wall_s": self.wall_s}


def _record_key(rec: Mapping[str, Any], names: Sequence[str]) -> str | None:
    try:
        return point_key(rec["analysis"], rec["gyro"], {n: rec[n] for n in names})
    except KeyError:
        return None


def run_sweep(
    definition: SweepDefinition,
    path: str | os.PathLike[str] | None = None,
    *,
    client: Any = None,
    scheduler: str | None = None,
    n_workers: int | None = None,
    force: bool = False,
    progress_bar: bool | None = None,
    on_record: Callable[[dict[str, Any], int, int], None] | None = None,
) -> SweepResult:
    """Run (or resume) a sweep on dask.distributed, appending each finished point to ``path``.

    Parameters
    ----------
    definition : SweepDefinition
        From :func:`define_sweep`.
    path : str or Path, optional
        Results file (JSON lines).  Without it nothing is written and nothing can be resumed.
    client : distributed.Client, optional
        Use this client (it is left open); otherwise one is made from ``scheduler`` / ``n_workers``.
    scheduler : str, optional
        Address ``tcp://HOST:PORT`` of a running dask scheduler.  Default: a LocalCluster.
    n_workers : int, optional
        Workers of the LocalCluster (processes with one thread each; default: CPU count).
    force : bool
        Replace a results file that holds another sweep instead of raising.
    progress_bar : bool or None
        tqdm bar on stderr; None shows it when stderr is a terminal.
    on_record : callable ``(record, points_done, n_points)``, optional
        Called after each newly computed point is on disk; may raise (e.g. KeyboardInterrupt)
        to stop the sweep, whose finished points stay in the file.

    Returns
    -------
    SweepResult

    Raises
    ------
    SweepResumeError
        ``path`` holds another sweep (and not ``force``) or is not a sweep file.
    InputError
        Bad ``scheduler`` / ``n_workers``, or the scheduler cannot be reached.
    """
    t0 = time.perf_counter()
    pool = TaskPool(client=client, scheduler=scheduler, n_workers=n_workers, name="railhunt-sweep")
    analysis = ANALYSES[definition.analysis]
    names = [r.name for r in definition.ranges]
    points = list(definition.points())
    store = SweepStore(path) if path is not None else None

    done: dict[str, dict[str, Any]] = {}
    if store is not None:
        header, stored = store.read()
        if header is not None and not force:
            diff = _first_difference(header["sweep"], _jsonable(definition.as_dict()))
            if diff:
                raise SweepResumeError(store.path, f"holds a different sweep ({diff}); rerun with the same "
                                                   "arguments to resume, or --force to start afresh")
            wanted = {p.key for p in points}
            for rec in stored:
                k = _record_key(rec, names)
                if k in wanted and k not in done:
                    done[k] = rec
        else:
            store.start(definition)
    n_resumed = len(done)
    todo = [p for p in points if p.key not in done]

    from tqdm import tqdm

    show = sys.stderr.isatty() if progress_bar is None else progress_bar
    bar = tqdm(total=len(points), initial=n_resumed, desc=f"sweep {definition.analysis}", unit="pt",
               file=sys.stderr, disable=not show, dynamic_ncols=True)
    try:
        with pool:
            by_key = {p.key: p for p in todo}
            for p in todo:
                pool.submit(p.key, _run_point, analysis, p)
            for key, rec, err in pool:
                if err is not None:  # the task itself could not run (e.g. its worker died)
                    p = by_key[key]
                    rec = _jsonable({**p.parameters, "gyro": p.gyro, "analysis": p.analysis,
                                     **{c: None for c in analysis.columns}, "status": "failed",
                                     "message": one_line_error(err), "elapsed_s": None})
                done[_record_key(rec, names)] = rec
                if store is not None:
                    store.append(rec)
                bar.update(1)
                if on_record is not None:
                    on_record(rec, len(done), len(points))
    finally:
        bar.close()

    records = [done[p.key] for p in points]
    n_failed = sum(r.get("status") == "failed" for r in records)
    return SweepResult(records=records, definition=definition, path=store.path if store else None,
                       n_points=len(points), n_computed=len(points) - n_resumed, n_resumed=n_resumed,
                       n_failed=n_failed, wall_s=time.perf_counter() - t0,
                       status="failed_points" if n_failed else "finished")
