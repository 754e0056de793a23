"""Time integration of the full nonlinear vehicle at one speed (the paper's Figures 9-15).

:func:`study` takes the vehicle (:func:`railhunt.analysis.vehicle_problem.vehicle_problem`) and
:class:`SimulationSettings`, disturbs wheelset 1 laterally by ``y0_mm`` and integrates with
:func:`railhunt.continuation.simulate.simulate`.  It returns every state on a fixed sample
grid, the gyroscopic moment about z and the total yaw moment of wheelset 1, and a
classification of ``y_w1`` over the last seconds.

Contact-table guard
-------------------
The contact tables cover ``vehicle.contact.y_min <= y_w <= vehicle.contact.y_max``
(about +-9.2 mm for LMA/60E1 with the rigid tables, the computed flange-climb limit with the
quasi-elastic ones, +-12 mm with flexible rails).  A wheelset outside that range is in flange
climb / derailment, where the model has no contact data: the run stops at the first sample
outside, with ``status="stopped"`` and a message naming the wheelset, its lateral shift
and the time, and keeps every sample up to that one.  When CVODES fails inside the
interval in which a wheelset leaves the table (it usually does), the interval is
re-integrated with fine RK4 steps to locate the exit (:func:`locate_table_exit`); the exit
state is then appended as the last sample (at its own time, off the output grid).

Further stop criteria (derailment: Y/Q above Nadal's limit for longer than a given time,
flange climb) go in ``SimulationSettings.stop_criteria``: each is a :class:`StopCriterion`
that, given the vehicle set-up, returns the ``stop(t, x)`` condition of
:func:`railhunt.continuation.simulate.simulate`; the first one that triggers stops the run
with ``status="stopped"`` and its message.

Classification
--------------
:func:`railhunt.continuation.oscillation.classify` on ``y_w1`` over the last ``window``
seconds (default ``min(8 s, t_end / 2)``: twelve periods of the 1.5 Hz hunting mode) with
:data:`CRITERIA`: ``"stationary"`` when the half peak-to-peak value is below
``zero_tol`` = 5e-6 m (1 % of the paper's 0.5 mm disturbance) or the peak amplitude
falls by more than 10 % over six periods (about 1.7 % per period) without slowing down;
``"periodic"`` when the last seven peak amplitudes agree within 5 % of their mean;
otherwise ``"growing"`` (more than 10 % growth over six periods) or ``"undecided"``.

Why six periods and 10 %: just above the Hopf speed the motion settles on a small
(~2 mm) cycle through a slowly decaying beat of period ~7 hunting periods (a second,
weakly damped mode; measured at 400 km/h: peak modulation +-25 % at 10 s, +-7 % at 20 s,
+-5 % at 60 s).  Comparing peaks three periods apart (the generic default) reads that
beat as decay or growth and calls a 2 mm oscillation "stationary"; six periods apart
and a 10 % threshold the beat moves the ratio by less than 0.9 x modulation depth, while
a true return to rest decays by more than 1.7 % per period more than 3 km/h below the
Hopf speed.

Backends (measured on the nominal vehicle, gyro "none", 650 km/h, 2 cores)
----------------------------------------------------------------------------
CVODES: CasADi SX virtual machine 1.48 s, compiled C 1.65 s for 2 simulated seconds on the
limit cycle: no gain, so ``backend="auto"`` uses ``"sx"`` (no compile).  RK4 with
h = 1e-4 s: SX 2.9 s, C 0.5 s per simulated second as a CasADi external; with the set-up
backend ``"fast"`` the whole RK4 loop runs in C over the compiled f
(:mod:`railhunt.continuation.native_rk4`; elastic contact in flange hunting at 600 km/h: 0.16 s
per simulated second against 0.77 s on the SX virtual machine), so ``"auto"`` uses ``"fast"``
for RK4 (the compiled library is cached on disk; a cold build takes about 15 s).
:func:`resolve_backend` makes that choice for the caller, who passes it to
:func:`~railhunt.analysis.vehicle_problem.vehicle_problem`.
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from typing import Any, Callable, Protocol

import numpy as np

from railhunt.analysis.studies.derailment import (DERAIL_TIME_S, check_derail_time, derailment_histories,
                                                  derailment_summary, nadal_stop, wheel_labels)
from railhunt.model.errors import InputError

__all__ = ["SimulationSettings", "SimulationResult", "StopCriterion", "study", "contact_bounds", "resolve_backend",
           "DEFAULT_ZERO_TOL", "RK4_STEP", "WINDOW_MAX", "METHODS",
           "simulation_settings", "locate_table_exit", "left_table_message", "wheelset_moments", "vehicle_criteria",
           "CRITERIA"]

#: m, classification threshold: 1 % of the paper's 0.5 mm disturbance
DEFAULT_ZERO_TOL = 5e-6
#: s, fixed step of the RK4 option.  Step-halving on LMA/60E1 (elastic contact, flexible rails, 6 s from a
#: 6 mm disturbance, compiled f): at 690 km/h in flange hunting h = 2e-4 / 4e-4 / 8e-4 s stay within
#: 3.2e-6 / 8.2e-6 / 3.8e-4 (largest state deviation over the run, relative) of h = 1e-4 s and the
#: amplitude within 1e-6; at 440 km/h, 12 s, the amplitude of h = 2e-4 s is that of 1e-4 s to 4e-10; the rigid
#: tables at 400 km/h: 1.1e-8.  RK4 is stable to at least 8e-4 s on both contacts; 2e-4 s keeps the
#: trajectories to a few parts per million at half the cost of 1e-4 s
#: (``tests/analysis/test_simulation_step.py`` checks it against h / 2)
RK4_STEP = 2e-4
#: most samples one simulation keeps (52 states + derived columns, 8 bytes each: ~0.5 GB)
MAX_SAMPLES = 1_000_000
#: s, longest default classification window
WINDOW_MAX = 8.0
#: classification thresholds shared with the brute-force ramp (see the module docstring)
CRITERIA = dict(zero_tol=DEFAULT_ZERO_TOL, n_periods=6, decay_tol=0.1, growth_tol=0.1, periodic_tol=0.05)
#: CVODES steps per sample interval (see :func:`simulation_settings`)
MAX_NUM_STEPS = 500
METHODS = ("cvodes", "rk4")
BACKENDS = ("auto", "sx", "c")



def resolve_backend(backend: str, method: str) -> str:
    """The set-up backend ``"auto"`` stands for: ``"sx"`` for CVODES, ``"fast"`` for RK4 (see module doc)."""
    if backend not in BACKENDS:
        raise InputError("backend", None, f"must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if backend != "auto":
        return backend
    return "fast" if method == "rk4" else "sx"


def contact_bounds(vehicle: Any):
    """A :class:`~railhunt.continuation.simulate.StateBounds` keeping every ``y_w`` inside the contact table."""
    from railhunt.continuation.simulate import StateBounds
    from railhunt.model.vehicle import WHEELSETS

    lo, hi = float(vehicle.contact.y_min), float(vehicle.contact.y_max)
    return StateBounds({f"y_{w}": (lo, hi) for w in WHEELSETS},
                       "wheelset left the contact table (flange climb / derailment)")


@dataclass(frozen=True)
class SimulationResult:
    """One time integration of the vehicle.

    Attributes
    ----------
    t : array (k,), s
        Sample times.
    x : array (k, 52)
        States (SI: m, rad, m/s, rad/s) in ``state_names`` order.
    state_names : tuple of str (52,)
    M_gz : array (k,), N m
        Gyroscopic moment about z of wheelset 1 (zero unless gyro is "z" or "both").
    yaw_moment_total : array (k,), N m
        Total yaw moment on wheelset 1 (suspension + creep + normal forces + M_gz).
    speed_kmh : float, km/h
    gyro, method, backend : str
        ``backend`` is the one actually used.
    y0_mm : float, mm
        Initial lateral displacement of wheelset 1 added to ``x0``.
    state : {"stationary", "periodic", "growing", "undecided"}
        Classification of ``y_w1`` over the last ``window`` seconds.
    amplitude_mm : float, mm
        ``max |y_w1|`` over the window.
    frequency_hz : float, Hz
        Of ``y_w1`` over the window (NaN unless oscillating).
    decay_ratio : float
        Peak ratio over three periods (NaN when fewer periods).
    classification : str
        Which rule decided.
    window : float, s
    status : {"finished", "stopped", "failed"}
        Reached ``t_end``; left the contact table; integrator failure (samples kept).
    message : str
    t_end : float, s
        Requested end time.
    wall_s : float, s
        Wall time of the integration.
    """

    t: np.ndarray
    x: np.ndarray = field(repr=False)
    state_names: tuple[str, ...] = field(repr=False)
    M_gz: np.ndarray = field(repr=False)
    yaw_moment_total: np.ndarray = field(repr=False)
    speed_kmh: float = 0.0
    gyro: str = "both"
    method: str = "cvodes"
    backend: str = "sx"
    y0_mm: float = 0.5
    state: str = "undecided"
    amplitude_mm: float = float("nan")
    frequency_hz: float = float("nan")
    decay_ratio: float = float("nan")
    classification: str = ""
    window: float = 0.0
    status: str = "finished"
    message: str = ""
    t_end: float = 0.0
    wall_s: float = 0.0
    settings: SimulationSettings | None = field(default=None, repr=False)
    Y_over_Q: np.ndarray | None = field(default=None, repr=False)
    nadal_limit: np.ndarray | None = field(default=None, repr=False)

    def __getitem__(self, name: str) -> np.ndarray:
        """Time history (k,) of state ``name`` (or ``"M_gz"``, ``"yaw_moment_total"``, ``"t"``,
        ``"Y_over_Q_w1L"``, ``"nadal_limit_w3R"``, ...)."""
        if name in ("t", "M_gz", "yaw_moment_total"):
            return getattr(self, name)
        for what in ("Y_over_Q", "nadal_limit"):
            if name.startswith(what + "_w") and getattr(self, what) is not None:
                labels = wheel_labels(getattr(self, what).shape[1] // 2)
                if name[len(what) + 1:] in labels:
                    return getattr(self, what)[:, labels.index(name[len(what) + 1:])]
        try:
            return self.x[:, self.state_names.index(name)]
        except ValueError:
            raise KeyError(f"unknown state {name!r}") from None

    @property
    def x_end(self) -> np.ndarray:
        """State (52,) at the last computed sample."""
        return self.x[-1].copy()

    def to_json(self) -> dict[str, Any]:
        """The scalar results (JSON-friendly; no time histories)."""
        return {"speed_kmh": self.speed_kmh, "gyro": self.gyro, "method": self.method, "backend": self.backend,
                "y0_mm": self.y0_mm, "t_end": self.t_end, "t_last": float(self.t[-1]), "samples": int(self.t.size),
                "state": self.state, "amplitude_mm": self.amplitude_mm,
                "frequency_hz": self.frequency_hz if self.state == "periodic" else None,
                "oscillation_frequency_hz": self.frequency_hz, "decay_ratio": self.decay_ratio,
                "classification": self.classification, "window_s": self.window, "status": self.status,
                "message": self.message, "wall_s": self.wall_s,
                "derailment": derailment_summary(self.t, self.Y_over_Q, self.nadal_limit),
                "settings": None if self.settings is None else self.settings.to_json()}


class StopCriterion(Protocol):
    """A stop rule for the vehicle: given the set-up, the ``stop(t, x) -> str | None`` of a run.

    ``stop`` is called at every sample with the time (s) and the state (52,) and returns a
    message when the run must end there (it may keep state between calls, e.g. how long
    Y/Q has been above Nadal's limit).  Build a fresh one per run.
    """

    def __call__(self, setup: Any) -> Callable[[float, np.ndarray], "str | None"]: ...


def _positive(name: str, value: Any, unit: str) -> None:
    try:
        ok = math.isfinite(value) and value > 0
    except TypeError:
        ok = False
    if not ok:
        raise InputError(name.replace("_", "-"), None, f"must be a positive finite time in {unit}, got {value!r}")


@dataclass(frozen=True)
class SimulationSettings:
    """One run of :func:`study`.

    Parameters
    ----------
    speed_kmh : float, km/h
    y0_mm : float, mm
        Added to ``y_w1`` of the initial state.
    t_end : float, s
        Simulated time (> 0).
    dt_out : float, s
        Sample interval of the output (``<= t_end``).
    method : {"cvodes", "rk4"}
        Stiff variable-step BDF (CVODES, tolerances ``rtol``/``atol``) or the paper's
        fixed-step classical Runge-Kutta with step ``rk4_step``.
    rtol, atol : float
        CVODES tolerances (atol in state units).
    rk4_step : float, s
        RK4 step (at most ``dt_out``).
    window : float or None, s
        Classified tail (default ``min(8 s, t_end / 2)``).
    zero_tol : float, m
        Half peak-to-peak ``y_w1`` below which the motion is at rest.
    x0 : tuple of float (52,) or None
        Initial state before the disturbance (default: centred vehicle at rest).
    stop_criteria : tuple of StopCriterion
        Stop rules beyond the contact-table guard, which is always on (module docstring).
    derail_time_s : float or None, s
        Stop when a wheel's Y/Q stays above its Nadal limit for this long
        (:mod:`railhunt.analysis.studies.derailment`); None: no derailment stop.
    """

    speed_kmh: float = 300.0
    y0_mm: float = 0.5
    t_end: float = 20.0
    dt_out: float = 0.005
    method: str = "cvodes"
    rtol: float = 1e-8
    atol: float = 1e-10
    rk4_step: float = RK4_STEP
    window: float | None = None
    zero_tol: float = DEFAULT_ZERO_TOL
    x0: tuple[float, ...] | None = None
    stop_criteria: tuple[StopCriterion, ...] = ()
    derail_time_s: float | None = DERAIL_TIME_S

    def __post_init__(self) -> None:
        _positive("t_end", self.t_end, "s")
        _positive("dt_out", self.dt_out, "s")
        if self.dt_out > self.t_end:
            raise InputError("dt_out", None, f"must be <= t_end = {self.t_end!r} s, got {self.dt_out!r}")
        samples = self.t_end / self.dt_out
        if samples > MAX_SAMPLES:
            # every sample of the 52 states is kept (and derived yaw moments): bound the memory
            raise InputError("--t-end", None, f"{self.t_end:g} s at --dt-out {self.dt_out:g} s is {samples:.3g} "
                                              f"samples; at most {MAX_SAMPLES:,} are kept (about "
                                              f"{MAX_SAMPLES * 60 * 8 / 1e9:.1f} GB): shorten --t-end or raise --dt-out")
        if not (isinstance(self.speed_kmh, (int, float)) and math.isfinite(self.speed_kmh) and self.speed_kmh > 0):
            raise InputError("speed", None, f"must be a positive finite speed in km/h, got {self.speed_kmh!r}")
        if not (isinstance(self.y0_mm, (int, float)) and math.isfinite(self.y0_mm)):
            raise InputError("y0", None, f"must be a finite displacement in mm, got {self.y0_mm!r}")
        if self.method not in METHODS:
            raise InputError("method", None, f"must be one of {', '.join(METHODS)}, got {self.method!r}")
        if self.method == "rk4":
            _positive("rk4_step", self.rk4_step, "s")
        if self.window is not None:
            _positive("window", self.window, "s")
        if self.derail_time_s is not None:
            object.__setattr__(self, "derail_time_s", check_derail_time(self.derail_time_s))
        if self.x0 is not None:
            object.__setattr__(self, "x0", tuple(float(v) for v in np.asarray(self.x0, float).reshape(-1)))
        if not all(callable(c) for c in self.stop_criteria):
            raise InputError("stop_criteria", None, f"must be callables (setup) -> stop(t, x), got {self.stop_criteria!r}")

    def to_json(self) -> dict[str, Any]:
        """The settings as plain values (``x0`` as a count, stop criteria by name)."""
        d = {k: v for k, v in asdict(self).items() if k not in ("x0", "stop_criteria")}
        d["x0"] = None if self.x0 is None else f"{len(self.x0)} values"
        d["stop_criteria"] = [getattr(c, "__name__", type(c).__name__) for c in self.stop_criteria]
        return d


def _stop_condition(setup: Any, settings: SimulationSettings, p: np.ndarray):
    """The contact-table bounds, joined with the derailment rule and the settings' stop criteria."""
    bounds = contact_bounds(setup.vehicle)
    extra = [c(setup) for c in settings.stop_criteria]
    if settings.derail_time_s is not None:
        extra.insert(0, nadal_stop(setup.vehicle.outputs, p, settings.derail_time_s))
    if not extra:
        return bounds
    from railhunt.continuation.simulate import _stop_checker

    table = _stop_checker(setup.problem, bounds)

    def stop(t: float, x: np.ndarray) -> str | None:
        hit = table(np.array([t]), np.asarray(x, float).reshape(1, -1))
        if hit is not None:
            return hit[1]
        for rule in extra:
            msg = rule(t, x)
            if msg:
                return msg
        return None

    return stop


def study(setup: Any, settings: SimulationSettings = SimulationSettings(),
          progress: Callable[[float, float], None] | None = None) -> SimulationResult:
    """Integrate the nonlinear vehicle at a constant speed from a lateral disturbance of wheelset 1.

    Parameters
    ----------
    setup : VehicleSetup
        From :func:`railhunt.analysis.vehicle_problem.vehicle_problem` (backend "sx" or "c";
        :func:`resolve_backend` says which is faster for a method).
    settings : SimulationSettings
    progress : callable ``(t_done, t_end)``, optional

    Returns
    -------
    SimulationResult
    """
    from railhunt.continuation.oscillation import classify
    from railhunt.continuation.simulate import simulate

    vehicle, problem = setup.vehicle, setup.problem
    lo, hi = float(vehicle.contact.y_min), float(vehicle.contact.y_max)
    iy = vehicle.index("y_w1")
    x = np.zeros(vehicle.n_states) if settings.x0 is None else np.array(settings.x0, float)
    if x.size != vehicle.n_states:
        raise InputError("x0", None, f"must have {vehicle.n_states} entries, got {x.size}")
    x[iy] += settings.y0_mm * 1e-3
    if not lo <= x[iy] <= hi:
        raise InputError("y0", None, f"y_w1 = {x[iy] * 1e3:.4g} mm is outside the contact table "
                                     f"[{lo * 1e3:.4g}, {hi * 1e3:.4g}] mm")
    t_end, dt_out = settings.t_end, settings.dt_out
    sim = simulation_settings(settings.method, rtol=settings.rtol, atol=settings.atol, rk4_step=settings.rk4_step,
                              dt_out=dt_out)
    p = setup.p(settings.speed_kmh)
    wall0 = time.perf_counter()
    tr = simulate(problem, x, p, t_end, dt_out, stop=_stop_condition(setup, settings, p), progress=progress,
                  settings=sim)
    wall = time.perf_counter() - wall0
    t_all, x_all, status, message = tr.t, tr.x, tr.status, tr.message
    if status == "failed":
        hit = locate_table_exit(problem, vehicle, tr.x_end, p, dt_out)
        if hit is not None:
            t_all = np.append(t_all, tr.t_last + hit[0])
            x_all = np.vstack([x_all, hit[1]])
            status = "stopped"
    y_last = x_all[-1, [vehicle.index(f"y_{w}") for w in _wheelsets()]]
    if status == "stopped" and not np.all((lo <= y_last) & (y_last <= hi)):
        message = left_table_message(vehicle, float(t_all[-1]), x_all[-1])
        if tr.status == "failed":
            message += f" (located by RK4 refinement after CVODES failed: {tr.message})"
    Mgz, Myaw = wheelset_moments(vehicle, x_all, p)
    derail = derailment_histories(vehicle.outputs, x_all, p)
    win = min(WINDOW_MAX, 0.5 * t_end) if settings.window is None else float(settings.window)
    y = x_all[:, iy]
    if t_all.size >= 2:
        c = classify(t_all, y, window=min(win, float(t_all[-1] - t_all[0])),
                     criteria=vehicle_criteria(settings.zero_tol))
        state, amp, freq, ratio, why = c.state, c.amplitude, c.frequency_hz, c.decay_ratio, c.message
    else:
        state, amp, freq, ratio, why = "undecided", abs(float(y[-1])), float("nan"), float("nan"), "fewer than 2 samples"
    if status != "finished":
        why = f"{why} (run {status} at t = {float(t_all[-1]):.6g} s)"
    return SimulationResult(t=t_all, x=x_all, state_names=tuple(problem.state_names), M_gz=Mgz, yaw_moment_total=Myaw,
                            speed_kmh=float(settings.speed_kmh), gyro=setup.gyro, method=settings.method,
                            backend=setup.backend, y0_mm=float(settings.y0_mm), state=state,
                            amplitude_mm=float(amp) * 1e3, frequency_hz=float(freq), decay_ratio=float(ratio),
                            classification=why, window=win, status=status, message=message, t_end=float(t_end),
                            wall_s=wall, settings=settings, Y_over_Q=derail["Y_over_Q"],
                            nadal_limit=derail["nadal_limit"])


def _wheelsets() -> tuple[str, ...]:
    from railhunt.model.vehicle import WHEELSETS

    return tuple(WHEELSETS)


def vehicle_criteria(zero_tol: float = DEFAULT_ZERO_TOL):
    """:class:`~railhunt.continuation.oscillation.OscillationCriteria` for ``y_w1`` (module docstring)."""
    from railhunt.continuation.oscillation import OscillationCriteria

    return OscillationCriteria(**{**CRITERIA, "zero_tol": float(zero_tol)})


def simulation_settings(method: str, rtol: float = 1e-8, atol: float = 1e-10, rk4_step: float = RK4_STEP,
                        dt_out: float = 0.005):
    """:class:`~railhunt.continuation.simulate.SimulationSettings` for the vehicle.

    CVODES gets at most :data:`MAX_NUM_STEPS` steps per sample interval: on the table a
    5 ms sample takes a few dozen steps even in flange contact, while a wheelset that
    leaves the table meets the steep linear continuation of the flange columns and would
    otherwise grind through 1e5 tiny steps (measured: 320 s) before failing.
    """
    from railhunt.continuation.simulate import SimulationSettings

    if method == "cvodes":
        return SimulationSettings(method="cvodes", rtol=rtol, atol=atol, max_num_steps=MAX_NUM_STEPS)
    return SimulationSettings(method="rk4", max_step=min(rk4_step, dt_out))


def locate_table_exit(problem: Any, vehicle: Any, x: np.ndarray, p: np.ndarray, dt_out: float,
                      dt_fine: float = 1e-4) -> tuple[float, np.ndarray] | None:
    """Whether a wheelset leaves the contact table within one sample interval after ``x``.

    CVODES fails when a wheelset leaves the table inside a sample interval (beyond the
    table the flange columns continue linearly and the model becomes arbitrarily stiff),
    so the bound check at the samples never sees it.  This re-integrates that interval
    from the last good state ``x`` (52,) with RK4 (h = dt_fine / 4) and output every
    ``dt_fine`` s, stopping at the table edge.

    Returns
    -------
    (tau, x_out) or None
        Time after ``x`` (s) and state (52,) of the first fine sample outside the table;
        None when the wheelsets stay on the table (the failure has another cause).
    """
    from railhunt.continuation.simulate import simulate

    tr = simulate(problem, x, p, dt_out, min(dt_fine, dt_out), method="rk4", max_step=min(dt_fine, dt_out) / 4,
                  stop=contact_bounds(vehicle))
    if tr.status != "stopped":
        return None
    return float(tr.t_last), tr.x_end.copy()


def left_table_message(vehicle: Any, t: float, x: np.ndarray) -> str:
    """Which wheelset left the contact table, where and when (for a stopped run's last state ``x`` (52,))."""
    from railhunt.model.vehicle import WHEELSETS

    lo, hi = float(vehicle.contact.y_min), float(vehicle.contact.y_max)
    out = []
    for k, w in enumerate(WHEELSETS, start=1):
        y = float(x[vehicle.index(f"y_{w}")])
        if not lo <= y <= hi:
            out.append(f"wheelset {k} (y_{w} = {y * 1e3:.3f} mm)")
    who = ", ".join(out) if out else "a wheelset"
    meta = getattr(vehicle.contact, "meta", None) or {}
    climb = meta.get("climb_limit_m")
    y_table_max = float(vehicle.params.get("y_table_max"))
    if climb is not None and max(-lo, hi) < y_table_max - 1e-9:
        # the quasi-elastic table was cut short of y_table_max by the flange-climb limit
        return (f"flange climb: {who} passed the flange-climb limit +-{abs(float(climb)) * 1e3:.4g} mm of the "
                f"contact ({meta.get('climb_limit_reason', '')}) at t = {t:.4g} s; the run stopped and keeps the "
                "samples up to this one")
    return (f"{who} left the contact table [{lo * 1e3:.4g}, {hi * 1e3:.4g}] mm at t = {t:.4g} s: "
            "flange climb / derailment, the model has no contact data there; the run stopped and keeps "
            "the samples up to this one")


def wheelset_moments(vehicle: Any, X: np.ndarray, p: np.ndarray, wheelset: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """``M_gz`` and ``yaw_moment_total`` (k,) N m of one wheelset (1..4) along the states ``X`` (k, 52)."""
    X = np.atleast_2d(np.asarray(X, float))
    k = X.shape[0]
    F = vehicle.outputs.map(k)
    out = F(x=X.T, p=np.repeat(np.asarray(p, float).reshape(-1, 1), k, axis=1))
    i = wheelset - 1
    return (np.asarray(out["M_gz"], float).reshape(4, k)[i].copy(),
            np.asarray(out["yaw_moment_total"], float).reshape(4, k)[i].copy())
