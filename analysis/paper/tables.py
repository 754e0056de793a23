"""The paper's Tables 2-5 recomputed by the studies, with the paper's values beside railhunt's.

* Tables 2 and 3 (linear critical speed against ``k_px`` / ``c_sx``, without and with
  gyroscopic action): :func:`tables_2_3`.  By default (``method="curve"``) the Hopf point
  of the nominal value is continued by pseudo-arclength in (speed, ``k_px`` or ``c_sx``)
  (:func:`railhunt.continuation.two_parameter.hopf_curve`) over the table's range, and each
  row is the curve read at the tabulated value by a Newton correction of the augmented
  Hopf system with the parameter held there (not an interpolation).  A row is taken from
  the curve only when the curve's Hopf pair is the first to cross (every other eigenvalue
  has a negative real part at that speed); otherwise, or where the curve does not reach
  the value, the row is the point-by-point solve of
  :func:`railhunt.analysis.studies.linear.parameter_table` (scan + Brent + Newton) and
  says why (``method_<g>``, ``note_<g>``).  ``method="points"`` is the point-by-point
  table throughout (the check of the curve).
* Tables 4 and 5 (v_b = Hopf speed, v_n = fold of cycles): :func:`tables_4_5`.  By default
  (``method="curve"``) the fold of cycles at the nominal (k_px, c_sx) seeds the curves of
  folds of cycles in (speed, k_px) and (speed, c_sx)
  (:func:`railhunt.continuation.cycle_fold_curve.fold_of_cycles_curve`) and the Hopf point
  the Hopf curves, and each row is these curves read by Newton at its value; a row they do
  not give is :func:`railhunt.analysis.studies.continuation.fold_speed` (one branch from the
  Hopf point per row, the ``"points"`` method), with the reason in its ``note``.
* v_n in the paper's sense, the lowest speed of the large-amplitude (flange-contact) branch:
  :func:`large_fold_rows` (``tables_4_5(large=True)``).  The large branch's fold at the nominal
  (k_px, c_sx) on the quasi-elastic flange contact with laterally flexible rails
  (:func:`large_branch_fold`, the whole diagram's steps) seeds fold-of-cycles curves in k_px and
  c_sx on its own RK4 mesh, read by Newton at each row; a row they do not give has a note.

The paper's nominal case of these tables has ``c_sx = 2.453e5`` N s/m (Appendix 2 prints
2.89e5, the value in railhunt's data file), so the fixed parameter is set to it
(:data:`TABLE_C_SX_NOMINAL`).  The paper's numbers are for comparison, never targets.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from railhunt.analysis.modes import classify_mode
from railhunt.analysis.paper import data as paper
from railhunt.analysis.studies.continuation import (ContinuationStudySettings, _orbit_stats, _shooting, fold_speed,
                                                    locate_vehicle_hopf, study, vehicle_for)
from railhunt.analysis.studies.diagram import DiagramSettings
from railhunt.analysis.studies.linear import _critical_on, _speed_grid, hopf_curve, l1_robust, parameter_table
from railhunt.analysis.vehicle_problem import VehicleSetup, vehicle_problem
from railhunt.continuation import CurveSettings
from railhunt.continuation.cycle_fold_curve import fold_of_cycles_curve
from railhunt.continuation.hopf import HopfPoint
from railhunt.continuation.two_parameter import Codim2Curve, Codim2Settings
from railhunt.continuation.two_parameter import hopf_curve as arclength_hopf_curve
from railhunt.model.errors import InputError
from railhunt.model.params import Params, load_params, with_param
from railhunt.model.units import kmh_to_ms, ms_to_kmh

__all__ = ["tables_2_3", "tables_4_5", "large_fold_rows", "large_branch_fold", "large_table_settings", "flange_params",
           "paper_columns", "linear_table_by_curve", "TABLE_C_SX_NOMINAL", "LARGE_AMPLITUDE_BAND",
           "TABLE_METHODS"]

#: N s/m, c_sx of the nominal column of the paper's Tables 2-5 (the data file has Appendix 2's 2.89e5)
TABLE_C_SX_NOMINAL = paper.PAPER_NOMINAL["c_sx"]
_LINEAR_TABLES = {"k_px": paper.TABLE2, "c_sx": paper.TABLE3}
#: our gyro case -> the paper's column name
_PAPER_CASE = {"both": "with", "none": "without"}
#: how the rows of Tables 2-5 are computed: a two-parameter curve read at the values, or one solve per value
TABLE_METHODS = ("curve", "points")


def paper_columns(table: dict[str, Any]) -> dict[str, Any]:
    """Add the paper's ``paper_none_kmh`` / ``paper_both_kmh`` to each row of a :func:`parameter_table` (NaN where it has none)."""
    par = table["par"]
    ref_table = _LINEAR_TABLES.get(par, {})
    for row in table["rows"]:
        ref = next((pv for k, pv in ref_table.items() if math.isclose(k, row[par], rel_tol=1e-9)), None)
        row["paper_none_kmh"] = ref[0] if ref else float("nan")
        row["paper_both_kmh"] = ref[1] if ref else float("nan")
    return table


def _hopf_row(setup: VehicleSetup, hp: HopfPoint, gyro: str, compute_l1: bool) -> dict[str, Any]:
    """The columns of one gyro case of a Table 2/3 row from a converged Hopf point (speed in m/s)."""
    speed = ms_to_kmh(hp.value)
    shape = classify_mode(hp.q, setup.params, 1j * hp.omega, setup.problem.state_names)
    return {f"linear_{gyro}_kmh": speed, f"hopf_{gyro}_kmh": speed, f"frequency_{gyro}_hz": hp.omega / (2 * math.pi),
            f"l1_{gyro}": hp.l1 if compute_l1 else math.nan, f"mode_{gyro}": shape.label,
            f"status_{gyro}": "found", f"method_{gyro}": "curve", f"note_{gyro}": ""}


def _other_pairs_stable(setup: VehicleSetup, hp: HopfPoint) -> tuple[bool, float]:
    """Whether every eigenvalue but the critical pair +-i omega has Re < 0 at the Hopf point; the largest such Re (1/s).

    A necessary condition for the Hopf point to be the first crossing as the speed rises:
    where another mode's Hopf curve crosses this one, that mode is unstable at this speed
    on one side, and the table of first crossings follows it there.
    """
    lam = np.linalg.eigvals(setup.problem.jac_x(hp.x, hp.p))
    pair = np.argsort(np.abs(np.abs(lam.imag) - hp.omega) + np.abs(lam.real))[:2]
    rest = np.delete(lam, pair)
    worst = float(np.max(rest.real)) if rest.size else -math.inf
    return worst < 0, worst


def _robust_l1(problem: Any, hp: HopfPoint) -> float:
    return l1_robust(problem, hp)[0]


def _curve_settings(values: np.ndarray, start_value: float, compute_l1: bool) -> Codim2Settings:
    """Pseudo-arclength settings of a vehicle Hopf curve over ``[values[0], values[-1]]`` (speed in m/s, scale 10 m/s).

    Steps of 0.25 (weighted) give about 6 points over a table's range: the rows are Newton
    solves of their own from the curve's cubic Hermite arcs (1-2 steps each), so a denser
    curve only costs.  With ``compute_l1`` the curve looks for generalised-Hopf points with l1 from
    :func:`~railhunt.analysis.studies.linear.l1_robust` (the contact tables' third derivative
    jumps at the centred equilibrium), the l1 of the point-by-point table.
    """
    span = float(values[-1] - values[0]) or abs(start_value)
    return Codim2Settings(p_scale=10.0, p2_scale=span / 2.5, x_scale=1e-3, p2_min=float(values[0]) - 1e-9 * span,
                          p2_max=float(values[-1]) + 1e-9 * span,
                          detect=("bogdanov_takens", "generalised_hopf") if compute_l1 else ("bogdanov_takens",),
                          curve=CurveSettings(ds=0.25, ds_max=0.25, tol=1e-9), l1_function=_robust_l1)


def _curve_dict(par: str, gyro: str, halves: Sequence[Codim2Curve], start_value: float) -> dict[str, Any]:
    """Both halves of a Hopf curve as one polyline in ``par`` order (the ``"curves"`` entry of a table)."""
    lo, hi = halves
    skip = 1 if len(lo) else 0  # both halves begin at the start point: keep it once

    def cat(a: np.ndarray, b: np.ndarray) -> list[float]:
        return np.concatenate([a[::-1], b[skip:]]).tolist()

    return {"par2": par, "gyro": gyro, "values": cat(lo.values2, hi.values2),
            "hopf_speed_kmh": cat(ms_to_kmh(lo.values), ms_to_kmh(hi.values)),
            "frequency_hz": cat(lo.omega / (2 * math.pi), hi.omega / (2 * math.pi)),
            "first_lyapunov": cat(lo.l1, hi.l1), "converged": [True] * (len(lo) + len(hi) - skip),
            "start_value": start_value, "status": f"{lo.status} / {hi.status}", "method": "arclength"}


def linear_table_by_curve(params: Params, par: str, values: Sequence[float], gyros: Sequence[str] = ("none", "both"),
                          *, vmin_kmh: float = 20.0, vmax_kmh: float = 1500.0, step_kmh: float = 5.0,
                          compute_l1: bool = True) -> dict[str, Any]:
    """Table 2/3 from the pseudo-arclength Hopf curve in (speed, ``par``), read at ``values`` by Newton.

    For each gyro case the Hopf point at the value nearest ``params``' own (scan + Brent +
    Newton as in :func:`~railhunt.analysis.studies.linear.parameter_table`) starts the curve
    :func:`~railhunt.continuation.two_parameter.hopf_curve` both ways over
    ``[min(values), max(values)]``; the row of each value is the curve's corrector solve at
    that value (:attr:`~railhunt.continuation.two_parameter.Codim2Curve.readings`), with its
    frequency, mode and l1 (:func:`~railhunt.analysis.studies.linear.l1_robust`, as the
    point-by-point table).  A value whose reading did not converge, or where another pair
    is unstable at the curve's speed (the curve's mode is then not the first to cross), is
    solved point by point; ``method_<g>`` says which, ``note_<g>`` why.

    Parameters
    ----------
    params : Params
        Base parameters (``par`` is made a symbolic input).
    par : "k_px" (N/m) or "c_sx" (N s/m)
    values : sequence of float, SI
    gyros : sequence of gyro cases
    vmin_kmh, vmax_kmh, step_kmh : float, km/h
        Scan of the start point (and of any point-by-point fallback).
    compute_l1 : bool
        l1 at every row; the curve then also looks for generalised-Hopf points.

    Returns
    -------
    dict as :func:`~railhunt.analysis.studies.linear.parameter_table` (``par``, ``unit``,
    ``values``, ``gyros``, ``rows``) plus ``method="curve"``, ``curve_info`` (per gyro:
    ``status``, ``message``, ``n_points``, ``special_points``, ``fallback``, ``elapsed_s``)
    and ``curves`` (per gyro, the curve's own points as a polyline).
    """
    if par not in _LINEAR_TABLES:
        raise InputError("par", par, "expected 'k_px' or 'c_sx'")
    vals = np.sort(np.asarray(values, float))
    grid = _speed_grid(vmin_kmh, vmax_kmh, step_kmh=step_kmh)
    rows: list[dict[str, Any]] = [{par: float(v)} for v in vals]
    info: dict[str, Any] = {}
    curves = []
    for g in gyros:
        t0 = time.perf_counter()
        setup = vehicle_problem(params, g, symbolic=(par,))
        pr = setup.problem
        k0 = int(np.argmin(np.abs(vals - params.get(par))))
        start = _critical_on(setup, pr.params(speed=0.0, **{par: float(vals[k0])}), grid, compute_l1=False)
        hp: HopfPoint | None = start.get("_hopf")
        fallback: dict[float, str] = {}
        if hp is None:
            fallback = {float(v): f"no Hopf point to start the curve at {par} = {vals[k0]:.6g} "
                                  f"({start['hopf_status']})" for v in vals}
            info[g] = {"status": "start_failed", "message": next(iter(fallback.values())), "n_points": 0,
                       "special_points": []}
        else:
            settings = _curve_settings(vals, float(vals[k0]), compute_l1)
            halves = [arclength_hopf_curve(pr, hp, par, settings, direction=-1, at_values2=vals[:k0]),
                      arclength_hopf_curve(pr, hp, par, settings, direction=1, at_values2=vals[k0:])]
            readings = [*halves[0].readings, *halves[1].readings]
            for row, r in zip(rows, readings):
                if not r.converged or r.hopf is None or not r.hopf.converged:
                    why = r.message if not r.converged else f"Hopf point at the reading: {r.hopf.message}"
                    fallback[row[par]] = f"curve reading {r.status}: {why}"
                    continue
                first, worst = _other_pairs_stable(setup, r.hopf)
                if not first:
                    fallback[row[par]] = (f"another pair has Re = {worst:.3g} 1/s > 0 at the curve's "
                                          f"{ms_to_kmh(r.hopf.value):.2f} km/h: the curve's mode is not the first "
                                          "to cross")
                    continue
                row.update(_hopf_row(setup, r.hopf, g, compute_l1))
            curves.append(_curve_dict(par, g, halves, float(vals[k0])))
            info[g] = {"status": f"{halves[0].status} / {halves[1].status}",
                       "message": f"{halves[0].message}; {halves[1].message}",
                       "n_points": len(halves[0]) + len(halves[1]) - (1 if len(halves[0]) else 0),
                       "special_points": [{"kind": sp.kind, "speed_kmh": ms_to_kmh(sp.value), par: sp.value2,
                                           "status": sp.status, "message": sp.message}
                                          for c in halves for sp in c.special_points]}
        if fallback:
            points = parameter_table(params, par, sorted(fallback), (g,), vmin_kmh=vmin_kmh, vmax_kmh=vmax_kmh,
                                     step_kmh=step_kmh, compute_l1=compute_l1)
            by_value = {r[par]: r for r in points["rows"]}
            for row in rows:
                if row[par] in fallback:
                    row.update({k: v for k, v in by_value[row[par]].items() if k != par})
                    row.update({f"method_{g}": "points", f"note_{g}": fallback[row[par]]})
        info[g].update(fallback=len(fallback), elapsed_s=time.perf_counter() - t0)
    for row in rows:
        if "linear_none_kmh" in row and "linear_both_kmh" in row:
            a, b = row["linear_none_kmh"], row["linear_both_kmh"]
            row["increase_kmh"] = b - a
            row["percent"] = 100.0 * (b - a) / a
    return {"par": par, "unit": params.unit(par), "values": vals.tolist(), "gyros": list(gyros), "rows": rows,
            "method": "curve", "curve_info": info, "curves": curves}


def tables_2_3(params: Params | None = None, *, gyros: Sequence[str] = ("none", "both"), which: Iterable[str] = ("k_px", "c_sx"),
               method: str = "curve", values: Mapping[str, Sequence[float]] | None = None, curves: bool = False,
               curve_points: int = 21, c_sx_nominal: float = TABLE_C_SX_NOMINAL, vmin_kmh: float = 20.0,
               vmax_kmh: float = 1500.0, step_kmh: float = 5.0, compute_l1: bool = True) -> dict[str, Any]:
    """The paper's Tables 2 (k_px) and 3 (c_sx), with and without gyroscopic action.

    The base parameters are ``params`` with ``c_sx = c_sx_nominal`` (the paper's nominal
    2.453e5 N s/m), then the varied parameter takes the paper's 11 values (or
    ``values[par]``).

    ``method="curve"`` (default): :func:`linear_table_by_curve`, the rows read off the
    pseudo-arclength Hopf curve by Newton at each value (point-by-point fallback per row,
    with the reason); ``"points"``: :func:`~railhunt.analysis.studies.linear.parameter_table`,
    one scan + Brent + Newton per value.  With ``curves=True`` the table also gets the Hopf
    speed as a curve: the arclength curve's own points (``method="curve"``) or
    :func:`~railhunt.analysis.studies.linear.hopf_curve` over ``curve_points`` values.

    Returns
    -------
    dict: ``"table2"`` / ``"table3"`` as :func:`parameter_table` with :func:`paper_columns`
    (plus ``"method"``, and ``"curves"`` with ``curves=True``), and ``"base"``: the fixed
    values used.
    """
    if method not in TABLE_METHODS:
        raise InputError("method", method, f"expected one of {', '.join(TABLE_METHODS)}")
    params = params if params is not None else load_params()
    base = with_param(params, "c_sx", float(c_sx_nominal))
    out: dict[str, Any] = {"base": {"c_sx": float(c_sx_nominal), "k_px": base.vehicle.k_px,
                                    "note": "paper's nominal c_sx = 2.453e5 N s/m (Tables 2-5), "
                                            "not Appendix 2's 2.89e5"}}
    scan = {"vmin_kmh": vmin_kmh, "vmax_kmh": vmax_kmh, "step_kmh": step_kmh, "compute_l1": compute_l1}
    for par in which:
        name = {"k_px": "table2", "c_sx": "table3"}[par]
        vals = sorted((values or {}).get(par, _LINEAR_TABLES[par]))
        if method == "curve":
            tab = paper_columns(linear_table_by_curve(base, par, vals, gyros, **scan))
            if not curves:
                tab.pop("curves")
        else:
            tab = paper_columns(parameter_table(base, par, vals, gyros, **scan))
            tab["method"] = "points"
            if curves:
                fine = np.linspace(vals[0], vals[-1], int(curve_points))
                tab["curves"] = [hopf_curve(base, g, par, fine, **scan) for g in gyros]
        out[name] = tab
    return out


@dataclass(frozen=True)
class _Orbit:
    """A periodic orbit as :func:`~railhunt.continuation.cycle_fold_curve.fold_of_cycles_curve` takes it.

    ``x0`` (n,) a point of the orbit (state units), ``period`` (s), ``p`` (m,) parameters
    (speed in m/s).
    """

    x0: np.ndarray
    period: float
    p: np.ndarray


#: states scale (m, rad, m/s, rad/s) of the fold-of-cycles curves of the vehicle: below the 0.1 mm cycles at the fold
FOLD_CURVE_X_SCALE = 1e-4
#: km/h: the fold that seeds the curves is located on the branch to this (its amplitude, along which the speed is
#: flat at a fold, is then good to about a per cent; with the study's 0.01 km/h it is off by tens of per cent, and
#: the fold system, which the Hopf point solves as well, can slide onto the Hopf point)
FOLD_SEED_EVENT_TOL_KMH = 1e-4


def _split(values: np.ndarray, start_value: float) -> tuple[np.ndarray, np.ndarray]:
    """``values`` below ``start_value`` (read on the half traced downwards) and the others (upwards)."""
    below = values < start_value
    return values[below], values[~below]


def _to_last(settings: Codim2Settings, values: np.ndarray, start_value: float, direction: int) -> Codim2Settings:
    """``settings`` with the bound ahead of a half-curve at its last value to read (it stops just past it).

    A half that only reads its start value takes no step (the start point is corrected).
    """
    slack = 1e-9 * max(abs(start_value), 1.0)
    if np.all(np.abs(values - start_value) <= slack):
        return replace(settings, curve=replace(settings.curve, max_steps=0))
    if direction < 0:
        return replace(settings, p2_min=float(np.min(values)) - slack)
    return replace(settings, p2_max=float(np.max(values)) + slack)


def _fold_curve_settings(hopf_settings: Codim2Settings, o: ContinuationStudySettings) -> Codim2Settings:
    """The fold-of-cycles curve's settings: the Hopf curve's bounds and scales, the states' :data:`FOLD_CURVE_X_SCALE`.

    The corrector's tolerance is the shooting tolerance ``o.tol`` (state units) with a noise
    floor, and more iterations: the fold condition's gradient is a difference of flow-map
    sensitivities, so Newton converges linearly (3-4 steps per point on the vehicle).
    """
    return replace(hopf_settings, x_scale=FOLD_CURVE_X_SCALE, detect=(), l1_function=None,
                   curve=CurveSettings(ds=0.2, ds_max=0.3, tol=o.tol, max_corrector_iterations=15, floor_factor=100,
                                       max_steps=50))


#: pseudo-arclength step of the large fold's curves: over a table's +-4 % in k_px or c_sx the flange cycle's fold
#: moves by 5 km/h along a nearly straight curve, so long steps reach the rows; each curve point costs about eight
#: flow Jacobians on the 1600-step mesh, and the rows are Newton readings to tolerance either way
LARGE_FOLD_CURVE_DS = 0.6
#: the fold-of-cycles curve's cycles must keep the seed's amplitude within these factors (small fold: a slide onto
#: the Hopf point divides it by orders of magnitude)
SMALL_AMPLITUDE_BAND = (0.2, 5.0)
#: the same for the large-amplitude (flange) fold of about 8 mm: narrower, since the stable small cycles (about 2 mm)
#: lie within the small fold's band
LARGE_AMPLITUDE_BAND = (0.5, 2.0)


def _fold_curves_of(setup: VehicleSetup, o: ContinuationStudySettings, seed: dict[str, Any], par2: str,
                    values: np.ndarray, seed_amplitude_mm: float,
                    amplitude_band: tuple[float, float] = SMALL_AMPLITUDE_BAND,
                    x_scale: float = FOLD_CURVE_X_SCALE, ds: float | None = None
                    ) -> tuple[dict[float, dict[str, Any]], dict[str, Any]]:
    """v_b and v_n at ``values`` of ``par2`` from the Hopf curve and the fold-of-cycles curve through the seed.

    The fold-of-cycles curve is shot as ``o`` says (:func:`~railhunt.analysis.studies.continuation._shooting`:
    ``o.steps`` RK4 steps, ``o.chord``), its states scaled by ``x_scale`` (one scale, state units), with
    pseudo-arclength steps ``ds`` (first and largest; default :func:`_fold_curve_settings`'); a reading whose
    cycle's amplitude leaves ``amplitude_band`` times ``seed_amplitude_mm`` gets a ``note`` instead of numbers.

    Returns ``{value: {"v_b_kmh", "v_n_kmh", "amplitude_mm", "first_lyapunov"} or {"note": why}}`` and the
    curves' info.
    """
    t0 = time.perf_counter()
    pr = setup.problem
    k2 = pr.index(par2)
    start_value = float(pr.p0[k2])
    lo, hi = _split(np.sort(values), start_value)
    hopf = locate_vehicle_hopf(setup, *o.hopf_sweep_kmh)
    out: dict[float, dict[str, Any]] = {}
    if not hopf.converged:
        why = f"no Hopf point at the seed: {hopf.status} {hopf.message}"
        return {float(v): {"note": why} for v in values}, {"status": "no_hopf", "message": why}
    hopf_settings = _curve_settings(np.sort(values), start_value, True)
    hopf_halves = [arclength_hopf_curve(pr, hopf, par2, _to_last(hopf_settings, vs, start_value, d), direction=d,
                                        at_values2=vs)
                   for d, vs in ((-1, lo), (1, hi)) if vs.size]
    fold_settings = replace(_fold_curve_settings(hopf_settings, o), x_scale=x_scale)
    if ds is not None:
        fold_settings = replace(fold_settings, curve=replace(fold_settings.curve, ds=ds, ds_max=ds))
    p_seed = pr.p0.copy()
    p_seed[0] = kmh_to_ms(seed["speed_kmh"])
    orbit = _Orbit(np.asarray(seed["x0"], float), float(seed["period_s"]), p_seed)
    shooting = _shooting(setup, o)
    flow = shooting.flow_map(pr)
    fold_halves = [fold_of_cycles_curve(pr, orbit, "speed", par2, _to_last(fold_settings, vs, start_value, d), shooting,
                                        direction=d, at_values2=vs)
                   for d, vs in ((-1, lo), (1, hi)) if vs.size]
    for hr, fr in zip([r for c in hopf_halves for r in c.readings], [r for c in fold_halves for r in c.readings]):
        if not hr.converged or not fr.converged:
            bad = hr if not hr.converged else fr
            out[fr.value2] = {"note": f"{'Hopf' if bad is hr else 'fold-of-cycles'} curve reading {bad.status}: "
                                      f"{bad.message}"}
            continue
        p = pr.p0.copy()
        p[0], p[k2] = fr.value, fr.value2
        amplitude = _orbit_stats(flow, setup, fr.x, fr.period, p)["amplitude_mm"]
        lo_f, hi_f = amplitude_band
        if not (lo_f * seed_amplitude_mm <= amplitude <= hi_f * seed_amplitude_mm):
            why = ("slid onto the Hopf point, which also solves the fold system" if amplitude < seed_amplitude_mm
                   else "onto another branch")
            out[fr.value2] = {"note": f"the fold-of-cycles curve reached a cycle of {amplitude:.3g} mm at "
                                      f"{par2} = {fr.value2:.6g}, outside {lo_f:g}-{hi_f:g} x the seed's "
                                      f"{seed_amplitude_mm:.3g} mm ({why})"}
            continue
        out[fr.value2] = {"v_b_kmh": ms_to_kmh(hr.value), "v_n_kmh": ms_to_kmh(fr.value), "amplitude_mm": amplitude,
                          "first_lyapunov": hr.l1, "fold_frequency_hz": 1.0 / fr.period}
    info = {"status": " / ".join(c.status for c in fold_halves),
            "message": "; ".join(c.message for c in fold_halves),
            "n_points": sum(len(c) for c in fold_halves) - (len(fold_halves) - 1),
            "hopf_status": " / ".join(c.status for c in hopf_halves),
            "elapsed_s": time.perf_counter() - t0}
    return out, info


def tables_4_5(params: Params | None = None, gyros: Sequence[str] = ("both", "none"),
               k_px_values: Sequence[float] = (1.315e7, 1.370e7, 1.425e7),
               c_sx_values: Sequence[float] = (2.355e5, 2.453e5, 2.551e5),
               c_sx_nominal: float = TABLE_C_SX_NOMINAL, progress: bool = False, method: str = "curve",
               large: bool = False, large_settings: DiagramSettings | None = None,
               large_seeds: Mapping[str, dict[str, Any]] | None = None, **options: Any) -> dict[str, Any]:
    """The paper's Tables 4 and 5 recomputed: v_b (Hopf) and v_n (fold) next to the paper's values.

    Table 4 varies k_px at c_sx = ``c_sx_nominal`` (the paper's nominal 2.453e5 N s/m, not the
    data file's Appendix 2 value 2.89e5); Table 5 varies c_sx at the file's k_px (1.37e7 N/m).

    ``method="curve"`` (default): per gyro case, the fold of cycles at the nominal (k_px,
    c_sx) (:func:`~railhunt.analysis.studies.continuation.study`, fold located to
    :data:`FOLD_SEED_EVENT_TOL_KMH`) seeds the fold-of-cycles curves in k_px and in c_sx
    (:func:`~railhunt.continuation.cycle_fold_curve.fold_of_cycles_curve`, both ways), and the
    Hopf point the Hopf curves; each row is those curves read by Newton at its value (v_n,
    v_b, the fold's amplitude from its orbit).  A row the curves do not give (no seed fold,
    a reading that fails, or a cycle far from the seed's amplitude) is the point-by-point
    :func:`~railhunt.analysis.studies.continuation.fold_speed`, and its ``note`` says why.
    ``method="points"``: :func:`fold_speed` at every row.  ``options`` are fields of
    :class:`~railhunt.analysis.studies.continuation.ContinuationStudySettings` (for both).

    The fold of the small cycles is v_n as a fold of cycles, not the paper's v_n: the paper's is
    the lowest speed of the large-amplitude (flange) branch.  With ``large=True`` every row also
    gets that one, ``v_n_large_kmh`` (with ``large_amplitude_mm``, ``large_frequency_hz`` and
    ``large_note``), from :func:`large_fold_rows` on the flange contact with ``large_settings``
    (default :func:`large_table_settings`; ``large_seeds``: its ``seeds``); its info is ``large_info``.

    Returns
    -------
    dict
        ``table4`` / ``table5``: lists of rows ``{gyro, k_px, c_sx, v_b_kmh, v_n_kmh,
        paper_v_b_kmh, paper_v_n_kmh, amplitude_mm, first_lyapunov, status, method, note}``;
        ``c_sx_nominal``; ``method``; ``curve_info`` (per gyro: the seed and each curve's
        status, points and time); ``elapsed_s``.
    """
    if method not in TABLE_METHODS:
        raise InputError("method", method, f"expected one of {', '.join(TABLE_METHODS)}")
    t0 = time.perf_counter()
    params = params if params is not None else load_params()
    k_px0 = float(params.get("k_px"))
    cache: dict[tuple, dict] = {}

    def get(gyro: str, k_px: float, c_sx: float) -> dict:
        key = (gyro, round(k_px), round(c_sx))
        if key not in cache:
            cache[key] = fold_speed(params, gyro, values={"k_px": k_px, "c_sx": c_sx}, **options)
        return cache[key]

    by_curve: dict[tuple, dict[str, Any]] = {}
    info: dict[str, Any] = {}
    if method == "curve":
        o = ContinuationStudySettings(**{"vmax_kmh": 1200.0, "stop_after_fold": True, **options,
                                         "event_tol_kmh": min(options.get("event_tol_kmh", 0.01),
                                                              FOLD_SEED_EVENT_TOL_KMH)})
        for g in gyros:
            setup = vehicle_for(params, g, o, k_px=k_px0, c_sx=float(c_sx_nominal))
            seed = study(setup, o)
            info[g] = {"seed": {"status": seed.status, "message": seed.message,
                                "v_n_kmh": seed.nonlinear_critical_speed_kmh, "elapsed_s": seed.elapsed_s}}
            if not seed.folds:
                for k in k_px_values:
                    by_curve[(g, round(k), round(c_sx_nominal))] = {"note": f"no fold at the seed: {seed.message}"}
                for c in c_sx_values:
                    by_curve[(g, round(k_px0), round(c))] = {"note": f"no fold at the seed: {seed.message}"}
                continue
            low = min(seed.folds, key=lambda f: f["speed_kmh"])
            for par2, vals in (("k_px", k_px_values), ("c_sx", c_sx_values)):
                if not len(vals):
                    continue
                rows_by_value, info[g][par2] = _fold_curves_of(setup, o, low, par2, np.asarray(vals, float),
                                                               low["amplitude_mm"])
                for v, r in rows_by_value.items():
                    key = (g, round(v), round(c_sx_nominal)) if par2 == "k_px" else (g, round(k_px0), round(v))
                    by_curve[key] = r

    def row(g: str, k: float, c: float, paper_table: Mapping[float, Any], varied: float) -> dict[str, Any]:
        pv = paper_table.get(varied, {}).get(_PAPER_CASE["none" if g == "none" else "both"], (math.nan, math.nan))
        base = {"gyro": g, "k_px": k, "c_sx": c, "paper_v_b_kmh": pv[0], "paper_v_n_kmh": pv[1]}
        rc = by_curve.get((g, round(k), round(c)), {"note": ""} if method == "points" else {"note": "not computed"})
        if "v_n_kmh" in rc:
            return {**base, "v_b_kmh": rc["v_b_kmh"], "v_n_kmh": rc["v_n_kmh"], "amplitude_mm": rc["amplitude_mm"],
                    "first_lyapunov": rc["first_lyapunov"], "status": "ok", "method": "curve", "note": ""}
        r = get(g, k, c)
        return {**base, "v_b_kmh": r["hopf_speed_kmh"], "v_n_kmh": r["nonlinear_critical_speed_kmh"],
                "amplitude_mm": r["amplitude_mm"], "first_lyapunov": r["first_lyapunov"], "status": r["status"],
                "method": "points", "note": rc["note"]}

    t4 = [row(g, k, c_sx_nominal, paper.TABLE4, k) for g in gyros for k in k_px_values]
    t5 = [row(g, k_px0, c, paper.TABLE5, c) for g in gyros for c in c_sx_values]
    out = {"table4": t4, "table5": t5, "c_sx_nominal": c_sx_nominal, "method": method, "curve_info": info}
    if large:
        lr = large_fold_rows(params, gyros, k_px_values, c_sx_values, c_sx_nominal, large_settings, large_seeds)
        for name in ("table4", "table5"):
            for r, q in zip(out[name], lr[name]):
                assert (r["gyro"], r["k_px"], r["c_sx"]) == (q["gyro"], q["k_px"], q["c_sx"])
                r.update({k: v for k, v in q.items() if k not in ("gyro", "k_px", "c_sx")})
        out["large_info"] = lr["info"]
    out["elapsed_s"] = time.perf_counter() - t0
    return out


# ---------------------------------------------------------------------------- v_n of the large-amplitude branch
#: states scale of the fold-of-cycles curve through the large (about 8 mm) fold: the branch's displacement scale
#: (ContinuationStudySettings.x_scale_m), not the small fold's :data:`FOLD_CURVE_X_SCALE`
LARGE_FOLD_CURVE_X_SCALE = 1e-3
#: km/h, the large branch's upper bound for the tables: above the 600 km/h start only its downward trace (to the
#: fold) matters, so the upward trace takes one step
LARGE_TABLE_VMAX_KMH = 610.0


def large_table_settings(vmax_kmh: float = 450.0, **fields: Any) -> DiagramSettings:
    """The whole diagram's settings for the large-branch v_n of Tables 4-5.

    As the reproduction's Figure 8 (small branch to ``vmax_kmh``, a 6 mm disturbance at
    600 km/h), but the large branch's upward trace ends at :data:`LARGE_TABLE_VMAX_KMH` and
    only 2 points are traced past its fold: neither moves the first fold of the downward trace.  ``fields`` replace
    other :class:`~railhunt.analysis.studies.diagram.DiagramSettings` fields.
    """
    kw = {"small": ContinuationStudySettings(vmax_kmh=vmax_kmh), "large_speed_kmh": 600.0, "large_y0_mm": 6.0,
          "large_points_after_fold": 2, "large_vmax_kmh": LARGE_TABLE_VMAX_KMH, **fields}
    return DiagramSettings(**kw)


def flange_params(params: Params) -> Params:
    """``params`` on the contact of the large-amplitude branch: the quasi-elastic two-point contact through the
    flange on laterally flexible rails (the reproduction's ``FLANGE_CONTACT`` / ``FLANGE_RAIL_STIFFNESS``); a
    parameter set that already chose the elastic contact keeps its rails."""
    from railhunt.analysis.paper.reproduce import FLANGE_CONTACT, FLANGE_RAIL_STIFFNESS

    if params.get("model") == FLANGE_CONTACT:
        return params
    return with_param(with_param(params, "model", FLANGE_CONTACT), "rail_lateral_stiffness", FLANGE_RAIL_STIFFNESS)


def large_branch_fold(setup: VehicleSetup, settings: DiagramSettings) -> dict[str, Any]:
    """The lowest fold of the large-amplitude branch with its orbit, from the whole diagram with ``settings``.

    :func:`railhunt.analysis.studies.diagram.study` on ``setup``: the small branch (whose largest
    cycle tells a large cycle from the small one), the simulation from a large disturbance, and
    the large branch's shooting and traces with its fold located (again on twice the mesh when
    its Floquet data fail the gate); its ``large_fold_seed``.

    Returns
    -------
    dict
        ``fold`` (the fold row with ``x0``, ``period_s``, ``speed_kmh``, ``amplitude_mm``,
        ``status``, ``precision_kmh``; None when there is none), ``steps`` (RK4 steps per period
        of the mesh the fold was located on), ``branch_steps`` (the branch's), ``refinement``,
        ``note`` (why there is no fold, else ""), ``elapsed_s``.
    """
    from railhunt.analysis.studies import diagram

    t0 = time.perf_counter()
    whole = diagram.study(setup, settings)
    seed = whole.large_fold_seed or {"fold": None, "steps": None, "branch_steps": None, "refinement": None}
    note = "" if seed["fold"] is not None else f"{whole.status}: {whole.message}"
    return {**seed, "note": note, "elapsed_s": time.perf_counter() - t0}


def large_fold_rows(params: Params | None = None, gyros: Sequence[str] = ("both", "none"),
                    k_px_values: Sequence[float] = (1.315e7, 1.370e7, 1.425e7),
                    c_sx_values: Sequence[float] = (2.355e5, 2.453e5, 2.551e5),
                    c_sx_nominal: float = TABLE_C_SX_NOMINAL, settings: DiagramSettings | None = None,
                    seeds: Mapping[str, dict[str, Any]] | None = None) -> dict[str, Any]:
    """v_n in the paper's sense, the fold of the large-amplitude (flange) branch, at the rows of Tables 4-5.

    Per gyro case, on the flange contact (:func:`flange_params`) at the nominal (k_px of
    ``params``, ``c_sx_nominal``): the large branch's fold (:func:`large_branch_fold`, the
    whole diagram's steps with ``settings``, default :func:`large_table_settings`) seeds the
    curves of folds of cycles in (speed, k_px) and (speed, c_sx)
    (:func:`~railhunt.continuation.cycle_fold_curve.fold_of_cycles_curve`) on the mesh the fold
    was located on (compiled RK4, Newton-chord shooting), and each row is a curve read by
    Newton at its value.  ``seeds`` (gyro -> :func:`large_branch_fold`'s dict, e.g. a diagram's
    ``large_fold_seed`` computed with the same parameters and the same large-branch settings) skips
    the diagram of those gyro cases.  A row the curves do not give, or whose cycle's amplitude leaves
    :data:`LARGE_AMPLITUDE_BAND` times the seed's, has ``v_n_large_kmh`` NaN and a
    ``large_note``; no row is filled in any other way.

    Returns
    -------
    dict
        ``table4`` / ``table5``: rows ``{gyro, k_px, c_sx, v_n_large_kmh, large_amplitude_mm,
        large_frequency_hz, large_note}``; ``info`` per gyro: the seed fold (speed, amplitude,
        period, status, precision, mesh), each curve's status and time, ``elapsed_s``.
    """
    params = flange_params(params if params is not None else load_params())
    settings = settings if settings is not None else large_table_settings()
    k_px0 = float(params.get("k_px"))
    found: dict[tuple, dict[str, Any]] = {}
    info: dict[str, Any] = {}
    for g in gyros:
        t0 = time.perf_counter()
        setup = vehicle_for(params, g, settings.small, k_px=k_px0, c_sx=float(c_sx_nominal))
        given = (seeds or {}).get(g)
        seed = {"note": "", "elapsed_s": 0.0, **given} if given is not None else large_branch_fold(setup, settings)
        fold = seed["fold"]
        info[g] = {"seed": {"note": seed["note"], "steps_per_period": seed["steps"],
                            "branch_steps_per_period": seed["branch_steps"], "refinement": seed["refinement"],
                            "elapsed_s": seed["elapsed_s"], "given": given is not None,
                            **({k: fold[k] for k in ("speed_kmh", "amplitude_mm", "period_s", "frequency_hz",
                                                    "status", "precision_kmh", "message")} if fold else {})}}
        for par2, vals in (("k_px", k_px_values), ("c_sx", c_sx_values)):
            if not len(vals):
                continue
            if fold is None:
                by_value = {float(v): {"note": f"no large-branch fold at the nominal: {seed['note']}"} for v in vals}
            else:
                o = replace(settings.small, steps=int(seed["steps"]), chord=True, flow="compiled")
                by_value, info[g][par2] = _fold_curves_of(
                    setup, o, fold, par2, np.asarray(vals, float), fold["amplitude_mm"],
                    amplitude_band=LARGE_AMPLITUDE_BAND, x_scale=LARGE_FOLD_CURVE_X_SCALE, ds=LARGE_FOLD_CURVE_DS)
            for v, r in by_value.items():
                key = (g, round(v), round(c_sx_nominal)) if par2 == "k_px" else (g, round(k_px0), round(v))
                found[key] = r
        info[g]["elapsed_s"] = time.perf_counter() - t0

    def row(g: str, k: float, c: float) -> dict[str, Any]:
        r = found.get((g, round(k), round(c)), {"note": "not computed"})
        return {"gyro": g, "k_px": k, "c_sx": c, "v_n_large_kmh": r.get("v_n_kmh", math.nan),
                "large_amplitude_mm": r.get("amplitude_mm", math.nan),
                "large_frequency_hz": r.get("fold_frequency_hz", math.nan), "large_note": r.get("note", "")}

    return {"table4": [row(g, k, c_sx_nominal) for g in gyros for k in k_px_values],
            "table5": [row(g, k_px0, c) for g in gyros for c in c_sx_values], "info": info,
            "settings": settings.to_json()}
