"""The paper's brute-force bifurcation diagram (§2.3, Figure 8): True's ramp method on the vehicle.

:func:`study` runs the generic :func:`railhunt.continuation.ramp.ramp` with the paper's
procedure on the 52-state vehicle (:class:`BruteForceSettings`):

* parameter: the speed (m/s inside, km/h here), stepped by ``step_kmh`` from ``vmin_kmh``
  to ``vmax_kmh``;
* disturbance: ``y_w1 = 0.5 mm`` added to every stationary end state on the way up
  (the first run starts from the centred vehicle plus that disturbance);
* observable: ``y_w1``; amplitude = ``max |y_w1|`` over the classified tail, in mm;
* each run lasts ``t_settle`` s; the last ``window`` s are classified;
* the up ramp ends at ``vmax_kmh``, when the amplitude exceeds ``amplitude_max_mm``, or when
  a run leaves the contact table (flange climb; that step is recorded with its message);
  the down ramp starts from the highest periodic state and ends at the first speed
  whose run returns to rest: ``v_n``.  The first periodic speed on the way up is ``v_b``.

Criterion: stationary vs periodic
---------------------------------
The ramp's classification (:func:`railhunt.continuation.oscillation.classify`) on ``y_w1``
over the last ``window`` seconds with the vehicle's thresholds
(:data:`railhunt.analysis.studies.simulation.CRITERIA`, reasons there): **stationary** when the
half peak-to-peak value is below 5 µm (1 % of the disturbance) or the peak amplitude
falls by more than 10 % over six periods without slowing down; **periodic** when the last
seven peak amplitudes agree within 5 %; otherwise the run is continued from its end
state by another ``t_settle`` (at most ``max_extend`` times) and recorded as
``growing``/``undecided`` if it still is.  Only a stationary step ends the down ramp.

Default settle times
--------------------
``t_settle = 20 s``, ``window = 8 s``: the hunting mode has 1.5-2.2 Hz, so the window
holds 12-17 periods (the criterion needs 7 whole ones) and each run 30-44 periods.
Below the Hopf speed the 0.5 mm disturbance decays by >1.7 % per period (the stationary
threshold) more than ~3 km/h away from it; after the jump onto the small cycle at v_b
the beat that settles it has decayed to about +-7 % after 20 s and +-5 % after 40-60 s,
which the two extensions (up to 60 s) cover.  Steps along an existing branch start
from the neighbouring cycle and settle within the first run.

Persistence
-----------
The study writes no files itself.  Given a :class:`~railhunt.continuation.ramp.RampStore`
(the ``bifurcation`` command passes ``<out>/brute_force_ramp.csv``), every finished step
is appended to it and fsynced, and ``resume=True`` continues a stored ramp of the same
settings.  The command writes ``brute_force_branch.csv`` (:data:`BRANCH_COLUMNS`, from
:attr:`BruteForceResult.rows`), the plot and the JSON summary.
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import asdict, dataclass, field
from typing import Any, Callable

import numpy as np

from railhunt.analysis.studies.simulation import (DEFAULT_ZERO_TOL, METHODS, RK4_STEP, contact_bounds,
                                                  simulation_settings, vehicle_criteria)
from railhunt.model.errors import InputError
from railhunt.model.units import kmh_to_ms, ms_to_kmh

__all__ = ["BruteForceSettings", "BruteForceResult", "study", "integration_method", "BRANCH_COLUMNS", "T_SETTLE",
           "WINDOW", "DISTURBANCE_MM", "AMPLITUDE_MAX_MM", "STORE_FILE"]

T_SETTLE = 20.0  #: s, default length of one ramp step
WINDOW = 8.0  #: s, default classified tail
DISTURBANCE_MM = 0.5  #: mm, the paper's y_w1 disturbance
AMPLITUDE_MAX_MM = 8.0  #: mm, "quite large": 1.2 mm short of the contact table's edge
#: columns of ``brute_force_branch.csv`` (the keys of :attr:`BruteForceResult.rows`)
BRANCH_COLUMNS = ("speed_kmh", "amplitude_mm", "direction", "state", "frequency_hz", "decay_ratio",
                  "run_status", "t_sim_s", "elapsed_s", "message")
#: file name of the ramp store the ``bifurcation`` command keeps under ``--out``
STORE_FILE = "brute_force_ramp.csv"


def integration_method(params: Any) -> str:
    """The ramp's integrator for a parameter set: ``"rk4"`` on the quasi-elastic (flange) contact, else ``"cvodes"``.

    In flange contact CVODES takes tiny steps (a 20 s run at 440 km/h does not finish in minutes),
    while RK4 in C over the compiled right-hand side (step ``simulation.RK4_STEP``) runs there at about 0.08 s
    per simulated second at h = 1e-4 s and 0.04 s at 2e-4 s.  Measured at h = 1e-4 s: LMA/60E1 with flexible rails
    (gyro none), 250-450 km/h in 10 km/h steps, up into flange hunting (9.3 mm at 440 km/h) and down out of it
    (rest at 270 km/h) in 126 s.
    On the one-point tables the motion never reaches the flange and CVODES keeps its accuracy control.
    """
    return "rk4" if params.contact.model == "elastic" else "cvodes"


def _check_range(vmin: float, vmax: float, step: float) -> None:
    for name, v in (("vmin", vmin), ("vmax", vmax), ("step", step)):
        if not np.isfinite(v):
            raise InputError(f"--{name}", None, f"must be finite, got {v!r}")
    if not vmin > 0:
        raise InputError("--vmin", None, f"must be > 0 km/h, got {vmin!r}")
    if not vmax > vmin:
        raise InputError("--vmax", None, f"must be > --vmin = {vmin!r} km/h, got {vmax!r}")
    if not step > 0:
        raise InputError("--step", None, f"must be > 0 km/h, got {step!r}")
    if step > vmax - vmin:
        raise InputError("--step", None, f"must be <= vmax - vmin = {vmax - vmin!r} km/h, got {step!r}")


@dataclass(frozen=True)
class BruteForceSettings:
    """True's ramp method on the vehicle.

    Parameters
    ----------
    vmin_kmh, vmax_kmh, step_kmh : float, km/h
        Speed grid ``vmin, vmin + step, ... <= vmax`` of the up ramp.
    t_settle, window, dt_out : float, s
        Length of each run, classified tail (``<= t_settle``), sample interval.
    method : {"cvodes", "rk4"}
    rtol, atol : float
        CVODES tolerances (default 1e-6 / 1e-9 m: amplitudes to ~1e-4 relative, well inside
        the 2 % periodicity test, and 2-3x faster than 1e-8).
    rk4_step : float, s
    amplitude_max_mm : float or None, mm
        The up ramp ends after a run with a larger ``y_w1`` amplitude.
    max_extend : int
        Extensions of a growing/undecided run.
    disturbance_mm : float, mm
        ``y_w1`` disturbance of stationary states.
    """

    vmin_kmh: float = 250.0
    vmax_kmh: float = 550.0
    step_kmh: float = 5.0
    t_settle: float = T_SETTLE
    window: float = WINDOW
    dt_out: float = 0.005
    method: str = "cvodes"
    rtol: float = 1e-6
    atol: float = 1e-9
    rk4_step: float = RK4_STEP
    amplitude_max_mm: float | None = AMPLITUDE_MAX_MM
    max_extend: int = 2
    disturbance_mm: float = DISTURBANCE_MM

    def __post_init__(self) -> None:
        _check_range(self.vmin_kmh, self.vmax_kmh, self.step_kmh)
        for name in ("t_settle", "window", "dt_out"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(name, None, f"must be a positive finite time in s, got {v!r}")
        if self.window > self.t_settle:
            raise InputError("window", None, f"must be <= t_settle = {self.t_settle!r} s, got {self.window!r}")
        if self.method not in METHODS:
            raise InputError("method", None, f"must be cvodes or rk4, got {self.method!r}")
        if self.amplitude_max_mm is not None and not self.amplitude_max_mm > 0:
            raise InputError("amplitude_max_mm", None, f"must be > 0 mm or None, got {self.amplitude_max_mm!r}")
        if not (isinstance(self.max_extend, int) and self.max_extend >= 0):
            raise InputError("max_extend", None, f"must be an integer >= 0, got {self.max_extend!r}")
        if not math.isfinite(self.disturbance_mm):
            raise InputError("disturbance_mm", None, f"must be a finite displacement in mm, got {self.disturbance_mm!r}")

    def n_up(self) -> int:
        """Number of speeds of the up ramp."""
        return int(math.floor((self.vmax_kmh - self.vmin_kmh) / self.step_kmh + 1e-9)) + 1


@dataclass(frozen=True)
class BruteForceResult:
    """v_b on the way up, v_n on the way down, and the branch.

    Attributes
    ----------
    gyro : str
    hopf_speed_kmh, nonlinear_critical_speed_kmh : float, km/h
        v_b (first periodic speed up) and v_n (first return to rest down); NaN when absent.
    hopf_bracket_kmh, nonlinear_critical_bracket_kmh : list of 2 floats, km/h
        The true points lie in between.
    status : {"finished", "no_periodic", "no_return"}
    message : str
        What ended the up ramp, and v_b / v_n, in km/h.
    steps, resumed_steps : int
    elapsed_s : float, s
        Wall time of all steps, including those before a resume.
    speed_kmh, amplitude_mm, direction, state, frequency_hz : lists (steps,)
        The branch (km/h, mm, "up"/"down", classification, Hz).
    rows : list of dict
        One row per step with the :data:`BRANCH_COLUMNS`.
    settings : dict
        The settings used (with the backend and the oscillation criteria).
    wall_s : float, s
        Wall time of this call.
    """

    gyro: str
    hopf_speed_kmh: float
    nonlinear_critical_speed_kmh: float
    hopf_bracket_kmh: list[float]
    nonlinear_critical_bracket_kmh: list[float]
    status: str
    message: str
    steps: int
    resumed_steps: int
    elapsed_s: float
    speed_kmh: list[float]
    amplitude_mm: list[float]
    direction: list[str]
    state: list[str]
    frequency_hz: list[float]
    rows: list[dict[str, Any]] = field(repr=False)
    settings: dict[str, Any] = field(repr=False)
    wall_s: float = 0.0

    def to_json(self) -> dict[str, Any]:
        """Every field except ``rows`` (the branch columns are there as lists)."""
        return {k: v for k, v in asdict(self).items() if k != "rows"}


def study(setup: Any, settings: BruteForceSettings = BruteForceSettings(), *, store: Any = None,
          resume: bool = False, progress: bool = False,
          on_step: Callable[[int, int, Any], None] | None = None,
          start_state: np.ndarray | None = None) -> BruteForceResult:
    """True's ramp method on the vehicle: v_b on the way up, v_n on the way down.

    Parameters
    ----------
    setup : VehicleSetup
        From :func:`railhunt.analysis.vehicle_problem.vehicle_problem` (backend "sx" or "c").
    settings : BruteForceSettings
    store : railhunt.continuation.ramp.RampStore or None
        Where every finished step is appended (None: kept in memory only).
    resume : bool
        Continue the ramp in ``store`` (same settings required).
    progress : bool
        tqdm bar over the speed steps on stderr.
    on_step : callable ``(steps_done, steps_planned, RampStep)``, optional
        Called after each newly computed step is stored (may raise KeyboardInterrupt to stop;
        the finished steps stay in the store for ``resume``).
    start_state : array (52,), optional
        A state on a cycle at ``vmax_kmh`` (e.g. the end of a run from a large disturbance):
        no up ramp; the ramp goes down from that cycle (``ramp(start="cycle")``), and v_n is
        the lower end of its branch (v_b is NaN).

    Returns
    -------
    BruteForceResult
    """
    from railhunt.continuation.ramp import RampResumeError, ramp

    wall0 = time.perf_counter()
    if resume and store is None:
        raise InputError("resume", None, "needs a ramp store (the folder given by --out) holding the stored ramp")
    o = settings
    vehicle, problem = setup.vehicle, setup.problem
    if start_state is not None:
        problem = problem.with_x0(np.asarray(start_state, float).reshape(-1))
    iy = vehicle.index("y_w1")
    d = np.zeros(vehicle.n_states)
    d[iy] = o.disturbance_mm * 1e-3
    sim = simulation_settings(o.method, rtol=o.rtol, atol=o.atol, rk4_step=o.rk4_step, dt_out=o.dt_out)
    crit = vehicle_criteria()
    v0, v1, h = (kmh_to_ms(v) for v in (o.vmin_kmh, o.vmax_kmh, o.step_kmh))
    bar = None
    if progress:
        from tqdm import tqdm

        # our own bar (km/h in the postfix; the ramp's own bar would show m/s)
        bar = tqdm(total=o.n_up(), desc=f"brute force gyro {setup.gyro}", unit="step", file=sys.stderr, leave=False,
                   dynamic_ncols=True)

    def step_done(done: int, planned: int, st: Any) -> None:
        if bar is not None:
            bar.total = planned
            bar.n = done
            bar.set_postfix_str(f"{st.direction} {_kmh(st.value):g} km/h {st.state}", refresh=False)
            bar.refresh()
        if on_step is not None:
            on_step(done, planned, st)

    try:
        res = ramp(problem, "speed", v0, v1, h, d, iy, o.t_settle, o.dt_out, window=o.window, settings=sim,
                   criteria=crit, amplitude_max=None if o.amplitude_max_mm is None else o.amplitude_max_mm * 1e-3,
                   max_extend=o.max_extend, stop=contact_bounds(vehicle), store=store, resume=resume,
                   progress=step_done, progress_bar=False, identity=run_identity_of(setup, o),
                   start="rest" if start_state is None else "cycle")
    except RampResumeError as err:
        if err.kind == "holds_steps":
            raise InputError("--out", None, f"{store.path} holds finished ramp steps; add --resume to continue "
                                            "them, or choose another --out") from None
        raise InputError("--resume" if resume else "--out", None, str(err)) from None
    finally:
        if bar is not None:
            bar.close()

    kmh = [_kmh(v) for v in res.value]
    steps = store.read_steps(problem.state_names) if store is not None else []
    used = {"vmin_kmh": float(o.vmin_kmh), "vmax_kmh": float(o.vmax_kmh), "step_kmh": float(o.step_kmh),
            "t_settle_s": float(o.t_settle), "window_s": float(o.window), "dt_out_s": float(o.dt_out),
            "method": o.method, "backend": setup.backend, "rtol": o.rtol if o.method == "cvodes" else None,
            "atol": o.atol if o.method == "cvodes" else None,
            "rk4_step_s": sim.max_step if o.method == "rk4" else None,
            "amplitude_max_mm": o.amplitude_max_mm, "max_extend": int(o.max_extend),
            "disturbance_mm": float(o.disturbance_mm), "zero_tol_mm": DEFAULT_ZERO_TOL * 1e3,
            "criteria": {k: v for k, v in vars(crit).items()}}
    return BruteForceResult(
        gyro=setup.gyro, hopf_speed_kmh=_kmh(res.v_b), nonlinear_critical_speed_kmh=_kmh(res.v_n),
        hopf_bracket_kmh=[_kmh(v) for v in res.v_b_bracket],
        nonlinear_critical_bracket_kmh=[_kmh(v) for v in res.v_n_bracket],
        status=res.status, message=_summary_message(res, kmh, steps, o.amplitude_max_mm, o.vmax_kmh),
        steps=int(res.value.size), resumed_steps=int(res.resumed_steps), elapsed_s=float(res.elapsed_s),
        speed_kmh=kmh, amplitude_mm=[float(a) * 1e3 for a in res.amplitude],
        direction=[str(s) for s in res.direction], state=[str(s) for s in res.state],
        frequency_hz=[float(f) for f in res.frequency], rows=_rows(res, kmh, steps), settings=used,
        wall_s=time.perf_counter() - wall0)


def run_identity_of(setup: Any, o: BruteForceSettings) -> dict[str, str]:
    """The ramp store's run identity: parameters, gyro, profiles by content, options as typed (km/h, s)."""
    from railhunt.analysis.run_identity import run_identity

    return run_identity(setup.params, setup.gyro, {
        "--vmin": f"{float(o.vmin_kmh)!r} km/h", "--vmax": f"{float(o.vmax_kmh)!r} km/h",
        "--step": f"{float(o.step_kmh)!r} km/h", "--t-settle": f"{float(o.t_settle)!r} s",
        "--window": f"{float(o.window)!r} s", "dt_out": f"{float(o.dt_out)!r} s", "method": o.method,
        "backend": setup.backend, "rtol": repr(o.rtol), "atol": f"{o.atol!r} m", "rk4_step": f"{o.rk4_step!r} s",
        "amplitude_max": "none" if o.amplitude_max_mm is None else f"{float(o.amplitude_max_mm)!r} mm",
        "max_extend": str(o.max_extend), "disturbance": f"{float(o.disturbance_mm)!r} mm"})


def _kmh(v: float) -> float:
    """m/s -> km/h with the round-off of the grid removed (10 significant digits)."""
    v = float(v)
    return v if math.isnan(v) else float(f"{ms_to_kmh(v):.10g}")


def _message_kmh(msg: str) -> str:
    """The ramp's step messages may speak of ``speed = <m/s>``; restate those values in km/h."""
    import re

    return re.sub(r"speed = ([0-9.eE+-]+)", lambda m: f"speed = {ms_to_kmh(float(m.group(1))):.4g} km/h", msg)


def _summary_message(res: Any, kmh: list[float], steps: list[Any], amplitude_max_mm: float | None,
                     vmax_kmh: float) -> str:
    """What ended the up ramp, and v_b / v_n, in km/h."""
    up = [i for i, d in enumerate(res.direction) if d == "up"]
    why = f"up ramp reached vmax = {vmax_kmh:g} km/h"
    if up:
        i = up[-1]
        st = steps[i] if i < len(steps) else None
        if st is not None and st.run_status != "finished":
            why = f"up ramp ended at {kmh[i]:g} km/h: {_message_kmh(st.message)}"
        elif amplitude_max_mm is not None and res.amplitude[i] * 1e3 > amplitude_max_mm:
            why = f"up ramp ended at {kmh[i]:g} km/h: amplitude {res.amplitude[i] * 1e3:.3g} mm > {amplitude_max_mm:g} mm"
        elif "stopped" in res.message or "failed" in res.message:
            why = f"up ramp ended at {kmh[i]:g} km/h: the run did not finish"
    vb, vn = _kmh(res.v_b), _kmh(res.v_n)
    tail = {"finished": f"v_b = {vb:g} km/h, v_n = {vn:g} km/h",
            "no_periodic": "no periodic run on the way up",
            "no_return": f"v_b = {vb:g} km/h; no return to rest on the way down"}.get(res.status, res.status)
    return f"{why}; {tail}"


def _rows(res: Any, kmh: list[float], steps: list[Any]) -> list[dict[str, Any]]:
    """Branch rows; the per-step run status, times and message come from the ramp store's steps."""
    rows = []
    for i, v in enumerate(kmh):
        st = steps[i] if i < len(steps) else None
        rows.append({"speed_kmh": v, "amplitude_mm": float(res.amplitude[i]) * 1e3, "direction": str(res.direction[i]),
                     "state": str(res.state[i]), "frequency_hz": float(res.frequency[i]),
                     "decay_ratio": float(res.decay_ratio[i]),
                     "run_status": st.run_status if st else "", "t_sim_s": st.t_sim_s if st else math.nan,
                     "elapsed_s": st.elapsed_s if st else math.nan,
                     "message": _message_kmh(st.message) if st else ""})
    return rows
