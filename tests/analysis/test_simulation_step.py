"""The default RK4 step (``simulation.RK4_STEP``) against half of it, where the step matters most.

RK4's error falls as h^4, so the difference between a run at h and one at h / 2 is ~15/16 of the
error at h.  The hardest case of the vehicle is flange contact on the quasi-elastic two-point
contact with flexible rails (stiff flange forces, contact-point jumps): from a 6 mm disturbance at
690 km/h on LMA/60E1 the motion grows into flange hunting (9.4 mm after 2 s).  On the SX virtual machine
(CasADi's RK4), so no compile is needed.
"""
from __future__ import annotations

import numpy as np
import pytest

from railhunt.analysis.studies.simulation import RK4_STEP
from railhunt.analysis.vehicle_problem import vehicle_problem
from railhunt.continuation.simulate import simulate
from railhunt.model.params import load_params, with_param
from railhunt.model.units import kmh_to_ms


@pytest.fixture(scope="module")
def flange_vehicle():
    params = with_param(with_param(load_params(), "model", "elastic"), "rail_lateral_stiffness", 4.5e7)
    return vehicle_problem(params, "none", backend="sx").problem


def test_the_default_rk4_step_is_converged_in_flange_contact(flange_vehicle):
    problem = flange_vehicle
    i = list(problem.state_names).index("y_w1")
    x0 = np.array(problem.x0, float)
    x0[i] += 6e-3
    p = np.array(problem.p0, float)
    p[0] = kmh_to_ms(690.0)
    runs = [np.asarray(simulate(problem, x0, p, 2.5, 0.005, method="rk4", max_step=h).x) for h in (RK4_STEP,
                                                                                                  RK4_STEP / 2)]
    coarse, fine = (r if r.shape[-1] == len(x0) else r.T for r in runs)
    assert np.max(np.abs(fine[:, i])) > 9e-3  # the run reaches the flange
    # states compared per state, relative to each state's largest value over the run
    scale = np.maximum(np.max(np.abs(fine), axis=0), 1e-12)
    deviation = np.max(np.abs(coarse - fine) / scale)
    assert deviation < 1e-5, deviation
