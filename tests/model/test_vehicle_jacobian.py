"""The vehicle's chain-rule Jacobian ``Vehicle.jac_x_p`` against CasADi's AD of the same right-hand side.

``jac_x_p`` differentiates through the table lookups by the chain rule (one derivative lookup
per wheelset); AD of ``rhs_p`` differentiates every lookup in every forward direction.  They are
two ways to the same derivative, so they must agree to round-off, on the rigid one-point tables,
the quasi-elastic two-point tables (through flange contact) and the conical contact, with a
symbolic parameter, at states spread over the whole table.
"""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from railhunt.model.contact import build_contact_model
from railhunt.model.params import load_params
from railhunt.model.vehicle import build_vehicle


@pytest.mark.parametrize("sets, y_max", [
    ((), 8e-3),
    (("model=elastic", "rail_lateral_stiffness=4.5e7"), 11e-3),
    (("model=conical",), 5e-3),
])
def test_chain_rule_jacobian_equals_ad(sets, y_max):
    params = load_params(sets=list(sets))
    veh = build_vehicle(params, gyro="both", contact=build_contact_model(params), symbolic=("k_px",))
    x, p = ca.SX.sym("x", veh.n_states), ca.SX.sym("p", 2)
    ad = ca.Function("ad", [x, p], [ca.densify(ca.jacobian(veh.rhs_p(x, p), x))])
    rng = np.random.default_rng(7)
    iy = [veh.index(f"y_w{i}") for i in (1, 2, 3, 4)]
    for _ in range(4):
        xv = rng.normal(size=veh.n_states) * 1e-3
        xv[iy] = rng.uniform(-y_max, y_max, 4)
        pv = [rng.uniform(50.0, 200.0), veh.params.get("k_px") * rng.uniform(0.5, 2.0)]
        reference = np.array(ad(xv, pv))
        chain = np.array(veh.jac_x_p(xv, pv))
        assert chain.shape == (veh.n_states, veh.n_states)
        np.testing.assert_allclose(chain, reference, rtol=0, atol=1e-12 * np.max(np.abs(reference)))
        # the lookups' columns are where the two differ in method: they must be there and agree
        assert np.all(np.abs(reference[:, iy]).max(axis=0) > 0)
