r"""Kinematically consistent parameters of the linear conical contact (Wickens' circular-arc formulas).

The conical contact (``contact.model = "conical"``) is

    r_L,R = R_0 +- lambda y,   delta_L,R = delta_0 +- epsilon y / d_0,   phi_w = sigma y / d_0,

with track-frame contact angles.  ``lambda``, ``epsilon`` and ``sigma`` are not independent:
for wheel and rail profiles that are circular arcs near the centred contact (wheel radius
``R_w``, concave, its centre on the rail side; rail head radius ``R_r``, convex), the
contact angle ``delta_0``, the centred rolling radius ``r_0`` and the half-distance ``d_0``
between the contact points, the first-order constraint relations are (A. H. Wickens, "The
dynamic stability of railway vehicle wheelsets and bogies having profiled wheels", Int. J.
Solids Structures 1 (1965) 319-341; in this form V. K. Garg and R. V. Dukkipati, Dynamics of
Railway Vehicle Systems, 1984, ch. 5)::

    lambda  = t R_w (d_0 + R_r t) / ((R_w - R_r)(d_0 - r_0 t))
    epsilon = d_0 (d_0 + R_w t)   / ((R_w - R_r)(d_0 - r_0 t))
    sigma   = d_0 t / (d_0 - r_0 t)                        with t = tan(delta_0).

(Derivation in brief: the centres of the two arcs stay ``R_w - R_r`` apart on the contact
normal, so the wheel-arc centre's lateral motion ``y + phi_w (r_0 + R_w)`` turns the normal by
that amount over ``R_w - R_r``; the two wheels' vertical constraints give the roll ``phi_w``;
the contact point slides ``R_w`` times the turn of the normal in the wheelset frame along a
profile of slope ``t``.)

Limit: a cone (straight generator, ``R_w -> inf``) on a knife-edge rail (``R_r = 0``) gives
``lambda = epsilon = sigma = d_0 t / (d_0 - r_0 t)``; this is also the exact first-order result
for the cone, where the roll of the wheelset adds ``r_0 t / d_0`` (18 % at ``lambda = 0.3``) to
the cone slope ``t``.  So the knife-edge cone of equivalent conicity ``lambda`` has
``tan(delta_0) = lambda d_0 / (d_0 + r_0 lambda)`` and ``epsilon = sigma = lambda``.
"""
from __future__ import annotations

import math

__all__ = ["wickens_parameters", "knife_edge_cone", "wheel_radius_for", "consistent_conical", "conical_kinematics",
           "CONICAL_SYMBOLIC_NAMES", "SymbolicConicalContact"]

#: parameters of the conical contact that may be symbolic inputs of the vehicle
#: (``build_vehicle(symbolic=...)``): one build serves every conicity / contact angle
CONICAL_SYMBOLIC_NAMES = ("conicity", "delta_0", "epsilon", "sigma")


def wickens_parameters(delta_0: float, r_0: float, d_0: float, wheel_radius: float, rail_radius: float
                       ) -> dict[str, float]:
    """``lambda``, ``epsilon`` and ``sigma`` of circular-arc profiles (Wickens 1965).

    Parameters
    ----------
    delta_0 : float, rad
        Contact angle of the centred wheelset.
    r_0, d_0 : float, m
        Centred rolling radius; half-distance between the contact points.
    wheel_radius : float, m
        Transverse radius ``R_w`` of the wheel profile (``math.inf``: a cone).
    rail_radius : float, m
        Transverse radius ``R_r`` of the rail head (0: knife edge); ``R_w > R_r``.

    Returns
    -------
    dict with ``conicity``, ``epsilon``, ``sigma`` (dimensionless).
    """
    t = math.tan(delta_0)
    if not d_0 - r_0 * t > 0:
        raise ValueError(f"need d_0 - r_0 tan(delta_0) > 0, got d_0={d_0}, r_0={r_0}, delta_0={delta_0}")
    sigma = d_0 * t / (d_0 - r_0 * t)
    if math.isinf(wheel_radius):
        # R_w -> inf: R_w / (R_w - R_r) -> 1 and (d_0 + R_w t) / (R_w - R_r) -> t
        lam = t * (d_0 + rail_radius * t) / (d_0 - r_0 * t)
        eps = d_0 * t / (d_0 - r_0 * t)
    else:
        if not wheel_radius > rail_radius:
            raise ValueError(f"need wheel_radius > rail_radius, got {wheel_radius} and {rail_radius}")
        gap = (wheel_radius - rail_radius) * (d_0 - r_0 * t)
        lam = t * wheel_radius * (d_0 + rail_radius * t) / gap
        eps = d_0 * (d_0 + wheel_radius * t) / gap
    return {"conicity": lam, "epsilon": eps, "sigma": sigma}


def knife_edge_cone(conicity: float, r_0: float, d_0: float) -> dict[str, float]:
    """The cone on knife-edge rails with equivalent conicity ``conicity``: ``delta_0`` (rad), ``epsilon = sigma = conicity``."""
    t = conicity * d_0 / (d_0 + r_0 * conicity)
    return {"delta_0": math.atan(t), "conicity": conicity, "epsilon": conicity, "sigma": conicity}


def wheel_radius_for(conicity: float, delta_0: float, r_0: float, d_0: float, rail_radius: float) -> float:
    """Wheel-profile radius ``R_w`` (m) that gives ``conicity`` on a rail head of radius ``rail_radius`` > 0.

    ``math.inf`` when the conicity is the cone's; negative (a convex wheel) below it.
    """
    if not rail_radius > 0:
        raise ValueError(f"rail_radius must be > 0 (a knife edge fixes the conicity to the cone's), got {rail_radius}")
    t = math.tan(delta_0)
    k = conicity * (d_0 - r_0 * t) / (t * (d_0 + rail_radius * t))  # = R_w / (R_w - R_r)
    if k == 1.0:
        return math.inf
    return k * rail_radius / (k - 1.0)


def consistent_conical(conicity: float, delta_0: float, r_0: float, d_0: float, rail_radius: float
                       ) -> dict[str, float]:
    """``epsilon`` and ``sigma`` consistent with ``conicity`` at a fixed contact angle ``delta_0``.

    The wheel radius is solved from the conicity (:func:`wheel_radius_for`) on the given rail
    head radius, then :func:`wickens_parameters` gives ``epsilon`` and ``sigma``.

    Returns
    -------
    dict with ``delta_0`` (rad), ``conicity``, ``epsilon``, ``sigma``, ``wheel_radius`` (m).
    """
    t = math.tan(delta_0)
    k = conicity * (d_0 - r_0 * t) / (t * (d_0 + rail_radius * t))
    # epsilon written without R_w, so that it passes smoothly through the cone (k = 1)
    eps = d_0 * (d_0 * (k - 1.0) + k * rail_radius * t) / (rail_radius * (d_0 - r_0 * t))
    sigma = d_0 * t / (d_0 - r_0 * t)
    return {"delta_0": delta_0, "conicity": conicity, "epsilon": eps, "sigma": sigma,
            "wheel_radius": wheel_radius_for(conicity, delta_0, r_0, d_0, rail_radius)}


def conical_kinematics(y, R0, d0, lam, delta0, eps, sigma) -> dict:
    """The linear cone's kinematic quantities at the lateral shift ``y`` (m), the one place they are written:

        r_L,R = R_0 +- lambda y,   delta_L,R = delta_0 +- epsilon y / d_0,   phi_w = sigma y / d_0,
        dphi/dy = sigma / d_0.

    Any argument may be a number or a CasADi expression (``y`` an SX symbol for the contact Function);
    lengths in m, angles in rad.
    """
    return {"r_L": R0 + lam * y, "r_R": R0 - lam * y,
            "delta_L": delta0 + eps * y / d0, "delta_R": delta0 - eps * y / d0,
            "phi_w": sigma * y / d0, "dphi_dy": sigma / d0 + 0 * y}


class SymbolicConicalContact:
    """The linear conical contact with some of :data:`CONICAL_SYMBOLIC_NAMES` as CasADi SX symbols.

    What :func:`railhunt.model.vehicle.build_vehicle` reads of a contact model (``kind``,
    ``points``, ``y_min``, ``y_max`` in m, ``N_ref`` in N, ``table`` and ``geometry(y)``), with
    the kinematics of the numeric conical contact from the same :func:`conical_kinematics` and its
    N_ref = W / (2 cos delta_0) in the same operations, so that a vehicle built with the symbols and
    evaluated at values gives the numbers of the vehicle built at those values.

    The other keys (creep coefficients, semi-axes, shares, rail positions) do not depend on
    these four and are those of ``reference``, the numeric conical contact model of the
    parameters the vehicle is built from.

    Parameters
    ----------
    reference : railhunt.model.contact.ConicalContactModel
        The contact at the parameter values (its ``kind`` must be ``"conical"``).
    params : Params
        R_0, d_0 (m), W (N) and the values of the conical parameters that stay numbers.
    symbols : dict name -> casadi.SX
        The symbolic ones (names from :data:`CONICAL_SYMBOLIC_NAMES`).
    """

    kind = "conical"

    def __init__(self, reference, params, symbols) -> None:
        import casadi as ca

        if getattr(reference, "kind", "") != "conical":
            raise ValueError(f"symbolic {sorted(symbols)} need the conical contact, got {getattr(reference, 'kind', '')!r}")
        unknown = set(symbols) - set(CONICAL_SYMBOLIC_NAMES)
        if unknown:
            raise ValueError(f"{sorted(unknown)} are not conical-contact parameters {CONICAL_SYMBOLIC_NAMES}")
        self.reference = reference
        self.points, self.table = tuple(reference.points), None
        self.y_min, self.y_max = float(reference.y_min), float(reference.y_max)
        c, v = params.conical, params.vehicle
        self._R0, self._d0 = float(v.R_0), float(v.d_0)
        self._value = {name: symbols.get(name, float(getattr(c, name))) for name in CONICAL_SYMBOLIC_NAMES}
        delta0 = self._value["delta_0"]
        # the numeric model's N_ref = W / (2 cos delta_0) (railhunt.model.contact.conical_contact_model)
        self.N_ref = (float(v.W) / (2.0 * ca.cos(delta0)) if "delta_0" in symbols
                      else float(reference.N_ref))

    def geometry(self, y):
        """Every key of the conical contact at the lateral shift ``y`` (m; an SX scalar): SX expressions."""
        g = dict(self.reference.geometry(y))
        g.update(conical_kinematics(y, self._R0, self._d0, *(self._value[k] for k in CONICAL_SYMBOLIC_NAMES)))
        return g

    def centred_rolling_radius(self) -> float:
        """r0 (m) of the centred wheelset: R_0 for every conicity (the reference's value)."""
        g0 = self.reference.geometry(0.0)
        return 0.5 * (float(g0["r_L"]) + float(g0["r_R"]))
