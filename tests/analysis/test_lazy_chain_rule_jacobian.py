"""The vehicle's chain-rule Jacobian ``jac_x_p`` is built on first use and stored once built.

A build for the SX backends stores the vehicle without it; the compiled "fast" backend asks for it
(``_vehicle(..., need_jacobian=True)``): from the same process's build, or by building again, and
the stored file then has it, so that the next process restores it.
"""
from __future__ import annotations

import numpy as np

from railhunt.analysis import vehicle_problem as vp
from railhunt.model.codegen import load_function_bundle
from railhunt.model.params import load_params
from railhunt.model.vehicle import build_vehicle

BUILD = {"roll_rate": "exact", "saturation": "she"}


def _stored_has_jacobian(params, gyro):
    key = vp.vehicle_cache_key(params, gyro, (), BUILD)
    funcs, _meta = load_function_bundle(vp._vehicle_cache_path(key), key)
    return "jac_x_p" in funcs


def test_built_on_first_use_with_the_values_of_ad():
    params = load_params()
    vehicle = build_vehicle(params, gyro="both", contact=vp.contact_for(params))
    assert vehicle.built_jac_x_p is None and vehicle.jac_x_p_builder is not None
    jac = vehicle.jac_x_p
    assert vehicle.built_jac_x_p is jac and vehicle.jac_x_p is jac and vehicle.jac_x_p_builder is None
    x = np.random.default_rng(5).uniform(-2e-3, 2e-3, vehicle.n_states)
    p = vehicle.p(70.0)
    ad = np.asarray(vehicle.jacobian(x, 70.0))
    assert np.max(np.abs(np.asarray(jac(x, p)) - ad)) <= 1e-9 * np.max(np.abs(ad))


def test_stored_without_it_then_with_it_once_asked_for(private_cache):
    params = load_params()
    vehicle, _ = vp._vehicle(params, "none", (), BUILD)
    assert vehicle.built_jac_x_p is None and not _stored_has_jacobian(params, "none")
    # the fast backend's request: this process's build gives it, and the file is written again with it
    asked, _ = vp._vehicle(params, "none", (), BUILD, need_jacobian=True)
    assert asked.built_jac_x_p is not None and _stored_has_jacobian(params, "none")
    # a new process (nothing built in it) restores it from the file
    vp.clear_cache()
    restored, _ = vp._vehicle(params, "none", (), BUILD, need_jacobian=True)
    assert restored.built_jac_x_p is not None and restored.jac_x_p_builder is None
    x = np.full(restored.n_states, 1e-4)
    p = restored.p(55.0)
    assert np.array_equal(np.asarray(restored.jac_x_p(x, p)), np.asarray(asked.jac_x_p(x, p)))


def test_a_file_without_it_is_rebuilt_when_asked_for(private_cache):
    params = load_params()
    vp._vehicle(params, "none", (), BUILD)
    vp.clear_cache()  # another process: the file lacks the Jacobian and nothing was built here
    asked, _ = vp._vehicle(params, "none", (), BUILD, need_jacobian=True)
    assert asked.jac_x_p is not None and _stored_has_jacobian(params, "none")
