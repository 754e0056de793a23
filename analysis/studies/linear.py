"""Linear stability of the vehicle: root loci, linear critical speed, exact Hopf point, l1, mode.

Two independent routes to the critical speed, used together so each checks the other:

* **eigenvalue crossing** -- the largest real part of the eigenvalues of ``df/dx`` at the
  trivial (centred) equilibrium, scanned on a speed grid, bracketed at its first upward
  sign change and refined by Brent's method on ``max Re lambda(V)`` (``xtol`` 1e-7 m/s);
* **exact Hopf point** -- Newton on the augmented system of
  :func:`railhunt.continuation.locate_hopf`, started from the cubic interpolation of the
  coarse bracket (not from the refined crossing), with CasADi's exact derivatives, then the
  first Lyapunov coefficient ``l1`` (> 0: subcritical, hunting exists below the linear
  critical speed).

The mode that goes unstable is classified from the Hopf eigenvector by
:func:`railhunt.analysis.modes.classify_mode`.

Speeds are km/h at this interface (names end in ``_kmh``), m/s inside.  Functions return
data (dicts of plain numbers/lists, or :class:`LinearResult`); plotting is in
``railhunt.analysis.plots.linear``.

The paper's Tables 2-3 (these functions over its parameter values, beside its numbers) are
in :mod:`railhunt.analysis.paper.tables`.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import asdict, dataclass, field, replace
from typing import Any, Sequence

import numpy as np

from railhunt.analysis.modes import ModeShape, classify_mode
from railhunt.analysis.vehicle_problem import VehicleSetup, vehicle_problem
from railhunt.continuation import (EigenSweep, HopfPoint, Problem, continue_hopf, eigen_sweep, first_crossing,
                                   first_lyapunov, locate_hopf)
from railhunt.continuation.hopf import first_lyapunov_at
from railhunt.continuation.lru import LRUCache
from railhunt.continuation.roots import brentq
from railhunt.model.errors import InputError
from railhunt.model.params import Params, load_params, with_params
from railhunt.model.units import kmh_to_ms, ms_to_kmh

__all__ = ["LinearSettings", "LinearResult", "study", "critical_speed", "hopf_curve", "parameter_table",
           "conicity_map", "conical_params", "l1_robust", "GYRO_CASES", "L1_CONVENTION", "SATURATION_NOTE",
           "CONTACT_ANGLE_OPTIONS"]

GYRO_CASES = ("none", "x", "z", "both")

#: how ``first_lyapunov`` is normalised (the wording of :func:`railhunt.continuation.first_lyapunov`)
L1_CONVENTION = ("Kuznetsov's invariant formula (Elements of Applied Bifurcation Theory, 3rd ed., eq. 5.39) with "
                 "q^H q = 1 and <p, q> = 1, i.e. l1 = Re(c1)/omega for the normal form w' = i omega w + c1 w|w|^2 "
                 "in the coordinate along q (units 1/(s m^2) for this vehicle); MatCont's nf_H uses the same "
                 "normalisation but prints Re(c1): l1_MatCont = omega * l1")
#: what the linear analysis linearises, per ``saturation`` option
SATURATION_NOTE = {"she": "Shen-Hedrick-Elkins saturation linearised at the static spin creepage (creep stiffness "
                          "2-4 % below Kalker's linear value; the linear critical speed depends on mu)",
                   "none": "linear Kalker creep forces (textbook linear critical speed, independent of mu)"}

#: contact-angle assumptions of :func:`conical_params` and the conicity map
CONTACT_ANGLE_OPTIONS = ("knife_edge", "fixed")
#: m, transverse radius of the 60E1 rail head crown (EN 13674-1: R300), for ``contact_angle="fixed"``
RAIL_HEAD_RADIUS = 0.3


def conical_params(params: Params, conicity: float, contact_angle: str = "knife_edge", delta_0: float = 0.025,
                   rail_radius: float = RAIL_HEAD_RADIUS) -> Params:
    """``params`` with a kinematically consistent linear conical contact of equivalent conicity ``conicity``.

    ``epsilon`` and ``sigma`` follow from the contact angle, r0 = R_0 and d_0 by Wickens'
    circular-arc formulas (:mod:`railhunt.model.conical_geometry`):

    * ``contact_angle="knife_edge"``: a cone on knife-edge rails, ``tan delta_0 = lambda d_0 /
      (d_0 + R_0 lambda)`` (about atan lambda), ``epsilon = sigma = lambda``;
    * ``contact_angle="fixed"``: the contact angle held at ``delta_0`` (rad; 0.025 is LMA/60E1's
      centred contact), the wheel radius solved from ``lambda`` on a rail head of radius
      ``rail_radius`` (m), ``epsilon`` and ``sigma`` from it.

    Creep coefficients stay those of ``params.conical``.
    """
    from railhunt.model.conical_geometry import consistent_conical, knife_edge_cone

    lam = float(conicity)
    if not (lam > 0 and math.isfinite(lam)):
        raise InputError("conicity", conicity, "expected a positive number")
    if contact_angle not in CONTACT_ANGLE_OPTIONS:
        raise InputError("--contact-angle", contact_angle, f"expected one of {', '.join(CONTACT_ANGLE_OPTIONS)}")
    v = params.vehicle
    geo = (knife_edge_cone(lam, v.R_0, v.d_0) if contact_angle == "knife_edge"
           else consistent_conical(lam, float(delta_0), v.R_0, v.d_0, float(rail_radius)))
    return with_params(params, {"model": "conical", "conicity": lam, "delta_0": geo["delta_0"],
                                "epsilon": geo["epsilon"], "sigma": geo["sigma"]})


_L1_NUDGE = 1e-12  # m, rad, m/s: well inside the first 0.1 mm interval of the contact tables


def l1_robust(problem: Problem, hopf: HopfPoint) -> tuple[float, float, float]:
    """First Lyapunov coefficient as the limit towards the equilibrium, and the two one-sided values.

    The contact tables are cubic B-splines with a knot at y = 0: their third derivative is
    piecewise constant, and CasADi's AD returns 0 for it exactly on the knot, so ``l1`` at the
    exactly centred equilibrium misses the cubic term of the rolling-radius difference (for
    the nominal vehicle 0.20 instead of 1.29).  ``l1`` is therefore evaluated with every state
    shifted by +-1e-12 (inside the first table interval on either side); both sides agree for
    the symmetric vehicle and their mean is returned.

    Returns
    -------
    (l1, l1_minus, l1_plus) : floats, as :func:`railhunt.continuation.first_lyapunov`.
    """
    lp, lm = first_lyapunov_at(problem, hopf, [hopf.x + _L1_NUDGE, hopf.x - _L1_NUDGE])
    return float(0.5 * (lp + lm)), float(lm), float(lp)


#: Jacobians at the reference state as functions of p only, per right-hand side (see _jacobians_at_x0)
_JACOBIANS_AT_X0: LRUCache = LRUCache(8)
#: speeds per batched evaluation of the scan (a few more than needed past the crossing are cheap)
_SCAN_CHUNK = 16


class _JacobianChunks:
    """Dense ``df/dx(x0, p)`` for up to ``size`` parameter vectors per call, written into numpy buffers.

    One mapped call evaluated through CasADi's ``Function.buffer`` (inputs and outputs are
    numpy memory: no DM on the way; 3.6 instead of 5.8 ms per 16 vehicle Jacobians).
    """

    def __init__(self, jac: Any, n: int, m: int, size: int = _SCAN_CHUNK) -> None:
        self.n, self.m, self.size = n, m, size
        self._p = np.zeros(m * size)             # column k: the parameter vector of point k
        self._out = np.zeros(n * n * size)       # dense, column-major, point after point
        self._buffer, self._evaluate = (jac.map(size) if size > 1 else jac).buffer()
        self._buffer.set_arg(0, memoryview(self._p))
        self._buffer.set_res(0, memoryview(self._out))

    def __call__(self, p_columns: np.ndarray) -> np.ndarray:
        """``df/dx`` (k, n, n) at the k <= ``size`` parameter vectors ``p_columns`` (m, k)."""
        k = p_columns.shape[1]
        p_all = self._p.reshape(self.m, self.size, order="F")
        p_all[:, :k] = p_columns
        p_all[:, k:] = p_columns[:, -1:]                # unused points: the last one again
        self._evaluate()
        return self._out.reshape(self.n, self.n, self.size, order="F")[:, :, :k].transpose(2, 0, 1).copy()


def _jacobians_at_x0(problem: Problem) -> tuple[Any, _JacobianChunks]:
    """CasADi Function ``p -> df/dx(x0, p)`` (dense) with the reference state substituted as constants,
    and its chunked evaluation.

    CasADi folds the constant parts at construction, leaving 24213 instead of 38203 SX
    instructions for the vehicle; the values are those of ``problem.jac_x(problem.x0, p)`` bit
    for bit (the same operations on the same numbers).
    """
    key = (id(problem.rhs), problem.x0.tobytes())
    hit = _JACOBIANS_AT_X0.get(key)
    if hit is None or hit[0] is not problem.rhs:  # the stored reference keeps id() from being reused
        fun = _jacobian_function_at_x0(problem)
        hit = _JACOBIANS_AT_X0[key] = (problem.rhs, fun, _JacobianChunks(fun, problem.n, problem.m),
                                       _JacobianChunks(fun, problem.n, problem.m, 1))
    return hit[1], hit[2]


#: bump when what :func:`_jacobian_function_at_x0` stores changes
_JAC_X0_FORMAT = "jac-x0-1"


def _jacobian_function_at_x0(problem: Problem) -> Any:
    """The Function of :func:`_jacobians_at_x0`: built and kept on disk.

    Substituting the reference state leaves the AD graph of ``df/dx`` with many identical
    pieces (the contact tables' derivative calls with the same constant arguments and zero
    seeds, 136 calls of the tables' MX functions for the vehicle).  ``casadi.cse`` would merge
    them (6502 instead of 24213 SX instructions, the same numbers bit for bit), but it does not
    pay: it costs about 80 ms per vehicle and saves about 60 us per evaluation, while a scan
    evaluates ``df/dx`` tens of times (measured: a sweep's linear point at a new k_px 0.43 s with
    it, 0.29 s without; the warm linear analysis 0.026 s with, 0.030 s without).  The Function
    is stored in the disk cache
    (``railhunt.model.codegen.default_cache_dir()``, ``railhunt_jac_x0_<hash>.casadi``) under the
    SHA-256 of the serialised right-hand side (the contact tables' data included), the reference
    state, the CasADi version and ``_JAC_X0_FORMAT``; a new process loads it in about 10 ms.
    """
    import hashlib

    import casadi as ca

    from railhunt.model.codegen import default_cache_dir, load_function_bundle, save_function_bundle

    x, p, _ = problem.symbols
    if not isinstance(x, ca.SX):   # MX (e.g. an external rhs): no elimination, no disk copy
        return ca.Function("jac_x_at_x0", [p], [ca.densify(ca.substitute(problem.jac_x_function(x, p), x,
                                                                         ca.DM(problem.x0)))])
    try:
        h = hashlib.sha256(problem.rhs.serialize().encode("ascii"))
    except RuntimeError:        # a Function CasADi cannot serialise: built in this process only
        h = None
    path = key = None
    if h is not None:
        h.update(b"\0" + problem.x0.tobytes() + b"\0" + f"{_JAC_X0_FORMAT} {ca.__version__}".encode())
        key = h.hexdigest()[:24]
        path = default_cache_dir() / f"railhunt_jac_x0_{key}.casadi"
        stored = load_function_bundle(path, key)
        if stored is not None and "jac_x_at_x0" in stored[0]:
            return stored[0]["jac_x_at_x0"]
    jac = ca.densify(ca.substitute(problem.jac_x_function(x, p), x, ca.DM(problem.x0)))
    fun = ca.Function("jac_x_at_x0", [p], [jac])
    if path is not None:
        try:
            save_function_bundle(path, {"jac_x_at_x0": fun}, key)
        except OSError:  # a full or read-only disk only costs the elimination next time
            pass
    return fun


def _jacobian_at_x0(problem: Problem, p: np.ndarray) -> np.ndarray:
    """``df/dx(x0, p)`` (n, n) by :func:`_jacobians_at_x0`'s Function, through numpy buffers (one point)."""
    _jacobians_at_x0(problem)
    return _JACOBIANS_AT_X0[(id(problem.rhs), problem.x0.tobytes())][3](p[:, None])[0]


def _max_real(setup: VehicleSetup, p: np.ndarray, speed_ms: float) -> float:
    """Largest real part (1/s) of the eigenvalues of ``df/dx`` at the reference state and ``speed_ms`` (m/s)."""
    pv = p.copy()
    pv[0] = speed_ms
    return float(np.max(np.linalg.eigvals(_jacobian_at_x0(setup.problem, pv)).real))


#: eigenvalue problems per stacked call of the scan: the scan stops after the crossing, so the
#: last chunk's Jacobians past it are computed (cheap) but not their eigenvalues; stacking more
#: saves nothing measurable per 52 x 52 problem (0.27 ms each) and wastes those past the crossing
_EIG_BATCH = 1


def _scan_to_crossing(setup: VehicleSetup, p: np.ndarray, v_ms: np.ndarray) -> tuple[np.ndarray, int | None]:
    """``max Re lambda`` (1/s) on the speeds ``v_ms`` (m/s) up to the first upward crossing, and its index.

    The same values as :func:`_max_real` at each speed in turn, stopping after the first i with
    ``mr[i] < 0 <= mr[i + 1]`` (returned as ``i_up``; None without a crossing); evaluated
    ``_SCAN_CHUNK`` speeds at a time (one mapped Jacobian call into numpy buffers,
    :class:`_JacobianChunks`, which removes most of their per-call overhead) and
    ``_EIG_BATCH`` eigenvalue problems per call, so none past the crossing.
    """
    mr, i_up, _ = _scan_with_jacobians(setup, p, v_ms)
    return mr, i_up


def _scan_with_jacobians(setup: VehicleSetup, p: np.ndarray, v_ms: np.ndarray
                         ) -> tuple[np.ndarray, int | None, dict[int, np.ndarray]]:
    """:func:`_scan_to_crossing` and the Jacobians of its last two chunks by speed index (for the eigen sweep)."""
    chunks = _jacobians_at_x0(setup.problem)[1]
    mr: list[float] = []
    kept: dict[int, np.ndarray] = {}
    for start in range(0, len(v_ms), _SCAN_CHUNK):
        speeds = v_ms[start:start + _SCAN_CHUNK]
        pv = np.repeat(p[:, None], len(speeds), axis=1)
        pv[0] = speeds
        mats = chunks(pv)
        kept = {i: m for i, m in kept.items() if i >= start - _SCAN_CHUNK}
        kept.update((start + k, m) for k, m in enumerate(mats))
        for sub in range(0, len(speeds), _EIG_BATCH):
            block = mats[sub:sub + _EIG_BATCH]
            finite = np.isfinite(block).all(axis=(1, 2))
            good = len(block) if finite.all() else int(np.argmin(finite))
            # non-finite Jacobians are passed on one by one, so they fail exactly where the plain loop would
            values = list(np.max(np.linalg.eigvals(block[:good]).real, axis=1)) if good else []
            values += [None] * (len(block) - good)
            for k, value in enumerate(values):
                mr.append(float(value) if value is not None else float(np.max(np.linalg.eigvals(block[k]).real)))
                i = len(mr) - 1
                if i > 0 and mr[-2] < 0 <= mr[-1]:
                    return np.asarray(mr), i - 1, kept
    return np.asarray(mr), None, kept


def _speed_grid(vmin_kmh: float, vmax_kmh: float, n: int | None = None, step_kmh: float | None = None) -> np.ndarray:
    if not (math.isfinite(vmin_kmh) and math.isfinite(vmax_kmh)) or vmin_kmh <= 0:
        raise InputError("--vmin", vmin_kmh, "expected a positive speed in km/h")
    if not vmax_kmh > vmin_kmh:
        raise InputError("--vmax", vmax_kmh, f"expected a speed above --vmin ({vmin_kmh} km/h)")
    if n is not None:
        if int(n) < 2:
            raise InputError("--n", n, "expected at least 2 speeds")
        return np.linspace(vmin_kmh, vmax_kmh, int(n))
    step = float(step_kmh if step_kmh is not None else 5.0)
    if not step > 0:
        raise InputError("--step", step_kmh, "expected a positive step in km/h")
    k = max(int(math.ceil((vmax_kmh - vmin_kmh) / step)), 1)
    return np.linspace(vmin_kmh, vmax_kmh, k + 1)


# ---------------------------------------------------------------------------- core
def _critical_on(setup: VehicleSetup, p: np.ndarray, speeds_kmh: np.ndarray, compute_l1: bool = True,
                 sweep: EigenSweep | None = None) -> dict[str, Any]:
    """Critical speed on one problem and parameter vector (speed entry ignored).

    ``sweep`` (a tracked eigen sweep over ``speeds_kmh`` in m/s) is reused when given;
    otherwise the scan stops at the first upward crossing.
    """
    pr = setup.problem
    v_ms = kmh_to_ms(speeds_kmh)
    out: dict[str, Any] = {
        "linear_critical_speed_kmh": float("nan"), "hopf_speed_kmh": float("nan"), "frequency_hz": float("nan"),
        "omega_rad_s": float("nan"), "first_lyapunov": float("nan"), "l1_one_sided": [float("nan"), float("nan")],
        "l1_at_exact_equilibrium": float("nan"), "criticality": "", "mode": "",
        "mode_family": "", "classification": None, "crossing_status": "", "crossing_kind": "",
        "hopf_status": "", "hopf_message": "", "newton_iterations": 0, "hopf_residual": float("nan"),
        "newton_minus_crossing_kmh": float("nan"), "bracket_kmh": [float("nan"), float("nan")],
        "scanned_to_kmh": float("nan"), "gyro": setup.vehicle.gyro,
    }
    if sweep is not None:
        mr = sweep.max_real
        i_up = next((i for i in range(len(mr) - 1) if mr[i] < 0 <= mr[i + 1]), None)
        out["scanned_to_kmh"] = float(speeds_kmh[-1])
        status0 = "always_unstable" if np.all(mr >= 0) else ("always_stable" if np.all(mr < 0) else "no_crossing")
    else:
        mr, i_up, scan_jacobians = _scan_with_jacobians(setup, p, v_ms)
        out["scanned_to_kmh"] = float(speeds_kmh[len(mr) - 1])
        status0 = "always_unstable" if np.all(mr >= 0) else ("always_stable" if np.all(mr < 0) else "no_crossing")
    if i_up is None:
        out["crossing_status"] = status0
        out["hopf_status"] = "no_crossing"
        return out
    lo, hi = float(v_ms[i_up]), float(v_ms[i_up + 1])
    out["crossing_status"] = "found"
    out["bracket_kmh"] = [ms_to_kmh(lo), ms_to_kmh(hi)]
    # route 1: the eigenvalue crossing, refined by Brent on max Re(lambda)
    v_cross = brentq(lambda v: _max_real(setup, p, v), lo, hi, xtol=1e-7, rtol=1e-12)
    out["linear_critical_speed_kmh"] = ms_to_kmh(v_cross)
    # route 2: Newton on the augmented system from the coarse bracket's crossing
    if sweep is None:
        w = np.arange(max(i_up - 1, 0), min(i_up + 3, len(v_ms)))
        # the scan's Jacobians at these speeds where it has them (the same numbers as problem.jac_x)
        jacs = [scan_jacobians.get(int(i)) for i in w]
        missing = [k for k, j in enumerate(jacs) if j is None]
        if missing:
            pv = np.repeat(p[:, None], len(missing), axis=1)
            pv[0] = v_ms[w[missing]]
            for k, j in zip(missing, _jacobians_at_x0(pr)[1](pv)):
                jacs[k] = j
        sweep = eigen_sweep(pr, "speed", v_ms[w], p=p, jacobians=np.array(jacs))
    crossing = first_crossing(sweep)
    out["crossing_kind"] = crossing.kind
    hp: HopfPoint | None = None
    if crossing.found and crossing.kind == "complex":
        hp = locate_hopf(pr, crossing, compute_l1=False)
        # the Hopf point must be THE crossing found by route 1: Newton from a coarse bracket
        # can converge to another Hopf point of the same bracket (14757 km/h for a crossing
        # at 315 km/h on a 100..1e6 km/h grid of 11 speeds)
        half_width = 1e-6 * v_cross
        if hp.converged and not abs(hp.value - v_cross) <= half_width:
            hp = replace(hp, converged=False, status="outside_bracket",
                         message=f"Newton converged to {ms_to_kmh(hp.value):.6g} km/h, outside the bracket "
                                 f"[{ms_to_kmh(v_cross - half_width):.8g}, {ms_to_kmh(v_cross + half_width):.8g}] "
                                 f"km/h of the eigenvalue crossing; refine the sweep (--n, --vmin, --vmax)")
        if hp.converged and compute_l1:
            # l1_robust's two one-sided values and the value at the exact equilibrium, in one batch
            lp, lm, l1_exact = first_lyapunov_at(pr, hp, [hp.x + _L1_NUDGE, hp.x - _L1_NUDGE, hp.x])
            l1 = float(0.5 * (lp + lm))
            out["l1_one_sided"] = [float(lm), float(lp)]
            out["l1_at_exact_equilibrium"] = float(l1_exact)
            hp = replace(hp, l1=l1)
        out["hopf_status"] = hp.status
        out["hopf_message"] = hp.message
        out["newton_iterations"] = int(hp.iterations)
        out["hopf_residual"] = float(hp.residual_norm)
    else:
        out["hopf_status"] = "no_crossing" if not crossing.found else "real_crossing"
    if hp is not None and hp.converged:
        out["hopf_speed_kmh"] = ms_to_kmh(hp.value)
        out["omega_rad_s"] = hp.omega
        out["frequency_hz"] = hp.omega / (2 * np.pi)
        out["first_lyapunov"] = hp.l1
        if np.isfinite(hp.l1):
            out["criticality"] = "subcritical" if hp.l1 > 0 else "supercritical"
        out["newton_minus_crossing_kmh"] = out["hopf_speed_kmh"] - out["linear_critical_speed_kmh"]
        shape = classify_mode(hp.q, setup.params, 1j * hp.omega, pr.state_names)
        out["_hopf"] = hp
    else:
        pv = p.copy()
        pv[0] = v_cross
        lam, vec = np.linalg.eig(pr.jac_x(pr.x0, pv))
        k = int(np.argmax(lam.real + 1e-9 * np.sign(lam.imag)))
        out["frequency_hz"] = abs(lam[k].imag) / (2 * np.pi)
        out["omega_rad_s"] = abs(lam[k].imag)
        shape = classify_mode(vec[:, k], setup.params, lam[k], pr.state_names)
    out["mode"] = shape.label
    out["mode_family"] = shape.family
    out["classification"] = shape.as_dict()
    out["_shape"] = shape
    return out


def _public(d: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in d.items() if not k.startswith("_")}


def critical_speed(params: Params | None = None, gyro: str = "both", *, vmin_kmh: float = 20.0,
                   vmax_kmh: float = 1200.0, step_kmh: float = 5.0, compute_l1: bool = True,
                   saturation: str = "she") -> dict[str, Any]:
    """Linear critical speed, exact Hopf point, l1 and the unstable mode of one vehicle.

    The scan of ``max Re lambda`` from ``vmin_kmh`` in steps of ``step_kmh`` stops at the
    first upward crossing (an instability window narrower than the step can be missed).

    Parameters
    ----------
    params : Params (default nominal).
    gyro : "none", "x", "z" or "both".
    vmin_kmh, vmax_kmh, step_kmh : float, km/h; scan range and step.
    compute_l1 : bool
    saturation : "she" (Shen-Hedrick-Elkins, linearised at the static spin creepage: 2-4 % below
        the linear creep stiffness, and mu-dependent) or "none" (textbook linear Kalker).

    Returns
    -------
    dict with ``linear_critical_speed_kmh`` (eigenvalue crossing, Brent-refined),
    ``hopf_speed_kmh`` (Newton), ``frequency_hz``, ``omega_rad_s``, ``first_lyapunov``,
    ``criticality``, ``mode`` (label), ``mode_family``, ``classification`` (dict),
    ``crossing_status`` ("found", "always_stable", "always_unstable", "no_crossing"),
    ``crossing_kind`` ("complex"/"real"), ``hopf_status``, ``newton_iterations``,
    ``newton_minus_crossing_kmh``, ``bracket_kmh``, ``scanned_to_kmh``, ``gyro``.
    Speeds are NaN when there is no crossing in the range.
    """
    setup = vehicle_problem(params if params is not None else _nominal_params(), gyro, saturation=saturation)
    grid = _speed_grid(vmin_kmh, vmax_kmh, step_kmh=step_kmh)
    return {**_public(_critical_on(setup, setup.problem.p0.copy(), grid, compute_l1)), "saturation": saturation}


#: (text of the nominal parameter file, its Params): parsing the TOML costs about 0.5 ms a call
_NOMINAL: list[tuple[str, Params]] = []


def _nominal_params() -> Params:
    """``load_params()``, parsed again only when the nominal file's text changed (Params are frozen)."""
    from railhunt.model.params import nominal_params_path

    try:
        text = nominal_params_path().read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return load_params()  # its own error
    if not _NOMINAL or _NOMINAL[0][0] != text:
        _NOMINAL[:] = [(text, load_params())]
    return _NOMINAL[0][1]


# ---------------------------------------------------------------------------- full study
@dataclass(frozen=True)
class LinearSettings:
    """The eigenvalue sweep of :func:`study`.

    Parameters
    ----------
    vmin_kmh, vmax_kmh : float, km/h
        Sweep range (``0 < vmin_kmh < vmax_kmh``).
    n : int
        Number of speeds (>= 2); steps small enough for eigenvector tracking (about
        5 km/h works for this vehicle).
    compute_l1 : bool
        Also the first Lyapunov coefficient at the Hopf point.
    """

    vmin_kmh: float = 100.0
    vmax_kmh: float = 500.0
    n: int = 81
    compute_l1: bool = True

    def __post_init__(self) -> None:
        _speed_grid(self.vmin_kmh, self.vmax_kmh, n=self.n)  # raises InputError naming the bad field

    def speeds_kmh(self) -> np.ndarray:
        """The sweep's speeds (n,), km/h."""
        return _speed_grid(self.vmin_kmh, self.vmax_kmh, n=self.n)


@dataclass(frozen=True, eq=False)
class LinearResult:
    """Eigenvalue sweep with tracked modes, the critical mode's locus and the critical point.

    Attributes
    ----------
    gyro : str
    speed_kmh : array (k,), km/h
    eigenvalues : array (k, 52) complex, 1/s
        Column ``j`` follows one mode (eigenvector continuity).
    critical_mode : int
        Column of the mode that crosses first (or, without a crossing, of the mode with the
        largest real part at the end of the sweep; positive imaginary member of its pair).
    locus : array (k,) complex
        ``eigenvalues[:, critical_mode]``.
    result : dict
        As :func:`critical_speed` (``linear_critical_speed_kmh``, ``hopf_speed_kmh``, ...).
    mode_shape : ModeShape or None
        Classification of the critical mode at the Hopf point (or at the crossing, or at
        the end of the sweep).
    modes_at_end : list of dict
        Classification of the six least-damped oscillatory modes at the last speed.
    settings : LinearSettings
    status : str
        ``result["crossing_status"]``: "found", "always_stable", "always_unstable" or "no_crossing";
        "failed" when a complex crossing was found but the Hopf point was not (``message`` says why).
    message : str
    """

    gyro: str
    speed_kmh: np.ndarray
    eigenvalues: np.ndarray
    critical_mode: int
    locus: np.ndarray
    result: dict[str, Any]
    mode_shape: ModeShape | None
    modes_at_end: list[dict[str, Any]] = field(default_factory=list)
    settings: LinearSettings = field(default_factory=LinearSettings)
    status: str = ""
    message: str = ""

    def to_json(self) -> dict[str, Any]:
        """JSON-friendly summary: the keys of :func:`critical_speed` and ``hopf: {...}`` (no eigenvalue arrays)."""
        r = self.result
        return {
            "gyro": self.gyro,
            "saturation": r.get("saturation", "she"),
            "saturation_note": SATURATION_NOTE[r.get("saturation", "she")],
            "linear_critical_speed_kmh": r["linear_critical_speed_kmh"],
            "hopf": {"speed_kmh": r["hopf_speed_kmh"], "frequency_hz": r["frequency_hz"],
                     "first_lyapunov": r["first_lyapunov"], "l1_convention": L1_CONVENTION,
                     "l1_matcont": r["first_lyapunov"] * r["omega_rad_s"], "criticality": r["criticality"],
                     "l1_one_sided": r["l1_one_sided"], "status": r["hopf_status"], "message": r["hopf_message"],
                     "newton_iterations": r["newton_iterations"],
                     "newton_minus_crossing_kmh": r["newton_minus_crossing_kmh"]},
            "mode": r["mode"], "mode_family": r["mode_family"], "classification": r["classification"],
            "crossing_status": r["crossing_status"], "bracket_kmh": r["bracket_kmh"],
            "sweep": {"vmin_kmh": float(self.speed_kmh[0]), "vmax_kmh": float(self.speed_kmh[-1]),
                      "n": int(self.speed_kmh.size)},
            "modes_at_vmax": self.modes_at_end,
            "status": self.status, "message": self.message, "settings": asdict(self.settings),
        }


def _status(r: dict[str, Any]) -> str:
    """The crossing status, or "failed" when a complex crossing was found but no Hopf point at it."""
    if r["crossing_status"] == "found" and r["crossing_kind"] == "complex" and r["hopf_status"] != "converged":
        return "failed"
    return r["crossing_status"]


def _message(r: dict[str, Any]) -> str:
    if r["crossing_status"] != "found":
        return f"no upward crossing of max Re(lambda) in the sweep ({r['crossing_status']})"
    if _status(r) == "failed":
        return (f"linear critical speed {r['linear_critical_speed_kmh']:.4f} km/h; Hopf point {r['hopf_status']}: "
                f"{r['hopf_message']}")
    return (f"linear critical speed {r['linear_critical_speed_kmh']:.4f} km/h; Hopf point {r['hopf_status']} "
            f"at {r['hopf_speed_kmh']:.4f} km/h, {r['frequency_hz']:.4f} Hz, l1 = {r['first_lyapunov']:.4g} "
            f"{r['criticality']}; mode {r['mode']}")


def study(setup: VehicleSetup, settings: LinearSettings = LinearSettings()) -> LinearResult:
    """Tracked eigenvalue sweep, linear critical speed, exact Hopf point, l1 and the unstable mode.

    Parameters
    ----------
    setup : VehicleSetup
        From :func:`railhunt.analysis.vehicle_problem.vehicle_problem` (its ``problem.p0``
        gives the symbolic parameters' values; the speed entry is swept).
    settings : LinearSettings

    Returns
    -------
    LinearResult
    """
    grid = settings.speeds_kmh()
    pr = setup.problem
    sweep = eigen_sweep(pr, "speed", kmh_to_ms(grid))
    res = _critical_on(setup, pr.p0.copy(), grid, settings.compute_l1, sweep=sweep)
    lams = sweep.eigenvalues
    if res["crossing_status"] == "found":
        j = int(first_crossing(sweep).mode)
    else:
        last = lams[-1]
        j = int(np.argmax(last.real + 1e-9 * np.sign(last.imag)))
    shape = res.get("_shape")
    if shape is None and sweep.eigenvectors is not None:
        shape = classify_mode(sweep.eigenvectors[-1, :, j], setup.params, lams[-1, j], pr.state_names)
        res["mode"], res["mode_family"], res["classification"] = shape.label, shape.family, shape.as_dict()
    modes_end = []
    if sweep.eigenvectors is not None:
        last = lams[-1]
        osc = [k for k in np.argsort(-last.real) if last[k].imag > 1e-6][:6]
        for k in osc:
            s = classify_mode(sweep.eigenvectors[-1, :, k], setup.params, last[k], pr.state_names)
            modes_end.append({"column": int(k), "real_1_s": float(last[k].real), "frequency_hz": s.frequency_hz,
                              "damping_ratio": s.damping_ratio, "label": s.label})
    pub = {**_public(res), "saturation": setup.vehicle.saturation}
    return LinearResult(setup.gyro, grid, lams, j, lams[:, j].copy(), pub, shape, modes_end, settings,
                        status=_status(pub), message=_message(pub))


# ---------------------------------------------------------------------------- 2nd parameter
def _check_par2(par2: str) -> None:
    if par2 not in ("k_px", "c_sx"):
        raise InputError("par2", par2, "expected 'k_px' or 'c_sx'")


def parameter_table(params: Params | None, par: str, values: Sequence[float], gyros: Sequence[str] = ("none", "both"),
                    *, vmin_kmh: float = 20.0, vmax_kmh: float = 1500.0, step_kmh: float = 5.0,
                    compute_l1: bool = True) -> dict[str, Any]:
    """Critical speed for each value of vehicle parameter ``par`` and each gyro case.

    ``par`` is made a symbolic input of the vehicle (one build per gyro case), then each
    value is a scan + Brent + Newton as in :func:`critical_speed`.

    Returns
    -------
    dict: ``par``, ``values`` (SI), ``gyros``, ``rows`` (one dict per value with, per gyro
    case ``g``, ``linear_<g>_kmh``, ``hopf_<g>_kmh``, ``frequency_<g>_hz``, ``l1_<g>``,
    ``mode_<g>``; and ``increase_kmh``/``percent`` of ``both`` over ``none`` when both are
    present).
    """
    params = params if params is not None else load_params()
    grid = _speed_grid(vmin_kmh, vmax_kmh, step_kmh=step_kmh)
    rows = [{par: float(v)} for v in values]
    for g in gyros:
        setup = vehicle_problem(params, g, symbolic=(par,))
        for row, v in zip(rows, values):
            p = setup.problem.params(speed=0.0, **{par: float(v)})
            r = _critical_on(setup, p, grid, compute_l1)
            row.update({f"linear_{g}_kmh": r["linear_critical_speed_kmh"], f"hopf_{g}_kmh": r["hopf_speed_kmh"],
                        f"frequency_{g}_hz": r["frequency_hz"], f"l1_{g}": r["first_lyapunov"],
                        f"mode_{g}": r["mode"], f"status_{g}": r["crossing_status"]})
    for row in rows:
        if "linear_none_kmh" in row and "linear_both_kmh" in row:
            a, b = row["linear_none_kmh"], row["linear_both_kmh"]
            row["increase_kmh"] = b - a
            row["percent"] = 100.0 * (b - a) / a
    return {"par": par, "unit": params.unit(par), "values": [float(v) for v in values], "gyros": list(gyros),
            "rows": rows}


def hopf_curve(params: Params | None, gyro: str, par2: str, values: Sequence[float], *, vmin_kmh: float = 20.0,
               vmax_kmh: float = 1500.0, step_kmh: float = 5.0, compute_l1: bool = True,
               method: str = "points") -> dict[str, Any]:
    """Hopf speed as a continuous curve in ``par2`` ("k_px" or "c_sx") via ``continue_hopf``.

    The curve starts at the value of ``values`` nearest the parameter's value in ``params``
    (its Hopf point from :func:`critical_speed`'s method) and is continued both ways.  It
    follows that one Hopf point: where another mode becomes the first to cross, the curve
    and the table of first crossings part (compare with :func:`parameter_table`).

    ``method="arclength"`` follows the same Hopf point by pseudo-arclength in (speed, par2)
    instead (:func:`railhunt.continuation.two_parameter.hopf_curve`, so a curve that turns
    in ``par2`` is not lost) over ``[min(values), max(values)]``; the result then holds the
    curve's own points in curve order (``values`` are its ``par2`` values), ``first_lyapunov``
    is the curve's l1 and ``special_points`` its Bogdanov-Takens / generalised-Hopf points.

    Returns
    -------
    dict: ``par2``, ``gyro``, ``values`` (SI, ascending), ``hopf_speed_kmh``,
    ``frequency_hz``, ``first_lyapunov``, ``converged`` (lists), ``start_value``, ``status``.
    """
    _check_par2(par2)
    if method not in ("points", "arclength"):
        raise InputError("method", method, "expected 'points' or 'arclength'")
    params = params if params is not None else load_params()
    vals = np.sort(np.asarray(values, float))
    setup = vehicle_problem(params, gyro, symbolic=(par2,))
    pr = setup.problem
    k0 = int(np.argmin(np.abs(vals - params.get(par2))))
    p = pr.params(speed=0.0, **{par2: float(vals[k0])})
    start = _critical_on(setup, p, _speed_grid(vmin_kmh, vmax_kmh, step_kmh=step_kmh), compute_l1)
    n = vals.size
    speed = np.full(n, np.nan)
    freq, l1 = np.full(n, np.nan), np.full(n, np.nan)
    conv = np.zeros(n, bool)
    hp: HopfPoint | None = start.get("_hopf")
    if hp is None:
        return {"par2": par2, "gyro": gyro, "values": vals.tolist(), "hopf_speed_kmh": speed.tolist(),
                "frequency_hz": freq.tolist(), "first_lyapunov": l1.tolist(), "converged": conv.tolist(),
                "start_value": float(vals[k0]), "status": f"no Hopf point at the start ({start['hopf_status']})"}
    if method == "arclength":
        return _hopf_curve_arclength(pr, hp, par2, gyro, vals, float(vals[k0]), compute_l1)
    speed[k0], freq[k0], l1[k0], conv[k0] = ms_to_kmh(hp.value), hp.omega / (2 * np.pi), hp.l1, True
    for idx in (np.arange(k0 + 1, n), np.arange(k0 - 1, -1, -1)):
        if idx.size == 0:
            continue
        curve = continue_hopf(pr, hp, par2, vals[idx], compute_l1=False)
        speed[idx] = ms_to_kmh(curve.par_values)
        freq[idx] = curve.omega / (2 * np.pi)
        if compute_l1:
            l1[idx] = [l1_robust(pr, h)[0] if h.converged else np.nan for h in curve.points]
        conv[idx] = curve.converged
    speed[~conv] = np.nan
    return {"par2": par2, "gyro": gyro, "values": vals.tolist(), "hopf_speed_kmh": speed.tolist(),
            "frequency_hz": freq.tolist(), "first_lyapunov": l1.tolist(), "converged": conv.tolist(),
            "start_value": float(vals[k0]), "status": "ok" if conv.all() else f"{int((~conv).sum())} points failed"}


def _hopf_curve_arclength(pr: Problem, hp: HopfPoint, par2: str, gyro: str, vals: np.ndarray, start_value: float,
                          compute_l1: bool) -> dict[str, Any]:
    """Both halves of the pseudo-arclength Hopf curve from ``hp`` within ``[vals[0], vals[-1]]``."""
    from railhunt.continuation import CurveSettings
    from railhunt.continuation.two_parameter import Codim2Settings
    from railhunt.continuation.two_parameter import hopf_curve as arclength_curve

    span = float(vals[-1] - vals[0]) or abs(start_value)
    settings = Codim2Settings(p_scale=10.0, p2_scale=span / 2.5, x_scale=1e-3, p2_min=float(vals[0]) - 1e-9 * span,
                              p2_max=float(vals[-1]) + 1e-9 * span,
                              detect=("bogdanov_takens", "generalised_hopf") if compute_l1 else ("bogdanov_takens",),
                              curve=CurveSettings(ds=0.12, ds_max=0.12, tol=1e-9))
    halves = [arclength_curve(pr, hp, par2, settings, direction=d) for d in (-1, 1)]
    lo, hi = halves
    skip = 1 if len(lo) else 0  # both halves begin at the start point: keep it once

    def cat(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return np.concatenate([a[::-1], b[skip:]])

    return {"par2": par2, "gyro": gyro, "values": cat(lo.values2, hi.values2).tolist(),
            "hopf_speed_kmh": ms_to_kmh(cat(lo.values, hi.values)).tolist(),
            "frequency_hz": (cat(lo.omega, hi.omega) / (2 * np.pi)).tolist(),
            "first_lyapunov": cat(lo.l1, hi.l1).tolist(), "converged": [True] * (len(lo) + len(hi) - skip),
            "start_value": start_value, "status": f"{lo.status} / {hi.status}",
            "special_points": [{"kind": sp.kind, "speed_kmh": ms_to_kmh(sp.value), par2: sp.value2,
                                "status": sp.status} for c in halves for sp in c.special_points]}


# ---------------------------------------------------------------------------- conicity map
def conicity_map(params: Params | None = None, conicities: Sequence[float] | None = None,
                 gyros: Sequence[str] = ("none", "both"), *, vmin_kmh: float = 10.0, vmax_kmh: float = 1500.0,
                 step_kmh: float = 2.5, compute_l1: bool = True, include_nominal: bool = True,
                 contact_angle: str = "knife_edge", delta_0: float = 0.025, saturation: str = "she") -> dict[str, Any]:
    """Linear critical speed against equivalent conicity (conical contact), marked by mode.

    Each conicity uses :func:`conical_params` with ``contact_angle`` ("knife_edge": a cone,
    ``delta_0 ~ atan lambda``, ``epsilon = sigma = lambda``; "fixed": ``delta_0`` held, with
    Wickens' consistent ``epsilon`` and ``sigma``).  The gyroscopic moment about z scales with
    the roll rate, i.e. with ``sigma ~ delta_0``: the two assumptions differ most there.  The scan (step ``step_kmh``) stops at the first crossing; a point with no
    crossing up to ``vmax_kmh`` is reported with ``crossing_status="always_stable"``.

    Parameters
    ----------
    params : Params (default nominal; its contact tables are used for the nominal point).
    conicities : array (m,), default 14 values geometrically spaced from 0.01 to 0.5.
    gyros : gyro cases.
    include_nominal : also compute the profile-table vehicle of ``params`` and its
        equivalent conicity (EN 15302 at 3 mm amplitude) to mark where it sits.

    Returns
    -------
    dict: ``rows`` (conicity, gyro, linear_critical_speed_kmh, hopf_speed_kmh,
    frequency_hz, first_lyapunov, mode, mode_family, crossing_status, kinematic_bogie_hz
    -- the rigid-bogie kinematic frequency at the critical speed), ``nominal`` (rows of the
    profile-table vehicle with its ``equivalent_conicity_3mm``), ``contact`` (the rule used).
    """
    params = params if params is not None else load_params()
    lams = np.geomspace(0.01, 0.5, 14) if conicities is None else np.asarray(conicities, float)
    grid = _speed_grid(vmin_kmh, vmax_kmh, step_kmh=step_kmh)
    v = params.vehicle
    rows = []
    for lam in lams:
        pc = conical_params(params, float(lam), contact_angle, delta_0)
        for g in gyros:
            setup = vehicle_problem(pc, g, saturation=saturation)
            r = _critical_on(setup, setup.problem.p0.copy(), grid, compute_l1)
            vc = kmh_to_ms(r["linear_critical_speed_kmh"])
            f_kin = vc / (2 * np.pi) * math.sqrt(lam / (v.R_0 * v.d_0) / (1 + (v.l_t / v.d_0) ** 2))
            rows.append({"conicity": float(lam), "gyro": g, **{k: r[k] for k in (
                "linear_critical_speed_kmh", "hopf_speed_kmh", "frequency_hz", "first_lyapunov", "mode",
                "mode_family", "crossing_status", "newton_minus_crossing_kmh")}, "kinematic_bogie_hz": f_kin,
                "delta_0": pc.conical.delta_0, "epsilon": pc.conical.epsilon, "sigma": pc.conical.sigma})
    nominal = []
    if include_nominal and params.contact.model == "tables":
        lam_eq = float("nan")
        try:
            from railhunt.model.contact import cached_contact_table
            from railhunt.model.contact_geometry import equivalent_conicity

            table, _src = cached_contact_table(params)
            lam_eq = float(equivalent_conicity(table, 0.003).klingel[0])
        except Exception as err:  # the map stays useful without the marker
            warnings.warn(f"equivalent conicity of the nominal tables not available: {err}")
        for g in gyros:
            r = critical_speed(params, g, vmin_kmh=vmin_kmh, vmax_kmh=vmax_kmh, step_kmh=step_kmh,
                               compute_l1=compute_l1, saturation=saturation)
            nominal.append({"equivalent_conicity_3mm": lam_eq, "gyro": g,
                            **{k: r[k] for k in ("linear_critical_speed_kmh", "hopf_speed_kmh", "frequency_hz",
                                                 "first_lyapunov", "mode", "mode_family", "crossing_status")}})
    return {"rows": rows, "nominal": nominal, "gyros": list(gyros), "conicities": [float(x) for x in lams],
            "contact": ("conical, knife-edge cone: tan delta_0 = conicity d_0/(d_0 + R_0 conicity), epsilon = sigma "
                        "= conicity" if contact_angle == "knife_edge" else
                        f"conical, contact angle held at delta_0 = {delta_0:g} rad, epsilon and sigma from Wickens' "
                        f"formulas on a rail head of radius {RAIL_HEAD_RADIUS:g} m")
                       + "; creep coefficients of [contact.conical]",
            "contact_angle": contact_angle, "saturation": saturation,
            "scan": {"vmin_kmh": vmin_kmh, "vmax_kmh": vmax_kmh, "step_kmh": step_kmh}}
