"""The one binding of the vehicle to a continuation Problem, and its cache.

Physics check: the set-up reused for another value of a symbolic parameter has the same
Jacobian as a vehicle built afresh with that value (a second, independent build).
"""
from __future__ import annotations

import numpy as np
import pytest

from railhunt.analysis.studies.linear import conical_params
from railhunt.analysis.vehicle_problem import vehicle_problem
from railhunt.model.errors import InputError
from railhunt.model.params import load_params, with_param


@pytest.fixture(scope="module")
def conical():
    return conical_params(load_params(), 0.15)  # no contact tables: a quick build


def test_symbolic_values_reuse_one_function_and_equal_a_fresh_build(conical):
    a = vehicle_problem(conical, "both", symbolic=("k_px",))
    b = vehicle_problem(with_param(conical, "k_px", 1.2e7), "both", symbolic=("k_px",))
    assert b.problem.rhs is a.problem.rhs  # one build serves every value of k_px
    assert b.problem.p0[1] == 1.2e7 and a.problem.p0[1] == conical.vehicle.k_px
    fresh = vehicle_problem(with_param(conical, "k_px", 1.2e7), "both")  # k_px baked in: another key
    assert fresh.problem.rhs is not a.problem.rhs
    x = np.zeros(fresh.problem.n)
    x[fresh.index("y_w1")] = 1e-3
    J_sym = b.problem.jac_x(x, b.p(300.0))
    J_new = fresh.problem.jac_x(x, fresh.p(300.0))
    assert np.allclose(J_sym, J_new, rtol=1e-12, atol=1e-9 * np.max(np.abs(J_new)))


def test_equal_inputs_give_the_cached_setup(conical):
    assert vehicle_problem(conical, "none") is vehicle_problem(conical, "none")
    assert vehicle_problem(conical, "none") is not vehicle_problem(conical, "x")


def test_bad_choices_name_the_field():
    with pytest.raises(InputError, match="--gyro"):
        vehicle_problem(gyro="sideways")
    with pytest.raises(InputError, match="backend"):
        vehicle_problem(backend="fortran")


def test_compiled_flow_needs_the_fast_backend(conical):
    with pytest.raises(ValueError, match="backend='fast'"):
        vehicle_problem(conical, "none").flow(10)
