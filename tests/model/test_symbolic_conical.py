"""The conical contact's parameters as symbolic inputs of the vehicle, against builds at the values.

One vehicle with ``conicity``, ``delta_0``, ``epsilon`` and ``sigma`` symbolic
(:class:`railhunt.model.conical_geometry.SymbolicConicalContact`) must give what a vehicle built at
each value gives: the contact expressions and the right-hand side bit for bit, the Jacobian and
the critical speeds to rounding.
"""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from railhunt.analysis.studies import solve
from railhunt.analysis.studies.linear import _critical_on, _speed_grid, conical_params
from railhunt.analysis.vehicle_problem import contact_for, vehicle_problem
from railhunt.model.conical_geometry import CONICAL_SYMBOLIC_NAMES, SymbolicConicalContact
from railhunt.model.params import load_params, with_params
from railhunt.model.vehicle import build_vehicle

#: (conicity, contact-angle assumption, delta_0 rad): a knife-edge cone and two fixed contact angles
CASES = ((0.3, "fixed", 0.025), (0.4, "knife_edge", 0.0), (0.31, "fixed", 0.1))


@pytest.fixture(scope="module")
def base():
    return with_params(load_params(), {"c_sx": 2.453e5})


def test_symbolic_contact_expressions_equal_the_numeric_conical_contact(base):
    """Every key at several shifts, the symbols set to the values: the numeric model's numbers exactly."""
    for lam, angle, d0 in CASES:
        pc = conical_params(base, lam, angle, d0)
        numeric = contact_for(pc)
        syms = {name: ca.SX.sym(name) for name in CONICAL_SYMBOLIC_NAMES}
        symbolic = SymbolicConicalContact(numeric, pc, syms)
        y = ca.SX.sym("y")
        g = symbolic.geometry(y)
        values = [float(pc.get(name)) for name in CONICAL_SYMBOLIC_NAMES]
        keys = sorted(g)
        fun = ca.Function("g", [y, ca.vertcat(*syms.values())], [ca.SX(g[k]) for k in keys])
        for yv in (-4e-3, -1e-3, 0.0, 2.5e-3, 6e-3):
            got = dict(zip(keys, (float(v) for v in fun(yv, values))))
            assert got == numeric.geometry(yv)
        n_ref = ca.Function("n", [ca.vertcat(*syms.values())], [symbolic.N_ref])(values)
        assert float(n_ref) == numeric.N_ref
        assert symbolic.centred_rolling_radius() == pc.vehicle.R_0


def test_one_symbolic_build_gives_the_right_hand_side_of_builds_at_the_values(base):
    """f bit for bit, df/dx to 1e-12 of its norm, for three conical contacts and both gyro cases."""
    x = np.random.default_rng(1).normal(size=52) * 1e-3
    rhs = set()
    for gyro in ("none", "both"):
        for lam, angle, d0 in CASES:
            pc = conical_params(base, lam, angle, d0)
            per_value = vehicle_problem(pc, gyro).problem
            shared = vehicle_problem(pc, gyro, symbolic=CONICAL_SYMBOLIC_NAMES).problem
            rhs.add(id(shared.rhs))
            for v_ms in (40.0, 150.0):
                pa, pb = per_value.params(speed=v_ms), shared.params(speed=v_ms)
                assert np.array_equal(per_value.f(x, pa), shared.f(x, pb))
                ja, jb = per_value.jac_x(per_value.x0, pa), shared.jac_x(shared.x0, pb)
                assert np.max(np.abs(ja - jb)) <= 1e-12 * np.max(np.abs(ja))
    assert len(rhs) == 2  # one build per gyro case for all three contacts


def test_critical_speeds_equal_those_of_builds_at_the_values(base):
    """The solver's critical speed (symbolic conical vehicle) against a vehicle built at each value: 1e-12."""
    settings = solve.SolveSettings(target_kmh=541.5, param="conicity", scan_vmax_kmh=1500.0, scan_step_kmh=10.0)
    grid = _speed_grid(settings.scan_vmin_kmh, settings.scan_vmax_kmh, step_kmh=settings.scan_step_kmh)
    for lam, angle, d0 in CASES:
        pc = conical_params(base, lam, angle, d0)
        for gyro in ("none", "both"):
            got = solve.hopf_speed_at(pc, gyro, settings)
            setup = vehicle_problem(pc, gyro)  # conical parameters as numbers: the old per-value build
            assert setup.problem.m == 1
            want = _critical_on(setup, setup.problem.p0.copy(), grid, compute_l1=False)
            assert got["crossing_status"] == want["crossing_status"] == "found"
            assert got["mode"] == want["mode"]
            for key in ("linear_critical_speed_kmh", "hopf_speed_kmh", "frequency_hz"):
                assert got[key] == pytest.approx(want[key], rel=1e-12, abs=0.0), (lam, angle, gyro, key)


def test_symbolic_conical_parameters_need_the_conical_contact(base):
    nominal = base  # LMA / 60E1 tables
    with pytest.raises(ValueError, match="conical contact"):
        build_vehicle(nominal, gyro="none", contact=contact_for(nominal), symbolic=("conicity",))
    with pytest.raises(ValueError, match="cannot be symbolic"):
        build_vehicle(nominal, gyro="none", contact=contact_for(nominal), symbolic=("f11",))
