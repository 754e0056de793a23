"""Warm starts: the vehicle's Functions restored from the disk cache (issue 14, item 1).

The restored vehicle must be the built one (same f, df/dx and diagnostics, same contact
bounds and key); any change of parameters, profiles, options or model source must give
another cache key; a damaged cache file must be rebuilt, not loaded.
"""
from __future__ import annotations

import shutil

import numpy as np

import railhunt.model as model_package
from railhunt.analysis import vehicle_problem as vp
from railhunt.model.codegen import load_function_bundle
from railhunt.model.params import load_params, with_params


def _stored_files(folder):
    return sorted(folder.glob("railhunt_vehicle_*.casadi"))


def _evaluations(setup):
    rng = np.random.default_rng(3)
    x = rng.uniform(-2e-3, 2e-3, setup.problem.n)
    p = setup.problem.p0.copy()
    p[0] = 83.0
    out = setup.vehicle.diagnostics(x, 83.0)
    return setup.problem.f(x, p), setup.problem.jac_x(x, p), out


def test_restored_vehicle_equals_the_built_one(private_cache):
    built = vp.vehicle_problem(None, "both", symbolic=("k_px",))
    [stored] = _stored_files(private_cache)
    vp.clear_cache()
    restored = vp.vehicle_problem(None, "both", symbolic=("k_px",))
    assert built.vehicle.contact.table is not None and restored.vehicle.contact.table is None
    assert _stored_files(private_cache) == [stored]
    f_b, j_b, d_b = _evaluations(built)
    f_r, j_r, d_r = _evaluations(restored)
    np.testing.assert_array_equal(f_r, f_b)
    np.testing.assert_array_equal(j_r, j_b)
    assert d_r.keys() == d_b.keys()
    for k in d_b:
        np.testing.assert_array_equal(d_r[k], d_b[k])
    vb, vr = built.vehicle, restored.vehicle
    assert (vr.par_names, vr.normal_loads, vr.roll_rate, vr.saturation) == (vb.par_names, vb.normal_loads,
                                                                             vb.roll_rate, vb.saturation)
    np.testing.assert_array_equal(vr.p_nominal, vb.p_nominal)
    np.testing.assert_array_equal(vr.f(f_b * 0 + 1e-3, 70.0), vb.f(f_b * 0 + 1e-3, 70.0))
    cb, cr = vb.contact, vr.contact
    assert (cr.kind, cr.y_min, cr.y_max, cr.N_ref, cr.points, cr.cache_key()) == (
        cb.kind, cb.y_min, cb.y_max, cb.N_ref, cb.points, cb.cache_key())
    assert cr.geometry(0.0031) == cb.geometry(0.0031)
    assert cr.meta["smoothing"] == cb.meta["smoothing"]


def test_cache_key_changes_with_every_input(tmp_path, monkeypatch):
    params = load_params()
    base = vp.vehicle_cache_key(params, "both", (), {"roll_rate": "exact", "saturation": "she"})
    changed = [
        vp.vehicle_cache_key(with_params(params, {"c_sx": 1.01 * params.vehicle.c_sx}), "both", (),
                             {"roll_rate": "exact", "saturation": "she"}),
        vp.vehicle_cache_key(with_params(params, {"mu": 1.1 * params.get("mu")}), "both", (), {"roll_rate": "exact", "saturation": "she"}),
        vp.vehicle_cache_key(params, "none", (), {"roll_rate": "exact", "saturation": "she"}),
        vp.vehicle_cache_key(params, "both", ("k_px",), {"roll_rate": "exact", "saturation": "she"}),
        vp.vehicle_cache_key(params, "both", (), {"roll_rate": "paper", "saturation": "she"}),
        vp.vehicle_cache_key(params, "both", (), {"roll_rate": "exact", "saturation": "she", "printed": ["eq3"]}),
    ]
    # the value of a symbolic parameter is an input of the Functions, not part of the key
    assert vp.vehicle_cache_key(with_params(params, {"k_px": 2e7}), "both", ("k_px",),
                                {"roll_rate": "exact", "saturation": "she"}) == changed[3]
    # another wheel profile: a copy with one value changed
    wheel = params.resolve_path(params.contact.wheel_profile)
    text = wheel.read_text().splitlines()
    last = len(text) - 1
    text[last] = text[last] + "1"
    other = tmp_path / "wheel.csv"
    other.write_text("\n".join(text) + "\n")
    changed.append(vp.vehicle_cache_key(with_params(params, {"wheel_profile": str(other)}), "both", (),
                                        {"roll_rate": "exact", "saturation": "she"}))
    # the model's source: a copy of the package with one byte more in one file
    copy = tmp_path / "model"
    shutil.copytree(model_package.__path__[0], copy, ignore=shutil.ignore_patterns("__pycache__"))
    with open(copy / "vehicle.py", "a") as fh:
        fh.write("\n")
    monkeypatch.setattr(model_package, "__file__", str(copy / "__init__.py"))
    changed.append(vp.vehicle_cache_key(params, "both", (), {"roll_rate": "exact", "saturation": "she"}))
    assert len(set(changed)) == len(changed) and base not in changed


def test_damaged_cache_file_is_rebuilt(private_cache):
    built = vp.vehicle_problem(None, "none")
    [stored] = _stored_files(private_cache)
    data = stored.read_bytes()
    stored.write_bytes(data[: len(data) // 3])      # what a full disk or a killed writer leaves
    vp.clear_cache()
    rebuilt = vp.vehicle_problem(None, "none")
    assert rebuilt.vehicle.contact.table is not None      # built again, not restored
    key = stored.name.removeprefix("railhunt_vehicle_").removesuffix(".casadi")
    assert load_function_bundle(stored, key) is not None   # and stored again, complete
    np.testing.assert_array_equal(_evaluations(rebuilt)[1], _evaluations(built)[1])


def test_stored_file_of_another_layout_is_rebuilt(private_cache):
    from railhunt.model.codegen import save_function_bundle

    built = vp.vehicle_problem(None, "none")
    [stored] = _stored_files(private_cache)
    key = stored.name.removeprefix("railhunt_vehicle_").removesuffix(".casadi")
    # a valid bundle under the right key whose data lack what the vehicle needs
    save_function_bundle(stored, {"rhs_p": built.vehicle.rhs_p}, key, {"vehicle": {}})
    vp.clear_cache()
    rebuilt = vp.vehicle_problem(None, "none")
    assert rebuilt.vehicle.contact.table is not None
    assert load_function_bundle(stored, key)[1]["contact"]["kind"] == "tables"   # stored again, complete
