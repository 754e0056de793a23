"""Piecewise-polynomial lookups in generated C (railhunt.model.spline_c) against CasADi's own B-splines.

Tolerances:
* generated + compiled lookup vs CasADi's evaluation of the same B-spline: both are exact
  representations of the same polynomial pieces, evaluated in different bases (Horner about the
  interval's midpoint, |t| <= h/2, against Cox-de Boor), so they differ by rounding only; 1e-13
  relative to the largest value of each output (derivative splines: of each derivative output).
* the vehicle's compiled f and df/dx against the SX virtual machine (CasADi's B-splines): the
  lookups differ by rounding, which the rest of f carries through a few dozen operations; 1e-12
  relative to the largest entry.
"""
from __future__ import annotations

import re
import shutil
import subprocess

import casadi as ca
import numpy as np
import pytest

from railhunt.model import spline_c
from railhunt.model.codegen import CFunction, _generate, compile_shared

needs_cc = pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler 'cc' on PATH")


def _uniform_interpolant(name: str, degree: int, n_nodes: int, m: int, rng) -> tuple[ca.Function, np.ndarray]:
    """A B-spline of ``m`` outputs through random values on a uniform grid; returns it and its distinct knots.

    Degree 0 (which ``casadi.interpolant`` does not make) is a ``Function.bspline`` on the grid.
    """
    x0, h = rng.uniform(-0.02, 0.02), rng.uniform(1e-4, 1e-2)
    grid = x0 + h * np.arange(n_nodes)
    if degree == 0:
        coefs = rng.normal(size=(n_nodes - 1, m))
        fn = ca.Function.bspline(name, [grid.tolist()], coefs.ravel().tolist(), [0], m)
        return fn, grid
    values = rng.normal(size=(n_nodes, m)) * rng.uniform(0.1, 10.0, m)
    fn = ca.interpolant(name, "bspline", [grid.tolist()], values.ravel().tolist(), {"degree": [degree]})
    return fn, grid


def _points(grid: np.ndarray, degree: int, rng) -> np.ndarray:
    """Interior points, both end pieces, the ends, beyond the ends and (degree >= 2) every interior node.

    A degree-0 spline and the derivative of a degree-1 spline (degree 0) are not evaluated by
    CasADi at the first or an interior knot: casadi_nd_boor_eval reads and writes out of bounds
    there (the process aborts).
    """
    lo, hi, h = grid[0], grid[-1], grid[1] - grid[0]
    pts = [rng.uniform(lo, hi, 40), lo + rng.uniform(0, 2 * h, 6), hi - rng.uniform(0, 2 * h, 6),
           [hi, lo - h, hi + h, np.nextafter(lo, -np.inf), np.nextafter(hi, np.inf), -1.0, 1.0]]
    if degree >= 2:
        pts.append(grid[:-1])
        pts.append(np.nextafter(grid[1:-1], np.inf))
    return np.concatenate([np.asarray(p, dtype=float) for p in pts])


def _compiled(fn: ca.Function, tmp_path, stem: str) -> tuple[CFunction, str]:
    src, _ = _generate([fn], stem)
    c_file = tmp_path / f"{stem}.c"
    c_file.write_text(src)
    return CFunction(compile_shared(c_file, tmp_path / f"{stem}.so"), fn.name()), src


def _per_output_error(got: np.ndarray, ref: np.ndarray) -> float:
    scale = np.maximum(np.max(np.abs(ref), axis=0), 1e-300)
    return float(np.max(np.abs(got - ref) / scale))


@needs_cc
@pytest.mark.parametrize("degree", [0, 1, 2, 3, 4, 5])
def test_lookup_equals_casadi_bspline_and_its_derivative(degree, tmp_path):
    rng = np.random.default_rng(100 + degree)
    x = ca.MX.sym("x")  # Function.bspline (degree 0) does not take SX
    splines, grids = [], []
    for k, (n_nodes, m) in enumerate([(12, 1), (37, 3), (185, 7)]):
        fn, grid = _uniform_interpolant(f"s{k}", degree, n_nodes, m, rng)
        splines.append(fn)
        grids.append(grid)
    for k, (fn, grid) in enumerate(zip(splines, grids)):
        value = fn(x)
        outs = [value] + ([ca.jacobian(value, x)] if degree >= 1 else [])
        F = ca.Function(f"lookup_d{degree}_{k}", [x], [ca.vec(o) for o in outs])
        cf, src = _compiled(F, tmp_path, F.name())
        assert "nd_boor_eval)(" not in src and "railhunt_pp_eval_d" in src
        pts = _points(grid, degree, rng)
        for j in range(len(outs)):
            ref = np.array([np.asarray(F.call([p])[j]).ravel() for p in pts])
            got = []
            for p in pts:
                cf.inputs[0][:] = p
                cf.call()
                got.append(cf.outputs[j].copy())
            got = np.array(got)
            outside = (pts < grid[0]) | (pts > grid[-1])
            assert np.all(got[outside] == 0.0)
            assert np.all(ref[outside] == 0.0)
            assert _per_output_error(got, ref) <= 1e-13, (k, j)


@needs_cc
def test_nan_and_infinite_points_give_nan_as_casadi(tmp_path):
    rng = np.random.default_rng(7)
    fn, _ = _uniform_interpolant("s", 3, 20, 2, rng)
    x = ca.SX.sym("x")
    F = ca.Function("lookup_nan", [x], [fn(x)])
    cf, _ = _compiled(F, tmp_path, "lookup_nan")
    for p in (np.nan, np.inf, -np.inf):
        cf.inputs[0][:] = p
        cf.call()
        assert np.all(np.isnan(cf.outputs[0])) and np.all(np.isnan(np.asarray(F(p)).ravel()))


def test_piecewise_polynomial_matches_scipy_bspline_and_keeps_the_ends():
    from scipy.interpolate import BSpline

    rng = np.random.default_rng(3)
    grid = 0.003 + 1e-4 * np.arange(30)
    d = 3
    # not-a-knot: the distinct knots skip the second and the second-to-last node
    knots = np.concatenate([[grid[0]] * (d + 1), grid[2:-2], [grid[-1]] * (d + 1)])
    coefs = rng.normal(size=(knots.size - d - 1, 4))
    pp = spline_c.uniform_piecewise_polynomial(knots, coefs, d)
    assert pp is not None and pp.n_intervals == grid.size - 1 and pp.lo == grid[0] and pp.hi == grid[-1]
    xs = np.concatenate([rng.uniform(grid[0], grid[-1], 200), [grid[0], grid[-1]]])
    assert np.max(np.abs(pp(xs) - BSpline(knots, coefs, d)(xs))) <= 1e-13 * np.max(np.abs(coefs))


def test_non_uniform_and_unclamped_knots_have_no_piecewise_polynomial():
    d = 2
    uneven = np.array([0, 0, 0, 0.1, 0.23, 0.3, 0.47, 0.6, 0.6, 0.6])
    assert spline_c.uniform_piecewise_polynomial(uneven, np.ones((uneven.size - d - 1, 1)), d) is None
    unclamped = np.linspace(0.0, 1.0, 12)
    assert spline_c.uniform_piecewise_polynomial(unclamped, np.ones((unclamped.size - d - 1, 1)), d) is None
    off_lattice = np.array([0, 0, 0, 0.1, 0.2, 0.3 + 1e-9, 0.4, 0.5, 0.5, 0.5])
    assert spline_c.uniform_piecewise_polynomial(off_lattice, np.ones((off_lattice.size - d - 1, 1)), d) is None


@needs_cc
def test_non_uniform_and_2d_calls_stay_casadis(tmp_path):
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    uneven = ca.interpolant("uneven", "bspline", [[0.0, 0.1, 0.15, 0.4, 0.5, 0.9, 1.0]],
                            np.sin(np.arange(7.0)).tolist())
    g = np.linspace(0, 1, 6)
    two_d = ca.interpolant("two_d", "bspline", [g.tolist(), g.tolist()], np.cos(np.arange(36.0)).tolist())
    even = ca.interpolant("even", "bspline", [g.tolist()], np.cos(g).tolist())
    F = ca.Function("mixed", [x, y], [uneven(x) + two_d(ca.vertcat(x, y)) + even(y)])
    src, _ = _generate([F], "mixed")
    assert src.count("nd_boor_eval)(") == 2  # the non-uniform and the 2-D spline
    assert src.count("railhunt_pp_eval_d3_m1(") == 2  # the evaluator's definition and its one call
    c_file = tmp_path / "mixed.c"
    c_file.write_text(src)
    cf = CFunction(compile_shared(c_file, tmp_path / "mixed.so"), "mixed")
    for px, py in np.random.default_rng(1).uniform(-0.1, 1.1, (30, 2)):
        assert cf(px, py)[0][0] == pytest.approx(float(F(px, py)), rel=1e-13, abs=1e-15)


def _rewritten_example() -> tuple[spline_c.SplineRewrite, str, np.ndarray]:
    """A cubic of 3 outputs on 50 nodes and its derivative: (the rewrite, CasADi's C, the grid)."""
    rng = np.random.default_rng(11)
    fn, grid = _uniform_interpolant("s", 3, 50, 3, rng)
    x = ca.SX.sym("x")
    F = ca.Function("parse", [x], [fn(x), ca.jacobian(fn(x), x)])
    cg = ca.CodeGenerator("parse.c")
    cg.add(F)
    raw = cg.dump()
    return spline_c.specialise_bspline_calls(raw), raw, grid


def test_generated_arrays_parse_back_exactly():
    rewrite, raw, grid = _rewritten_example()
    # CasADi's arrays parse to exactly the knots it was given
    arrays = spline_c.parse_static_arrays(raw)
    knot_arrays = [v for v in arrays.values() if v.dtype == float and v.size == grid.size + 4]
    assert any(np.array_equal(v[4:-4], grid[2:-2]) and v[0] == grid[0] for v in knot_arrays)
    assert rewrite.replaced == 2 and not rewrite.kept
    emitted = spline_c.parse_static_arrays(rewrite.source.replace("railhunt_pp_eval_table", "casadi_t"))
    for name, pp in rewrite.tables.items():
        text = emitted[name.replace("railhunt_pp_eval_table", "casadi_t")]
        assert text.tobytes() == pp.table.ravel().tobytes()  # bit for bit
    # the rewrite is idempotent
    assert spline_c.specialise_bspline_calls(rewrite.source).source == rewrite.source


@needs_cc
def test_c_compiler_reads_the_emitted_coefficients_bit_for_bit(tmp_path):
    """The decimal text of every emitted coefficient is what the C compiler turns into the same double."""
    rewrite, _, _ = _rewritten_example()
    name, pp = next(iter(rewrite.tables.items()))
    definition = re.search(rf"^static const casadi_real {name}\[\d+\] = \{{[^}}]*\}};", rewrite.source, re.M).group(0)
    main = tmp_path / "print_table.c"
    main.write_text("#include <stdio.h>\n#define casadi_real double\n" + definition + "\n"
                    f"int main(void) {{ for (int i = 0; i < {pp.table.size}; ++i) printf(\"%a\\n\", {name}[i]);"
                    " return 0; }\n")
    exe = tmp_path / "print_table"
    subprocess.run(["cc", "-O0", str(main), "-o", str(exe)], check=True)
    printed = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.split()
    assert np.array([float.fromhex(v) for v in printed]).tobytes() == pp.table.ravel().tobytes()


def test_switch_off_keeps_casadis_calls(monkeypatch):
    x = ca.SX.sym("x")
    fn = ca.interpolant("s", "bspline", [np.linspace(0, 1, 9).tolist()], np.arange(9.0).tolist())
    F = ca.Function("switch", [x], [fn(x)])
    on_tag = spline_c.generation_tag()
    monkeypatch.setenv(spline_c.ENV_SWITCH, "casadi")
    assert spline_c.generation_tag() != on_tag
    src, _ = _generate([F], "switch")
    assert "nd_boor_eval)(" in src and "railhunt_pp_eval" not in src
    monkeypatch.delenv(spline_c.ENV_SWITCH)
    assert "railhunt_pp_eval" in _generate([F], "switch")[0]
    monkeypatch.setenv(spline_c.ENV_SWITCH, "bogus")
    with pytest.raises(ValueError, match=spline_c.ENV_SWITCH):
        spline_c.enabled()


@needs_cc
def test_switch_is_part_of_the_compiled_cache_key(monkeypatch, tmp_path):
    """A library built with one form of the lookups is never loaded for the other, even by key alone."""
    from railhunt.model.codegen import compiled, synthetic_rhs

    toy = synthetic_rhs(4, 11)
    on = compiled(toy, "switch", cache_dir=tmp_path, derivatives="none", jacobian=False, source_hash=False)
    monkeypatch.setenv(spline_c.ENV_SWITCH, "casadi")
    off = compiled(toy, "switch", cache_dir=tmp_path, derivatives="none", jacobian=False, source_hash=False)
    assert off.built and off.digest != on.digest
    assert "nd_boor_eval)(" in off.c_file.read_text() and "railhunt_pp_eval" in on.c_file.read_text()
    x = np.linspace(-0.004, 0.004, 4)
    assert np.allclose(np.asarray(on["rhs"](x, 30.0)), np.asarray(off["rhs"](x, 30.0)), rtol=1e-13, atol=0)


# ---------------------------------------------------------------------------------- the vehicle
@pytest.fixture(scope="module", params=["tables", "elastic"])
def vehicle_functions(request):
    from railhunt.model.contact import build_contact_model
    from railhunt.model.params import load_params, with_params
    from railhunt.model.vehicle import build_vehicle

    params = with_params(load_params(), {"model": request.param})
    veh = build_vehicle(params, gyro="both", contact=build_contact_model(params))
    xs, vs = ca.SX.sym("x", veh.n_states), ca.SX.sym("v")
    f = veh.rhs(xs, vs)
    return (request.param, veh, ca.Function("veh_f", [xs, vs], [f]),
            ca.Function("veh_J", [xs, vs], [ca.densify(ca.jacobian(f, xs))]))


def test_vehicle_generated_c_has_no_generic_bspline_call(vehicle_functions):
    """Every lookup of the vehicle's f and df/dx is a piecewise polynomial: a CasADi change that breaks
    the pattern of its generated C shows up here instead of as a silently slower f."""
    model, veh, f, J = vehicle_functions
    for fn in (f, J, veh.jac_x_p):
        src, _ = _generate([fn], f"{fn.name()}_{model}")
        assert "nd_boor_eval)(" not in src, model
        assert src.count("railhunt_pp_eval_d") >= 4


@needs_cc
def test_vehicle_compiled_f_and_jacobian_equal_sx(vehicle_functions, tmp_path):
    """f, its AD Jacobian and the chain-rule Jacobian the fast backend compiles (``Vehicle.jac_x_p``)."""
    model, veh, f, J = vehicle_functions
    cf, _ = _compiled(f, tmp_path, f"veh_f_{model}")
    cj, _ = _compiled(J, tmp_path, f"veh_J_{model}")
    cjp, _ = _compiled(veh.jac_x_p, tmp_path, f"veh_jac_x_p_{model}")
    rng = np.random.default_rng(5)
    iy = [i for i, s in enumerate(veh.state_names) if s.startswith("y_")]
    for k in range(6):
        x = rng.uniform(-1e-3, 1e-3, veh.n_states)
        x[iy] = rng.uniform(-6e-3, 6e-3, len(iy))  # lateral wheelset shifts across the tables, m
        speed = 30.0 + 10.0 * k  # m/s
        ref_f = np.asarray(f(x, speed)).ravel()
        ref_J = np.asarray(J(x, speed))
        got_f = cf(x, speed)[0]
        got_J = cj(x, speed)[0].reshape(ref_J.shape, order="F")
        assert np.max(np.abs(got_f - ref_f)) <= 1e-12 * np.max(np.abs(ref_f)), model
        assert np.max(np.abs(got_J - ref_J)) <= 1e-12 * np.max(np.abs(ref_J)), model
        p = veh.p(speed)
        ref_Jp = np.asarray(veh.jac_x_p(x, p))
        got_Jp = cjp(x, p)[0].reshape(ref_Jp.shape, order="F")
        assert np.max(np.abs(got_Jp - ref_Jp)) <= 1e-12 * np.max(np.abs(ref_Jp)), model
