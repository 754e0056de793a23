r"""The 23-DOF high-speed vehicle with 6 damper nodes as one CasADi SX function x' = f(x, V).

Bodies, axes and state order
----------------------------
Track frame: x forward (direction of travel), y to the LEFT, z UP; rotations right-handed
(roll ``phi`` about x, pitch ``beta`` about y, yaw ``psi`` about z)::

          x (forward)                      z (up)
          ^                                ^
          |   w1   front bogie t1          |    car body c (CG)
      y <-+   w2                            |    ----[secondary]----
          |                                 |    bogie t1/t2 (CG)
          |   w3   rear bogie t2            |    ----[primary]------
          |   w4                            +--------> y (left)
                                                 wheelset, rails

The car body sits at x = 0, bogie 1 at x = +l_c, bogie 2 at x = -l_c; wheelsets 1, 2 at
x = +-l_t from bogie 1, wheelsets 3, 4 at x = +-l_t from bogie 2 (the paper uses l_t
both as the primary-spring and as the wheelset half-spacing).

``STATE_NAMES`` (52 states):

* 23 displacements: ``y_c z_c phi_c psi_c beta_c``, ``y_t1 z_t1 phi_t1 psi_t1 beta_t1``,
  ``y_t2 ... beta_t2``, ``y_w1 psi_w1 ... y_w4 psi_w4`` (m, rad);
* 23 velocities, the same names with ``_dot`` (m/s, rad/s);
* 6 massless damper nodes: ``y_h1 y_h2`` (lateral dampers, lateral node displacement) and
  ``y_sL1 y_sR1 y_sL2 y_sR2`` (yaw dampers, LONGITUDINAL node displacement despite the
  paper's letter y), m.

The wheelset roll ``phi_w`` and vertical position ``z_w`` are not states: they follow the
lateral shift through the contact geometry (``contact.geometry(y_w)``), and their equations
of motion determine the normal forces.

Physics, as built here
----------------------
*Suspension* (``railhunt.model.suspension``): every spring and damper is an element between
two body points, so forces act equal and opposite and the passive stiffness and damping
matrices are symmetric by construction.  Per axle box (at y = +-d_zx, h_tz below the bogie
CG): k_px, k_py, k_pz, c_pz.  Per air spring (at y = +-d_kh, h_tk above the bogie CG and
h_ck below the car-body CG): k_tx1, k_ty1, k_tz1.  Per bogie: one lateral damper (series
k_ty2-c_ty2, h_th above the bogie CG, h_ch below the car-body CG) and two yaw dampers
(series k_sx-c_sx at y = +-d_sx, h_ts above the bogie CG, h_cs below the car-body CG);
the spring of each series element is on the bogie side (paper Eqs. 13-14).

*Contact* (per wheel; the source followed is Garg & Dukkipati, Dynamics of Railway Vehicle
Systems, 1984, ch. 5, written here in vector form): the wheel material velocity at the
contact point is ``v = (V, y_w', z_w') + omega x p`` with ``omega = (phi_w', 0, psi_w') +
Omega a``, the axle direction ``a = Rz(psi_w) Rx(phi_w) e_y`` and the spin rate
``Omega = V / r0`` (r0 = rolling radius of the centred wheelset, so that the centred
wheelset has no longitudinal creep).  With the contact frame e1 (wheelset heading),
t (lateral tangent), n (normal, from rail into wheel, tilted by the track-frame contact
angle delta towards the track centre), the creepages are

    xi_x = v.e1 / V,   xi_y = v.t / V,   xi_sp = omega.n / V  (1/m).

To first order these are the familiar
``xi_xL = 1 - r_L/r0 - l_L psi'/V``, ``xi_yL = (y' + r_L phi' - V psi)/(V cos delta_L)``,
``xi_spL = (psi' cos delta_L - Omega sin(delta_L - phi_w))/V`` (left; right with the mirrored
signs), with l_L the lateral arm of the contact point from the wheelset centre.
Kalker's linear law (paper Eq. 16) ``Fx = -f11 xi_x, Fy = -f22 xi_y - f23 xi_sp,
Mz = f23 xi_y - f33 xi_sp`` with coefficients scaled from the tabulated load N_ref to the
actual N (``f11, f22 ~ N^(2/3)``, ``f23 ~ N``, ``f33 ~ N^(4/3)``, since a b ~ N^(2/3)), then
Shen-Hedrick-Elkins saturation (Eqs. 18-21) on the resultant; all three are the functions of
``railhunt.model.creep`` (one law, tested there).

*Several contact points per wheel* (one mechanism for every contact model): the contact model
lists its point suffixes in ``contact.points`` (``("",)`` for one-point models, ``("", "2")``
for tread and flange); every key above exists per point (``r_L2``, ``delta_L2``, ...), and
``share_Sk`` is the fraction of wheel S's total normal load N_S carried by point k (from the
static quasi-elastic solution; the shares of a wheel sum to 1).  Point k carries
``N_Sk = share_Sk N_S`` along its own normal at its own position, and has its own creepages
(at a steep flange the spin creepage is large), its own load-scaled Kalker coefficients, its
own saturation with mu N_Sk and its own moments.  Below a point load of ``_N_FADE`` = 250 N its
creep forces fade out (a C^2 smoothstep), so a point out of contact (share 0) exerts nothing.

*Normal forces*: the wheelset's vertical and roll equations with the constraint
``z_w = Z(y_w)``, ``phi_w = Phi(y_w)`` together with its lateral equation are three linear
equations in (y_w'', N_L, N_R) for given creep forces (solved in closed form); the columns of
N_S are ``sum_k share_Sk n_Sk`` and ``sum_k share_Sk (p_Sk x n_Sk)``.  The creep forces depend
on N through saturation and load scaling; they are evaluated at the normal forces of a first
solve without creep forces, and with ``normal_loads="linearised"`` (the default for several
points per wheel) also linearised in N about them and solved together with the three equations
(one Newton step of the load/creep fixed point; ``"one_step"`` omits the linear term).

*Derailment outputs* (``outputs``): per wheel Y (lateral force of the rail on the wheel,
positive towards the track centre), Q (vertical), Y/Q and Nadal's limit
``(tan delta - mu)/(1 + mu tan delta)`` at the steepest loaded point; per point the normal
load ``N_point_<key>``, creep forces and creepages.

*Gyroscopic moments* of the spinning wheelset (angular momentum I_wy Omega a):
``M_gx = I_wy Omega psi_w'`` (Eq. 24) enters the roll equation and therefore the normal
forces; ``M_gz = -I_wy Omega phi_w'`` (Eq. 25) enters the yaw equation.  ``gyro`` switches
them: "none", "x", "z", "both".  The roll rate in M_gz is either the paper's Eq. (26)
``phi_w' = y_w' (delta_L + delta_R)/(2 d_0)`` (``roll_rate="paper"``) or the kinematically
exact ``dPhi/dy_w * y_w'`` from the contact table (``roll_rate="exact"``).

Where railhunt differs from the printed Eqs. (1)-(15), and why
------------------------------------------------------------
1. Eq. (3): ``2 h_tz phi_ti`` lacks its stiffness; from the elements it is
   ``4 k_py h_tz phi_ti`` (two wheelsets x two boxes).
2. Eq. (5): the sign of the primary lateral term; the element form gives the moment
   ``-h_tz`` times the primary lateral force consistently with Eq. (3).
3. Eq. (6): the bogie yaw equation is printed with I_ty; the yaw inertia I_tz is used.
   Eqs. (11)/(12): the car-body yaw/pitch inertias are swapped; yaw uses I_cz, pitch I_cy
   (Appendix 2 meanings).
4. Eq. (11): ``y_sR1 - y_sR1`` (a term that cancels itself) is ``y_sR1 - y_sL1``.
5. Eq. (13): ``h_ck`` in the lateral-damper node equation is ``h_ch``.
6. Eq. (1): the contact-angle subscripts of N_L and N_R are crossed; here each wheel's own
   contact angle is used.
7. Eq. (15): the factor ``2 cos(.)`` must be ``1/(2 cos(.))`` for the normal forces to carry
   the axle load; here the normal forces are solved from the vertical and roll equations
   directly, which gives N = W / (2 cos delta) for the centred wheelset.
8. Eqs. (7), (12), (14): the sign of the yaw-damper height h_ts disagrees with Appendix 1
   ("height above the bogie CG"); here the attachment point is h_ts above the bogie CG.
9. Contact angles are measured in the TRACK frame (they already contain the roll angle),
   so the paper's ``delta_L + phi_w`` / ``delta_R - phi_w`` read ``delta_L`` / ``delta_R``.
10. Creep forces act in the tangent plane of each contact: their lateral components are
   ``F_y cos delta`` and their vertical components ``+-F_y sin delta`` enter the normal-force
   equations; the paper's Eq. (1) adds F_yL + F_yR unprojected.  The yaw moments of the
   normal and creep forces (Eq. 2's ``d_0 psi_w (...)`` terms) come from the cross product
   of the contact-point position with the force, with the contact points' true lateral
   arms from the table instead of d_0.
11. The spin rate is V / r0 with r0 the table's centred rolling radius (the paper writes
   V / R_0); for LMA/60E1 they differ by 0.04 %, and the choice removes a spurious steady
   longitudinal creepage of the centred wheelset.
12. Like the paper, gravity's geometric stiffness on the suspended bodies (the m g h phi
   terms of the roll equations) is not modelled; gravity acts through the axle load W on
   the contact only.  Aerodynamic loads are zero.
13. Data: Appendix 2 gives c_sx = 2.89e5 N s/m, the nominal column of Tables 3/5 uses
   2.453e5; the data file keeps the Appendix value (see its comment).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping, Sequence

import casadi as ca
import numpy as np

from railhunt.model.conical_geometry import CONICAL_SYMBOLIC_NAMES, SymbolicConicalContact
from railhunt.model.params import Params, load_params
from railhunt.model.suspension import (
    BODY_COORDS, Damper, Point, SeriesSpringDamper, Spring, point_displacement,
)

__all__ = [
    "Vehicle", "build_vehicle", "STATE_NAMES", "DISPLACEMENT_NAMES", "NODE_NAMES", "GYRO_OPTIONS",
    "ROLL_RATE_OPTIONS", "N_STATES", "suspension_elements", "WHEELSETS", "symbolic_parameter_names",
    "passive_forces", "node_rates", "passive_matrices", "nadal_limit", "NADAL_MIN_SHARE",
]

GYRO_OPTIONS = ("none", "x", "z", "both")
ROLL_RATE_OPTIONS = ("paper", "exact")
SATURATION_OPTIONS = ("she", "none")
NORMAL_LOAD_OPTIONS = ("one_step", "linearised")

BOGIES = ("t1", "t2")
WHEELSETS = ("w1", "w2", "w3", "w4")
#: wheelset -> (bogie, sign of its x position relative to the bogie centre)
WHEELSET_BOGIE = {"w1": ("t1", +1.0), "w2": ("t1", -1.0), "w3": ("t2", +1.0), "w4": ("t2", -1.0)}
#: bogie -> sign of its x position relative to the car body
BOGIE_SIGN = {"t1": +1.0, "t2": -1.0}

_FULL_BODY_ORDER = ("y", "z", "phi", "psi", "beta")  # order of a body's states (paper's Table 1)
DISPLACEMENT_NAMES: tuple[str, ...] = tuple(
    [f"{c}_{b}" for b in ("c",) + BOGIES for c in _FULL_BODY_ORDER]
    + [f"{c}_{w}" for w in WHEELSETS for c in ("y", "psi")]
)
NODE_NAMES: tuple[str, ...] = ("y_h1", "y_h2", "y_sL1", "y_sR1", "y_sL2", "y_sR2")
STATE_NAMES: tuple[str, ...] = DISPLACEMENT_NAMES + tuple(n + "_dot" for n in DISPLACEMENT_NAMES) + NODE_NAMES
N_DOF = len(DISPLACEMENT_NAMES)
N_STATES = len(STATE_NAMES)
assert N_DOF == 23 and N_STATES == 52

# N, floor of a point's normal load in load scaling and saturation (below _N_FADE its forces fade out,
# so the kink of this floor is weighted by less than 1e-6)
_N_MIN = 1.0
# N, load below which a point's creep forces fade out, C^2 (creep.load_fade: wheel unloading, a flange
# point coming into contact).  Above the ringing of the share interpolants, which the tables accept up to
# 2e-3 of the share's range (about 140 N of a 70 kN wheel load; LMA/60E1 with flexible rails: 3.4e-4,
# 24 N): a fade band inside the ringing would switch the forces on and off at many shifts, a kink each
# time, and a Newton iteration on a flange-contact cycle then cycles instead of converging.
_N_FADE = 250.0


def symbolic_parameter_names() -> tuple[str, ...]:
    """Vehicle parameters that may be made symbolic inputs of the right-hand side."""
    from dataclasses import fields as _fields

    from railhunt.model.params import VehicleParams

    return tuple(f.name for f in _fields(VehicleParams) if f.name not in ("R_0",))


# ---------------------------------------------------------------------------------- elements
def suspension_elements(P: Mapping[str, Any]) -> list:
    """The vehicle's suspension as a list of elements, from parameter values ``P`` (floats or SX)."""
    els: list = []
    for bog in BOGIES:
        n = bog[1]
        xb = BOGIE_SIGN[bog] * P["l_c"]
        for w, (b, sx) in WHEELSET_BOGIE.items():
            if b != bog:
                continue
            for side, sy in (("L", 1.0), ("R", -1.0)):
                on_bogie = Point(bog, sx * P["l_t"], sy * P["d_zx"], -P["h_tz"])
                on_ws = Point(w, 0.0, sy * P["d_zx"], 0.0)
                els.append(Spring(f"primary_x_{w}{side}", on_ws, on_bogie, "x", P["k_px"]))
                els.append(Spring(f"primary_y_{w}{side}", on_ws, on_bogie, "y", P["k_py"]))
                els.append(Spring(f"primary_z_{w}{side}", on_ws, on_bogie, "z", P["k_pz"]))
                els.append(Damper(f"primary_cz_{w}{side}", on_ws, on_bogie, "z", P["c_pz"]))
        for side, sy in (("L", 1.0), ("R", -1.0)):
            on_bogie = Point(bog, 0.0, sy * P["d_kh"], P["h_tk"])
            on_car = Point("c", xb, sy * P["d_kh"], -P["h_ck"])
            els.append(Spring(f"secondary_x_{bog}{side}", on_bogie, on_car, "x", P["k_tx1"]))
            els.append(Spring(f"secondary_y_{bog}{side}", on_bogie, on_car, "y", P["k_ty1"]))
            els.append(Spring(f"secondary_z_{bog}{side}", on_bogie, on_car, "z", P["k_tz1"]))
        els.append(SeriesSpringDamper(f"lateral_damper_{bog}", f"y_h{n}", Point(bog, 0.0, 0.0, P["h_th"]),
                                      Point("c", xb, 0.0, -P["h_ch"]), "y", P["k_ty2"], P["c_ty2"]))
        for side, sy in (("L", 1.0), ("R", -1.0)):
            els.append(SeriesSpringDamper(f"yaw_damper_{bog}{side}", f"y_s{side}{n}",
                                          Point(bog, 0.0, sy * P["d_sx"], P["h_ts"]),
                                          Point("c", xb, sy * P["d_sx"], -P["h_cs"]), "x", P["k_sx"], P["c_sx"]))
    return els


def _grad(point: Point, axis: str) -> list:
    """d(displacement of point along axis)/d(body coordinates in BODY_COORDS order)."""
    basis = []
    for i in range(len(BODY_COORDS)):
        unit = [1.0 if j == i else 0.0 for j in range(len(BODY_COORDS))]
        basis.append(point_displacement(unit, point, axis))
    return basis


def passive_forces(els, q: Mapping[str, list], qd: Mapping[str, list], s: Mapping[str, Any],
                   sd: Mapping[str, Any]) -> tuple[dict[str, list], dict[str, Any]]:
    """Generalised suspension forces on body coordinates and on damper nodes.

    ``q``/``qd``: body -> five coordinates/velocities (BODY_COORDS order); ``s``/``sd``:
    node -> displacement/velocity.  Returns ``(Q, G)``: ``Q[body][i]`` and ``G[node]``.
    Node velocities are treated as independent here; the vehicle makes the nodes massless
    by solving ``G[node] = 0`` for ``sd`` (:func:`node_rates`).
    """
    Q = {b: [0.0] * len(BODY_COORDS) for b in q}
    G: dict[str, Any] = {}

    def add(point: Point, axis: str, force):
        g = _grad(point, axis)
        for i in range(len(BODY_COORDS)):
            Q[point.body][i] = Q[point.body][i] + force * g[i]

    for el in els:
        ua = point_displacement(q[el.a.body], el.a, el.axis)
        ub = point_displacement(q[el.b.body], el.b, el.axis)
        if isinstance(el, Spring):
            f = el.k * (ub - ua)  # tension: acts on a along +e, on b along -e
            add(el.a, el.axis, f)
            add(el.b, el.axis, -f)
        elif isinstance(el, Damper):
            va = point_displacement(qd[el.a.body], el.a, el.axis)
            vb = point_displacement(qd[el.b.body], el.b, el.axis)
            f = el.c * (vb - va)
            add(el.a, el.axis, f)
            add(el.b, el.axis, -f)
        else:  # series spring (a -> node) and damper (node -> b)
            vb = point_displacement(qd[el.b.body], el.b, el.axis)
            f_spring = el.k * (s[el.node] - ua)
            f_damper = el.c * (vb - sd[el.node])
            add(el.a, el.axis, f_spring)
            add(el.b, el.axis, -f_damper)
            G[el.node] = -f_spring + f_damper
    return Q, G


def node_rates(els, q: Mapping[str, list], qd: Mapping[str, list], s: Mapping[str, Any]) -> dict[str, Any]:
    """Velocities of the massless damper nodes: the solution of ``G[node] = 0``."""
    rates = {}
    for el in els:
        if isinstance(el, SeriesSpringDamper):
            ua = point_displacement(q[el.a.body], el.a, el.axis)
            vb = point_displacement(qd[el.b.body], el.b, el.axis)
            rates[el.node] = vb - el.k * (s[el.node] - ua) / el.c
    return rates


# ---------------------------------------------------------------------------------- contact
def _rot_z(psi):
    c, s = ca.cos(psi), ca.sin(psi)
    return lambda v: ca.vertcat(c * v[0] - s * v[1], s * v[0] + c * v[1], v[2])


def nadal_limit(delta, mu):
    """Nadal's flange-climb limit (tan delta - mu) / (1 + mu tan delta) of Y/Q (-).

    Parameters
    ----------
    delta : float, array or casadi, rad, contact angle of the flanging point
    mu : float, -, friction coefficient
    """
    tan = ca.tan(delta) if isinstance(delta, (ca.SX, ca.MX, ca.DM)) else np.tan(delta)
    return (tan - mu) / (1.0 + mu * tan)


@dataclass(frozen=True)
class _Wheelset:
    """State of one wheelset with its slaved vertical position and roll (SX scalars, SI)."""

    y: Any
    yd: Any
    psi: Any
    psid: Any
    geometry: dict  # contact.geometry(y) keys plus the slaved derivatives dz_dy, dphi_dy_ad, d2z_dy2, d2phi_dy2
    zd: Any  # dz_w/dt, m/s
    phid: Any  # dphi_w/dt, rad/s


@dataclass(frozen=True)
class _ContactPoint:
    """One contact point of one wheel, in the track frame (SX).

    ``share`` is the fraction of the wheel's normal load on this point, ``None`` for one-point
    contact models (the point carries the whole load: no multiplication in the expressions).
    """

    side: str  # "L" or "R"
    key: str  # side + the contact model's point suffix ("L", "L2", ...)
    share: Any
    r: Any  # m, rolling radius
    delta: Any  # rad, track-frame contact angle
    p: Any  # (3,) m, contact point relative to the wheelset centre
    e1: Any  # (3,) rolling direction (wheelset heading)
    t: Any  # (3,) lateral tangent of the contact plane
    n: Any  # (3,) normal, from the rail into the wheel
    f11: Any  # N, at N_ref
    f22: Any  # N
    f23: Any  # N m
    f33: Any  # N m^2


def _contact_frames(ws: _Wheelset, suffixes: Sequence[str], rot) -> list[_ContactPoint]:
    """Position and frame of every contact point of both wheels (left first); ``rot`` = Rz(psi_w)."""
    g = ws.geometry
    phi = g["phi_w"]
    e1 = rot(ca.vertcat(1.0, 0.0, 0.0))
    e2 = rot(ca.vertcat(0.0, 1.0, 0.0))
    e3 = ca.vertcat(0.0, 0.0, 1.0)
    points = []
    for side, sgn in (("L", 1.0), ("R", -1.0)):
        for suffix in suffixes:
            key = side + suffix
            r, delta = g[f"r_{key}"], g[f"delta_{key}"]
            lat = g[f"ytrack_{key}"] - ws.y  # track-frame lateral offset of the contact point (signed)
            l_ws = (lat - r * ca.sin(phi)) / ca.cos(phi)  # along the axle
            zc = l_ws * ca.sin(phi) - r * ca.cos(phi)
            points.append(_ContactPoint(
                side=side, key=key, share=g[f"share_{key}"] if len(suffixes) > 1 else None, r=r, delta=delta,
                p=rot(ca.vertcat(0.0, lat, zc)), e1=e1, t=ca.cos(delta) * e2 + sgn * ca.sin(delta) * e3,
                n=-sgn * ca.sin(delta) * e2 + ca.cos(delta) * e3,
                f11=g[f"f11_{key}"], f22=g[f"f22_{key}"], f23=g[f"f23_{key}"], f33=g[f"f33_{key}"]))
    return points


def _creepages(point: _ContactPoint, v_centre, omega, V) -> tuple[Any, Any, Any]:
    """(xi_x, xi_y, xi_sp) of one point: wheel material velocity v = v_centre + omega x p.

    ``v_centre`` (3,) m/s, ``omega`` (3,) rad/s, ``V`` m/s; xi_sp in 1/m.
    """
    v = v_centre + ca.cross(omega, point.p)
    return ca.dot(v, point.e1) / V, ca.dot(v, point.t) / V, ca.dot(omega, point.n) / V


def _point_load(point: _ContactPoint, N_wheel):
    """Normal load of one point (N) from its wheel's total normal load ``N_wheel`` (N)."""
    return N_wheel if point.share is None else point.share * N_wheel


def _point_law(N, f_ref: Sequence[Any], xi: Sequence[Any], N_ref: float, mu, saturation: str, fade: bool):
    """(Fx, Fy, Mz) (N, N, N m) of one contact point at normal load N (N).

    ``f_ref`` = (f11, f22, f23, f33) at N_ref, ``xi`` = (xi_x, xi_y, xi_sp): Kalker's
    coefficients scaled to the load, his linear law and Shen-Hedrick-Elkins saturation with
    mu N (railhunt.model.creep) at a load of at least _N_MIN; with ``fade`` the forces fade out (C^2)
    below _N_FADE.
    """
    from railhunt.model.creep import linear_creep_forces, load_fade, load_scaled_coefficients, she_saturation

    N_eff = ca.fmax(N, _N_MIN)
    coeffs = load_scaled_coefficients(*f_ref, N_eff, N_ref)
    Fx, Fy, Mz = linear_creep_forces(*coeffs, *xi)
    if saturation == "she":
        eps = she_saturation(Fx, Fy, mu * N_eff)
        Fx, Fy, Mz = eps * Fx, eps * Fy, eps * Mz
    if fade:
        scale = load_fade(N, _N_FADE)
        Fx, Fy, Mz = scale * Fx, scale * Fy, scale * Mz
    return Fx, Fy, Mz


_LAW_SLOPES: dict[tuple, ca.Function] = {}


def _point_law_slope(N_ref: float, mu: float, saturation: str, fade: bool) -> ca.Function:
    """Function (N, f11, f22, f23, f33, xi_x, xi_y, xi_sp) -> d(Fx, Fy, Mz)/dN of :func:`_point_law`.

    A small Function of its own, so that inlining it differentiates only the law (a few dozen
    operations per point), not the whole contact graph.
    """
    key = (float(N_ref), float(mu), saturation, fade)
    if key not in _LAW_SLOPES:
        args = [ca.SX.sym(n) for n in ("N", "f11", "f22", "f23", "f33", "xi_x", "xi_y", "xi_sp")]
        law = ca.vertcat(*_point_law(args[0], args[1:5], args[5:8], N_ref, mu, saturation, fade))
        _LAW_SLOPES[key] = ca.Function("creep_law_slope", args, [ca.jacobian(law, args[0])])
    return _LAW_SLOPES[key]


def _creep_forces(points: Sequence[_ContactPoint], creep: Mapping[str, tuple], N_wheel: Mapping[str, Any],
                  N_ref: float, mu, saturation: str, slopes: bool = False):
    """Creep forces of every point at the wheel loads ``N_wheel`` (side -> N).

    Each point's Kalker coefficients are scaled from N_ref to its own load and saturated
    with mu times that load (:func:`_point_law`); a point that may leave contact (several
    points per wheel) fades out below ``_N_FADE``, so with no load (share 0) it exerts nothing.
    Returns ``(F, M, per_point, per_side, d)``: force (3,) and moment (3,) about the wheelset
    centre on the wheelset; ``per_point[key] = (Fx, Fy, Mz)`` (N, N, N m); ``per_side[side]``
    the creep force (3,) on that wheel; with ``slopes`` ``d[side]`` holds the derivatives of
    F, M, per_side[side] and each of that side's points' (Fx, Fy, Mz) with respect to the
    wheel load N_side (same keys, ``None`` without ``slopes``).
    """
    F, M = ca.SX.zeros(3), ca.SX.zeros(3)
    per_point: dict[str, tuple] = {}
    per_side = {"L": ca.SX.zeros(3), "R": ca.SX.zeros(3)}
    d: dict[str, Any] = {side: {"F": ca.SX.zeros(3), "M": ca.SX.zeros(3), "side": ca.SX.zeros(3), "points": {}}
                         for side in ("L", "R")} if slopes else {"L": None, "R": None}
    for pt in points:
        N = _point_load(pt, N_wheel[pt.side])
        f_ref, xi = (pt.f11, pt.f22, pt.f23, pt.f33), creep[pt.key]
        Fx, Fy, Mz = _point_law(N, f_ref, xi, N_ref, mu, saturation, pt.share is not None)
        force = Fx * pt.e1 + Fy * pt.t
        F = F + force
        M = M + ca.cross(pt.p, force) + Mz * pt.n
        per_side[pt.side] = per_side[pt.side] + force
        per_point[pt.key] = (Fx, Fy, Mz)
        if slopes:
            dlaw = _point_law_slope(N_ref, mu, saturation, pt.share is not None)(N, *f_ref, *xi)
            dlaw = [_point_load(pt, dlaw[i]) for i in range(3)]  # chain rule: dN_point/dN_wheel = share
            dforce = dlaw[0] * pt.e1 + dlaw[1] * pt.t
            ds = d[pt.side]
            ds["F"] = ds["F"] + dforce
            ds["M"] = ds["M"] + ca.cross(pt.p, dforce) + dlaw[2] * pt.n
            ds["side"] = ds["side"] + dforce
            ds["points"][pt.key] = tuple(dlaw)
    return F, M, per_point, per_side, d


def _load_columns(points: Sequence[_ContactPoint]) -> dict[str, tuple[Any, Any]]:
    """Per side: (sum_k share_k n_k, sum_k share_k p_k x n_k), the force and moment of a unit wheel load."""
    cols: dict[str, tuple[Any, Any]] = {}
    for pt in points:
        n, m = _point_load(pt, pt.n), _point_load(pt, ca.cross(pt.p, pt.n))
        if pt.side in cols:
            n, m = cols[pt.side][0] + n, cols[pt.side][1] + m
        cols[pt.side] = (n, m)
    return cols


def _normal_force_solve(ws: _Wheelset, cols: Mapping[str, tuple], Qw: Sequence[Any], P: Mapping[str, Any],
                        M_gx, creep_terms: Sequence[Any], creep_slope: Any = None, printed: Sequence[str] = ()) -> list:
    """(y_w'', N_L, N_R) from the wheelset's lateral, vertical and roll equations (Cramer's rule).

    ``cols`` from :func:`_load_columns`; ``Qw`` the suspension's generalised forces on the
    wheelset (BODY_COORDS order); ``M_gx`` the gyroscopic roll moment.  The creep terms of the
    three equations (lateral force, vertical force, roll moment; N, N, N m) are
    ``creep_terms + creep_slope @ (N_L, N_R)`` with ``creep_slope`` (3x2, or None for 0).
    N_L, N_R are the wheels' total normal loads (N).  ``printed``: the printed Eqs. (1), (15)
    (:func:`railhunt.model.printed.lateral_load_components`, :func:`~railhunt.model.printed.normal_loads_printed`).
    """
    from railhunt.model import printed as printed_equations

    (nL, mL), (nR, mR) = cols["L"], cols["R"]
    g, yd = ws.geometry, ws.yd
    ci = {c: i for i, c in enumerate(BODY_COORDS)}
    lateral_L, lateral_R = printed_equations.lateral_load_components(nL[1], nR[1], printed)
    A = [[P["m_w"], -lateral_L, -lateral_R],
         [P["m_w"] * g["dz_dy"], -nL[2], -nR[2]],
         [P["I_wx"] * g["dphi_dy_ad"], -mL[0], -mR[0]]]
    if creep_slope is not None:
        A = [[A[i][0], A[i][1] - creep_slope[i, 0], A[i][2] - creep_slope[i, 1]] for i in range(3)]
    b = [Qw[ci["y"]] + creep_terms[0],
         Qw[ci["z"]] + creep_terms[1] - P["W"] - P["m_w"] * g["d2z_dy2"] * yd ** 2,
         Qw[ci["phi"]] + creep_terms[2] + M_gx - P["I_wx"] * g["d2phi_dy2"] * yd ** 2]
    return printed_equations.normal_loads_printed(_cramer3(A, b), A, b, (nL[2], nR[2]), printed)


# ---------------------------------------------------------------------------------- vehicle
@dataclass(frozen=True)
class Vehicle:
    """The symbolic vehicle model.

    Attributes
    ----------
    rhs : casadi.Function ``(x[52], speed m/s) -> xdot[52]``, callable with numbers and SX/MX.
    rhs_p : casadi.Function ``(x[52], p) -> xdot[52]`` with ``p = [speed m/s, *symbolic]``.
    par_names : names of the entries of ``p`` (``"speed"`` first, then the symbolic parameters).
    p_nominal : values of ``p`` at the parameter file's values (speed entry = 0).
    outputs : casadi.Function ``(x, p) -> named diagnostics`` (normal and creep forces,
        creepages, gyroscopic and total yaw moments per wheelset, in N, N m).
    jac_x_p : casadi.Function ``(x, p) -> d xdot / d x`` (52x52, dense), by the chain rule through the
        table lookups (:func:`_chain_rule_jacobian`); the same values as AD of ``rhs_p``, several
        times cheaper in compiled code.  Built on first use (``jac_x_p_builder``: 90 ms of the
        160 ms of a build with the LMA/60E1 tables, and only the compiled "fast" backend uses it);
        None for a vehicle restored without it.
    built_jac_x_p : the Function ``jac_x_p`` once built or restored (None before).
    state_names, n_states, params, gyro, roll_rate, saturation, normal_loads, contact.
    """

    rhs: ca.Function
    rhs_p: ca.Function
    par_names: tuple[str, ...]
    p_nominal: np.ndarray
    outputs: ca.Function
    params: Params
    gyro: str
    roll_rate: str
    saturation: str
    contact: Any
    normal_loads: str = "one_step"
    state_names: tuple[str, ...] = STATE_NAMES
    n_states: int = N_STATES
    elements: tuple = field(default=(), repr=False)
    built_jac_x_p: ca.Function | None = field(default=None, repr=False)
    jac_x_p_builder: Callable[[], ca.Function] | None = field(default=None, repr=False, compare=False)

    @property
    def jac_x_p(self) -> ca.Function | None:
        """The chain-rule ``d xdot / d x`` Function (see the class docstring), built on first use."""
        if self.built_jac_x_p is None and self.jac_x_p_builder is not None:
            object.__setattr__(self, "built_jac_x_p", self.jac_x_p_builder())
            object.__setattr__(self, "jac_x_p_builder", None)  # the build's graphs are no longer needed
        return self.built_jac_x_p

    def index(self, name: str) -> int:
        """Position of state ``name`` in the state vector."""
        try:
            return self.state_names.index(name)
        except ValueError:
            raise ValueError(f"unknown state {name!r}") from None

    def p(self, speed_ms: float, **values: float) -> np.ndarray:
        """Parameter vector for ``rhs_p`` at ``speed_ms`` (m/s) with symbolic parameters set by name."""
        p = self.p_nominal.copy()
        p[0] = float(speed_ms)
        for k, v in values.items():
            if k not in self.par_names:
                raise ValueError(f"{k!r} is not a symbolic parameter of this model (have {list(self.par_names)})")
            p[self.par_names.index(k)] = float(v)
        return p

    def f(self, x: np.ndarray, speed_ms: float) -> np.ndarray:
        """Evaluate the right-hand side numerically (SI)."""
        return np.asarray(self.rhs(x, speed_ms), dtype=float).reshape(-1)

    def jacobian_function(self, wrt: str = "x") -> ca.Function:
        """CasADi Function ``(x, speed) -> df/dx`` (52x52, sparse) or ``df/dV`` (52x1) for ``wrt="speed"``."""
        x = ca.SX.sym("x", self.n_states)
        v = ca.SX.sym("speed")
        f = self.rhs(x, v)
        if wrt == "x":
            return ca.Function("rhs_jac_x", [x, v], [ca.jacobian(f, x)], ["x", "speed_ms"], ["jac_x"])
        if wrt == "speed":
            return ca.Function("rhs_jac_speed", [x, v], [ca.jacobian(f, v)], ["x", "speed_ms"], ["jac_speed"])
        raise ValueError(f"wrt must be 'x' or 'speed', got {wrt!r}")

    def jacobian(self, x: np.ndarray, speed_ms: float, wrt: str = "x", dense: bool = True):
        """Exact Jacobian at (x, speed): numpy array if ``dense`` else ``scipy.sparse.csc_matrix``."""
        J = self.jacobian_function(wrt)(x, speed_ms)
        if dense:
            return np.asarray(ca.densify(J), dtype=float)
        import scipy.sparse as sp

        Jsp = J.sparsity()
        rows, cols = Jsp.get_triplet()
        return sp.csc_matrix((np.asarray(J.nonzeros(), float), (rows, cols)), shape=J.shape)

    def diagnostics(self, x: np.ndarray, speed_ms: float) -> dict[str, np.ndarray]:
        """Named diagnostic outputs at a numeric state (per-wheelset arrays of shape (4,))."""
        out = self.outputs(x=x, p=self.p(speed_ms))
        return {k: np.asarray(v, dtype=float).reshape(-1) for k, v in out.items()}



def build_vehicle(params: Params | None = None, gyro: str = "both", contact: Any = None,
                  roll_rate: str = "exact", saturation: str = "she", symbolic: Iterable[str] = (),
                  normal_loads: str | None = None, printed: Iterable[str] = ()) -> Vehicle:
    """Build the 52-state vehicle model.

    Parameters
    ----------
    params : parameters (default: the nominal file).
    gyro : "none" | "x" | "z" | "both" — which wheelset gyroscopic moments are included.
    contact : a contact model with ``geometry(y)`` (default: built from ``params`` — the
        LMA/60E1 tables, or the conical option when ``params.contact.model == "conical"``).
    roll_rate : "exact" (dPhi/dy * y') or "paper" (Eq. 26) roll rate in the moment about z.
    saturation : "she" (Shen-Hedrick-Elkins) or "none" (linear Kalker forces).
    normal_loads : how the creep forces' dependence on the normal loads is resolved:
        "one_step" (creep forces at the loads of a solve without them) or "linearised" (also
        linearised in the loads about those and solved together: one Newton step, exact for
        fully saturated points; it agrees with the fully iterated loads to 4e-6 km/h in the
        critical speed).  Default: "linearised" for contact models with several points per wheel
        (in flange contact one step misses the loads by 1-20 %), "one_step" for one-point models:
        it keeps their recorded (golden) results, although it raises the rigid
        tables' linear critical speed by 2.55 km/h (310.34 vs 307.80 km/h, gyro "none").
    symbolic : vehicle parameter names (e.g. ``("k_px", "c_sx")``) made inputs of ``rhs_p``; with the
        conical contact also its ``conicity``, ``delta_0`` (rad), ``epsilon``, ``sigma``
        (:data:`~railhunt.model.conical_geometry.CONICAL_SYMBOLIC_NAMES`; the load ``N_ref`` then follows
        delta_0): one build for every conical contact, the same numbers as a build at the values.
        The Vehicle's ``contact`` is then the numeric contact of ``params`` (the values it was built at).
    printed : switches of the printed equations (:mod:`railhunt.model.printed`); default: the parameter
        key ``params.printed`` ("" = none); a non-empty argument replaces the key.
    """
    from railhunt.model.printed import roll_rate_printed, switches_in_effect

    printed = switches_in_effect(printed, params)
    roll_rate = roll_rate_printed(roll_rate, printed)
    if gyro not in GYRO_OPTIONS:
        raise ValueError(f"gyro must be one of {GYRO_OPTIONS}, got {gyro!r}")
    if roll_rate not in ROLL_RATE_OPTIONS:
        raise ValueError(f"roll_rate must be one of {ROLL_RATE_OPTIONS}, got {roll_rate!r}")
    if saturation not in SATURATION_OPTIONS:
        raise ValueError(f"saturation must be one of {SATURATION_OPTIONS}, got {saturation!r}")
    params = params if params is not None else load_params()
    if contact is None:
        from railhunt.model.contact import build_contact_model

        contact = build_contact_model(params)
    if normal_loads is None:
        normal_loads = "linearised" if len(contact.points) > 1 else "one_step"
    if normal_loads not in NORMAL_LOAD_OPTIONS:
        raise ValueError(f"normal_loads must be one of {NORMAL_LOAD_OPTIONS}, got {normal_loads!r}")
    symbolic = tuple(symbolic)
    allowed = symbolic_parameter_names()
    for name in symbolic:
        if name not in allowed + CONICAL_SYMBOLIC_NAMES:
            raise ValueError(f"{name!r} cannot be symbolic; choose from {allowed + CONICAL_SYMBOLIC_NAMES}")

    P: dict[str, Any] = {k: float(v) for k, v in params.as_dict().items() if isinstance(v, (int, float))}
    psym = [ca.SX.sym(name) for name in symbolic]
    for name, s in zip(symbolic, psym):
        P[name] = s
    V = ca.SX.sym("speed_ms")
    x = ca.SX.sym("x", N_STATES)
    p = ca.vertcat(V, *psym)
    contact_symbols = {name: s for name, s in zip(symbolic, psym) if name in CONICAL_SYMBOLIC_NAMES}
    model_contact = contact  # the contact the equations see: with the symbolic conical parameters, if any
    if contact_symbols:
        if normal_loads != "one_step":  # the load-slope functions are cached per numeric N_ref
            raise ValueError(f"symbolic {sorted(contact_symbols)} need normal_loads='one_step'")
        model_contact = SymbolicConicalContact(contact, params, contact_symbols)
    # the equations with the tables' values as symbols G_w, then the tables substituted: f is the same
    # expression, and its Jacobian follows by the chain rule with one derivative lookup per wheelset
    # (_chain_rule_jacobian) instead of one per AD direction
    geo = _wheel_geometry(model_contact, _curvature_smoothing(P, contact), p if contact_symbols else None)
    G = {w: ca.SX.sym(f"geometry_{w}", geo.n_out()) for w in WHEELSETS}
    symbols = {w: {geo.name_out(i): G[w][i] for i in range(geo.n_out())} for w in WHEELSETS}
    xdot_g, outs_g = _equations(x, V, P, model_contact, gyro, roll_rate, saturation, normal_loads, printed, symbols)
    out_names = list(outs_g)
    core = ca.Function("railhunt_core", [x, p, *G.values()], [xdot_g, *(outs_g[k] for k in out_names)])
    y_of = {w: x[STATE_NAMES.index(f"y_{w}")] for w in WHEELSETS}
    geo_args = (p,) if contact_symbols else ()  # the geometry's own inputs besides y
    looked_up = [ca.vertcat(*geo(y_of[w], *geo_args)) for w in WHEELSETS]
    xdot, *out_values = core(x, p, *looked_up)
    # common subexpressions merged (the same operations, so the same values bit for bit): the chain-rule
    # Jacobian 79k instead of 99k SX instructions, 27 instead of 32 us per compiled call (elastic contact)
    xdot = ca.cse(xdot)

    def jac_x_p_builder() -> ca.Function:
        jac_x = ca.cse(_chain_rule_jacobian(xdot_g, x, p, G, geo, y_of, looked_up, geo_args))
        return ca.Function("railhunt_rhs_p_jac", [x, p], [jac_x], ["x", "p"], ["dxdot_dx"])

    par_names = ("speed",) + symbolic
    p_nominal = np.array([0.0] + [float(params.get(n)) for n in symbolic])
    rhs_p = ca.Function("railhunt_rhs_p", [x, p], [xdot], ["x", "p"], ["xdot"])
    outputs = ca.Function("railhunt_outputs", [x, p], out_values, ["x", "p"], out_names)
    xs = ca.SX.sym("x", N_STATES)
    vs = ca.SX.sym("speed_ms")
    rhs = ca.Function("railhunt_rhs", [xs, vs], [rhs_p(xs, ca.vertcat(vs, *p_nominal[1:]))],
                      ["x", "speed_ms"], ["xdot"])
    return Vehicle(rhs=rhs, rhs_p=rhs_p, par_names=par_names, p_nominal=p_nominal, outputs=outputs,
                   params=params, gyro=gyro, roll_rate=roll_rate, saturation=saturation, contact=contact,
                   normal_loads=normal_loads,
                   elements=tuple(suspension_elements({k: params.get(k) for k in allowed})),
                   jac_x_p_builder=jac_x_p_builder)


def _chain_rule_jacobian(xdot_g, x, p, G: Mapping[str, Any], geo: ca.Function, y_of: Mapping[str, Any],
                         looked_up: Sequence[Any], geo_args: Sequence[Any] = ()):
    """Dense ``d xdot / d x`` (SX) by the chain rule through the wheelsets' table lookups.

    ``xdot_g`` is the right-hand side with each wheelset's table values as the symbols ``G[w]``:
    ``J = d xdot_g/dx + sum_w (d xdot_g/dG_w) (dG_w/dy_w) e_{y_w}^T``, then ``G_w`` replaced by the
    lookups ``looked_up`` and ``dG_w/dy_w`` by one derivative lookup at ``y_w``.  CasADi's AD of
    the composed f differentiates every lookup once per forward direction (252 B-spline calls in
    the Jacobian of the elastic vehicle against 12 in f, most of its cost); here there are 12 + 12.
    The value is the same Jacobian (tests/model/test_vehicle_jacobian.py).  ``geo_args``: the
    inputs of ``geo`` after y (the parameter vector ``p`` when the contact has symbolic parameters).
    """
    n = x.numel()
    ysym = ca.SX.sym("y")
    arg_syms = [ca.SX.sym(f"geometry_input_{k}", a.sparsity()) for k, a in enumerate(geo_args)]
    dgeo = ca.Function("wheel_geometry_slope", [ysym, *arg_syms],
                       [ca.jacobian(ca.vertcat(*geo(ysym, *arg_syms)), ysym)])
    dG = {w: ca.SX.sym(f"dgeometry_{w}", G[w].numel()) for w in G}
    J = ca.jacobian(xdot_g, x)
    for w in G:
        column = ca.mtimes(ca.jacobian(xdot_g, G[w]), dG[w])
        pick = ca.DM(1, n)
        pick[0, STATE_NAMES.index(f"y_{w}")] = 1.0
        J = J + ca.mtimes(column, ca.sparsify(pick))
    core = ca.Function("railhunt_core_jac", [x, p, *G.values(), *dG.values()], [ca.densify(J)])
    return core(x, p, *looked_up, *(dgeo(y_of[w], *geo_args) for w in G))


def _equations(x, V, P, contact, gyro, roll_rate, saturation, normal_loads, printed=(), geometry=None):
    """Assemble xdot (52,) and diagnostic outputs from state ``x`` and speed ``V`` (SX).

    The named steps: :func:`_kinematics` (body coordinates, slaved wheelset z and roll;
    ``geometry`` as there), the suspension forces, :func:`_rigid_body_accelerations` (car body
    and bogies), then per wheelset :func:`_wheelset_equations` (contact frames, creepages,
    creep forces, the normal-force solve and the yaw equation).
    """
    from railhunt.model import printed as printed_equations

    q, qd, nodes, wheelsets = _kinematics(x, contact, _curvature_smoothing(P, contact), geometry)
    els = suspension_elements(printed_equations.element_parameters(P, printed))
    node_rate = node_rates(els, q, qd, nodes)
    Q, _ = passive_forces(els, q, qd, nodes, node_rate)
    Q = printed_equations.forces_printed(Q, els, passive_forces, BODY_COORDS, P, q, qd, nodes, node_rate, printed)
    # the printed Eq. (13) changes the node equation only, not the damper force on the bodies
    node_xdot = printed_equations.node_rates_printed(node_rate, suspension_elements, node_rates, P, q, qd, nodes, printed)
    acc = _rigid_body_accelerations(Q, printed_equations.inertias_printed(P, printed))
    Omega = V / _centred_rolling_radius(contact)  # the centred wheelset rolls without longitudinal creep
    suffixes = tuple(contact.points)
    outs: dict[str, list] = {}
    for w in WHEELSETS:
        ydd, psidd, diag = _wheelset_equations(wheelsets[w], Q[w], P, V, Omega, contact.N_ref, suffixes,
                                               gyro, roll_rate, saturation, normal_loads, printed)
        acc[f"y_{w}"], acc[f"psi_{w}"] = ydd, psidd
        for k, v in diag.items():
            outs.setdefault(k, []).append(v)

    xdot = [None] * N_STATES
    for name in DISPLACEMENT_NAMES:
        xdot[STATE_NAMES.index(name)] = x[STATE_NAMES.index(name + "_dot")]
        xdot[STATE_NAMES.index(name + "_dot")] = acc[name]
    for n in NODE_NAMES:
        xdot[STATE_NAMES.index(n)] = node_xdot[n]
    return ca.vertcat(*[ca.SX(e) for e in xdot]), {k: ca.vertcat(*[ca.SX(e) for e in v]) for k, v in outs.items()}


def _wheel_geometry(contact, curvature_smoothing: float = 0.0, parameters: Any = None) -> ca.Function:
    """``y (m) -> every contact-geometry quantity of a wheelset`` (one output per key, sorted).

    The contact model's geometry and the slaved derivatives (:func:`_slaved_derivatives`):
    all that a wheelset's equations take from the contact tables, as a function of its
    lateral displacement alone; with ``parameters`` (the SX vector ``p`` of the vehicle, for a
    contact whose geometry holds symbols of it: :class:`~railhunt.model.conical_geometry.SymbolicConicalContact`)
    a function ``(y, p)``.
    """
    ysym = ca.SX.sym("y")
    g_sym = contact.geometry(ysym)
    keys = sorted(g_sym)
    inputs, names_in = ([ysym], ["y"]) if parameters is None else ([ysym, parameters], ["y", "p"])
    gfun = ca.Function("contact_geometry", inputs, [ca.SX(g_sym[k]) for k in keys], names_in, keys)
    if parameters is None:
        slaved = _slaved_derivatives(contact, ysym, g_sym, curvature_smoothing)
    else:
        slaved = _affine_slaved_derivatives(ysym, parameters, g_sym)
    g = dict(gfun.call(dict(zip(names_in, inputs))))
    g.update(slaved.call(dict(zip(names_in, inputs))))
    names = sorted(g)
    return ca.Function("wheel_geometry", inputs, [g[k] for k in names], names_in, names)


def _curvature_smoothing(P: Mapping[str, Any], contact) -> float:
    """The Gaussian length (m) of the slaved curvature terms: elastic contact only."""
    return float(P.get("curvature_smoothing", 0.0)) if getattr(contact, "kind", "") == "elastic" else 0.0


def _kinematics(x, contact, curvature_smoothing: float = 0.0, geometry: Mapping[str, Mapping[str, Any]] | None = None):
    """Body coordinates and rates from the state, with each wheelset's z_w, phi_w slaved to y_w.

    ``geometry`` (wheelset -> key -> SX), when given, stands for the tables' values at each
    wheelset's y_w (symbols, for the chain-rule Jacobian of :func:`build_vehicle`); by default they
    are looked up in the tables.

    Returns ``(q, qd, nodes, wheelsets)``: body -> five coordinates / rates (BODY_COORDS
    order), node -> displacement, wheelset -> :class:`_Wheelset`.
    """
    idx = {n: i for i, n in enumerate(STATE_NAMES)}
    q: dict[str, list] = {}
    qd: dict[str, list] = {}
    for b in ("c",) + BOGIES:
        q[b] = [x[idx[f"{c}_{b}"]] for c in BODY_COORDS]
        qd[b] = [x[idx[f"{c}_{b}_dot"]] for c in BODY_COORDS]
    lookup = _wheel_geometry(contact, curvature_smoothing) if geometry is None else None
    wheelsets = {}
    for w in WHEELSETS:
        y, yd = x[idx[f"y_{w}"]], x[idx[f"y_{w}_dot"]]
        g = dict(lookup(y=y)) if geometry is None else dict(geometry[w])
        ws = _Wheelset(y=y, yd=yd, psi=x[idx[f"psi_{w}"]], psid=x[idx[f"psi_{w}_dot"]], geometry=g,
                       zd=g["dz_dy"] * yd, phid=g["dphi_dy_ad"] * yd)
        wheelsets[w] = ws
        q[w] = [y, g["z_w"], g["phi_w"], 0.0, ws.psi]
        qd[w] = [yd, ws.zd, ws.phid, 0.0, ws.psid]
    nodes = {n: x[idx[n]] for n in NODE_NAMES}
    return q, qd, nodes, wheelsets


def _rigid_body_accelerations(Q: Mapping[str, list], P: Mapping[str, Any]) -> dict[str, Any]:
    """Accelerations of the car body and the bogies from their generalised forces (diagonal mass)."""
    ci = {c: i for i, c in enumerate(BODY_COORDS)}
    acc: dict[str, Any] = {}
    mass = {"c": (P["m_c"], P["I_cx"], P["I_cy"], P["I_cz"]),
            "t1": (P["m_t"], P["I_tx"], P["I_ty"], P["I_tz"]),
            "t2": (P["m_t"], P["I_tx"], P["I_ty"], P["I_tz"])}
    for b, (m, Ix, Iy, Iz) in mass.items():
        acc[f"y_{b}"] = Q[b][ci["y"]] / m
        acc[f"z_{b}"] = Q[b][ci["z"]] / m
        acc[f"phi_{b}"] = Q[b][ci["phi"]] / Ix
        acc[f"beta_{b}"] = Q[b][ci["beta"]] / Iy
        acc[f"psi_{b}"] = Q[b][ci["psi"]] / Iz
    return acc


def _centred_rolling_radius(contact) -> float:
    """r0 (m): mean rolling radius of the centred wheelset's tread points."""
    if hasattr(contact, "centred_rolling_radius"):  # symbolic parameters: the same for all their values
        return contact.centred_rolling_radius()
    g0 = contact.geometry(0.0)
    return 0.5 * (float(ca.DM(g0["r_L"])) + float(ca.DM(g0["r_R"])))


def _gyroscopic_moments(ws: _Wheelset, P: Mapping[str, Any], Omega, gyro: str, roll_rate: str):
    """(M_gx, M_gz), N m: Eq. (24) I_wy Omega psi' and Eq. (25) -I_wy Omega phi' (switched by ``gyro``)."""
    M_gx = P["I_wy"] * Omega * ws.psid if gyro in ("x", "both") else 0.0
    if roll_rate == "paper":
        phid = ws.yd * (ws.geometry["delta_L"] + ws.geometry["delta_R"]) / (2.0 * P["d_0"])
    else:
        phid = ws.phid
    M_gz = -P["I_wy"] * Omega * phid if gyro in ("z", "both") else 0.0
    return M_gx, M_gz


def _wheelset_equations(ws: _Wheelset, Qw, P, V, Omega, N_ref: float, suffixes: Sequence[str], gyro: str,
                        roll_rate: str, saturation: str, normal_loads: str, printed: Sequence[str] = ()):
    """Lateral and yaw accelerations of one wheelset and its diagnostics (name -> SX scalar).

    The creep forces depend on the normal loads through load scaling and saturation.  They are
    evaluated at the loads N0 of a first solve without creep forces; with ``normal_loads =
    "linearised"`` they are moreover linearised in (N_L, N_R) about N0 and the coupled system
    solved (one Newton step of the load/creep fixed point, exact for fully saturated points).
    """
    rot = _rot_z(ws.psi)
    points = _contact_frames(ws, suffixes, rot)
    axle = rot(ca.vertcat(0.0, ca.cos(ws.geometry["phi_w"]), ca.sin(ws.geometry["phi_w"])))
    omega = ca.vertcat(ws.phid, 0.0, ws.psid) + Omega * axle
    v_centre = ca.vertcat(V, ws.yd, ws.zd)
    creep = {pt.key: _creepages(pt, v_centre, omega, V) for pt in points}
    M_gx, M_gz = _gyroscopic_moments(ws, P, Omega, gyro, roll_rate)
    cols = _load_columns(points)
    _, NL0, NR0 = _normal_force_solve(ws, cols, Qw, P, M_gx, ca.SX.zeros(3), printed=printed)
    if normal_loads == "one_step":
        Fc, Mc, per_point, per_side, _ = _creep_forces(points, creep, {"L": NL0, "R": NR0}, N_ref, P["mu"],
                                                       saturation)
        ydd, N_L, N_R = _normal_force_solve(ws, cols, Qw, P, M_gx, [Fc[1], Fc[2], Mc[0]], printed=printed)
    else:
        forces = _creep_forces(points, creep, {"L": NL0, "R": NR0}, N_ref, P["mu"], saturation, slopes=True)
        ydd, N_L, N_R, Fc, Mc, per_point, per_side = _linearised_load_solve(ws, cols, Qw, P, M_gx, forces, NL0, NR0,
                                                                            printed)
    N_wheel = {"L": N_L, "R": N_R}
    yaw_normal = N_L * cols["L"][1][2] + N_R * cols["R"][1][2]  # yaw moment of the normal forces
    yaw_total = Qw[BODY_COORDS.index("psi")] + Mc[2] + yaw_normal + M_gz
    diag = {"N_L": N_L, "N_R": N_R, "M_gx": M_gx, "M_gz": M_gz, "yaw_moment_total": yaw_total,
            "lateral_force_total": P["m_w"] * ydd, "phi_w": ws.geometry["phi_w"], "z_w": ws.geometry["z_w"]}
    diag.update(_point_outputs(points, creep, per_point, N_wheel))
    diag.update(_derailment_outputs(points, cols, per_side, N_wheel, P["mu"]))
    return ydd, yaw_total / P["I_wz"], diag


def _linearised_load_solve(ws: _Wheelset, cols, Qw, P, M_gx, forces: tuple, NL0, NR0, printed: Sequence[str] = ()):
    """(y'', N_L, N_R) with the creep forces linearised in the wheel loads about (NL0, NR0).

    ``forces`` is :func:`_creep_forces`'s result at (NL0, NR0) with slopes; returns the solve
    and the creep forces ``Fc, Mc, per_point, per_side`` updated to the new loads.
    """
    Fc, Mc, per_point, per_side, d = forces
    # creep terms of the lateral, vertical and roll equations, affine in (N_L, N_R) about N0
    slope = ca.vertcat(ca.horzcat(d["L"]["F"][1], d["R"]["F"][1]), ca.horzcat(d["L"]["F"][2], d["R"]["F"][2]),
                       ca.horzcat(d["L"]["M"][0], d["R"]["M"][0]))
    terms = ca.vertcat(Fc[1], Fc[2], Mc[0]) - ca.mtimes(slope, ca.vertcat(NL0, NR0))
    ydd, N_L, N_R = _normal_force_solve(ws, cols, Qw, P, M_gx, [terms[0], terms[1], terms[2]], slope, printed)
    dN = {"L": N_L - NL0, "R": N_R - NR0}
    Fc = Fc + d["L"]["F"] * dN["L"] + d["R"]["F"] * dN["R"]
    Mc = Mc + d["L"]["M"] * dN["L"] + d["R"]["M"] * dN["R"]
    per_side = {side: per_side[side] + d[side]["side"] * dN[side] for side in ("L", "R")}
    per_point = {key: tuple(v + dv * dN[key[0]] for v, dv in zip(val, d[key[0]]["points"][key]))
                 for key, val in per_point.items()}
    return ydd, N_L, N_R, Fc, Mc, per_point, per_side


def _point_outputs(points, creep, per_point, N_wheel) -> dict[str, Any]:
    """Per contact point: normal load ``N_point_<key>`` (N), creep forces ``Fx_/Fy_/Mz_<key>``
    (N, N, N m, saturated, at the first-solve loads) and creepages ``xi_x_/xi_y_/xi_sp_<key>``."""
    out: dict[str, Any] = {}
    for pt in points:
        out[f"N_point_{pt.key}"] = _point_load(pt, N_wheel[pt.side])
        for name, value in zip(("Fx", "Fy", "Mz"), per_point[pt.key]):
            out[f"{name}_{pt.key}"] = value
        for name, value in zip(("xi_x", "xi_y", "xi_sp"), creep[pt.key]):
            out[f"{name}_{pt.key}"] = value
    return out


#: share of a wheel's normal load that a contact point must carry to set the Nadal angle (-)
NADAL_MIN_SHARE = 0.5


def _derailment_outputs(points, cols, per_side, N_wheel, mu) -> dict[str, Any]:
    """Per wheel: Y, Q (N), Y/Q and Nadal's limit at the steepest loaded point.

    Y is the lateral force of the rail on the wheel (normal plus creep forces, track frame),
    positive towards the track centre (so a flange force is positive); Q the vertical force.
    The Nadal angle ``delta_nadal_<side>`` is the largest contact angle among the wheel's
    points that carry at least :data:`NADAL_MIN_SHARE` of its load (for one-point models the
    point's own angle): the wheel climbs on the point it rides on.  With any loaded point
    (share > 0) a flange root that is only just touching, at 20-25 deg and a few per cent of
    the load, set a Nadal limit near 0.1 and stopped flange-contact runs at 600 km/h long
    before the flange carried the wheel.
    """
    out: dict[str, Any] = {}
    for side, sgn in (("L", 1.0), ("R", -1.0)):
        force = N_wheel[side] * cols[side][0] + per_side[side]
        Y, Qv = -sgn * force[1], force[2]
        delta = None
        for pt in (p for p in points if p.side == side):
            if delta is None:
                delta = pt.delta
            else:
                delta = ca.if_else(ca.logic_and(pt.share >= NADAL_MIN_SHARE, pt.delta > delta), pt.delta, delta)
        out.update({f"Y_{side}": Y, f"Q_{side}": Qv, f"Y_over_Q_{side}": Y / Qv, f"delta_nadal_{side}": delta,
                    f"nadal_limit_{side}": nadal_limit(delta, mu)})
    return out


#: the slaved derivatives: output -> (geometry key, order of the derivative in y)
_SLAVED = {"dz_dy": ("z_w", 1), "dphi_dy_ad": ("phi_w", 1), "d2z_dy2": ("z_w", 2), "d2phi_dy2": ("phi_w", 2)}


def _slaved_expressions(ysym, g_sym) -> dict[str, Any]:
    """AD expressions of the slaved derivatives (:data:`_SLAVED`) of the geometry ``g_sym`` in ``ysym``."""
    exprs = {}
    for out, (key, order) in _SLAVED.items():
        e = ca.SX(g_sym[key])
        for _ in range(order):
            e = ca.jacobian(e, ysym)
        exprs[out] = e
    return exprs


def _affine_slaved_derivatives(ysym, parameters, g_sym) -> ca.Function:
    """The slaved derivatives of :func:`_slaved_derivatives` for a geometry affine in y with symbolic
    coefficients (the conical contact with symbolic parameters): ``(y, p) -> dz_dy, dphi_dy_ad,
    d2z_dy2, d2phi_dy2``, the AD derivatives themselves.

    :func:`_slaved_derivatives` samples the same AD expressions and, finding them constant (as for
    the numeric conical contact), uses the sampled value; the expression evaluated at the
    parameters' values is that value (the same operations on the same numbers).
    """
    exprs = _slaved_expressions(ysym, g_sym)
    for out, e in exprs.items():
        if ca.depends_on(e, ysym):
            raise ValueError(f"{out} of a contact with symbolic parameters depends on y (an affine geometry is needed)")
        exprs[out] = e + 0 * ysym
    return ca.Function("slaved_kinematics", [ysym, parameters], list(exprs.values()), ["y", "p"], list(exprs))


def _slaved_derivatives(contact, ysym, g_sym, curvature_smoothing: float = 0.0) -> ca.Function:
    """dZ/dy, dPhi/dy and their second derivatives as their own interpolants.

    Differentiating the contact interpolants twice inside f and then three more times for
    the first Lyapunov coefficient would exceed the degree of the B-splines; the
    derivatives are therefore sampled once (by AD of the contact geometry) on a fine grid and
    re-interpolated with quintic B-splines, so f itself contains no nested derivative.

    ``curvature_smoothing`` (m, > 0) averages the two curvatures Z'' and Phi'' over a Gaussian of
    that standard deviation (:func:`_gaussian_average`): they enter only the velocity-squared
    terms m_w Z'' y_w'^2 and I_wx Phi'' y_w'^2 of the normal-load equations (docs/model.md,
    "Slaved curvature terms").
    """
    exprs = _slaved_expressions(ysym, g_sym)
    if ca.Function("probe", [ysym], list(exprs.values())).has_free():
        raise ValueError("contact geometry depends on symbols other than y")
    table = getattr(contact, "table", None)
    grid = np.asarray(table.y, float) if table is not None else np.linspace(contact.y_min, contact.y_max, 481)
    outs, sampled = {}, {}
    for out, e in exprs.items():
        fe = ca.Function(out, [ysym], [e])
        vals = np.array([float(fe(yi)) for yi in grid])
        if curvature_smoothing > 0.0 and out in ("d2z_dy2", "d2phi_dy2"):
            vals = _gaussian_average(grid, vals, curvature_smoothing)
        if np.ptp(vals) == 0.0:  # constant (e.g. conical contact): no interpolant needed
            outs[out] = ca.SX(vals[0]) + 0 * ysym
        else:
            sampled[out] = vals
    if sampled:  # one stacked interpolant: one knot search per evaluation for all of them
        from railhunt.model.contact import to_stacked_interpolant

        interp, names = to_stacked_interpolant(grid, sampled, "slaved_kinematics_table", degree=5)
        values = interp(ysym)
        outs.update({name: values[i] for i, name in enumerate(names)})
    return ca.Function("slaved_kinematics", [ysym], [outs[k] for k in exprs], ["y"], list(exprs))


def _gaussian_average(grid: np.ndarray, values: np.ndarray, length: float) -> np.ndarray:
    """``values`` on the uniform ``grid`` (m) averaged with a Gaussian of standard deviation ``length`` (m).

    The kernel is cut at 4 lengths and renormalised where it passes the grid's ends, so a
    constant stays constant and nothing is extrapolated.
    """
    step = float(grid[1] - grid[0])
    half = min(max(1, int(math.ceil(4.0 * length / step))), (len(values) - 1) // 2)
    kernel = np.exp(-0.5 * (np.arange(-half, half + 1) * step / length) ** 2)
    weight = np.convolve(np.ones_like(values), kernel, mode="same")
    return np.convolve(values, kernel, mode="same") / weight


def _cramer3(A: Sequence[Sequence[Any]], b: Sequence[Any]) -> list:
    """Solve the 3x3 linear system A u = b symbolically by Cramer's rule."""
    def det(M):
        return (M[0][0] * (M[1][1] * M[2][2] - M[1][2] * M[2][1])
                - M[0][1] * (M[1][0] * M[2][2] - M[1][2] * M[2][0])
                + M[0][2] * (M[1][0] * M[2][1] - M[1][1] * M[2][0]))

    D = det(A)
    out = []
    for j in range(3):
        Mj = [[b[i] if k == j else A[i][k] for k in range(3)] for i in range(3)]
        out.append(det(Mj) / D)
    return out


def passive_matrices(params: Params | None = None) -> dict[str, Any]:
    """Mass, stiffness and damping matrices of the passive suspension (contact forces off).

    Coordinates: the five coordinates of car body and bogies, y, z, phi, psi of each
    wheelset (treated as free bodies), then the six damper nodes.  The matrices are
    obtained by AD of :func:`passive_forces`, the same function the equations of motion
    use: ``G(q, s, qd, sd) = -K [q; s] - C [qd; sd]``.

    Returns a dict with ``names`` (list of coordinate names), ``M`` (diagonal mass matrix,
    zero on the massless nodes), ``K`` (N/m, N m/rad), ``C`` (N s/m ...), ``n_nodes``.
    """
    params = params if params is not None else load_params()
    P = {k: float(v) for k, v in params.as_dict().items() if isinstance(v, (int, float))}
    names: list[str] = []
    syms: list[Any] = []
    vsyms: list[Any] = []
    q: dict[str, list] = {}
    qd: dict[str, list] = {}
    masses: list[float] = []
    inertia = {"c": (P["m_c"], P["m_c"], P["I_cx"], P["I_cy"], P["I_cz"]),
               "t1": (P["m_t"], P["m_t"], P["I_tx"], P["I_ty"], P["I_tz"]),
               "t2": (P["m_t"], P["m_t"], P["I_tx"], P["I_ty"], P["I_tz"])}
    for w in WHEELSETS:
        inertia[w] = (P["m_w"], P["m_w"], P["I_wx"], 0.0, P["I_wz"])
    for b, mvals in inertia.items():
        q[b], qd[b] = [], []
        for c, m in zip(BODY_COORDS, mvals):
            if b.startswith("w") and c == "beta":
                q[b].append(0.0)
                qd[b].append(0.0)
                continue
            s_, v_ = ca.SX.sym(f"{c}_{b}"), ca.SX.sym(f"{c}_{b}_dot")
            q[b].append(s_)
            qd[b].append(v_)
            names.append(f"{c}_{b}")
            syms.append(s_)
            vsyms.append(v_)
            masses.append(m)
    s = {n: ca.SX.sym(n) for n in NODE_NAMES}
    sd = {n: ca.SX.sym(n + "_dot") for n in NODE_NAMES}
    els = suspension_elements(P)
    Q, G = passive_forces(els, q, qd, s, sd)
    gen = []
    for b in inertia:
        for i, c in enumerate(BODY_COORDS):
            if b.startswith("w") and c == "beta":
                continue
            gen.append(Q[b][i])
    gen += [G[n] for n in NODE_NAMES]
    coords = ca.vertcat(*syms, *[s[n] for n in NODE_NAMES])
    rates = ca.vertcat(*vsyms, *[sd[n] for n in NODE_NAMES])
    gen_v = ca.vertcat(*[ca.SX(gi) for gi in gen])
    zero = np.zeros(coords.numel())
    K = -np.asarray(ca.Function("K", [coords, rates], [ca.jacobian(gen_v, coords)])(zero, zero))
    C = -np.asarray(ca.Function("C", [coords, rates], [ca.jacobian(gen_v, rates)])(zero, zero))
    M = np.diag(masses + [0.0] * len(NODE_NAMES))
    return {"names": names + list(NODE_NAMES), "M": M, "K": K, "C": C, "n_nodes": len(NODE_NAMES)}
