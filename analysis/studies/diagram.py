"""The whole bifurcation diagram of the vehicle: every branch, the small and the large-amplitude one.

:func:`study` joins three computations on one vehicle set-up:

1. the centred equilibrium and its Hopf point, and the periodic branch born there
   (:func:`railhunt.analysis.studies.continuation.study`): unstable small cycles down to the
   fold of cycles, the stable small branch up to its Neimark-Sacker point and beyond;
2. a large-amplitude (flange-contact) cycle found by time integration: the vehicle is
   disturbed by ``large_y0_mm`` of ``y_w1`` at ``large_speed_kmh`` and simulated for
   ``large_settle_s`` (:func:`railhunt.analysis.studies.simulation.study`); when ``y_w1``
   settles on a cycle larger than every cycle of the small branch, its end state and period
   start the shooting (:func:`railhunt.continuation.switching.start_from_orbit`);
3. the large-amplitude branch traced from that orbit by pseudo-arclength continuation in
   both senses of the speed: down through its fold (the lowest speed at which flange hunting
   persists: ``large_amplitude_fold_kmh``, the paper's v_n) and up to ``vmax_kmh``.

Branches are reported as a list of segments of one stability (:data:`BRANCH_KINDS`):
``equilibrium`` (stable below the Hopf speed, unstable above), ``small_amplitude`` and
``large_amplitude`` periodic orbits, each with its speed range, amplitude range (max |y_w1|,
mm) and largest nontrivial Floquet multiplier modulus.

Why a simulation and not branch switching: on this vehicle the small branch loses stability
at a Neimark-Sacker point (a torus), not at a fold or branch point of cycles that would
connect it to the large branch, so no generic switch leads there; a settled simulation is
the one general way onto a branch that is not connected to a computed one.  When the
simulation does not settle on a cycle (it stops on a derailment criterion or at the
contact's flange-climb limit, or still grows), the large branch is reported missing with
that reason; it is never guessed.

Speeds are km/h at the interface, m/s inside; amplitudes are mm at the interface.
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace
from typing import Any, Callable

import numpy as np

from railhunt.analysis.studies import continuation as small_study
from railhunt.analysis.studies.continuation import ContinuationStudySettings
from railhunt.analysis.vehicle_problem import VehicleSetup
from railhunt.model.errors import InputError

__all__ = ["DiagramSettings", "DiagramResult", "study", "branch_segments", "BRANCH_KINDS", "LARGE_COLUMNS"]

BRANCH_KINDS = ("equilibrium", "small_amplitude", "large_amplitude")
#: columns of the large branch's rows (as the small branch's, plus which trace found the point)
LARGE_COLUMNS = small_study.BRANCH_COLUMNS + ("trace",)


@dataclass(frozen=True)
class DiagramSettings:
    """The whole diagram (all fields have defaults).

    Parameters
    ----------
    small : ContinuationStudySettings
        The branch from the Hopf point (its ``vmax_kmh`` is also the upper bound of the
        large branch).
    large_speed_kmh : float, km/h
        Speed of the simulation that looks for a large-amplitude cycle (the paper's
        Figures 9-10 are at 600 and 690 km/h).
    large_y0_mm : float, mm
        Lateral disturbance of wheelset 1 for that simulation (large enough to reach the
        flange: the paper's "large disturbance").
    large_settle_s : float, s
        Simulated time; the last ``min(8 s, large_settle_s / 2)`` are classified.
    large_steps : int
        First RK4 step count per period tried for the large branch's shooting (flange contact
        is stiffer than the tread, so it needs more than the small branch's ``small.steps``).
        The count is doubled, up to ``large_steps_max``, until the shot start orbit's trivial
        Floquet multiplier lies within ``large_trivial_tol`` of 1 (the accuracy of every
        multiplier and of the fold's location rests on it).
    large_steps_max : int
        Largest RK4 step count per period of the large branch.
    large_trivial_tol : float
        ``|mu_trivial - 1|`` the start orbit must reach; a fifth of the continuation's gate
        (1e-3), since along the branch the error varies by several times (LMA/60E1 with flexible
        rails at 600 km/h: 7.4e-4 / 1.2e-4 / 5.3e-5 with 800 / 1600 / 3200 steps; 1600 kept the
        whole branch and its fold below the gate).
    large_ds : float
        First pseudo-arclength step of the large branch (scaled units as ``small.ds``).  The
        start is a converged orbit far from any bifurcation, so it starts long: 0.4 instead of
        0.1 took 28 instead of 34 points to the same fold (280.3256 km/h, LMA/60E1, gyro none).
    large_ds_max : float
        Largest pseudo-arclength step of the large branch (scaled units as ``small.ds_max``;
        the flange-contact branch is flat in amplitude, so it takes longer steps).
    large_min_ratio : float
        The settled cycle counts as large when its amplitude exceeds this times the largest
        amplitude of the small branch (else it is the small cycle again).
    large_max_steps : int
        Continuation steps of each of the two traces of the large branch.
    large_points_after_fold : int
        Points of the unstable large branch traced past its fold (the downward trace stops then).
    large_vmax_kmh : float, km/h
        Upper speed bound of the large branch (the paper's Figure 8 ends at 750 km/h).
    """

    small: ContinuationStudySettings = field(default_factory=ContinuationStudySettings)
    large_speed_kmh: float = 600.0
    large_y0_mm: float = 6.0
    large_settle_s: float = 12.0
    large_steps: int = 800
    large_steps_max: int = 3200
    large_trivial_tol: float = 2e-4
    large_ds: float = 0.4
    large_ds_max: float = 2.0
    large_min_ratio: float = 1.5
    large_max_steps: int = 60
    large_points_after_fold: int = 8
    large_vmax_kmh: float = 750.0

    def __post_init__(self) -> None:
        if not isinstance(self.small, ContinuationStudySettings):
            raise InputError("small", None, f"must be ContinuationStudySettings, got {type(self.small).__name__}")
        for name in ("large_speed_kmh", "large_settle_s", "large_min_ratio", "large_vmax_kmh"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError("--" + name.replace("_", "-"), None, f"must be a positive finite number, got {v!r}")
        if not (isinstance(self.large_y0_mm, (int, float)) and math.isfinite(self.large_y0_mm)):
            raise InputError("--large-y0", None, f"must be a finite displacement in mm, got {self.large_y0_mm!r}")
        for name in ("large_trivial_tol", "large_ds", "large_ds_max"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(name, None, f"must be a positive finite number, got {v!r}")
        if not (isinstance(self.large_steps_max, int) and self.large_steps_max >= self.large_steps):
            raise InputError("large_steps_max", None, f"must be an integer >= large_steps ({self.large_steps!r}), "
                                                      f"got {self.large_steps_max!r}")
        for name in ("large_steps", "large_max_steps", "large_points_after_fold"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise InputError("--" + name.replace("_", "-"), None, f"must be an integer >= 1, got {v!r}")
        if not self.small.speed_min_kmh < self.large_speed_kmh < self.large_vmax_kmh:
            raise InputError("--large-speed", None, f"must lie in ({self.small.speed_min_kmh!r}, "
                                                    f"{self.large_vmax_kmh!r}) km/h (the large branch's bounds), "
                                                    f"got {self.large_speed_kmh!r}")

    def to_json(self) -> dict[str, Any]:
        """The settings as plain values."""
        return asdict(self)


@dataclass(frozen=True)
class DiagramResult:
    """Every branch of the vehicle's bifurcation diagram.

    Attributes
    ----------
    gyro : str
    status : {"ok", "no_large_cycle", "large_start_failed", "no_large_fold", "small_failed"}
    message : str
    linear_critical_speed_kmh : float, km/h
        The Hopf speed of the centred equilibrium (first eigenvalue crossing).
    hopf_speed_kmh, small_fold_kmh, neimark_sacker_kmh : float, km/h
        Hopf point, fold of the small branch, first Neimark-Sacker point on it (NaN if none).
    large_amplitude_fold_kmh : float, km/h
        Fold of the large-amplitude branch: the lowest speed of flange hunting (NaN if none).
    large_fold : dict or None
        ``speed_kmh, amplitude_mm, period_s, frequency_hz, status, precision_kmh,
        multipliers`` (moduli, largest first) at that fold.
    large_fold_seed : dict or None
        That fold with its orbit and mesh (:func:`large_fold_seed`): seeds the fold's curves in a second
        parameter.
    branches : list of dict
        Segments of one stability: ``kind`` (:data:`BRANCH_KINDS`), ``stable``,
        ``speed_min_kmh``, ``speed_max_kmh``, ``amplitude_min_mm``, ``amplitude_max_mm``,
        ``max_multiplier`` (largest nontrivial modulus; NaN for the equilibrium), ``n_points``.
    large_start : dict
        The simulation that found the large cycle: ``speed_kmh``, ``state``, ``amplitude_mm``,
        ``frequency_hz``, ``status``, ``message``; and the shooting's ``status``/``message``.
    small : dict
        The small branch's result (:meth:`~railhunt.analysis.studies.continuation.ContinuationResult.to_json`).
    large_rows : list of dict
        Points of the large branch (:data:`LARGE_COLUMNS`), both traces, in branch order (from the end of the downward trace).
    timings : dict of float, s
    elapsed_s : float, s
    settings : DiagramSettings
    """

    gyro: str
    status: str
    message: str
    linear_critical_speed_kmh: float
    hopf_speed_kmh: float
    small_fold_kmh: float
    neimark_sacker_kmh: float
    large_amplitude_fold_kmh: float = math.nan
    large_fold: dict[str, Any] | None = None
    large_fold_seed: dict[str, Any] | None = field(default=None, repr=False)
    branches: list[dict[str, Any]] = field(default_factory=list)
    large_start: dict[str, Any] = field(default_factory=dict)
    small: dict[str, Any] = field(default_factory=dict, repr=False)
    large_rows: list[dict[str, Any]] = field(default_factory=list, repr=False)
    timings: dict[str, float] = field(default_factory=dict)
    elapsed_s: float = 0.0
    settings: DiagramSettings = field(default_factory=DiagramSettings, repr=False)

    def to_json(self) -> dict[str, Any]:
        """The result with the large branch as columns (``large_points``) and the settings."""
        out = {k: getattr(self, k) for k in self.__dataclass_fields__ if k not in ("large_rows", "settings")}
        out["large_points"] = {c: [r.get(c) for r in self.large_rows] for c in LARGE_COLUMNS}
        out["options"] = self.settings.to_json()
        return out


# ---------------------------------------------------------------------------- branches
def branch_segments(kind: str, rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Split branch rows (in branch order) into segments of one stability.

    Parameters
    ----------
    kind : str
        One of :data:`BRANCH_KINDS` (periodic kinds).
    rows : list of dict
        With ``speed_kmh``, ``amplitude_mm``, ``stable``, ``max_multiplier``.

    Returns
    -------
    list of dict
        As :attr:`DiagramResult.branches`.
    """
    out: list[dict[str, Any]] = []
    start = 0
    for i in range(1, len(rows) + 1):
        if i == len(rows) or bool(rows[i]["stable"]) != bool(rows[start]["stable"]):
            seg = rows[start:i]
            v = [r["speed_kmh"] for r in seg]
            a = [r["amplitude_mm"] for r in seg]
            out.append({"kind": kind, "stable": bool(seg[0]["stable"]), "speed_min_kmh": float(min(v)),
                        "speed_max_kmh": float(max(v)), "amplitude_min_mm": float(min(a)),
                        "amplitude_max_mm": float(max(a)),
                        "max_multiplier": float(max(r["max_multiplier"] for r in seg)), "n_points": len(seg)})
            start = i
    return out


def _equilibrium_segments(hopf_kmh: float, o: ContinuationStudySettings) -> list[dict[str, Any]]:
    common = {"kind": "equilibrium", "amplitude_min_mm": 0.0, "amplitude_max_mm": 0.0,
              "max_multiplier": math.nan, "n_points": 0}
    if not math.isfinite(hopf_kmh):
        return []
    return [{**common, "stable": True, "speed_min_kmh": o.speed_min_kmh, "speed_max_kmh": hopf_kmh},
            {**common, "stable": False, "speed_min_kmh": hopf_kmh, "speed_max_kmh": o.vmax_kmh}]


def _first(special: list[dict[str, Any]], kind: str) -> float:
    v = [s["speed_kmh"] for s in special if s["kind"] == kind and s["status"] != "guess"]
    return float(min(v)) if v else math.nan


# ---------------------------------------------------------------------------- large branch
def _large_cycle(setup: VehicleSetup, o: DiagramSettings, small_max_mm: float) -> tuple[Any, dict[str, Any]]:
    """Simulate from a large disturbance; the settled large cycle's (x_end, period) or None, and the record."""
    from railhunt.analysis.studies import simulation

    # fixed-step RK4 (the paper's scheme, h = simulation.RK4_STEP): in flange contact CVODES takes tiny steps (measured on a
    # loaded 2-core machine: 12 s at 600 km/h from 6 mm on LMA/60E1 unfinished after 15 min of wall time)
    # no derailment stop: the question is whether the model has the cycle; how close it comes to derailing is
    # reported (``derailment``), not used to cut the run short (the flange-climb limit still ends it)
    sim_settings = simulation.SimulationSettings(speed_kmh=o.large_speed_kmh, y0_mm=o.large_y0_mm,
                                                 t_end=o.large_settle_s, dt_out=0.002, method="rk4",
                                                 derail_time_s=None)
    sim = simulation.study(setup, sim_settings)
    rec = {"speed_kmh": o.large_speed_kmh, "y0_mm": o.large_y0_mm, "t_end_s": o.large_settle_s,
           "state": sim.state, "amplitude_mm": sim.amplitude_mm, "frequency_hz": sim.frequency_hz,
           "status": sim.status, "message": sim.message or sim.classification,
           "derailment": sim.to_json()["derailment"]}
    if sim.status != "finished":
        rec["why"] = f"the simulation at {o.large_speed_kmh:g} km/h from y_w1 = {o.large_y0_mm:g} mm {sim.status}: {sim.message}"
        return None, rec
    if sim.state != "periodic":
        rec["why"] = (f"the simulation at {o.large_speed_kmh:g} km/h from y_w1 = {o.large_y0_mm:g} mm did not settle "
                      f"on a cycle in {o.large_settle_s:g} s ({sim.state}: {sim.classification})")
        return None, rec
    if not sim.amplitude_mm > o.large_min_ratio * small_max_mm:
        rec["why"] = (f"the simulation at {o.large_speed_kmh:g} km/h settled on a cycle of {sim.amplitude_mm:.3g} mm, "
                      f"not larger than {o.large_min_ratio:g} x the small branch's {small_max_mm:.3g} mm: no "
                      "large-amplitude cycle from this disturbance")
        return None, rec
    return (sim.x_end, 1.0 / sim.frequency_hz), rec


def _large_steps(setup: VehicleSetup, x_end: np.ndarray, period: float, p: np.ndarray, o: DiagramSettings
                 ) -> tuple[int | None, list[dict[str, Any]], tuple[np.ndarray, float]]:
    """RK4 steps per period for the large branch, every try (steps, status, trivial error, message), and the
    last converged orbit's (x0, period) (the simulated ones if none converged).

    Shoots the simulated cycle with ``o.large_steps`` steps, doubling up to ``o.large_steps_max``
    until the orbit's trivial multiplier is within ``o.large_trivial_tol`` of 1; None if no count does.
    """
    from railhunt.continuation import ShootingSettings, find_periodic_orbit

    tries: list[dict[str, Any]] = []
    steps = o.large_steps
    while steps <= o.large_steps_max:
        shoot = ShootingSettings(segments=o.small.segments, tol=o.small.tol, max_iterations=20, flow=setup.flow(steps),
                                 chord=True)
        orbit = find_periodic_orbit(setup.problem, x_end, period, p, shoot)
        err = float(orbit.floquet.trivial_error) if orbit.floquet is not None else math.nan
        tries.append({"steps_per_period": steps, "status": orbit.status, "trivial_error": err,
                      "message": orbit.message or f"|mu_trivial - 1| = {err:.3g} with {steps} steps per period"})
        if orbit.converged:  # the finer shot, or the trace, starts from this orbit
            x_end, period = orbit.x0, orbit.period
            if err <= o.large_trivial_tol:
                return steps, tries, (x_end, period)
        steps *= 2
    return None, tries, (x_end, period)


def _trace_large(setup: VehicleSetup, x_end: np.ndarray, period: float, o: DiagramSettings,
                 on_point: Callable[[dict[str, Any]], None] | None, progress: bool, t0: float
                 ) -> dict[str, Any]:
    """Shoot the large cycle and trace it down (through the fold) and up; rows, folds and messages."""
    from railhunt.continuation.switching import start_from_orbit

    p = setup.p(o.large_speed_kmh)
    out: dict[str, Any] = {"rows": [], "folds": [], "traces": {}, "start": {}}
    steps, tries, (x_end, period) = _large_steps(setup, x_end, period, p, o)
    out["steps"] = {"steps_per_period": steps, "tries": tries}
    if steps is None:
        out["start"] = {"status": "not_converged", "message": "; ".join(t["message"] for t in tries)}
        return out
    # Newton-chord: at 1600 steps a Jacobian of the flow costs about 12 residuals (measured on LMA/60E1)
    up = replace(o.small, steps=steps, chord=True, max_steps=o.large_max_steps, y_bound_fraction=1.0,
                 stop_after_fold=False, vmax_kmh=o.large_vmax_kmh, ds=min(o.large_ds, o.large_ds_max),
                 ds_max=o.large_ds_max)
    # downwards the branch folds (v_n) and comes back unstable: followed for large_points_after_fold points
    down = replace(up, stop_after_fold=True, points_after_fold=o.large_points_after_fold)
    shoot = small_study._shooting(setup, up)
    for label, direction in (("down", -1), ("up", 1)):
        large = down if label == "down" else up
        start = start_from_orbit(setup.problem, x_end, period, p, "speed", shoot, direction=direction)
        out["start"] = {"status": start.status, "message": start.message}
        if not start.converged:
            return out
        x_end, period = start.orbit.x0, start.orbit.period  # the second trace starts from the exact orbit

        def tagged(row: dict[str, Any], label: str = label) -> None:
            row["trace"] = label
            if on_point is not None:
                on_point(row)

        tb = small_study._trace_branch(setup, None, large, on_point=tagged, progress=progress, t0=t0, start=start)
        # branch order: the downward trace reversed (its far end first), then the upward one without the
        # start point both traces share
        out["rows"] = tb["rows"][::-1] if label == "down" else out["rows"] + tb["rows"][1:]
        out["traces"][label] = {"status": tb["status"], "message": tb["message"], "n_points": len(tb["rows"])}
        if tb.get("branch") is not None:
            out["folds"] += _fold_rows(setup, tb, label)
            if label == "down":
                out["fold_refinement"] = _refine_fold_mesh(setup, tb, down, o, out["folds"])
    return out


def _fold_rows(setup: VehicleSetup, traced: dict[str, Any], label: str) -> list[dict[str, Any]]:
    """The folds of a traced branch as rows, with the trace's label and the six largest multiplier moduli."""
    rows = []
    for fold, sp in zip(small_study._fold_dicts(setup, traced["branch"], traced["flow"]),
                        traced["branch"].special("fold")):
        moduli = np.sort(np.abs(np.asarray(sp.multipliers)))[::-1] if sp.multipliers is not None else []
        rows.append({**fold, "trace": label, "multipliers": [float(m) for m in moduli[:6]]})
    return rows


def _refine_fold_mesh(setup: VehicleSetup, traced: dict[str, Any], down: ContinuationStudySettings,
                      o: DiagramSettings, folds: list[dict[str, Any]]) -> dict[str, Any]:
    """Locate the large branch's lowest fold again on twice the RK4 mesh when its Floquet data failed the gate.

    The step count is chosen at the start orbit (``large_speed_kmh``), and the trivial multiplier's
    error grows towards the fold (LMA/60E1 with flexible rails: 1.2e-4 at 600 km/h, 1.8e-3 at the fold
    with 1600 steps).  The branch is shot again on ``2 steps`` at its last point before the fold
    and traced through it; the fold found there replaces the coarse one in ``folds`` (in place) when
    it is located (:data:`~railhunt.continuation.events.LOCATED`).  Returns a record (steps, status,
    message, the coarse fold's speed and status).
    """
    from railhunt.continuation.events import LOCATED
    from railhunt.continuation.switching import start_from_orbit

    mine = [f for f in folds if f["trace"] == "down" and f["status"] != "guess"]
    if not mine:
        return {"status": "no_fold"}
    coarse = min(mine, key=lambda f: f["speed_kmh"])
    steps = 2 * down.steps
    record = {"steps_per_period": steps, "coarse_speed_kmh": coarse["speed_kmh"], "coarse_status": coarse["status"]}
    if coarse["status"] in LOCATED:
        return {**record, "status": "not_needed"}
    if steps > o.large_steps_max:
        return {**record, "status": "skipped", "message": f"{steps} steps per period exceed large_steps_max"}
    branch = traced["branch"]
    before = max(0, coarse["index"] - 1)
    # half the coarse trace's step there: two or three fine points reach the fold
    ds = float(branch.ds[min(before + 1, len(branch.ds) - 1)]) / 2
    fine = replace(down, steps=steps, ds=min(down.ds_max, max(down.ds_min, ds)), points_after_fold=1)
    shoot = small_study._shooting(setup, fine)
    p = setup.problem.p0.copy()
    p[setup.problem.index("speed")] = float(branch.p[before])
    start = start_from_orbit(setup.problem, branch.x0[before], float(branch.period[before]), p, "speed", shoot,
                             direction=-1)
    if not start.converged:
        return {**record, "status": "start_failed", "message": start.message}
    tb = small_study._trace_branch(setup, None, fine, start=start)
    found = [f for f in _fold_rows(setup, tb, "down") if f["status"] in LOCATED] if tb.get("branch") else []
    if not found:
        return {**record, "status": "no_fold", "message": tb.get("message", "")}
    best = min(found, key=lambda f: f["speed_kmh"])
    best["message"] = "; ".join(m for m in (best["message"], f"located on {steps} RK4 steps per period (the "
                                            f"{down.steps}-step fold at {coarse['speed_kmh']:.3f} km/h was "
                                            f"{coarse['status']}: {coarse['message']})") if m)
    folds[folds.index(coarse)] = best
    return {**record, "status": "refined", "speed_kmh": best["speed_kmh"], "fold_status": best["status"],
            "n_points": len(tb["rows"])}


# ---------------------------------------------------------------------------- study
def large_fold_seed(large: dict[str, Any]) -> dict[str, Any]:
    """The lowest fold of a traced large branch (:func:`_trace_large`) with its orbit and mesh: what seeds a
    curve of such folds in a second parameter (Tables 4-5).

    Returns ``fold`` (the fold row, ``x0`` (n,) as a list, ``period_s``, ``speed_kmh``, ``amplitude_mm``,
    ``status``, ``precision_kmh``, ...; None when the trace has no fold), ``steps`` (RK4 steps per period of
    the mesh the fold was located on: the refinement's when it re-located this fold, else the branch's),
    ``branch_steps``, ``refinement``.
    """
    branch_steps = large["steps"]["steps_per_period"] if large.get("steps") else None
    refinement = large.get("fold_refinement")
    folds = [f for f in large.get("folds", []) if f["status"] != "guess"]
    out: dict[str, Any] = {"fold": None, "steps": None, "branch_steps": branch_steps, "refinement": refinement}
    if not folds:
        return out
    fold = min(folds, key=lambda f: f["speed_kmh"])
    refined = (refinement is not None and refinement.get("status") == "refined"
               and fold["speed_kmh"] == refinement.get("speed_kmh"))
    fold = {**fold, "x0": np.asarray(fold["x0"], float).tolist()}
    return {**out, "fold": fold, "steps": refinement["steps_per_period"] if refined else branch_steps}


def study(setup: VehicleSetup, settings: DiagramSettings = DiagramSettings(), *,
          on_point: Callable[[str, dict[str, Any]], None] | None = None, progress: bool = False) -> DiagramResult:
    """Every branch of the vehicle's bifurcation diagram (module docstring).

    Parameters
    ----------
    setup : VehicleSetup
        From :func:`railhunt.analysis.studies.continuation.vehicle_for` (backend of
        ``settings.small.flow``).
    settings : DiagramSettings
    on_point : callable ``(branch_kind, row)``, optional
        Called with every branch point as it is found (``"small_amplitude"`` or
        ``"large_amplitude"``, and the row).
    progress : bool
        tqdm bars on stderr.

    Returns
    -------
    DiagramResult
        KeyboardInterrupt propagates; every point handed to ``on_point`` stays there.
    """
    t0 = time.perf_counter()
    o = settings
    small = small_study.study(setup, o.small, progress=progress,
                              on_point=None if on_point is None else (lambda r: on_point("small_amplitude", r)))
    timings = {"small_s": time.perf_counter() - t0}
    special = small.special_points
    hopf_kmh = small.hopf_speed_kmh
    common: dict[str, Any] = dict(gyro=setup.gyro, linear_critical_speed_kmh=hopf_kmh, hopf_speed_kmh=hopf_kmh,
                                  small_fold_kmh=small.nonlinear_critical_speed_kmh,
                                  neimark_sacker_kmh=_first(special, "neimark_sacker"), small=small.to_json(),
                                  settings=o)
    branches = _equilibrium_segments(hopf_kmh, o.small) + branch_segments("small_amplitude", small.rows)
    if small.status in ("no_hopf", "start_failed"):
        return DiagramResult(status="small_failed", message=small.message, branches=branches, timings=timings,
                             elapsed_s=time.perf_counter() - t0, **common)
    small_max = max((r["amplitude_mm"] for r in small.rows), default=0.0)
    ts = time.perf_counter()
    cycle, rec = _large_cycle(setup, o, small_max)
    timings["large_simulation_s"] = time.perf_counter() - ts
    if cycle is None:
        return DiagramResult(status="no_large_cycle", message=rec["why"], branches=branches, large_start=rec,
                             timings=timings, elapsed_s=time.perf_counter() - t0, **common)
    ts = time.perf_counter()
    large = _trace_large(setup, cycle[0], cycle[1], o,
                         None if on_point is None else (lambda r: on_point("large_amplitude", r)), progress, t0)
    timings["large_trace_s"] = time.perf_counter() - ts
    rec.update(shooting_status=large["start"].get("status"), shooting_message=large["start"].get("message"),
               traces=large["traces"], shooting_steps=large.get("steps"), fold_refinement=large.get("fold_refinement"))
    rows = large["rows"]
    if not rows:
        return DiagramResult(status="large_start_failed",
                             message=f"shooting from the simulated large cycle failed: {large['start'].get('message')}",
                             branches=branches, large_start=rec, timings=timings,
                             elapsed_s=time.perf_counter() - t0, **common)
    branches += branch_segments("large_amplitude", rows)
    folds = [f for f in large["folds"] if f["status"] != "guess"]
    if not folds:
        low = min(r["speed_kmh"] for r in rows)
        return DiagramResult(status="no_large_fold",
                             message=(f"the large-amplitude branch was traced down to {low:.1f} km/h without a fold "
                                      f"({large['traces'].get('down', {}).get('message', '')})"),
                             branches=branches, large_start=rec, large_rows=rows, timings=timings,
                             elapsed_s=time.perf_counter() - t0, **common)
    seed = large_fold_seed(large)
    fold = {k: v for k, v in seed["fold"].items() if k != "x0"}
    fold_status = small_study.status_text(fold["status"], fold["precision_kmh"], precision=False)
    msg = (f"large-amplitude branch: fold at {fold['speed_kmh']:.2f} km/h ({fold_status}, amplitude "
           f"{fold['amplitude_mm']:.2f} mm); small branch: Hopf {hopf_kmh:.2f}, fold {common['small_fold_kmh']:.3f}, "
           f"Neimark-Sacker {common['neimark_sacker_kmh']:.1f} km/h")
    return DiagramResult(status="ok", message=msg, large_amplitude_fold_kmh=float(fold["speed_kmh"]),
                         large_fold=fold, large_fold_seed=seed, branches=branches, large_start=rec, large_rows=rows, timings=timings,
                         elapsed_s=time.perf_counter() - t0, **common)

