"""Target-speed solver: the value of one parameter at which the Hopf speed equals a target speed.

Two routes, chosen by the parameter:

* **vehicle parameters** (any of :func:`railhunt.model.vehicle.symbolic_parameter_names`,
  e.g. ``c_sx``, ``k_px``, ``m_t``): the parameter becomes a symbolic input of the
  vehicle, and the answer is a solution of the augmented Hopf system of
  :func:`railhunt.continuation.solve_hopf` with the *parameter free and the speed fixed at
  the target* (Newton with CasADi's exact Jacobian, quadratic convergence).  The Newton
  start comes from the Hopf point of the first eigenvalue crossing at the starting value,
  followed by pseudo-arclength along its Hopf curve in (speed, parameter)
  (:func:`railhunt.continuation.two_parameter.hopf_curve`) until the speed reaches the
  target; a curve that turns back in the parameter is followed, not lost.
* **contact and track parameters** (``conicity``, ``delta_0``, ``epsilon``, ``sigma``,
  ``rail_inclination``, ``flange_back``, ``gauge``, ``mu``, ...): the contact tables are
  rebuilt for every iterate (the models are cached per contact data by
  :func:`railhunt.analysis.vehicle_problem.contact_for`, the profile tables on disk).  The
  tables are not differentiable in these parameters, so the scalar equation
  ``V_hopf(value) = target`` is solved by the secant method, switching to Brent's
  bracketed method (inverse quadratic / secant / bisection) as soon as a sign change is
  known or when ``bracket`` is given.  ``V_hopf`` is the Hopf speed of the *first*
  eigenvalue crossing, so it can jump where another mode becomes the first to cross.

At the solution the study reports the first crossing of the eigenvalues (is the solved Hopf
point really the linear critical speed, or does another mode cross first?), the unstable
mode, the other gyroscopic case and optionally the fold of cycles (the nonlinear critical
speed, by shooting continuation).  Speeds are km/h at this interface, SI inside.

The printed-equation switches (:mod:`railhunt.model.printed`) come with the parameters (their
key ``printed``): every vehicle of the study, the fold's compiled shooting vehicle included, is
built from them.
"""
from __future__ import annotations

import copy
import math
from dataclasses import asdict, dataclass, field
from typing import Any, Callable

import numpy as np
from scipy.optimize import brentq

from railhunt.analysis.vehicle_problem import GYRO_OPTIONS, vehicle_problem
from railhunt.continuation import CurveSettings, HopfPoint, solve_hopf
from railhunt.continuation.jsonable import json_ready
from railhunt.continuation.lru import LRUCache
from railhunt.continuation.two_parameter import Codim2Settings, hopf_curve
from railhunt.model.errors import InputError
from railhunt.model.params import Params, with_params
from railhunt.model.units import kmh_to_ms, ms_to_kmh

__all__ = ["SolveSettings", "SolveResult", "study", "hopf_speed_at", "with_value", "SATURATION_OPTIONS"]

SATURATION_OPTIONS = ("she", "none")
#: the other gyroscopic case reported at the solution
OTHER_GYRO = {"none": "both", "both": "none", "x": "both", "z": "both"}


def _vehicle_parameters() -> tuple[str, ...]:
    from railhunt.model.vehicle import symbolic_parameter_names

    return symbolic_parameter_names()


@dataclass(frozen=True)
class SolveSettings:
    """What to solve for.

    Parameters
    ----------
    target_kmh : float, km/h
        Hopf speed wanted (> 0).
    param : str
        Parameter to solve for (flat name of the parameter file, e.g. ``"c_sx"``, ``"conicity"``).
    gyro : {"none", "x", "z", "both"}
        Gyroscopic case in which the Hopf speed equals the target.
    bracket : (lo, hi) or None, SI units of ``param``
        Interval the value must lie in (Newton's curve stays in it; the scalar route
        starts from it and needs a sign change of ``V_hopf - target`` over it).
    start : float or None, SI
        Starting value (default: the value in the parameters, or the bracket's middle
        when that lies outside the bracket).
    saturation : {"she", "none"}
        Creep-force saturation of the vehicle (``"she"`` linearised at the static spin
        creepage, as every railhunt linear result; ``"none"``: linear Kalker forces).
    scan_vmin_kmh, scan_vmax_kmh, scan_step_kmh : float, km/h
        Eigenvalue scan that finds the first crossing (start and check at the solution).
    rtol : float
        Relative tolerance of the value on the scalar route (Newton's is ``tol`` of its
        residual, 1e-10 by default, which gives the value to about 1e-12 relative).
    max_iter : int
        Iterations of the scalar route.
    other_gyro : bool
        Also the Hopf speed of the other gyro case at the solution.
    contact_angle : {"", "knife_edge", "fixed"}
        With ``param="conicity"``: "" changes the conicity alone; "knife_edge" / "fixed" make
        every iterate a kinematically consistent conical contact
        (:func:`railhunt.analysis.studies.linear.conical_params`: a cone on knife-edge rails, or
        the contact angle held at ``delta_0`` rad with Wickens' epsilon and sigma).
    delta_0 : float, rad
        Contact angle of ``contact_angle="fixed"``.
    fold : bool
        Also the fold of cycles (nonlinear critical speed) at the solution, for both gyro
        cases computed (costs a compiled shooting continuation per case: minutes).
    """

    target_kmh: float
    param: str
    gyro: str = "none"
    bracket: tuple[float, float] | None = None
    start: float | None = None
    saturation: str = "she"
    scan_vmin_kmh: float = 20.0
    scan_vmax_kmh: float = 1500.0
    scan_step_kmh: float = 5.0
    rtol: float = 1e-10
    max_iter: int = 40
    other_gyro: bool = True
    fold: bool = False
    contact_angle: str = ""
    delta_0: float = 0.025

    def __post_init__(self) -> None:
        if self.contact_angle not in ("", "knife_edge", "fixed"):
            raise InputError("--contact-angle", self.contact_angle, "expected knife_edge or fixed")
        if self.contact_angle and self.param != "conicity":
            raise InputError("--contact-angle", self.contact_angle, f"only with --param conicity, got {self.param!r}")
        if not (math.isfinite(self.target_kmh) and self.target_kmh > 0):
            raise InputError("--target-kmh", self.target_kmh, "expected a positive speed in km/h")
        if self.gyro not in GYRO_OPTIONS:
            raise InputError("--gyro", self.gyro, f"expected one of {', '.join(GYRO_OPTIONS)}")
        if self.saturation not in SATURATION_OPTIONS:
            raise InputError("--saturation", self.saturation, f"expected one of {', '.join(SATURATION_OPTIONS)}")
        if self.bracket is not None:
            lo, hi = self.bracket
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise InputError("--bracket", f"{lo}:{hi}", "expected LO:HI with LO < HI (SI units of --param)")
        if self.start is not None and not math.isfinite(self.start):
            raise InputError("start", self.start, "expected a finite number")
        if not (0 < self.scan_vmin_kmh < self.scan_vmax_kmh and self.scan_step_kmh > 0):
            raise InputError("scan", (self.scan_vmin_kmh, self.scan_vmax_kmh, self.scan_step_kmh),
                             "expected 0 < scan_vmin_kmh < scan_vmax_kmh and scan_step_kmh > 0")
        if not (0 < self.rtol < 1e-2):
            raise InputError("rtol", self.rtol, "expected a relative tolerance in (0, 1e-2)")
        if int(self.max_iter) < 2:
            raise InputError("max_iter", self.max_iter, "expected at least 2 iterations")


@dataclass(frozen=True, eq=False)
class SolveResult:
    """The solved parameter value and what the vehicle does there.

    Attributes
    ----------
    status : str
        ``"converged"``: the tracked Hopf speed equals the target and it is the first
        crossing; ``"other_mode_first"``: solved, but another mode crosses first (at
        ``first_crossing_kmh``); ``"failed"``: no solution (``message`` says why).
    message : str
    param, unit : str
    value : float, SI
        The solution (NaN when failed).
    start_value : float, SI
    method : str
        ``"newton_hopf_system"`` (vehicle parameter) or ``"secant_brent"`` (contact/track).
    target_kmh : float, km/h
    gyro : str
    hopf : dict
        At the solution in ``gyro``: ``speed_kmh``, ``frequency_hz``, ``residual``,
        ``newton_iterations``.
    first_crossing_kmh : float, km/h
        First upward crossing of max Re(lambda) at the solution (``gyro``).
    mode, mode_family : str
        The unstable mode at the first crossing.
    other : dict
        The other gyro case at the solution: ``gyro``, ``hopf_speed_kmh``,
        ``linear_critical_speed_kmh``, ``mode``, ``percent`` (its rise over the target).
    folds : dict
        gyro -> fold of cycles (``nonlinear_critical_speed_kmh``, ``status``) when asked.
    history : list of [value, hopf_speed_kmh]
        The iterates (curve points and Newton's end for the vehicle route).
    saturation : str
    printed : list of str
        The printed-equation switches of the vehicle (the parameter key ``printed``, :mod:`railhunt.model.printed`).
    elapsed_s : float
    settings : SolveSettings
    """

    status: str
    message: str
    param: str
    unit: str
    value: float
    start_value: float
    method: str
    target_kmh: float
    gyro: str
    hopf: dict[str, Any] = field(default_factory=dict)
    first_crossing_kmh: float = math.nan
    mode: str = ""
    mode_family: str = ""
    other: dict[str, Any] = field(default_factory=dict)
    folds: dict[str, Any] = field(default_factory=dict)
    history: list[list[float]] = field(default_factory=list)
    saturation: str = "she"
    printed: list[str] = field(default_factory=list)
    elapsed_s: float = 0.0
    settings: SolveSettings | None = None

    def to_json(self) -> dict[str, Any]:
        """Every field as plain JSON values (NaN -> null)."""
        d = {k: getattr(self, k) for k in ("status", "message", "param", "unit", "value", "start_value", "method",
                                           "target_kmh", "gyro", "hopf", "first_crossing_kmh", "mode",
                                           "mode_family", "other", "folds", "history", "saturation", "printed",
                                           "elapsed_s")}
        d["settings"] = asdict(self.settings) if self.settings is not None else None
        return json_ready(d)


# ---------------------------------------------------------------------------- helpers
def hopf_speed_at(params: Params, gyro: str, settings: SolveSettings) -> dict[str, Any]:
    """Linear critical speed, Hopf point and mode of the first crossing for ``params`` (km/h).

    With the conical contact its parameters (conicity, delta_0, epsilon, sigma) are symbolic
    inputs of the vehicle, so that one build per gyro case serves every conical contact (the
    scalar route's iterates, the conicity studies): the right-hand side is the same bit for bit
    as that of a vehicle built at the values, its Jacobian the same to rounding (1e-16 relative).
    """
    from railhunt.analysis.studies.linear import _critical_on, _public, _speed_grid
    from railhunt.model.conical_geometry import CONICAL_SYMBOLIC_NAMES

    symbolic = CONICAL_SYMBOLIC_NAMES if params.contact.model == "conical" else ()
    setup = vehicle_problem(params, gyro, symbolic=symbolic, saturation=settings.saturation)
    grid = _speed_grid(settings.scan_vmin_kmh, settings.scan_vmax_kmh, step_kmh=settings.scan_step_kmh)
    # the same function, parameter vector and grid give the same result: the scalar route asks for the
    # last iterate's value again at its solution (the report, then the caller's own check)
    key = (id(setup.problem.rhs), setup.problem.p0.tobytes(), grid.tobytes())
    hit = _HOPF_SPEEDS.get(key)
    if hit is None or hit[0] is not setup.problem.rhs:  # the stored reference keeps id() from being reused
        hit = (setup.problem.rhs, _public(_critical_on(setup, setup.problem.p0.copy(), grid, compute_l1=False)))
        _HOPF_SPEEDS[key] = hit
    return copy.deepcopy(hit[1])


#: (rhs, result) of :func:`hopf_speed_at` by (id of the rhs, parameter vector, speed grid)
_HOPF_SPEEDS: LRUCache = LRUCache(16)


def with_value(params: Params, s: SolveSettings, value: float) -> Params:
    """``params`` with the solved parameter at ``value`` (a consistent conical contact with ``contact_angle``)."""
    if s.contact_angle:
        from railhunt.analysis.studies.linear import conical_params

        return conical_params(params, value, s.contact_angle, s.delta_0)
    return with_params(params, {s.param: value})


def _start_value(params: Params, s: SolveSettings) -> float:
    if s.start is not None:
        return float(s.start)
    v = float(params.get(s.param))
    if s.bracket is not None and not (s.bracket[0] <= v <= s.bracket[1]):
        v = 0.5 * (s.bracket[0] + s.bracket[1])
    return v


def _report(params: Params, s: SolveSettings, value: float) -> dict[str, Any]:
    """First crossing, mode, other gyro case and folds at the solution."""
    at = with_value(params, s, value)
    out: dict[str, Any] = {}
    first = hopf_speed_at(at, s.gyro, s)
    out["first_crossing_kmh"] = first["linear_critical_speed_kmh"]
    out["first_hopf_kmh"] = first["hopf_speed_kmh"]
    out["mode"], out["mode_family"] = first["mode"], first["mode_family"]
    if s.other_gyro:
        g = OTHER_GYRO[s.gyro]
        r = hopf_speed_at(at, g, s)
        out["other"] = {"gyro": g, "hopf_speed_kmh": r["hopf_speed_kmh"],
                        "linear_critical_speed_kmh": r["linear_critical_speed_kmh"], "mode": r["mode"],
                        "frequency_hz": r["frequency_hz"],
                        "percent": 100.0 * (r["linear_critical_speed_kmh"] / s.target_kmh - 1.0)}
    if s.fold:
        from railhunt.analysis.studies.continuation import fold_speed

        gyros = [s.gyro] + ([OTHER_GYRO[s.gyro]] if s.other_gyro else [])
        out["folds"] = {}
        for g in gyros:
            f = fold_speed(at, g)
            out["folds"][g] = {k: f[k] for k in ("nonlinear_critical_speed_kmh", "hopf_speed_kmh", "status",
                                                 "amplitude_mm", "message")}
    return out


# ---------------------------------------------------------------------------- vehicle parameter: Newton
def _solve_vehicle(params: Params, s: SolveSettings, x0: float) -> tuple[float, HopfPoint | None, list, str]:
    """Newton on the Hopf system with ``s.param`` free at the target speed; returns (value, hopf, history, why)."""
    from railhunt.analysis.studies.linear import _critical_on, _speed_grid

    setup = vehicle_problem(with_params(params, {s.param: x0}), s.gyro, symbolic=(s.param,), saturation=s.saturation)
    pr = setup.problem
    grid = _speed_grid(s.scan_vmin_kmh, s.scan_vmax_kmh, step_kmh=s.scan_step_kmh)
    start = _critical_on(setup, pr.p0.copy(), grid, compute_l1=False)
    hp0: HopfPoint | None = start.get("_hopf")
    if hp0 is None:
        return math.nan, None, [], (f"no Hopf point at the start {s.param} = {x0:.6g} ({start['crossing_status']}, "
                                    f"{start['hopf_status']}) in {s.scan_vmin_kmh:g}..{s.scan_vmax_kmh:g} km/h")
    history = [[x0, ms_to_kmh(hp0.value)]]
    v_target = kmh_to_ms(s.target_kmh)
    # the same Hopf point with the parameter as the Hopf unknown (speed fixed where it is)
    hp = solve_hopf(pr, s.param, hp0.p, hp0.x, hp0.omega, hp0.q, compute_l1=False)
    if not hp.converged:
        return math.nan, None, history, f"the start Hopf point did not converge in {s.param}: {hp.message}"
    if abs(hp0.value - v_target) > 1e-9 * v_target:
        lo, hi = s.bracket if s.bracket is not None else (-math.inf, math.inf)
        span = abs(v_target - hp0.value)
        up = v_target > hp0.value
        # the curve ends at the first point past the target speed (the bound), so it cannot overshoot
        settings = Codim2Settings(p_scale=max(abs(x0), 1e-12) / 2.0, p2_scale=span / 2.5, x_scale=1e-3,
                                  p_min=lo, p_max=hi,
                                  p2_min=hp0.value - 0.5 * span if up else v_target,
                                  p2_max=v_target if up else hp0.value + 0.5 * span,
                                  detect=(), curve=CurveSettings(ds=0.12, ds_max=0.25, tol=1e-9, max_steps=200))
        curve = hopf_curve(pr, hp, "speed", settings, direction=1 if up else -1)
        history += [[float(a), ms_to_kmh(float(b))] for a, b in zip(curve.values[1:], curve.values2[1:])]
        if len(curve) == 0:
            return math.nan, None, history, f"the Hopf curve did not start: {curve.message}"
        # the point of the curve nearest the target speed starts Newton at the target
        k = int(np.argmin(np.abs(curve.values2 - v_target)))
        if curve.status != "p2_bound":
            return math.nan, None, history, (
                f"the Hopf curve in ({s.param}, speed) ended before reaching {s.target_kmh:g} km/h "
                f"({curve.status}: {curve.message}); nearest {ms_to_kmh(curve.values2[k]):.6g} km/h at "
                f"{s.param} = {curve.values[k]:.6g}")
        guess_p = hp.p.copy()
        guess_p[pr.index("speed")] = v_target
        guess_p[pr.index(s.param)] = curve.values[k]
        hp = solve_hopf(pr, s.param, guess_p, curve.x[k], float(curve.omega[k]), compute_l1=False)
    if not hp.converged:
        return math.nan, None, history, f"Newton on the Hopf system at {s.target_kmh:g} km/h: {hp.message}"
    history.append([hp.value, s.target_kmh])
    return float(hp.value), hp, history, ""


# ---------------------------------------------------------------------------- contact parameter: scalar
class _Jump(RuntimeError):
    """Brent's sign change is a jump of the first crossing from one mode to another, not a root."""


def _solve_scalar(params: Params, s: SolveSettings, x0: float) -> tuple[float, list, str]:
    """Secant, then Brent once a sign change is known, on ``V_hopf(value) - target`` (rebuilt tables)."""
    cache: dict[float, float] = {}
    history: list[list[float]] = []

    def g(v: float) -> float:
        if v not in cache:
            r = hopf_speed_at(with_value(params, s, float(v)), s.gyro, s)
            speed = r["hopf_speed_kmh"] if math.isfinite(r["hopf_speed_kmh"]) else r["linear_critical_speed_kmh"]
            if not math.isfinite(speed) and r["crossing_status"] == "always_stable":
                speed = s.scan_vmax_kmh  # stable up to the scan's end: above any target, for the sign
            cache[v] = speed
            history.append([float(v), float(speed)])
        return cache[v] - s.target_kmh

    def brent(a: float, b: float) -> float:
        root = brentq(g, a, b, xtol=s.rtol * max(abs(a), abs(b)), rtol=4 * np.finfo(float).eps,
                      maxiter=s.max_iter)
        if abs(g(root)) > max(1e-2, 1e-4 * s.target_kmh):
            # a sign change without a root: the first crossing jumps from one mode to another here
            near = sorted(cache, key=lambda v: abs(v - root))[:2]
            speeds = sorted(cache[v] for v in near)
            why = (f"on one side no mode crosses up to the scan's end ({s.scan_vmax_kmh:g} km/h)"
                   if speeds[1] >= s.scan_vmax_kmh else "another mode becomes the first to cross there")
            raise _Jump(f"the Hopf speed of the first crossing jumps across {s.target_kmh:g} km/h at "
                        f"{s.param} = {root:.8g} (between {speeds[0]:.6g} and {speeds[1]:.6g} km/h): {why}; "
                        "no value gives the target")
        return root

    if s.bracket is not None:
        a, b = s.bracket
        ga, gb = g(a), g(b)
        if not (math.isfinite(ga) and math.isfinite(gb)) or ga * gb > 0:
            return math.nan, history, (f"no sign change of the Hopf speed minus {s.target_kmh:g} km/h over "
                                       f"--bracket {a:g}:{b:g} ({ga + s.target_kmh:.6g} and "
                                       f"{gb + s.target_kmh:.6g} km/h)")
        try:
            return brent(a, b), history, ""
        except _Jump as jump:
            return math.nan, history, str(jump)
    a = x0
    b = x0 * 1.05 if x0 != 0 else 1e-3
    ga, gb = g(a), g(b)
    for _ in range(s.max_iter):
        if not (math.isfinite(ga) and math.isfinite(gb)):
            return math.nan, history, f"no Hopf point at {s.param} = {a if not math.isfinite(ga) else b:.6g}"
        if ga * gb <= 0:
            try:
                return brent(min(a, b), max(a, b)), history, ""
            except _Jump as jump:
                return math.nan, history, str(jump)
        if gb == ga:
            return math.nan, history, f"the Hopf speed does not change with {s.param} near {b:.6g}"
        c = b - gb * (b - a) / (gb - ga)
        # at most a factor 2 per step: the secant of a curved V(value) can throw the iterate out of range
        lo, hi = sorted((b / 2, 2 * b)) if b != 0 else (-1.0, 1.0)
        c = min(max(c, lo), hi)
        a, ga, b, gb = b, gb, c, g(c)
        if abs(b - a) <= s.rtol * abs(b):
            return b, history, ""
    return math.nan, history, f"secant on {s.param} did not converge in {s.max_iter} iterations"


# ---------------------------------------------------------------------------- study
def study(params: Params, settings: SolveSettings, progress: Callable[[str], None] | None = None) -> SolveResult:
    """Solve ``V_hopf(settings.param) = settings.target_kmh`` and describe the vehicle at the solution.

    Parameters
    ----------
    params : Params
        The vehicle (the parameter's value in it is the default start).
    settings : SolveSettings
    progress : callable, optional
        Receives one line per stage.

    Returns
    -------
    SolveResult
    """
    import time

    t0 = time.perf_counter()
    s = settings
    try:
        unit = params.unit(s.param)
    except Exception:
        raise InputError("--param", s.param, "expected the name of a parameter of the parameter file "
                                             "(railhunt params --show lists them)") from None
    x0 = _start_value(params, s)
    vehicle_route = s.param in _vehicle_parameters() and not s.contact_angle
    method = "newton_hopf_system" if vehicle_route else "secant_brent"
    hp: HopfPoint | None = None
    if vehicle_route:
        value, hp, history, why = _solve_vehicle(params, s, x0)
    else:
        value, history, why = _solve_scalar(params, s, x0)
    from railhunt.model.printed import parse_printed

    base = dict(param=s.param, unit=unit, start_value=x0, method=method, target_kmh=s.target_kmh, gyro=s.gyro,
                history=history, saturation=s.saturation, printed=list(parse_printed(params.printed)), settings=s)
    if why or not math.isfinite(value):
        return SolveResult("failed", why or "no solution", value=math.nan, elapsed_s=time.perf_counter() - t0,
                           **base)
    if s.bracket is not None and not (s.bracket[0] <= value <= s.bracket[1]):
        return SolveResult("failed", f"the solution {s.param} = {value:.8g} lies outside --bracket "
                                     f"{s.bracket[0]:g}:{s.bracket[1]:g}", value=value,
                           elapsed_s=time.perf_counter() - t0, **base)
    if progress:
        progress(f"{s.param} = {value:.10g} {unit}; checking the first crossing and the other cases")
    rep = _report(params, s, value)
    hopf = {"speed_kmh": ms_to_kmh(hp.p[0]) if hp is not None else rep["first_hopf_kmh"],
            "frequency_hz": hp.omega / (2 * np.pi) if hp is not None else math.nan,
            "residual": float(hp.residual_norm) if hp is not None else math.nan,
            "newton_iterations": int(hp.iterations) if hp is not None else 0}
    first = rep["first_crossing_kmh"]
    tol_kmh = max(1e-3, 1e-5 * s.target_kmh)
    if math.isfinite(first) and abs(first - s.target_kmh) <= tol_kmh:
        status = "converged"
        msg = (f"{s.param} = {value:.10g} {unit} gives the Hopf speed {s.target_kmh:g} km/h (gyro {s.gyro}), "
               f"the first crossing, mode {rep['mode']}")
    else:
        status = "other_mode_first"
        msg = (f"{s.param} = {value:.10g} {unit} puts the tracked Hopf point at {s.target_kmh:g} km/h (gyro "
               f"{s.gyro}), but the first crossing there is at {first:.6g} km/h ({rep['mode']}): "
               "the linear critical speed is not the target")
    return SolveResult(status, msg, value=value, hopf=hopf, first_crossing_kmh=first, mode=rep["mode"],
                       mode_family=rep["mode_family"], other=rep.get("other", {}), folds=rep.get("folds", {}),
                       elapsed_s=time.perf_counter() - t0, **base)
