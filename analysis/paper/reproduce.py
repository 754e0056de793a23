"""The paper, reproduced: every table and figure recomputed by railhunt, beside the paper's values.

:func:`reproduce` runs the sections below and writes ``report.md`` and ``report.html``
(figures embedded) under ``out_dir``.  Sections are split into independent *parts* (a gyro
case, a table, a speed) that run on the workers of a
:class:`~railhunt.analysis.sweep.pool.TaskPool` -- a local dask cluster of ``workers``
processes, or this process alone with ``workers=1`` (the serial run; the same numbers).  Each
finished part is stored under ``sections/`` (with its figures) the moment it completes, and a
section as ``sections/<name>.json`` once all its parts are in; a rerun with the same options
reuses the stored parts, so an interrupted run loses only the parts that were running.

Sections (paper item -> railhunt computation; its parts):

* contact: the LMA/60E1 contact geometry and equivalent conicity (the paper's input data);
* linear: Figures 4-5 (real part and root locus of the critical mode, with/without gyro);
* tables23: Tables 2-3 and Figures 6-7 (linear critical speed vs k_px and c_sx); a part per table;
* conicity: stability map over equivalent conicity (beyond the paper; explains the mode);
* what_reproduces: which contact or equation assumption gives the paper's 541.5 / 631 km/h;
* figure8: the bifurcation diagram by periodic-orbit continuation and by True's ramp method;
  a part per gyro case;
* tables45: Tables 4-5 (v_b = Hopf speed, v_n = fold of the small cycles and, in the full run at every
  row, the paper's v_n: the fold of the large-amplitude branch; --quick: that one only at the nominal
  row, from figure8); a part per gyro case;
* simulations: Figures 9-15 (phase portraits, gyro x/z/none comparison, yaw moments) at the
  paper's speeds (600, 690 km/h) and at two speeds of railhunt's own diagram (one in --quick; after figure8's
  gyro-"none" part, whose Hopf speed they are taken from); a part per speed.

Compiled code and tables are shared through the disk caches: the time histories' compiled
right-hand sides (one per gyro option) are each built by one task before the simulation parts
start, so two workers never compile the same C (a cold build of one takes minutes, loading it
from the cache a second; the time histories then run 5x faster than on the SX virtual
machine); the workers keep the contact tables in the contact-table disk cache beside the
compiled code (:func:`~railhunt.analysis.sweep.pool.worker_env`), so a table is built once,
not once per worker.

The paper's tables use c_sx = 2.453e5 N s/m as nominal (Appendix 2 says 2.89e5); every
section uses 2.453e5 except where c_sx is varied.
"""
from __future__ import annotations

import json
import math
import time
import traceback
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np

from railhunt.analysis.io import to_jsonable, write_atomic
from railhunt.analysis.paper import data as paper
from railhunt.analysis.paper.report import Report, fmt
from railhunt.analysis.paper.what_reproduces import report_what_reproduces, what_reproduces
from railhunt.model.params import Params, load_params, with_param

__all__ = ["reproduce", "ReproduceOptions", "SECTIONS"]

SECTIONS = ("contact", "linear", "tables23", "conicity", "what_reproduces", "figure8", "tables45", "simulations")


@dataclass(frozen=True)
class ReproduceOptions:
    """Grids and run lengths; ``quick_set()`` gives the coarse set (``benchmarks/bench_reproduce.py`` times it).

    sweep_n : speeds of the eigenvalue sweep 100-500 km/h; table_values : "paper" (the paper's
    11 values) or "ends" (first, nominal, last); conicities : equivalent conicities of the map;
    continuation_vmax_kmh : km/h, end of the small-amplitude branch; brute_force : (vmin, vmax,
    step) km/h of the ramp; brute_force_t_settle : s per ramp speed (None: railhunt's default);
    brute_force_flange : the ramp on the flange contact of the continuation (RK4; up into flange hunting and
    down out of it) rather than on the rigid one-point tables (--quick);
    tables45_full : all three values per table row, each with the large-branch v_n (else the nominal
    row, whose large-branch v_n comes from figure8); sim_t_end : s of
    each time history; gyro_cases : of the linear and nonlinear sections; large_points_after_fold :
    points of Figure 8's unstable large branch traced past its fold; large_steps_max,
    large_trivial_tol : finest RK4 mesh (steps per period) of the large branch and the start
    orbit's accuracy it must reach (:class:`~railhunt.analysis.studies.diagram.DiagramSettings`;
    --quick: 800 steps and 1e-3, a fold located to the branch's step); own_speeds : which of
    :data:`OWN_SPEED_OFFSETS_KMH` (railhunt's Hopf speed + 25 / + 110 km/h) get time histories.
    """

    quick: bool = False
    sweep_n: int = 161
    table_values: str = "paper"
    conicities: tuple[float, ...] = (0.01, 0.02, 0.03, 0.045, 0.06, 0.1, 0.15, 0.2, 0.3, 0.4, 0.5)
    continuation_vmax_kmh: float = 450.0
    brute_force: tuple[float, float, float] = (250.0, 460.0, 10.0)
    brute_force_t_settle: float | None = None
    brute_force_flange: bool = True
    tables45_full: bool = True
    sim_t_end: float = 20.0
    gyro_cases: tuple[str, ...] = ("none", "both")
    large_points_after_fold: int = 8
    large_steps_max: int = 3200
    large_trivial_tol: float = 2e-4
    own_speeds: tuple[str, ...] = ("railhunt_above_hopf", "railhunt_high")

    @staticmethod
    def quick_set() -> "ReproduceOptions":
        return ReproduceOptions(quick=True, sweep_n=41, table_values="ends", conicities=(0.02, 0.1, 0.3),
                                continuation_vmax_kmh=340.0, brute_force=(280.0, 330.0, 10.0),
                                brute_force_t_settle=20.0, brute_force_flange=False, tables45_full=False,
                                sim_t_end=8.0,
                                large_points_after_fold=3, large_steps_max=800, large_trivial_tol=1e-3,
                                own_speeds=("railhunt_above_hopf",))

    def key(self) -> dict[str, Any]:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


def _paper_params(params: Params) -> Params:
    return with_param(params, "c_sx", paper.PAPER_NOMINAL["c_sx"])


#: contact model of the sections that reach the flange (Figure 8's large branch, Figures 9-15)
FLANGE_CONTACT = "elastic"
#: N/m per rail, lateral rail-head stiffness of those sections (3 fasteners of 1.5e7 N/m, docs/model.md): on
#: rigid rails the LMA/60E1 flange is climbed before a flange-contact cycle settles
FLANGE_RAIL_STIFFNESS = 4.5e7
#: the paper's "small" (0.5 mm, §2.3) and a "large" disturbance of y_w1 (mm) that reaches the flange
DISTURBANCES_MM = {"small": 0.5, "large": 6.0}
#: gyroscopic options of the time histories (Figures 11-13 compare x, z and none)
SIMULATION_GYROS = ("none", "x", "z", "both")
#: km/h, the time histories' speeds: the paper's two, and railhunt's own Hopf speed (gyro none) plus these
PAPER_SPEEDS_KMH = {"paper_600": 600.0, "paper_690": 690.0}
OWN_SPEED_OFFSETS_KMH = {"railhunt_above_hopf": 25.0, "railhunt_high": 110.0}
#: km/h, the Hopf speed assumed for the own speeds when Figure 8 has none
FALLBACK_HOPF_KMH = 300.0


def _flange_params(params: Params) -> Params:
    """The paper's parameters with the two-point contact through the flange on laterally flexible rails
    (the large-amplitude motions); a parameter file that already chose the elastic contact keeps its rails."""
    p = _paper_params(params)
    if p.get("model") == FLANGE_CONTACT:
        return p
    return with_param(with_param(p, "model", FLANGE_CONTACT), "rail_lateral_stiffness", FLANGE_RAIL_STIFFNESS)


@dataclass(frozen=True)
class _Context:
    """What a part needs, sent to the worker that computes it (it pickles): folder, options, parameters.

    ``log`` is the progress callable in the serial run; on a dask worker it is None (the parent
    reports each part as it finishes).
    """

    out: Path
    options: ReproduceOptions
    params: Params
    log: Callable[[str], None] | None = field(default=None, compare=False)

    def fig(self, name: str) -> Path:
        return self.out / "figures" / f"{name}.png"

    def say(self, text: str) -> None:
        if self.log is not None:
            self.log(text)


@dataclass(frozen=True)
class _Part:
    """One task: ``fn(context, *args) -> (result, figures)`` for part ``name`` of ``section`` ("" = the whole section).

    A part with ``inputs`` (tags of other parts) is called ``fn(context, *args, inputs={tag: stored part})``
    once those of them that this run plans have finished (computed now or reused).
    """

    section: str
    name: str
    fn: Callable[..., tuple[dict, dict]]
    args: tuple = ()
    after: tuple[str, ...] = ()      # tags of preparation tasks that must finish first
    inputs: tuple[str, ...] = ()     # tags of parts whose stored results the part reads
    priority: int | None = None      # start order on the workers (default: the section's, _PRIORITY)

    @property
    def tag(self) -> str:
        return f"{self.section}.{self.name}" if self.name else self.section

    @property
    def label(self) -> str:
        return f"{self.section} ({self.name})" if self.name else self.section


def _jsonable(obj: Any) -> Any:
    return json.loads(json.dumps(to_jsonable(obj), default=str))


def _compute(ctx: _Context, part: _Part, key: dict, given: dict[str, dict] | None = None,
             pending: tuple[str, ...] = (), *pending_results: dict) -> dict[str, Any]:
    """Run one part (on a worker or inline) and return what is stored for it; a failure is recorded, never raised.

    The part's inputs are the stored parts ``given`` (finished before it was submitted) and the results of the
    tasks ``pending``, in that order, ``pending_results``.
    """
    t0 = time.perf_counter()
    try:
        kw = {"inputs": {**(given or {}), **dict(zip(pending, pending_results))}} if part.inputs else {}
        result, figures = part.fn(ctx, *part.args, **kw)
        status, message = "ok", ""
    except Exception as err:  # one failed part must not lose the others
        result, figures = {}, {}
        status = "failed"
        message = f"{type(err).__name__}: {err}".splitlines()[0]
        write_atomic(ctx.out / "sections" / f"{part.tag}.traceback.txt", traceback.format_exc())
    return {"key": key, "status": status, "message": message, "elapsed_s": time.perf_counter() - t0,
            "result": _jsonable(result), "figures": {k: str(Path(v).relative_to(ctx.out)) for k, v in figures.items()}}


def _compiled_rk4(ctx: _Context, gyro: str) -> float:
    """Build (or load from the disk cache) the compiled right-hand side of the time histories; seconds spent."""
    from railhunt.analysis.studies import simulation
    from railhunt.analysis.vehicle_problem import vehicle_problem

    # the backend the RK4 time histories resolve to (their C loop runs over its compiled f)
    return vehicle_problem(_flange_params(ctx.params), gyro, backend=simulation.resolve_backend("auto", "rk4")).compile_s


def _merge(results: list[dict]) -> dict[str, Any]:
    """One section's result from its parts' (in the section's order): dicts joined, lists concatenated."""
    out: dict[str, Any] = {}
    for res in results:
        for k, v in res.items():
            if isinstance(v, dict) and isinstance(out.get(k), dict):
                out[k] = {**out[k], **v}
            elif isinstance(v, list) and isinstance(out.get(k), list):
                out[k] = out[k] + v
            else:
                out[k] = v
    return out


class _Store:
    """The stored parts and sections under ``out/sections`` (one JSON file each, written atomically)."""

    def __init__(self, out: Path, options: ReproduceOptions, params: Params, log: Callable[[str], None]):
        from railhunt.analysis.run_identity import run_identity

        self.out, self.log = out, log
        self.dir = out / "sections"
        # parameters with units and the profiles by content (an edited profile is not reused)
        self.identity = run_identity(params, None, {f"option {k}": v for k, v in options.key().items()})
        self.base_key = {"options": options.key(), "params": params.as_dict(), "identity": self.identity}

    def key(self, part: _Part) -> dict[str, Any]:
        return {**self.base_key, "part": _jsonable({"name": part.name, "args": part.args})}

    def path(self, part: _Part) -> Path:
        return self.dir / (f"{part.section}/{part.name}.json" if part.name else f"{part.section}.json")

    def reused(self, part: _Part) -> dict[str, Any] | None:
        """The stored part if it is of this run, finished and its figures are there; else None."""
        path = self.path(part)
        if not path.exists():
            return None
        try:
            stored = json.loads(path.read_text())
        except (OSError, ValueError) as err:  # a damaged file is recomputed, never fatal
            self.log(f"{part.label}: cannot read {path} ({err}); recomputing")
            return None
        if stored.get("key") == self.key(part) and stored.get("status") == "ok" and all(
                (self.out / f).exists() for f in stored.get("figures", {}).values()):
            self.log(f"{part.label}: reused from {path}")
            return stored
        from railhunt.analysis.run_identity import identity_difference

        why = identity_difference((stored.get("key") or {}).get("identity"), self.identity)
        if why:
            self.log(f"{part.label}: the stored part is of another run ({why}); recomputing")
        return None

    def put(self, part: _Part, stored: dict[str, Any]) -> None:
        path = self.path(part)
        path.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(path, json.dumps(stored))

    def section(self, name: str, parts: list[_Part], stored: dict[str, dict]) -> dict[str, Any]:
        """Write ``sections/<name>.json`` of a section with several parts, all stored; return it."""
        mine = [stored[p.tag] for p in parts]
        failed = [(p, s) for p, s in zip(parts, mine) if s["status"] != "ok"]
        sec = {"key": self.base_key, "status": "failed" if failed else "ok",
               "message": f"{failed[0][0].name}: {failed[0][1]['message']}" if failed else "",
               "elapsed_s": sum(s["elapsed_s"] for s in mine),
               "result": _merge([s["result"] for s in mine if s["status"] == "ok"]),
               "figures": {k: v for s in mine for k, v in s["figures"].items()},
               "parts": {p.name: {"status": s["status"], "elapsed_s": s["elapsed_s"], "message": s["message"]}
                         for p, s in zip(parts, mine)}}
        write_atomic(self.dir / f"{name}.json", json.dumps(sec))
        return sec


def _save_figure(fig: Any, path: Path, dpi: int) -> Path:
    """Write a matplotlib figure (tight bounding box) and close it."""
    import matplotlib.pyplot as plt

    fig.savefig(path, dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return path


# ------------------------------------------------------------------------------ parts
def _contact(ctx: _Context):
    from railhunt.analysis.plots.contact import plot_equivalent_conicity, plot_rolling_radius_difference, save
    from railhunt.analysis.vehicle_problem import contact_for
    from railhunt.model.contact_geometry import equivalent_conicity

    contact = contact_for(ctx.params)
    amps = np.arange(1.0, 10.0) * 1e-3
    eq = equivalent_conicity(contact.table, amps)
    figs = {"delta_r": ctx.fig("contact_delta_r"), "conicity": ctx.fig("contact_equivalent_conicity")}
    save(plot_rolling_radius_difference(contact.table), figs["delta_r"])
    save(plot_equivalent_conicity(amps, eq.klingel, harmonic=eq.harmonic), figs["conicity"])
    res = {"amplitude_mm": (amps * 1e3).tolist(), "equivalent_conicity": np.asarray(eq.klingel).tolist(),
           "harmonic": np.asarray(eq.harmonic).tolist(), "y_range_mm": [contact.y_min * 1e3, contact.y_max * 1e3],
           "jumps_mm": sorted({round(abs(j.y) * 1e3, 2) for j in contact.table.jumps})}
    return res, figs


def _linear(ctx: _Context):
    from railhunt.analysis.plots.linear import plot_real_part, plot_root_locus, save
    from railhunt.analysis.studies import linear
    from railhunt.analysis.vehicle_problem import vehicle_problem

    p = _paper_params(ctx.params)
    settings = linear.LinearSettings(100.0, 500.0, ctx.options.sweep_n)
    studies = [linear.study(vehicle_problem(p, g), settings) for g in ctx.options.gyro_cases]
    figs = {"fig4": ctx.fig("fig4_real_part"), "fig5": ctx.fig("fig5_root_locus")}
    save(plot_real_part(studies), figs["fig4"])
    save(plot_root_locus(studies), figs["fig5"])
    return {s.gyro: s.to_json() for s in studies}, figs


def _values(options: ReproduceOptions, table: dict) -> list[float]:
    vals = sorted(table)
    return vals if options.table_values == "paper" else [vals[0], vals[len(vals) // 2], vals[-1]]


#: Tables 2 and 3: varied parameter, the paper's table, the figure's file name
LINEAR_TABLES = {"table2": ("k_px", paper.TABLE2, "fig6_table2"), "table3": ("c_sx", paper.TABLE3, "fig7_table3")}


def _linear_table(ctx: _Context, name: str):
    """Table 2 or 3 read off the pseudo-arclength Hopf curve in its parameter (point-by-point fallback per row)."""
    from railhunt.analysis.paper.tables import tables_2_3
    from railhunt.analysis.plots.linear import plot_parameter_table, save

    par, table, fig_name = LINEAR_TABLES[name]
    tab = tables_2_3(_paper_params(ctx.params), gyros=("none", "both"), which=(par,),
                     values={par: _values(ctx.options, table)})[name]
    fig = ctx.fig(fig_name)
    save(plot_parameter_table(tab), fig)
    return {name: tab}, {name: fig}


def _conicity(ctx: _Context):
    from railhunt.analysis.plots.linear import plot_conicity_map, save
    from railhunt.analysis.studies.linear import conicity_map

    cm = conicity_map(_paper_params(ctx.params), conicities=list(ctx.options.conicities), gyros=("none", "both"))
    fig = ctx.fig("conicity_map")
    save(plot_conicity_map(cm), fig)
    return cm, {"map": fig}


def _what_reproduces(ctx: _Context):
    return what_reproduces(_paper_params(ctx.params), quick=ctx.options.quick, log=ctx.log), {}


def _figure8_large_settings(options: ReproduceOptions) -> Any:
    """The whole diagram's settings of Figure 8: the small branch to ``continuation_vmax_kmh``, the large one
    from a large disturbance at 600 km/h."""
    from railhunt.analysis.studies.continuation import ContinuationStudySettings
    from railhunt.analysis.studies.diagram import DiagramSettings

    small = ContinuationStudySettings(vmax_kmh=options.continuation_vmax_kmh)
    return DiagramSettings(small=small, large_speed_kmh=600.0, large_y0_mm=DISTURBANCES_MM["large"],
                           large_points_after_fold=options.large_points_after_fold,
                           large_steps_max=options.large_steps_max, large_trivial_tol=options.large_trivial_tol)


def _figure8_diagram(ctx: _Context, g: str):
    """Figure 8's continuation for one gyro case on the flange contact: the small branch and the large one."""
    from railhunt.analysis.commands.bifurcation import continuation_run

    folder = ctx.out / "figure8" / g
    folder.mkdir(parents=True, exist_ok=True)
    large = _figure8_large_settings(ctx.options)
    co = continuation_run(_flange_params(ctx.params), g, large.small, folder, large=large)
    return {"hopf_speed_kmh": {g: co.get("hopf_speed_kmh")},
            "nonlinear_critical_speed_kmh": {g: co.get("nonlinear_critical_speed_kmh")},
            "large_amplitude_fold_kmh": {g: co.get("large_amplitude_fold_kmh")},
            "large_fold_seed": {g: co.get("large_fold_seed")},
            "continuation": {g: {k: co.get(k) for k in ("hopf_speed_kmh", "nonlinear_critical_speed_kmh", "folds",
                                                         "status", "message", "branch_end", "elapsed_s",
                                                         "special_points", "n_points", "branch", "large_branch",
                                                         "large_amplitude_fold_kmh", "large_fold",
                                                         "neimark_sacker_kmh", "branches", "diagram")}}}, {}


def _figure8_ramp(ctx: _Context, g: str):
    """Figure 8's True's ramp for one gyro case: on the flange contact of the continuation (RK4 in C: up into
    flange hunting and back down out of it, brute_force.integration_method); --quick keeps the rigid tables, whose
    short ramp near the Hopf speed stops at the table's end above the Neimark-Sacker speed."""
    from railhunt.analysis.commands.bifurcation import brute_force_run
    from railhunt.analysis.studies.brute_force import STORE_FILE, BruteForceSettings
    from railhunt.analysis.studies.brute_force import integration_method as brute_force_method
    from railhunt.model.errors import InputError

    p_ramp = _flange_params(ctx.params) if ctx.options.brute_force_flange else _paper_params(ctx.params)
    vmin, vmax, step = ctx.options.brute_force
    folder = ctx.out / "figure8" / g
    folder.mkdir(parents=True, exist_ok=True)
    bf_kw = {} if ctx.options.brute_force_t_settle is None else {"t_settle": ctx.options.brute_force_t_settle}
    bf_settings = BruteForceSettings(vmin_kmh=vmin, vmax_kmh=vmax, step_kmh=step,
                                     method=brute_force_method(p_ramp), **bf_kw)
    try:  # continue an interrupted ramp of the same settings
        bf = brute_force_run(p_ramp, g, bf_settings, folder, resume=(folder / STORE_FILE).exists())
    except InputError:  # a stored ramp of other settings: start afresh
        for f in folder.glob("brute_force*"):
            f.unlink()
        bf = brute_force_run(p_ramp, g, bf_settings, folder)
    ramp_contact = f"the {FLANGE_CONTACT} contact, RK4" if ctx.options.brute_force_flange else "the rigid tables"
    return {"ramp_contact": {g: ramp_contact},
            "brute_force": {g: {k: bf.get(k) for k in ("hopf_speed_kmh", "nonlinear_critical_speed_kmh",
                                                        "hopf_bracket_kmh", "nonlinear_critical_bracket_kmh",
                                                        "status", "message", "elapsed_s", "branch")}}}, {}


def _input_result(inputs: dict[str, dict], tag: str) -> dict[str, Any]:
    """The result of the finished input part ``tag``; RuntimeError when it failed."""
    got = inputs[tag]
    if got.get("status") != "ok":
        raise RuntimeError(f"part {tag} failed: {got.get('message')}")
    return got["result"]


def _figure8(ctx: _Context, g: str, *, inputs: dict[str, dict]):
    """Figure 8 for one gyro case from its two parts: the continuation's branches and the ramp's points."""
    import matplotlib.pyplot as plt

    from railhunt.analysis.plots.bifurcation import plot_bifurcation

    co = _input_result(inputs, f"figure8.{g}.diagram")["continuation"][g]
    bf = _input_result(inputs, f"figure8.{g}.ramp")["brute_force"][g]
    fig, ax = plt.subplots(figsize=(7, 4.5))
    folds = list(co.get("folds") or []) + ([co["large_fold"]] if co.get("large_fold") else [])
    plot_bifurcation(continuation=co.get("branch"), brute_force=bf.get("branch"), ax=ax,
                     folds=folds, hopf_speed_kmh=co.get("hopf_speed_kmh"), large_amplitude=co.get("large_branch"),
                     title=f"Bifurcation diagram, gyro {g} (c_sx = 2.453e5 N s/m, {FLANGE_CONTACT} contact)")
    return {}, {f"fig8_{g}": _save_figure(fig, ctx.fig(f"fig8_bifurcation_{g}"), dpi=110)}


def _tables45(ctx: _Context, g: str, *, inputs: dict[str, dict] | None = None):
    """Tables 4-5 for one gyro case; the full set also gets the large-branch v_n at every row (on the flange
    contact, Figure 8's large-branch settings; --quick: the nominal row's comes from Figure 8 alone).

    The large fold at the nominal row, which seeds the rows' curves, is Figure 8's (``inputs``: its finished
    diagram part) when that diagram was computed with the same settings; else it is computed here.
    """
    from dataclasses import replace

    from railhunt.analysis.paper.tables import TABLE_C_SX_NOMINAL, large_table_settings, tables_4_5

    if not ctx.options.tables45_full:
        return tables_4_5(ctx.params, gyros=(g,), k_px_values=(1.37e7,), c_sx_values=(2.453e5,)), {}
    large = large_table_settings(ctx.options.continuation_vmax_kmh, large_steps_max=ctx.options.large_steps_max,
                                 large_trivial_tol=ctx.options.large_trivial_tol)
    seeds = None
    diagram = (inputs or {}).get(f"figure8.{g}.diagram")
    # the two settings differ only in how far the large branch is traced past its fold and upwards: the fold
    # of the downward trace, the seed, is the same
    beyond_fold = {"large_points_after_fold": large.large_points_after_fold, "large_vmax_kmh": large.large_vmax_kmh}
    same = replace(_figure8_large_settings(ctx.options), **beyond_fold) == large
    if (diagram is not None and diagram.get("status") == "ok" and same
            and float(_flange_params(ctx.params).get("c_sx")) == TABLE_C_SX_NOMINAL):
        seed = _get(diagram, "result", "large_fold_seed", g)
        seeds = {g: seed} if seed is not None and seed.get("fold") is not None else None
    return tables_4_5(ctx.params, gyros=(g,), large=True, large_settings=large, large_seeds=seeds), {}


def own_speeds_kmh(hopf_speed_kmh: float | None, tags: tuple[str, ...]) -> dict[str, float]:
    """km/h, the time histories' speeds ``tags`` of railhunt's own diagram: its Hopf speed (gyro none) plus the
    offsets :data:`OWN_SPEED_OFFSETS_KMH`."""
    base = float(hopf_speed_kmh) if hopf_speed_kmh else FALLBACK_HOPF_KMH
    return {tag: float(round(base + OWN_SPEED_OFFSETS_KMH[tag])) for tag in tags}


def _simulations(ctx: _Context, tag: str, v: float):
    """Figures 9-15 at one speed ``v`` km/h: the four gyro options from the small disturbance, and at the
    paper's speeds gyro none/both from the large one."""
    import matplotlib.pyplot as plt

    from railhunt.analysis.plots.simulation import plot_comparison, plot_phase_portrait, plot_yaw_moments
    from railhunt.analysis.studies import simulation
    from railhunt.analysis.vehicle_problem import vehicle_problem

    p = _flange_params(ctx.params)
    # RK4 (the paper's scheme; h = simulation.RK4_STEP) in C over the compiled right-hand side (about 5x the SX virtual
    # machine; built once per gyro option by _compiled_rk4 before the parts start): in flange contact CVODES
    # takes tiny steps
    settings = simulation.SimulationSettings(speed_kmh=v, y0_mm=DISTURBANCES_MM["small"], t_end=ctx.options.sim_t_end,
                                             method="rk4")
    backend = simulation.resolve_backend("auto", settings.method)
    sims = {g: simulation.study(vehicle_problem(p, g, backend=backend), settings) for g in SIMULATION_GYROS}
    # the paper's "large disturbance" (Figures 9-10, 14b, 15b: the large-amplitude cycle through the flange),
    # at the paper's speeds
    at_paper_speed = tag in PAPER_SPEEDS_KMH
    large = replace(settings, y0_mm=DISTURBANCES_MM["large"])
    big = {g: simulation.study(vehicle_problem(p, g, backend=backend), large) for g in ("none", "both")} \
        if at_paper_speed else sims
    res: dict[str, Any] = {tag: {g: s.to_json() for g, s in sims.items()}, "speeds_kmh": {tag: v}}
    if at_paper_speed:
        res[tag + "_large_disturbance"] = {g: s.to_json() for g, s in big.items()}
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, g in zip(axes, ("none", "both")):
        plot_phase_portrait(sims[g], "y_w1", ax=ax, label=f"y0 {DISTURBANCES_MM['small']:g} mm")
        if at_paper_speed:
            plot_phase_portrait(big[g], "y_w1", ax=ax, label=f"y0 {DISTURBANCES_MM['large']:g} mm")
        ax.set_title(f"{v:.0f} km/h, gyro {g}")
        ax.legend(fontsize=8)
    figs = {f"phase_{tag}": _save_figure(fig, ctx.fig(f"fig9_10_phase_{tag}"), dpi=100)}
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, state in zip(axes, ("y_w1", "psi_w1")):
        plot_comparison([sims["none"], sims["x"], sims["z"]], state, ax=ax)
        ax.set_title(f"{state} at {v:.0f} km/h: gyro none / x / z")
    figs[f"gyro_{tag}"] = _save_figure(fig, ctx.fig(f"fig11_13_gyro_{tag}"), dpi=100)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, run, what in ((axes[0], sims["both"], "small"), (axes[1], big["both"], "large" if at_paper_speed
                                                                  else "small")):
        plot_yaw_moments(run, ax=ax)
        ax.set_title(f"wheelset 1 at {v:.0f} km/h (gyro both), y0 {DISTURBANCES_MM[what]:g} mm", fontsize=9)
    figs[f"moments_{tag}"] = _save_figure(fig, ctx.fig(f"fig14_15_moments_{tag}"), dpi=100)
    return res, figs


def _plan(options: ReproduceOptions) -> dict[str, list[_Part]]:
    """Every section's parts, in the section's order (the own-speed time histories come after figure8)."""
    compile_tags = tuple(f"compile.{g}" for g in SIMULATION_GYROS)
    return {
        "contact": [_Part("contact", "", _contact)],
        "linear": [_Part("linear", "", _linear)],
        "tables23": [_Part("tables23", name, _linear_table, (name,)) for name in LINEAR_TABLES],
        "conicity": [_Part("conicity", "", _conicity)],
        "what_reproduces": [_Part("what_reproduces", "", _what_reproduces)],
        "figure8": [part for g in options.gyro_cases for part in (
            _Part("figure8", f"{g}.ramp", _figure8_ramp, (g,), priority=80),
            _Part("figure8", f"{g}.diagram", _figure8_diagram, (g,), priority=90),
            _Part("figure8", g, _figure8, (g,), inputs=(f"figure8.{g}.ramp", f"figure8.{g}.diagram"), priority=85))],
        "tables45": [_Part("tables45", g, _tables45, (g,),
                           inputs=(f"figure8.{g}.diagram",) if options.tables45_full else (), priority=85)
                     for g in ("both", "none")],
        "simulations": [_Part("simulations", tag, _simulations, (tag, v), after=compile_tags)
                        for tag, v in PAPER_SPEEDS_KMH.items()],
    }


#: start order on the workers, longest first (measured on --quick, 2 cores) so that the short ones fill the gaps
_PRIORITY = {"figure8": 80, "simulations": 70, "what_reproduces": 60, "conicity": 50, "tables45": 40,
             "tables23": 30, "linear": 20, "contact": 10}


# ------------------------------------------------------------------------------ the run
class _Run:
    """One reproduce run: which parts to compute, on which pool, and what is finished."""

    def __init__(self, pool: Any, ctx: _Context, store: _Store, plan: dict[str, list[_Part]],
                 say: Callable[[str], None], on_section: Callable[[str, dict], None] | None):
        self.pool, self.ctx, self.store, self.plan, self.say, self.on_section = pool, ctx, store, plan, say, on_section
        self.stored: dict[str, dict] = {}          # part tag -> stored part
        self.done: dict[str, dict[str, Any]] = {}  # section -> stored section
        self.by_tag = {p.tag: p for parts in plan.values() for p in parts}
        # parts per section, the own-speed time histories included before they are known
        self.n_expected = {name: len(parts) + (name == "simulations") * len(ctx.options.own_speeds)
                           for name, parts in plan.items()}
        self.n_parts = sum(self.n_expected.values())
        self.own_speeds_started = "simulations" not in plan
        self.compiling = False
        self.t0 = time.perf_counter()

    def start(self, part: _Part) -> None:
        """Reuse the stored part, or submit it (and, first, the compile tasks it waits for)."""
        self.by_tag[part.tag] = part
        again = self.store.reused(part)
        if again is not None:
            self.finished(part, again)
            return
        after = () if self.pool.inline else part.after
        if after and not self.compiling:
            self.compiling = True
            for g in SIMULATION_GYROS:  # each compiled right-hand side built once, by one task
                self.pool.submit(f"compile.{g}", _compiled_rk4, self.ctx, g, priority=_PRIORITY[part.section] + 5)
        planned = [t for t in part.inputs if t in self.by_tag]
        given = {t: self.stored[t] for t in planned if t in self.stored}
        pending = tuple(t for t in planned if t not in self.stored)
        priority = _PRIORITY[part.section] if part.priority is None else part.priority
        self.pool.submit(part.tag, _compute, self.ctx, part, self.store.key(part), given, pending, priority=priority,
                         after=after, inputs=pending)

    def finished(self, part: _Part, sec: dict[str, Any]) -> None:
        """Keep a finished part; store its section when complete; start the own-speed time histories when due."""
        self.stored[part.tag] = sec
        parts = [p for p in self.plan[part.section] if p.tag in self.stored]
        if len(parts) == self.n_expected[part.section]:
            self.done[part.section] = sec if not part.name else self.store.section(part.section, parts, self.stored)
            if self.on_section is not None:
                self.on_section(part.section, self.done[part.section])
        if part.tag == "figure8.none.diagram":
            self.start_own_speeds(_get(sec, "result", "hopf_speed_kmh", "none"))

    def start_own_speeds(self, hopf_kmh: float | None) -> None:
        """The time histories at railhunt's own speeds, from figure8's Hopf speed (gyro none)."""
        if self.own_speeds_started:
            return
        self.own_speeds_started = True
        after = self.plan["simulations"][0].after
        own = [_Part("simulations", tag, _simulations, (tag, v), after=after)
               for tag, v in own_speeds_kmh(hopf_kmh, self.ctx.options.own_speeds).items()]
        self.plan["simulations"] = self.plan["simulations"] + own
        for part in own:
            self.start(part)

    def run(self) -> None:
        from railhunt.analysis.sweep.pool import one_line_error

        for parts in list(self.plan.values()):
            for part in parts:
                self.start(part)
        if not self.own_speeds_started and "none.diagram" not in (p.name for p in self.plan.get("figure8", [])):
            # Figure 8 (gyro none) is not part of this run: its stored part if it is of this run, else the fallback
            stored = self.store.reused(_Part("figure8", "none.diagram", _figure8_diagram, ("none",)))
            self.start_own_speeds(_get(stored, "result", "hopf_speed_kmh", "none"))
        self.say(f"{self.n_parts - len(self.stored)} of {self.n_parts} parts to compute "
                 + ("in this process" if self.pool.inline else f"on {self.pool.n_workers} workers"))
        for tag, value, err in self.pool:
            if tag.startswith("compile."):
                if err is not None:  # the parts that need it fail with the same message
                    self.say(f"time histories' compiled right-hand side, gyro {tag[8:]}: {one_line_error(err)}")
                elif value > 1.0:
                    self.say(f"time histories' compiled right-hand side, gyro {tag[8:]}: built in {value:.0f} s")
                continue
            part = self.by_tag[tag]
            sec = value if err is None else {"key": self.store.key(part), "status": "failed",
                                             "message": one_line_error(err), "elapsed_s": 0.0, "result": {},
                                             "figures": {}}
            self.store.put(part, sec)
            self.say(f"{part.label}: {sec['status']} in {sec['elapsed_s']:.0f} s"
                     + (f" ({sec['message']})" if sec["status"] != "ok" else "")
                     + f" [{len(self.stored) + 1}/{self.n_parts} parts, {time.perf_counter() - self.t0:.0f} s]")
            self.finished(part, sec)


def reproduce(out_dir: str | Path, quick: bool = False, params: Params | None = None,
              log: Callable[[str], None] | None = None, sections: tuple[str, ...] = SECTIONS,
              workers: int | None = None, on_section: Callable[[str, dict], None] | None = None) -> dict[str, Any]:
    """Recompute the paper's Tables 2-5 and Figures 4-15 and write ``report.md``/``report.html``.

    Parameters
    ----------
    out_dir : folder for the report, ``figures/``, ``sections/`` and the per-section data.
    quick : coarse grids and short runs instead of the full set (:meth:`ReproduceOptions.quick_set`).
    params : base parameters (default: the nominal file); c_sx is set to the paper's 2.453e5.
    log : callable receiving one progress line per part event (default: silent).
    sections : which sections to run (default all).
    workers : worker processes of the local dask cluster (default: the number of cores); 1 runs
        every part in this process, one after another (the same results).
    on_section : called ``(name, stored section)`` as each section is complete (computed or reused).

    Returns
    -------
    dict with ``report`` (md path), ``html``, ``sections`` (name -> status, elapsed_s (s of
    computing, summed over its parts), message, parts), ``elapsed_s`` (s, wall), ``workers``,
    the headline numbers, ``status`` ("ok", or "failed" when a section failed: the command's exit
    status 1) and ``message`` (the failed sections and why).
    """
    from railhunt.analysis.sweep.pool import TaskPool

    t0 = time.perf_counter()
    out = Path(out_dir)
    for sub in ("sections", "figures"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    options = ReproduceOptions.quick_set() if quick else ReproduceOptions()
    params = params if params is not None else load_params()
    say = log or (lambda s: None)
    plan = {name: parts for name, parts in _plan(options).items() if name in sections}
    with TaskPool(n_workers=workers, inline=True, name="railhunt-reproduce") as pool:
        run = _Run(pool, _Context(out, options, params, log=say if pool.inline else None),
                   _Store(out, options, params, say), plan, say, on_section)
        run.run()
    done = {name: run.done[name] for name in SECTIONS if name in run.done}
    report, unwritten = _build_report(out, options, done)
    md, html_path = report.write(out)
    summary = {k: {"status": "failed" if k in unwritten else v["status"], "elapsed_s": v["elapsed_s"],
                   "message": f"report: {unwritten[k]}" if k in unwritten else v["message"],
                   **({"parts": v["parts"]} if "parts" in v else {})} for k, v in done.items()}
    failed = {k: v for k, v in summary.items() if v["status"] != "ok"}
    return {"report": str(md), "html": str(html_path), "quick": quick, "elapsed_s": time.perf_counter() - t0,
            "workers": pool.n_workers, "sections": summary, "headline": _headline(done),
            "status": "failed" if failed else "ok",
            "message": "; ".join(f"section {k} failed: {v['message']}" for k, v in failed.items())}


def _headline(done: dict[str, dict]) -> dict[str, Any]:
    lin = done.get("linear", {}).get("result", {})
    f8 = done.get("figure8", {}).get("result", {})
    return {
        "linear_critical_speed_kmh": {g: lin.get(g, {}).get("linear_critical_speed_kmh") for g in ("none", "both")},
        "mode": {g: lin.get(g, {}).get("mode") for g in ("none", "both")},
        "hopf_speed_kmh": f8.get("hopf_speed_kmh"),
        "nonlinear_critical_speed_kmh": f8.get("nonlinear_critical_speed_kmh"),
        "paper": paper.HEADLINE,
    }


def _cell_text(message: str, limit: int = 160) -> str:
    """A message short enough for a table cell: without its parenthetical explanations and, if still longer than
    ``limit`` characters, cut at a word with an ellipsis (the JSON keeps the whole message)."""
    import re

    text = re.sub(r"\s*\([^()]*\)", "", message).strip()
    if len(text) <= limit:
        return text
    return text[:limit].rsplit(" ", 1)[0].rstrip(",;:") + " ..."


def _get(d: Any, *keys, default=None):
    for k in keys:
        if not isinstance(d, dict) or k not in d:
            return default
        d = d[k]
    return d


def _build_report(out: Path, options: ReproduceOptions, done: dict[str, dict]) -> tuple[Report, dict[str, str]]:
    """The report of the finished sections, and ``{section: message}`` of those whose text could not be written."""
    rep = Report("railhunt reproduces: wheelset gyroscopic action and the hunting stability of a high-speed train", out)
    rep.paragraph(
        "Every number below was recomputed by railhunt" + (" with the coarse --quick grids" if options.quick else "")
        + ". The paper's values stand beside railhunt's; they are not targets and nothing was tuned to them. "
        "The paper's tables use c_sx = 2.453e5 N s/m as the nominal yaw-damper damping (Appendix 2 prints 2.89e5); "
        "railhunt does the same except where c_sx is varied.")
    rep.heading("Why railhunt's numbers differ from the paper's")
    rep.bullets([
        "Profile data: the paper's LMA wheel runs on a CHN60 rail whose head it does not give; railhunt uses 60E1 (UIC 60) "
        "canted 1:40, gauge 1435 mm, flange-back spacing 1353 mm. The resulting equivalent conicity is low (about 0.03 at 3 mm).",
        "Creep constants: the paper does not give E, nu, G or the friction coefficient; railhunt uses Kalker's tabulated "
        "coefficients from the exact Hertz ellipse with E = 2.1e11 Pa, nu = 0.28, mu = 0.3, scaled with the actual normal load.",
        "Corrected equations: railhunt builds every force from suspension elements (see docs/model.md for the 15 places "
        "where it departs from the printed Eqs. 1-15: missing stiffness in Eq. 3, the self-cancelling term in Eq. 11, swapped "
        "inertias, the 1/(2 cos) of Eq. 15, crossed contact-angle subscripts, the sign of h_ts, ...).",
        "Exact methods: linear critical speeds come from Brent on the largest real part and Newton on the augmented Hopf "
        "system (agreeing to 1e-9 km/h); nonlinear critical speeds from the fold of periodic orbits located by shooting "
        "and pseudo-arclength continuation, not from ramped simulations alone.",
        "The mode that goes unstable first: with this low conicity railhunt's vehicle loses stability in a car-body "
        "lateral/roll mode near 1.5 Hz (body hunting), not in bogie hunting. The conicity map shows that bogie hunting "
        "appears only at much higher conicities. The gyroscopic moments act on the wheelsets' yaw and roll and have little "
        "lever on a car-body mode, which is why railhunt's gyroscopic gain is a few km/h instead of 90 km/h.",
    ])
    writers = {"contact": lambda: _report_contact(rep, out, done.get("contact")),
               "linear": lambda: _report_linear(rep, out, done.get("linear")),
               "tables23": lambda: _report_tables23(rep, out, done.get("tables23")),
               "conicity": lambda: _report_conicity(rep, out, done.get("conicity")),
               "what_reproduces": lambda: report_what_reproduces(rep, done.get("what_reproduces")),
               "figure8": lambda: _report_figure8(rep, out, done.get("figure8"), done.get("linear")),
               "tables45": lambda: _report_tables45(rep, done.get("tables45"), done.get("figure8")),
               "simulations": lambda: _report_simulations(rep, out, done.get("simulations"), options)}
    failed: dict[str, str] = {}
    for name in SECTIONS:
        try:
            writers[name]()
        except Exception as err:  # one section's text must not lose the whole report
            failed[name] = f"{type(err).__name__}: {err}".splitlines()[0]
            rep.paragraph(f"The report of section {name} could not be written: {failed[name]} "
                          f"(its results are in sections/{name}.json).")
    return rep, failed


def _opened(rep: Report, heading: str, sec: dict | None, title: str) -> dict | None:
    """Start a report section: its heading, then its stored result, or None after a line saying it was not run or failed."""
    rep.heading(heading)
    if sec is None:
        rep.paragraph(f"{title}: not run.")
        return None
    if sec["status"] != "ok":
        rep.paragraph(f"{title}: FAILED — {sec['message']} (details in sections/*.traceback.txt).")
        return None
    return sec["result"]


def _figure(rep: Report, out: Path, sec: dict, key: str, caption: str) -> None:
    rel = sec.get("figures", {}).get(key)
    rep.figure(out / rel if rel else None, caption)


def _report_contact(rep, out, sec):
    res = _opened(rep, "Input: LMA wheel on 60E1 rail, contact geometry", sec, "Contact geometry")
    if res is None:
        return
    rep.table(["amplitude (mm)", "equivalent conicity (EN 15302)", "first harmonic"],
              [[a, c, h] for a, c, h in zip(res["amplitude_mm"], res["equivalent_conicity"], res["harmonic"])], digits=4)
    rep.paragraph(f"Contact tables over y_w = {res['y_range_mm'][0]:.1f} ... {res['y_range_mm'][1]:.1f} mm; "
                  f"contact-point jumps at ±{', ±'.join(str(j) for j in res['jumps_mm'])} mm.")
    _figure(rep, out, sec, "delta_r", "Rolling-radius difference of LMA on 60E1")
    _figure(rep, out, sec, "conicity", "Equivalent conicity vs amplitude")


def _report_linear(rep, out, sec):
    res = _opened(rep, "Linear stability (paper Section 3, Figures 4-5)", sec, "Linear stability")
    if res is None:
        return
    rows = []
    for g, paper_key in (("none", "without"), ("both", "with")):
        s = res.get(g, {})
        rows.append([g, s.get("linear_critical_speed_kmh"), _get(s, "hopf", "speed_kmh"), _get(s, "hopf", "frequency_hz"),
                     _get(s, "hopf", "first_lyapunov"), s.get("mode"), paper.HEADLINE["linear_critical_speed"][paper_key]])
    rep.table(["gyro", "linear critical speed (km/h)", "Newton Hopf (km/h)", "frequency (Hz)", "l1", "mode",
               "paper (km/h)"], rows, digits=2)
    _figure(rep, out, sec, "fig4", "Figure 4: real part of the critical mode vs speed")
    _figure(rep, out, sec, "fig5", "Figure 5: root locus of the critical mode")


def _report_tables23(rep, out, sec):
    res = _opened(rep, "Tables 2 and 3, Figures 6-7: linear critical speed vs k_px and c_sx", sec, "Tables 2-3")
    if res is None:
        return
    for name, par, unit, ptable in (("table2", "k_px", "N/m", paper.TABLE2), ("table3", "c_sx", "N s/m", paper.TABLE3)):
        tab = res[name]
        rows = []
        for row, value in zip(tab["rows"], tab["values"]):
            p_none, p_both = ptable.get(value, (None, None))
            rows.append([f"{value:.4g}", row.get("linear_none_kmh"), row.get("linear_both_kmh"), row.get("increase_kmh"),
                         p_none, p_both, None if p_none is None else p_both - p_none])
        rep.paragraph(f"Table {name[-1]} ({par} in {unit}):")
        rep.table([par, "railhunt without gyro", "railhunt with gyro", "railhunt increase", "paper without",
                   "paper with", "paper increase"], rows)
        _figure(rep, out, sec, name, f"Figure {'6' if name == 'table2' else '7'}: linear critical speed vs {par}")


def _report_conicity(rep, out, sec):
    res = _opened(rep, "Beyond the paper: stability map over equivalent conicity", sec, "Conicity map")
    if res is None:
        return
    rows = [[r.get("conicity"), r.get("gyro"), r.get("linear_critical_speed_kmh"), r.get("frequency_hz"), r.get("mode")]
            for r in res.get("rows", [])]
    rep.table(["conicity", "gyro", "critical speed (km/h)", "frequency (Hz)", "mode going unstable"], rows, digits=3)
    _figure(rep, out, sec, "map", "Linear critical speed vs equivalent conicity (conical contact), by mode")


def _report_figure8(rep, out, sec, linear=None):
    res = _opened(rep, "Nonlinear stability (paper Section 4, Figure 8)", sec, "Bifurcation diagram")
    if res is None:
        return
    lin = {g: _get(linear, "result", g, "linear_critical_speed_kmh") for g in ("none", "both")}
    linear_contact = _get(linear, "key", "params", "model")
    if linear_contact != FLANGE_CONTACT and all(isinstance(v, (int, float)) for v in lin.values()):
        here = {g: res["continuation"].get(g, {}).get("hopf_speed_kmh") for g in ("none", "both")}
        rep.paragraph(
            "Why the Hopf speeds here differ from the linear section's: that section (like the paper's Sections 2-3) "
            f"uses the parameter file's contact (contact.model = {linear_contact}), "
            f"{lin['none']:.2f} / {lin['both']:.2f} km/h without / with "
            f"gyro; this one the contact that reaches the flange, the quasi-elastic two-point contact on laterally "
            f"flexible rails, where the same vehicle loses stability at {fmt(here['none'], 2)} / "
            f"{fmt(here['both'], 2)} km/h.")
    rows = []
    for g, pk in (("none", "without"), ("both", "with")):
        co, bf = res["continuation"].get(g, {}), res["brute_force"].get(g, {})
        rows.append([g, co.get("hopf_speed_kmh"), co.get("nonlinear_critical_speed_kmh"), co.get("neimark_sacker_kmh"),
                     co.get("large_amplitude_fold_kmh"), bf.get("hopf_speed_kmh"),
                     bf.get("nonlinear_critical_speed_kmh"), paper.HEADLINE["hopf_speed_brute_force"][pk],
                     paper.HEADLINE["nonlinear_critical_speed"][pk]])
    rep.table(["gyro", "Hopf v_b, exact (km/h)", "fold of the small branch (km/h)", "Neimark-Sacker (km/h)",
               "v_n = fold of the large branch (km/h)", "v_b, ramp (km/h)", "v_n, ramp (km/h)", "paper v_b",
               "paper v_n"], rows, digits=2)
    for g in res["continuation"]:
        co = res["continuation"][g]
        d = co.get("diagram") or {}
        rep.paragraph(f"gyro {g}, whole diagram ({d.get('status', 'not run')}): {d.get('message', '')}")
        branches = co.get("branches") or []
        if branches:
            rep.table(["branch", "stability", "from (km/h)", "to (km/h)", "max |y_w1| (mm)", "largest multiplier"],
                      [[b["kind"], "stable" if b["stable"] else "unstable", b["speed_min_kmh"], b["speed_max_kmh"],
                        b["amplitude_max_mm"], b["max_multiplier"]] for b in branches], digits=3)
    rep.paragraph(
        "How to read this: railhunt finds a subcritical Hopf bifurcation whose unstable branch turns at a fold of "
        "cycles only a few thousandths of a km/h below the Hopf speed (amplitude about 0.1 mm), so v_n and v_b "
        "practically coincide; the stable small cycle (about 2 mm of y_w1) then grows with speed and loses stability "
        "at a Neimark-Sacker point, after which the motion grows to flange contact. Figure 8 is computed with the "
        "quasi-elastic two-point contact through the flange (contact.model = elastic): the large-amplitude "
        "(flange-contact) branch is looked for by a simulation from a 6 mm disturbance at the paper's 600 km/h and, "
        "when that settles on a cycle, traced by shooting through its fold, the nonlinear critical speed v_n in the "
        "paper's sense (the lowest speed of flange hunting). The lines below each diagram say what was found; where "
        "the simulation passes the contact's flange-climb limit (the other wheel lifts off: the whole axle load on "
        "the flange) there is no large-amplitude cycle in the model, and the paper's wide hysteresis (v_n about "
        "170 km/h below v_b) is not reproduced: that is the case on rigid rails. Here the rails are laterally "
        f"flexible ({FLANGE_RAIL_STIFFNESS:.3g} N/m per rail, in series with the contact), the flange-contact cycle "
        "exists, and its branch folds below the linear critical speed, as in the paper. True's ramp method agrees with "
        "the continuation on the stable branches: on the flange contact (the full run) its up ramp follows the small "
        "cycles, jumps to flange hunting above the Neimark-Sacker speed, and its down ramp stays in flange hunting "
        "to within a step of the large branch's fold and returns to rest there or a step lower: just below a fold of "
        "cycles, and near a Hopf point, the motion changes too slowly to be told from a cycle within a finite run "
        "(critical slowing down), so the ramp's v_b and v_n are biased by up to two steps - the exact methods do not "
        "have that limit.")
    for g in res["continuation"]:
        co = res["continuation"][g]
        sp = co.get("special_points") or []
        kinds = ", ".join(f"{s.get('kind')} at {s.get('speed_kmh', s.get('p', float('nan'))):.2f} km/h"
                          if isinstance(s.get('speed_kmh', s.get('p')), (int, float)) else str(s.get("kind")) for s in sp)
        rep.paragraph(f"gyro {g}: {co.get('message') or ''} Special points: {kinds or 'none'}. "
                      f"Ramp: {res['brute_force'][g].get('message') or ''}")
        ramp_on = (res.get("ramp_contact") or {}).get(g, "the rigid tables")
        _figure(rep, out, sec, f"fig8_{g}", f"Figure 8 (gyro {g}): continuation with the elastic contact (stable "
                                            f"solid, unstable dashed) and True's ramp method on {ramp_on} (markers)")


def _report_tables45(rep, sec, figure8=None):
    res = _opened(rep, "Tables 4 and 5: Hopf speed v_b and nonlinear critical speed v_n", sec, "Tables 4-5")
    if res is None:
        return
    # v_n in the paper's sense is the fold of the large-amplitude branch: in the full run every row has it
    # (v_n_large_kmh, the fold-of-cycles curve through the large branch's fold); otherwise the nominal row's
    # comes from Figure 8's whole diagram and the others are not computed
    large = _get(figure8, "result", "large_amplitude_fold_kmh", default={}) or {}
    nominal = {"k_px": paper.PAPER_NOMINAL.get("k_px"), "c_sx": paper.PAPER_NOMINAL.get("c_sx")}
    notes = []
    for name, par in (("table4", "k_px"), ("table5", "c_sx")):
        rows = []
        for r in res.get(name, []):
            at_nominal = nominal[par] is not None and math.isclose(float(r.get(par)), float(nominal[par]), rel_tol=1e-9)
            if "v_n_large_kmh" in r:
                v_large = r["v_n_large_kmh"]
                found = isinstance(v_large, (int, float)) and math.isfinite(v_large)
                if not found:
                    notes.append(f"Table {name[-1]}, {par} = {r.get(par):.4g}, gyro {r.get('gyro')}: "
                                 f"{r.get('large_note') or 'no value'}")
                cell = v_large if found else "none (see note)"
            else:
                v_large = large.get(r.get("gyro")) if at_nominal else None
                found = isinstance(v_large, (int, float)) and math.isfinite(v_large)
                cell = v_large if found else ("none found" if at_nominal and r.get("gyro") in large
                                              else "not computed")
            rows.append([f"{r.get(par):.4g}", r.get("gyro"), r.get("v_b_kmh"), r.get("v_n_kmh"), cell,
                         r.get("paper_v_b_kmh"), r.get("paper_v_n_kmh"), r.get("status")])
        rep.paragraph(f"Table {name[-1]} ({par}):")
        rep.table([par, "gyro", "railhunt v_b", "railhunt v_n, fold of the small branch",
                   "railhunt v_n, fold of the large branch", "paper v_b", "paper v_n", "status"], rows, digits=2)
    full = any("v_n_large_kmh" in r for name in ("table4", "table5") for r in res.get(name, []))
    rep.paragraph(
        "Which v_n is the paper's: the paper's nonlinear critical speed (Tables 4-5) is the lowest speed of the "
        "large-amplitude (flange-contact) hunting branch, so it corresponds to the column \"fold of the large "
        "branch\". The column \"fold of the small branch\" is the fold of the unstable small cycles born at the "
        "subcritical Hopf point (rigid contact tables, 200 RK4 steps per period): a fold of cycles too, but only a few "
        "thousandths of a km/h below v_b, so it is not the paper's v_n. "
        + ("The large-branch fold of every row is the curve of folds of cycles in (speed, k_px) or (speed, c_sx) "
           "through the large branch's fold at the nominal row (the whole diagram's large branch on the "
           f"quasi-elastic flange contact with laterally flexible rails, {FLANGE_RAIL_STIFFNESS:.3g} N/m per rail), "
           "read by Newton at the row's value on the fold's RK4 mesh; a row the curve does not give says why."
           if full else
           "Only the nominal row's large-branch fold is computed here (from Figure 8); the full run reads every "
           "row off the curve of folds of cycles through it.")
        + " v_b here is the Hopf speed of the rigid contact tables.")
    for n in notes:
        rep.paragraph(n)


def _report_simulations(rep, out, sec, options: ReproduceOptions):
    res = _opened(rep, "Time histories (paper Figures 9-15)", sec, "Simulations")
    if res is None:
        return
    full = ReproduceOptions()
    paper_kmh = " and ".join(f"{v:g}" for v in PAPER_SPEEDS_KMH.values())
    own = " / + ".join(f"{OWN_SPEED_OFFSETS_KMH[t]:g}" for t in options.own_speeds)
    left_out = [f"+ {OWN_SPEED_OFFSETS_KMH[t]:g}" for t in full.own_speeds if t not in options.own_speeds]
    note = (f" (the --quick set: the full run also at {', '.join(left_out) or 'the same'} km/h, {full.sim_t_end:g} s "
            "each)") if options.quick else ""
    from railhunt.analysis.studies.simulation import RK4_STEP

    rep.paragraph(f"Each run lasts {options.sim_t_end:g} s (RK4, h = {RK4_STEP:g} s), at the paper's {paper_kmh} km/h and "
                  f"at railhunt's Hopf speed (gyro none, Figure 8) + {own} km/h{note}.")
    rows = []
    for tag, v in res["speeds_kmh"].items():
        for suffix in ("", "_large_disturbance"):
            for g, s in res.get(tag + suffix, {}).items():
                rows.append([f"{v:.0f}", g, s.get("y0_mm"), s.get("state"), s.get("amplitude_mm"), s.get("frequency_hz"),
                             s.get("status"), _cell_text(s.get("message") or "")])
    rep.table(["speed (km/h)", "gyro", "y0 (mm)", "state", "max |y_w1| (mm)", "frequency (Hz)", "run", "message"], rows,
              digits=2)
    for tag, v in res["speeds_kmh"].items():
        _figure(rep, out, sec, f"phase_{tag}", f"Figures 9-10: phase portrait y_w1 vs dy_w1/dt at {v:.0f} km/h")
        _figure(rep, out, sec, f"gyro_{tag}", f"Figures 11-13: gyro x / z / none at {v:.0f} km/h")
        _figure(rep, out, sec, f"moments_{tag}", f"Figures 14-15: gyroscopic moment about z and total yaw moment, {v:.0f} km/h")
