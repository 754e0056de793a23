"""Vehicle bifurcation diagram by periodic-orbit continuation; nonlinear critical speed.

:func:`study` follows the branch of periodic orbits born at the (subcritical) Hopf
point of the centred running vehicle: along the unstable small-amplitude branch towards
lower speed, through the fold of cycles (the nonlinear critical speed v_n), and up the
stable large-amplitude branch to ``settings.vmax_kmh`` or until a wheelset reaches the end of the
contact tables.  The generic tools of :mod:`railhunt.continuation` do the work (Hopf point
and l1, Hopf start, pseudo-arclength ``trace`` with fold detection and refinement,
Floquet multipliers); this module adds what makes them fast on the 52-state vehicle:

Fast flow map (``flow="compiled"``, the default: the binding's backend ``"fast"``)
    Single shooting needs, per Newton step, the end state of one period and its
    sensitivities with respect to the 52 start states, the period and the speed.  The
    generic :class:`~railhunt.continuation.integrators.FlowMap` gets these from CasADi
    (CVODES forward sensitivities or AD through a fixed-step RK4 graph): 54 directional
    derivatives per right-hand-side evaluation, which costs 4-50 s per Newton step on this
    model.  Here the right-hand side ``f`` and its dense Jacobian ``df/dx`` are compiled
    to C once (no derivative tower; cached on disk) and called through ctypes, and the
    classical RK4 scheme is applied to the state together with its variational equations
    ``Phi' = tau (J Phi + [0, f/tau, f_p])`` in numpy.  For a Runge-Kutta scheme this is
    exactly the derivative of the discrete RK4 map, so Newton converges quadratically and
    the orbits are the same as those of ``FlowMap(method="rk4", steps=...)``.  The speed
    derivative ``f_p`` is a central difference (relative step 1e-6; it only enters the
    parameter column of the Newton matrix and the tangent).  The flow map
    (:class:`~railhunt.continuation.integrators.CompiledRK4Flow`) is handed to the generic
    shooting code as ``ShootingSettings(flow=...)``.

Parameters that the studies vary (``k_px``, ``c_sx``, :data:`SYMBOLIC`) are symbolic inputs
of the compiled function, so one compilation per gyroscopic option serves all tables and
curves: :func:`vehicle_for` is the set-up every continuation study uses.

The study writes no files: each branch point is handed to ``on_point`` as it is found (the
``bifurcation`` command appends it to ``continuation_branch.csv`` through the durable line
store of :mod:`railhunt.analysis.io`).

Speeds are km/h at the interface and m/s inside; amplitudes are in mm at the interface.
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import asdict, dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from railhunt.analysis.vehicle_problem import VehicleSetup, vehicle_problem
from railhunt.continuation.events import LOCATED
from railhunt.continuation.integrators import IntegrationError, IntegratorSettings
from railhunt.model.errors import InputError
from railhunt.model.params import Params
from railhunt.model.units import kmh_to_ms, ms_to_kmh

__all__ = ["ContinuationStudySettings", "ContinuationResult", "study", "vehicle_for", "locate_vehicle_hopf",
           "fold_speed", "fold_curve", "gyro_decomposition", "status_text", "SYMBOLIC", "BRANCH_COLUMNS", "FLOWS"]

#: the parameters made symbolic inputs of the compiled right-hand side
SYMBOLIC = ("k_px", "c_sx")
#: flow maps of the shooting: compiled C RK4 with variational equations, or CasADi's
FLOWS = ("compiled", "casadi")
#: columns of ``continuation_branch.csv`` (the keys of :attr:`ContinuationResult.rows`)
BRANCH_COLUMNS = ("index", "speed_kmh", "period_s", "frequency_hz", "amplitude_mm", "max_y_c_mm",
                  "max_y_w_mm", "stable", "max_multiplier", "trivial_error", "iterations", "ds", "elapsed_s")


def vehicle_for(params: Params | None, gyro: str, settings: "ContinuationStudySettings | None" = None,
                **values: float) -> VehicleSetup:
    """The set-up of every continuation study: symbolic :data:`SYMBOLIC`, the backend ``settings.flow`` needs.

    ``values`` (SI) replace the reference values of the symbolic parameters.
    """
    settings = settings if settings is not None else ContinuationStudySettings()
    return vehicle_problem(params, gyro, symbolic=SYMBOLIC, backend=settings.backend).with_values(**values)


# ============================================================================ Hopf point
def locate_vehicle_hopf(setup: VehicleSetup, v_lo_kmh: float = 50.0, v_hi_kmh: float = 1200.0,
                        dv_kmh: float = 5.0, **values: float):
    """Hopf point of the centred running vehicle (first loss of stability as the speed rises).

    Parameters
    ----------
    setup : VehicleSetup
    v_lo_kmh, v_hi_kmh, dv_kmh : float, km/h
        Eigenvalue sweep at the centred equilibrium (x = 0 on tangent track).
    **values : float
        Symbolic parameters (``k_px`` N/m, ``c_sx`` N s/m) to use instead of the reference values.

    Returns
    -------
    railhunt.continuation.HopfPoint
        ``value`` in m/s, ``omega`` in rad/s, ``l1`` (> 0: subcritical).
    """
    from railhunt.continuation import eigen_sweep, locate_hopf

    pr = setup.problem.with_params(**values) if values else setup.problem
    speeds = np.arange(kmh_to_ms(v_lo_kmh), kmh_to_ms(v_hi_kmh) + 1e-9, kmh_to_ms(dv_kmh))
    sweep = eigen_sweep(pr, "speed", speeds, x_eq=np.zeros(pr.n), p=pr.p0, keep_vectors=True)
    return locate_hopf(pr, sweep)


@dataclass(frozen=True)
class ContinuationStudySettings:
    """The periodic-orbit continuation of the vehicle (all fields have defaults).

    Parameters
    ----------
    vmax_kmh : float, km/h
        Upper speed bound of the branch.
    steps : int
        RK4 steps per period (single shooting: per flow-map call).
    segments : int
        Shooting segments (each gets ``steps`` RK4 steps of length T/(segments*steps)).
    flow : "compiled" | "casadi"
        Compiled-C RK4 with variational equations (set-up backend "fast"), or the generic
        CasADi flow maps (backend "sx").
    integrator : "rk4" | "cvodes"
        Only with ``flow="casadi"``: CasADi RK4 graph or CVODES forward sensitivities.
    chord : bool
        Newton-chord correctors (``ShootingSettings.chord``): residuals without sensitivities,
        the Jacobian of the last point kept while it contracts.  Off by default: on the 200-step
        small branch it saves about 20 % and moves the fold by 0.002 km/h within its precision
        (the recorded golden numbers follow full Newton); the large branch's fine mesh turns it on
        (:mod:`railhunt.analysis.studies.diagram`).
    rtol, atol : float
        CVODES tolerances (``integrator="cvodes"``).
    tol : float
        Newton tolerance on the shooting residual (max-norm, state units).
    start_amplitude : float
        Size of the first orbit next to the Hopf point (2-norm of the state deviation).
    ds, ds_min, ds_max : float
        Pseudo-arclength steps in the weighted norm.
    x_scale_m, v_scale : float
        Scales of displacement-like (m, rad) and velocity-like (m/s, rad/s) states in the norm.
    p_scale_kmh : float, km/h
        Scale of speed changes in the norm.
    theta : float
    min_tangent_cos : float
        Smallest accepted cosine between successive tangents (see PseudoArclength).
    max_steps : int
    speed_min_kmh : float, km/h
        Lower speed bound of the branch.
    y_bound_fraction : float
        The branch stops when max |y_wi| over the orbit exceeds this fraction of the
        contact tables' range.
    event_tol_kmh : float, km/h
        Target precision of the refined fold.
    stop_after_fold : bool
        Stop a few points after the first fold (for fold speeds only).
    points_after_fold : int
        With ``stop_after_fold``: points traced past the first fold before stopping.
    hopf_sweep_kmh : (lo, hi, step)
        Eigenvalue sweep range for the Hopf point.
    """

    vmax_kmh: float = 700.0
    steps: int = 200
    segments: int = 1
    flow: str = "compiled"
    integrator: str = "rk4"
    chord: bool = False
    rtol: float = 1e-8
    atol: float = 1e-10
    tol: float = 1e-9
    start_amplitude: float = 5e-4
    ds: float = 0.01
    ds_min: float = 1e-4
    ds_max: float = 0.5
    x_scale_m: float = 1e-3
    v_scale: float = 1e-2
    p_scale_kmh: float = 20.0
    theta: float = 0.5
    min_tangent_cos: float = 0.5
    max_steps: int = 300
    speed_min_kmh: float = 20.0
    y_bound_fraction: float = 0.98
    event_tol_kmh: float = 0.01
    stop_after_fold: bool = False
    points_after_fold: int = 1
    hopf_sweep_kmh: tuple[float, float, float] = (50.0, 1200.0, 5.0)

    def __post_init__(self) -> None:
        if self.flow not in FLOWS:
            raise InputError("flow", None, f"must be one of {', '.join(FLOWS)}, got {self.flow!r}")
        if self.integrator not in ("rk4", "cvodes"):
            raise InputError("integrator", None, f"must be rk4 or cvodes, got {self.integrator!r}")
        if not isinstance(self.chord, bool):
            raise InputError("chord", None, f"must be true or false, got {self.chord!r}")
        if self.flow == "compiled" and self.integrator != "rk4":
            raise InputError("integrator", None, "flow='compiled' integrates with RK4; use flow='casadi' for CVODES")
        for name in ("steps", "segments", "max_steps"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise InputError(name, None, f"must be an integer >= 1, got {v!r}")
        for name in ("vmax_kmh", "tol", "start_amplitude", "ds", "ds_min", "ds_max", "x_scale_m", "v_scale",
                     "p_scale_kmh", "speed_min_kmh", "event_tol_kmh", "rtol", "atol"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(name, None, f"must be a positive finite number, got {v!r}")
        if not self.ds_min <= self.ds <= self.ds_max:
            raise InputError("ds", None, f"must lie in [ds_min, ds_max] = [{self.ds_min!r}, {self.ds_max!r}], got {self.ds!r}")
        if not self.vmax_kmh > self.speed_min_kmh:
            raise InputError("vmax_kmh", None, f"must be > speed_min_kmh = {self.speed_min_kmh!r}, got {self.vmax_kmh!r}")
        if not 0 < self.y_bound_fraction <= 1:
            raise InputError("y_bound_fraction", None, f"must lie in (0, 1], got {self.y_bound_fraction!r}")
        lo, hi, step = (float(v) for v in self.hopf_sweep_kmh)
        if not (0 < lo < hi and step > 0):
            raise InputError("hopf_sweep_kmh", None, f"must be (lo, hi, step) km/h with 0 < lo < hi, step > 0, "
                                                     f"got {self.hopf_sweep_kmh!r}")
        object.__setattr__(self, "hopf_sweep_kmh", (lo, hi, step))

    @property
    def backend(self) -> str:
        """The set-up backend this flow needs."""
        return "fast" if self.flow == "compiled" else "sx"



def _x_scale(names: Sequence[str], o: ContinuationStudySettings) -> tuple[float, ...]:
    return tuple(o.v_scale if n.endswith("_dot") else o.x_scale_m for n in names)


def _shooting(setup: VehicleSetup, o: ContinuationStudySettings):
    from railhunt.continuation import ShootingSettings

    if o.flow == "compiled":
        return ShootingSettings(segments=o.segments, tol=o.tol, max_iterations=12, flow=setup.flow(o.steps),
                                chord=o.chord)
    integ = (IntegratorSettings(method="rk4", steps=o.steps) if o.integrator == "rk4"
             else IntegratorSettings(method="cvodes", rtol=o.rtol, atol=o.atol))
    return ShootingSettings(segments=o.segments, tol=o.tol, max_iterations=12, integrator=integ, chord=o.chord)


def _orbit_stats(flow: Any, setup: VehicleSetup, x0: np.ndarray, period: float, p: np.ndarray,
                 n_samples: int = 129) -> dict[str, float]:
    """max |y_w1|, max |y_c| and max |y_wi| over one period (mm)."""
    xs = flow.sample(x0, period, p, n_samples)
    iw = [setup.index(f"y_w{i}") for i in (1, 2, 3, 4)]
    return {"amplitude_mm": 1e3 * float(np.max(np.abs(xs[:, iw[0]]))),
            "max_y_c_mm": 1e3 * float(np.max(np.abs(xs[:, setup.index("y_c")]))),
            "max_y_w_mm": 1e3 * float(np.max(np.abs(xs[:, iw])))}


def _trace_branch(setup: VehicleSetup, hopf: Any, o: ContinuationStudySettings,
                  on_point: Callable[[dict[str, Any]], None] | None = None, progress: bool = False,
                  t0: float | None = None, start: Any = None) -> dict[str, Any]:
    """Hopf start (or the given ``start``, e.g. a BranchStart) + pseudo-arclength trace; the Branch, rows, timings."""
    from tqdm import tqdm

    from railhunt.continuation import (AmplitudeMeasure, ContinuationSettings, PseudoArclength,
                                       start_from_hopf, trace)
    t0 = time.perf_counter() if t0 is None else t0
    pr = setup.problem
    shoot = _shooting(setup, o)
    flow = shoot.flow_map(pr)
    iw = [setup.index(f"y_w{i}") for i in (1, 2, 3, 4)]
    iy1, iyc = iw[0], setup.index("y_c")
    last: dict[str, np.ndarray] = {}

    def amp(t: np.ndarray, x: np.ndarray) -> float:
        last["x"] = x
        return float(np.max(np.abs(x[:, iy1])))

    y_bound = o.y_bound_fraction * min(abs(setup.vehicle.contact.y_min), abs(setup.vehicle.contact.y_max))
    ts = time.perf_counter()
    what = "Hopf start" if start is None else "start"
    if start is None:
        start = start_from_hopf(pr, hopf, amplitude=o.start_amplitude, settings=shoot)
    t_start = time.perf_counter() - ts
    if not start.converged:
        return {"status": "start_failed", "message": f"{what}: {start.status} {start.message}",
                "rows": [], "branch": None, "t_start": t_start, "t_trace": 0.0}
    cs = ContinuationSettings(
        ds=o.ds, ds_min=o.ds_min, ds_max=o.ds_max, max_steps=o.max_steps,
        p_min=kmh_to_ms(o.speed_min_kmh), p_max=kmh_to_ms(o.vmax_kmh),
        amplitude=AmplitudeMeasure(kind="callable", fn=amp, n_samples=96),
        # with Newton-chord the limit counts Jacobians: a step that needs a third fresh one is too long, and
        # halving it is cheaper than more Jacobians at 1600 steps (LMA/60E1 large branch: every converged
        # correction took at most 3, a failing one 6, i.e. 3.5 s)
        shooting=shoot, event_p_tol=kmh_to_ms(o.event_tol_kmh), max_corrector_iterations=3 if o.chord else 6,
        easy_iterations=3)
    method = PseudoArclength(theta=o.theta, min_tangent_cos=o.min_tangent_cos, x_scale=_x_scale(pr.state_names, o), p_scale=kmh_to_ms(o.p_scale_kmh))
    rows: list[dict[str, Any]] = []
    state = {"turned": None}
    bar = tqdm(desc=f"continuation gyro={setup.gyro}", unit="pt", file=sys.stderr, disable=not progress,
               leave=False, dynamic_ncols=True)

    def callback(step: int, pt: Any) -> bool:
        x = last.get("x")
        if x is None or step == 0:
            x = flow.sample(pt.x0, pt.period, pt.params, 96)
        row = {"index": int(pt.index), "speed_kmh": ms_to_kmh(pt.p), "period_s": float(pt.period),
               "frequency_hz": 1.0 / float(pt.period), "amplitude_mm": 1e3 * float(np.max(np.abs(x[:, iy1]))),
               "max_y_c_mm": 1e3 * float(np.max(np.abs(x[:, iyc]))),
               "max_y_w_mm": 1e3 * float(np.max(np.abs(x[:, iw]))), "stable": bool(pt.stable),
               "max_multiplier": float(pt.floquet.max_modulus), "trivial_error": float(pt.floquet.trivial_error),
               "iterations": int(pt.iterations), "ds": float(pt.ds), "elapsed_s": time.perf_counter() - t0}
        rows.append(row)
        if on_point is not None:
            on_point(row)
        bar.update(1)
        bar.set_postfix_str(f"v={row['speed_kmh']:.1f} km/h A={row['amplitude_mm']:.2f} mm "
                            f"{'stable' if row['stable'] else 'unstable'}", refresh=False)
        if row["max_y_w_mm"] > 1e3 * y_bound:
            state["why"] = f"a wheelset reached {row['max_y_w_mm']:.2f} mm > {1e3 * y_bound:.2f} mm (contact table bound)"
            return True
        if o.stop_after_fold and len(rows) >= 2:
            if state["turned"] is None and rows[-1]["speed_kmh"] > rows[-2]["speed_kmh"]:
                state["turned"] = len(rows)
            if state["turned"] is not None and len(rows) >= state["turned"] + o.points_after_fold:
                state["why"] = "stopped after the first fold"
                return True
        return False

    ts = time.perf_counter()
    try:
        branch = trace(pr, start, method, cs, callback=callback)
    finally:
        bar.close()
    t_trace = time.perf_counter() - ts
    msg = state.get("why", branch.message)
    if "why" not in state and branch.status == "p_bound" and len(branch):  # the core speaks m/s; this module km/h
        msg = (f"the next step left the speeds [{o.speed_min_kmh:g}, {o.vmax_kmh:g}] km/h (last point at "
               f"{ms_to_kmh(float(branch.p[-1])):.1f} km/h)")
    return {"status": "traced", "branch": branch, "rows": rows, "message": msg, "t_start": t_start,
            "t_trace": t_trace, "start": start, "flow": flow}


def _fold_dicts(setup: VehicleSetup, branch: Any, flow: Any) -> list[dict[str, Any]]:
    """Folds of ``branch`` as dicts (speed km/h, amplitude mm, period s, status, precision km/h)."""
    out = []
    for sp in branch.special("fold"):
        p = setup.problem.p0.copy()
        p[0] = sp.p
        try:
            st = _orbit_stats(flow, setup, sp.x0, sp.period, p)
        except IntegrationError:
            st = {"amplitude_mm": math.nan, "max_y_c_mm": math.nan, "max_y_w_mm": math.nan}
        out.append({"speed_kmh": ms_to_kmh(sp.p), "amplitude_mm": st["amplitude_mm"],
                    "max_y_c_mm": st["max_y_c_mm"], "period_s": float(sp.period),
                    "frequency_hz": 1.0 / float(sp.period), "status": sp.status,
                    "precision_kmh": ms_to_kmh(sp.precision) if np.isfinite(sp.precision) else math.nan,
                    "index": int(sp.index), "iterations": int(sp.iterations), "message": sp.message,
                    "x0": [float(v) for v in sp.x0]})
    return out

def status_text(status: str, precision_kmh: float, precision: bool = True) -> str:
    """A special point's status for messages and reports.

    ``"limited"`` is spelt out, ``"limited by the integration error, +-0.02 km/h"``: located as well as
    the integrator allows, with that error (:data:`railhunt.continuation.events.LOCATED`).  Other statuses
    as they are, followed by ``", +-... km/h"`` when ``precision``.
    """
    bound = f"+-{precision_kmh:.2g} km/h"
    if status == "limited":
        return f"limited by the integration error, {bound}"
    return f"{status}, {bound}" if precision else status


def _hopf_dict(h: Any) -> dict[str, Any]:
    ok = bool(h.converged)
    return {"speed_kmh": ms_to_kmh(h.value) if ok else math.nan,
            "frequency_hz": float(h.omega) / (2 * math.pi) if ok else math.nan,
            "first_lyapunov": float(h.l1) if ok else math.nan, "status": h.status,
            "crossing_speed": float(h.crossing_speed) if ok else math.nan}




@dataclass(frozen=True)
class ContinuationResult:
    """The periodic branch from the Hopf point, its folds and special points.

    Attributes
    ----------
    gyro : str
    status : {"ok", "no_fold", "fold_not_converged", "no_hopf", "start_failed"}
        ``"ok"``: the lowest fold is located, its status (in ``folds``) ``"converged"`` or
        ``"limited"`` (by the integration error, to its ``precision_kmh``).
    message : str
    hopf : dict
        ``speed_kmh``, ``frequency_hz``, ``first_lyapunov``, ``status``, ``crossing_speed`` (m/s).
    hopf_speed_kmh : float, km/h
    nonlinear_critical_speed_kmh : float, km/h
        Speed of the lowest fold of cycles (NaN without a fold).
    folds : list of dict
        ``speed_kmh, amplitude_mm, max_y_c_mm, period_s, frequency_hz, status, precision_kmh, ...``.
    special_points : list of dict
        ``kind, speed_kmh, status, precision_kmh`` of every special point on the branch.
    rows : list of dict
        The branch points with the :data:`BRANCH_COLUMNS`.
    n_points : int
    branch_end : dict
        Why the trace stopped (``status``, ``message``).
    max_trivial_error : float
        Largest distance of the trivial Floquet multiplier from 1 along the branch.
    timings : dict of float, s
    values : dict
        Symbolic parameters of the set-up (SI).
    settings : ContinuationStudySettings
    elapsed_s : float, s
    """

    gyro: str
    status: str
    message: str
    hopf: dict[str, Any]
    hopf_speed_kmh: float
    nonlinear_critical_speed_kmh: float = math.nan
    folds: list[dict[str, Any]] = field(default_factory=list)
    special_points: list[dict[str, Any]] = field(default_factory=list)
    rows: list[dict[str, Any]] = field(default_factory=list, repr=False)
    n_points: int = 0
    branch_end: dict[str, Any] = field(default_factory=dict)
    max_trivial_error: float = math.nan
    timings: dict[str, float] = field(default_factory=dict)
    values: dict[str, float] = field(default_factory=dict)
    settings: ContinuationStudySettings = field(default_factory=ContinuationStudySettings, repr=False)
    elapsed_s: float = 0.0

    def to_json(self) -> dict[str, Any]:
        """The result with the branch as columns (``points``) and the settings as ``options``."""
        out = {k: getattr(self, k) for k in self.__dataclass_fields__ if k not in ("rows", "settings")}
        out["points"] = {c: [r[c] for r in self.rows] for c in BRANCH_COLUMNS}
        out["options"] = asdict(self.settings)
        return out


def study(setup: VehicleSetup, settings: ContinuationStudySettings = ContinuationStudySettings(), *,
          on_point: Callable[[dict[str, Any]], None] | None = None, progress: bool = False) -> ContinuationResult:
    """Bifurcation diagram of the vehicle by continuation of periodic orbits from the Hopf point.

    Parameters
    ----------
    setup : VehicleSetup
        From :func:`vehicle_for` (symbolic ``k_px``, ``c_sx``; backend ``settings.backend``);
        ``setup.problem.p0`` holds their values.
    settings : ContinuationStudySettings
    on_point : callable ``(row)``, optional
        Called with each branch point (a dict with the :data:`BRANCH_COLUMNS`) as it is found.
    progress : bool
        tqdm bar on stderr.

    Returns
    -------
    ContinuationResult
        KeyboardInterrupt propagates; every point handed to ``on_point`` stays there.
    """
    t0 = time.perf_counter()
    o = settings
    if o.flow == "compiled" and setup.backend != "fast":
        raise ValueError(f"flow='compiled' needs a set-up with backend='fast' (vehicle_for), got {setup.backend!r}")
    values = {k: float(setup.problem.params()[setup.problem.par_names.index(k)]) for k in setup.symbolic}
    timings: dict[str, float] = {"build_s": setup.compile_s}
    ts = time.perf_counter()
    h = locate_vehicle_hopf(setup, *o.hopf_sweep_kmh)
    timings["hopf_s"] = time.perf_counter() - ts
    hopf = _hopf_dict(h)
    common = dict(gyro=setup.gyro, hopf=hopf, hopf_speed_kmh=hopf["speed_kmh"], timings=timings, values=values,
                  settings=o)
    if not h.converged:
        return ContinuationResult(status="no_hopf", message=f"no Hopf point in {o.hopf_sweep_kmh[:2]} km/h: "
                                  f"{h.status} {h.message}", elapsed_s=time.perf_counter() - t0, **common)
    tb = _trace_branch(setup, h, o, on_point=on_point, progress=progress, t0=t0)
    timings["start_s"], timings["trace_s"] = tb["t_start"], tb["t_trace"]
    rows = tb["rows"]
    if tb["status"] != "traced":
        return ContinuationResult(status=tb["status"], message=tb["message"], rows=rows, n_points=len(rows),
                                  elapsed_s=time.perf_counter() - t0, **common)
    branch = tb["branch"]
    folds = _fold_dicts(setup, branch, tb["flow"])
    special = [{"kind": s.kind, "speed_kmh": ms_to_kmh(s.p), "status": s.status,
                "precision_kmh": ms_to_kmh(s.precision) if np.isfinite(s.precision) else math.nan}
               for s in branch.special_points]
    tr_err = [r["trivial_error"] for r in rows]
    if folds:
        low = min(folds, key=lambda f: f["speed_kmh"])
        # "limited" (refined as far as the integration error allows) is a located fold too
        status = "ok" if low["status"] in LOCATED else "fold_not_converged"
        v_n = low["speed_kmh"]
        message = (f"fold of cycles at {low['speed_kmh']:.3f} km/h ({status_text(low['status'], low['precision_kmh'])}), "
                   f"amplitude {low['amplitude_mm']:.3f} mm; branch ended: {tb['message']}")
    else:
        status, v_n = "no_fold", math.nan
        message = f"no fold of cycles on the branch; branch ended: {tb['message']}"
    return ContinuationResult(status=status, message=message, nonlinear_critical_speed_kmh=v_n, folds=folds,
                              special_points=special, rows=rows, n_points=len(rows),
                              branch_end={"status": branch.status, "message": tb["message"]},
                              max_trivial_error=float(max(tr_err)) if tr_err else math.nan,
                              elapsed_s=time.perf_counter() - t0, **common)


def fold_speed(params: Params | None = None, gyro: str = "both", values: Mapping[str, float] | None = None,
               **options: Any) -> dict[str, Any]:
    """Nonlinear critical speed: the fold of cycles on the branch from the Hopf point (stops just past it).

    Parameters
    ----------
    params : Params, optional
    gyro : "none" | "x" | "z" | "both"
    values : dict, optional
        Symbolic parameters (``k_px`` N/m, ``c_sx`` N s/m) instead of those of ``params``.
    **options
        Fields of :class:`ContinuationStudySettings`; ``vmax_kmh`` defaults to 1200 and
        ``stop_after_fold`` to True here.

    Returns
    -------
    dict
        ``nonlinear_critical_speed_kmh``, ``hopf_speed_kmh``, ``status`` ("ok", "no_fold",
        "no_hopf", "start_failed", "fold_not_converged": the study's), ``fold_status`` (the lowest fold's own
        location status, e.g. "converged", "limited", "suspect"; "none" without a fold), ``amplitude_mm``
        (max |y_w1| at the fold), ``precision_kmh``, ``hopf_frequency_hz``, ``first_lyapunov``, ``elapsed_s``,
        ``message``, ``n_points``.
    """
    options = {"vmax_kmh": 1200.0, "stop_after_fold": True, **options}
    settings = ContinuationStudySettings(**options)
    r = study(vehicle_for(params, gyro, settings, **dict(values or {})), settings)
    low = min(r.folds, key=lambda f: f["speed_kmh"]) if r.folds else None
    return {"nonlinear_critical_speed_kmh": r.nonlinear_critical_speed_kmh,
            "hopf_speed_kmh": r.hopf_speed_kmh, "status": r.status, "message": r.message,
            "amplitude_mm": low["amplitude_mm"] if low else math.nan,
            "precision_kmh": low["precision_kmh"] if low else math.nan,
            "fold_status": low["status"] if low else "none",
            "fold_frequency_hz": low["frequency_hz"] if low else math.nan,
            "hopf_frequency_hz": r.hopf["frequency_hz"], "first_lyapunov": r.hopf["first_lyapunov"],
            "elapsed_s": r.elapsed_s, "n_points": r.n_points, "gyro": gyro, "values": r.values}


def fold_curve(params: Params | None, gyro: str, par2: str, values: Sequence[float],
               progress: bool = False, fixed: Mapping[str, float] | None = None, **options: Any) -> dict[str, Any]:
    """Hopf and fold speeds as curves in a second parameter (``"k_px"`` N/m or ``"c_sx"`` N s/m).

    At each value the Hopf point is located (eigen sweep + Newton on the augmented system)
    and the fold re-located by a short continuation from it (:func:`fold_speed`).
    ``fixed`` sets the other symbolic parameter (e.g. ``{"c_sx": 2.453e5}``); ``options``
    go to :func:`fold_speed`.

    Returns
    -------
    dict
        ``par2``, ``values`` (k,), ``hopf_speed_kmh`` (k,), ``fold_speed_kmh`` (k,),
        ``amplitude_mm`` (k,), ``precision_kmh`` (k,), ``status`` (k,), ``elapsed_s``.
    """
    if par2 not in SYMBOLIC:
        raise InputError("par2", None, f"must be one of {', '.join(SYMBOLIC)}, got {par2!r}")
    t0 = time.perf_counter()
    rows = []
    from tqdm import tqdm

    for v in tqdm(list(values), desc=f"fold curve {par2}", file=sys.stderr, disable=not progress, leave=False):
        vals = dict(fixed or {})
        vals[par2] = float(v)
        rows.append(fold_speed(params, gyro, values=vals, **options))
    return {"par2": par2, "gyro": gyro, "values": [float(v) for v in values],
            "hopf_speed_kmh": [r["hopf_speed_kmh"] for r in rows],
            "fold_speed_kmh": [r["nonlinear_critical_speed_kmh"] for r in rows],
            "amplitude_mm": [r["amplitude_mm"] for r in rows], "precision_kmh": [r["precision_kmh"] for r in rows],
            "first_lyapunov": [r["first_lyapunov"] for r in rows],
            "status": [r["status"] for r in rows], "elapsed_s": time.perf_counter() - t0}


def gyro_decomposition(params: Params | None = None, gyros: Sequence[str] = ("none", "x", "z", "both"),
                       **options: Any) -> dict[str, Any]:
    """Hopf and fold speeds for each gyroscopic option (``values=`` sets k_px / c_sx).

    Returns
    -------
    dict gyro -> result of :func:`fold_speed`, plus ``elapsed_s``.
    """
    t0 = time.perf_counter()
    out: dict[str, Any] = {g: fold_speed(params, g, **dict(options)) for g in gyros}
    out["elapsed_s"] = time.perf_counter() - t0
    return out
