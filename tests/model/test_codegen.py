"""C export and compiled backend (railhunt.model.codegen), on toy systems with a bspline table.

Tolerances:
* compiled C vs the SX virtual machine: the same operations in the same order on the same
  libm, so they agree to rounding; relative 1e-12 (of the largest entry) leaves room for
  the compiler reassociating nothing but constant folding.
* AD Jacobian vs central differences: truncation h^2 |f'''| / 6 plus rounding eps |f| / h;
  with h = 1e-6 * 1 cm-scale states that is ~1e-10 of the Jacobian's scale, so 1e-6
  relative is a margin of 1e4 yet still catches any wrong entry.
"""
from __future__ import annotations

import re
import shutil
import subprocess
import sys

import casadi as ca
import numpy as np
import pytest

from railhunt.model.codegen import (
    CFunction, CompileError, compile_command, compile_shared, compiled, export_c, synthetic_rhs,
)

HAVE_CC = shutil.which("cc") is not None
needs_cc = pytest.mark.skipif(not HAVE_CC, reason="no C compiler 'cc' on PATH: cannot compile the exported C")

SPEED = 30.0  # m/s


def _states(n: int, k: int, seed: int = 0) -> np.ndarray:
    """k random states (k, n) inside the toy's table range (|q| < 8 mm, |q'| < 0.1 m/s)."""
    rng = np.random.default_rng(seed)
    m = n // 2
    return np.hstack([rng.uniform(-0.008, 0.008, (k, m)), rng.uniform(-0.1, 0.1, (k, n - m))])


def _sx_jacobian(F: ca.Function) -> ca.Function:
    x, v = ca.SX.sym("x", F.size1_in(0)), ca.SX.sym("v")
    return ca.Function("J", [x, v], [ca.jacobian(F(x, v), x)])


def _assert_rel(a: np.ndarray, b: np.ndarray, rtol: float) -> None:
    scale = np.max(np.abs(b))
    assert np.max(np.abs(a - b)) <= rtol * scale, (np.max(np.abs(a - b)), scale)


@pytest.fixture(scope="module")
def toy():
    """An 8-state chain with a bspline contact table (SX Function)."""
    return synthetic_rhs(8)


@pytest.fixture(scope="module")
def toy_export(toy, tmp_path_factory):
    out = tmp_path_factory.mktemp("export")
    names = [f"q{i}" for i in range(4)] + [f"qdot{i}" for i in range(4)]
    exp = export_c(toy, out, "toy", state_names=names, doc="Toy chain, SI units.\nline two")
    return exp


@pytest.fixture(scope="module")
def toy_so(toy_export):
    if not HAVE_CC:
        pytest.skip("no C compiler 'cc' on PATH: cannot compile the exported C")
    return compile_shared(toy_export.c_file, toy_export.c_file.with_suffix(".so"))


def test_synthetic_rhs_calls_a_bspline_interpolant(toy):
    assert toy.is_a("SXFunction")
    assert toy.get_function() == ["contact_table"]
    assert toy.get_function("contact_table").class_name() == "BSplineInterpolant"


def test_export_returns_files_and_names(toy_export):
    exp = toy_export
    assert exp.c_file.is_file() and exp.header.is_file()
    assert exp.n_states == 8
    assert exp.functions == {"rhs": "toy", "jacobian": "toy_jac"}
    assert exp.state_names[:2] == ("q0", "q1") and exp.state_names[-1] == "qdot3"


def test_header_lists_state_names_in_order(toy_export):
    text = toy_export.header.read_text()
    assert "#define toy_N_STATES 8" in text
    array = re.search(r"toy_state_names\[toy_N_STATES\] = \{(.*?)\};", text, re.S)
    assert array is not None
    assert re.findall(r'"([^"]*)"', array.group(1)) == list(toy_export.state_names)
    comment = re.findall(r"^ \*\s+(\d+): (\S+)$", text, re.M)
    assert [(int(i), s) for i, s in comment] == list(enumerate(toy_export.state_names))
    assert "Toy chain, SI units." in text
    for decl in ("int toy(const casadi_real** arg", "int toy_jac(const casadi_real** arg",
                 "toy_work(", "toy_sparsity_in(", "toy_sparsity_out(", "toy_n_in("):
        assert decl in text


def test_compile_command_is_the_plain_one(toy_export, tmp_path):
    cmd = compile_command(toy_export.c_file, tmp_path / "toy.so")
    assert cmd == ["cc", "-O2", "-shared", "-fPIC", str(toy_export.c_file), "-o", str(tmp_path / "toy.so"), "-lm"]


@needs_cc
def test_c_equals_sx_at_random_states(toy, toy_so):
    f = CFunction(toy_so, "toy")
    j = CFunction(toy_so, "toy_jac")
    assert j.shape_out == [((8, 8), 64)]  # dense, column-major
    J = _sx_jacobian(toy)
    for x in _states(8, 20):
        _assert_rel(f(x, SPEED)[0], np.asarray(toy(x, SPEED)).ravel(), 1e-12)
        _assert_rel(j(x, SPEED)[0].reshape(8, 8, order="F"), np.asarray(J(x, SPEED)), 1e-12)


@needs_cc
def test_c_jacobian_matches_central_differences(toy, toy_so):
    f = CFunction(toy_so, "toy")
    j = CFunction(toy_so, "toy_jac")
    h = 1e-6  # m (or m/s): states are ~1e-2, so relative step 1e-4 of the table spacing 5e-4 m
    for x in _states(8, 3, seed=1):
        jac = j(x, SPEED)[0].reshape(8, 8, order="F")
        fd = np.empty((8, 8))
        for k in range(8):
            e = np.zeros(8)
            e[k] = h
            fd[:, k] = (f(x + e, SPEED)[0] - f(x - e, SPEED)[0]) / (2 * h)
        _assert_rel(jac, fd, 1e-6)


@needs_cc
def test_header_compiles_in_a_c_program(toy_export, tmp_path):
    main = tmp_path / "main.c"
    main.write_text(f"""
#include <stdio.h>
#include "{toy_export.header}"
int main(void) {{
  casadi_real x[toy_N_STATES] = {{0.001, -0.002, 0.003, 0.0, 0.01, 0.0, -0.02, 0.0}};
  casadi_real v = 30.0, xdot[toy_N_STATES];
  const casadi_real* arg[toy_SZ_ARG] = {{x, &v}};
  casadi_real* res[toy_SZ_RES] = {{xdot}};
  casadi_int iw[toy_SZ_IW + 1]; casadi_real w[toy_SZ_W + 1];
  int i;
  if (toy(arg, res, iw, w, 0)) return 1;
  for (i = 0; i < toy_N_STATES; ++i) printf("%s %.17g\\n", toy_state_names[i], xdot[i]);
  return 0;
}}
""")
    exe = tmp_path / "main"
    subprocess.run(["cc", "-O2", "-Wall", "-Werror", str(main), str(toy_export.c_file), "-o", str(exe), "-lm"],
                   check=True, capture_output=True)
    lines = subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout.split()
    names, values = lines[0::2], np.array(lines[1::2], float)
    assert names == list(toy_export.state_names)
    x = np.array([0.001, -0.002, 0.003, 0.0, 0.01, 0.0, -0.02, 0.0])
    _assert_rel(values, np.asarray(synthetic_rhs(8)(x, 30.0)).ravel(), 1e-12)


@needs_cc
def test_fifty_state_export_compiles_and_matches(tmp_path):
    F = synthetic_rhs(50)
    exp = export_c(F, tmp_path, "toy50")
    assert "#define toy50_N_STATES 50" in exp.header.read_text()
    so = compile_shared(exp.c_file, tmp_path / "toy50.so")
    f, j, J = CFunction(so, "toy50"), CFunction(so, "toy50_jac"), _sx_jacobian(F)
    for x in _states(50, 3, seed=2):
        _assert_rel(f(x, SPEED)[0], np.asarray(F(x, SPEED)).ravel(), 1e-12)
        _assert_rel(j(x, SPEED)[0].reshape(50, 50, order="F"), np.asarray(J(x, SPEED)), 1e-12)


@needs_cc
def test_sparse_jacobian_option(toy, tmp_path):
    exp = export_c(toy, tmp_path, "toys", sparse_jacobian=True)
    so = compile_shared(exp.c_file, tmp_path / "toys.so")
    ext = ca.external("toys_jac", str(so))
    J = _sx_jacobian(toy)
    assert ext.sparsity_out(0) == J.sparsity_out(0)
    x = _states(8, 1)[0]
    _assert_rel(np.asarray(ca.densify(ext(x, SPEED))), np.asarray(ca.densify(J(x, SPEED))), 1e-12)


def test_export_validates_state_names(toy, tmp_path):
    with pytest.raises(ValueError, match="state_names has 3 names"):
        export_c(toy, tmp_path, "bad", state_names=["a", "b", "c"])
    with pytest.raises(ValueError, match="C identifier"):
        export_c(toy, tmp_path, "not-a-c-name")


@needs_cc
def test_compile_error_is_one_line_naming_the_compiler(tmp_path):
    bad = tmp_path / "bad.c"
    bad.write_text("int f(void) { return undefined_symbol_here; }\n")
    with pytest.raises(CompileError) as err:
        compile_shared(bad, tmp_path / "bad.so")
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith("cc failed") and "undefined_symbol_here" in msg
    assert not list(tmp_path.glob("*.so*")), "no partial library may be left behind"


def test_missing_compiler_is_reported(tmp_path):
    src = tmp_path / "a.c"
    src.write_text("int f(void) { return 0; }\n")
    with pytest.raises(CompileError, match="'no-such-cc-railhunt' not found"):
        compile_shared(src, tmp_path / "a.so", cc="no-such-cc-railhunt")


@needs_cc
def test_cache_reuses_and_rebuilds(toy, tmp_path):
    first = compiled(toy, "k_px=1e6;gyro=both", cache_dir=tmp_path)
    assert first.built and first.so_path.is_file()
    mtime = first.so_path.stat().st_mtime_ns
    again = compiled(toy, "k_px=1e6;gyro=both", cache_dir=tmp_path)
    assert not again.built and again.so_path == first.so_path
    assert again.so_path.stat().st_mtime_ns == mtime
    other_key = compiled(toy, "k_px=2e6;gyro=both", cache_dir=tmp_path)
    assert other_key.built and other_key.so_path != first.so_path
    # the same key but a different function (new generated source) must rebuild too
    other_fun = compiled(synthetic_rhs(6), "k_px=1e6;gyro=both", cache_dir=tmp_path)
    assert other_fun.built and other_fun.so_path not in (first.so_path, other_key.so_path)
    assert len(list(tmp_path.glob("*.so"))) == 3
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")], "temporary files left behind"


@needs_cc
def test_cache_dir_from_environment(toy, tmp_path, monkeypatch):
    monkeypatch.setenv("RAILHUNT_CACHE", str(tmp_path))
    c = compiled(toy, "env")
    assert c.so_path.parent == tmp_path / "compiled"


@needs_cc
def test_two_processes_build_the_same_library_at_once(tmp_path):
    code = ("import sys; from railhunt.model.codegen import compiled, synthetic_rhs; "
            "c = compiled(synthetic_rhs(4), 'race', cache_dir=sys.argv[1]); "
            "print(float(c['rhs']([0.001, 0, 0, 0.01], 30.0)[2]))")
    procs = [subprocess.Popen([sys.executable, "-c", code, str(tmp_path)], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outs = [p.communicate(timeout=120) for p in procs]
    assert all(p.returncode == 0 for p in procs), [o[1] for o in outs]
    expected = float(synthetic_rhs(4)([0.001, 0, 0, 0.01], 30.0)[2])
    assert [float(o[0]) for o in outs] == pytest.approx([expected, expected], rel=1e-12)
    assert len(list(tmp_path.glob("*.so"))) == 1
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


@needs_cc
def test_compiled_functions_from_numpy(toy, tmp_path):
    c = compiled(toy, "numpy", cache_dir=tmp_path)
    assert set(c) >= {"rhs", "jacobian"}
    J = _sx_jacobian(toy)
    x = _states(8, 1, seed=3)[0]
    _assert_rel(np.asarray(c["rhs"](x, SPEED)).ravel(), np.asarray(toy(x, SPEED)).ravel(), 1e-12)
    _assert_rel(np.asarray(c["jacobian"](x, SPEED)), np.asarray(J(x, SPEED)), 1e-12)


def _flow_functions(fun, sym):
    """CVODES flow over 10 ms: end state, forward-sensitivity Jacobian, adjoint gradient (lazily built)."""
    x, v = sym.sym("x", 8), sym.sym("v")
    integ = ca.integrator("I", "cvodes", {"x": x, "p": v, "ode": fun(x, v)}, 0.0, 0.01,
                          {"abstol": 1e-12, "reltol": 1e-10, "max_num_steps": 100_000})
    x0, p = ca.MX.sym("x0", 8), ca.MX.sym("p")
    xf = integ(x0=x0, p=p)["xf"]
    wrt = ca.vertcat(x0, p)
    return {"xf": lambda: ca.Function("xf", [x0, p], [xf]),
            "fwd": lambda: ca.Function("fwd", [x0, p], [ca.jacobian(xf, wrt)]),
            "adj": lambda: ca.Function("adj", [x0, p], [ca.gradient(ca.sumsqr(xf), wrt)]),
            "mx_jac": lambda: ca.Function("mj", [x0, p], [ca.jacobian(fun(x0, p), x0)])}


# Same ODE, same tolerances, rhs equal to rounding: CVODES takes the same steps, so results
# agree far below reltol = 1e-10 (exactly, in practice, when the derivative functions are
# exact too); 1e3 * reltol still passes if a step or Newton choice diverges.
CVODES_RTOL = 1e-7


@needs_cc
@pytest.mark.parametrize("level, parts", [("first", ("xf", "adj", "mx_jac")),
                                          ("sensitivities", ("xf", "fwd", "adj", "mx_jac"))])
def test_external_rhs_in_cvodes_matches_sx(toy, tmp_path, level, parts):
    ext = compiled(toy, "cvodes", cache_dir=tmp_path, derivatives=level)["rhs"]
    ref, got = _flow_functions(toy, ca.SX), _flow_functions(ext, ca.MX)
    x0 = _states(8, 1, seed=4)[0]
    for part in parts:
        _assert_rel(np.asarray(got[part]()(x0, SPEED)), np.asarray(ref[part]()(x0, SPEED)), CVODES_RTOL)


@needs_cc
def test_forward_sensitivities_need_the_sensitivities_level(toy, tmp_path):
    ext = compiled(toy, "cvodes", cache_dir=tmp_path, derivatives="first")["rhs"]
    with pytest.raises(RuntimeError, match="Derivatives cannot be calculated"):
        _flow_functions(ext, ca.MX)["fwd"]()


@needs_cc
def test_split_sources_flags_per_function_and_only_what_is_needed(toy, tmp_path):
    full = compiled(toy, "split", cache_dir=tmp_path)
    assert len(full.c_files) == 5 and all(c.is_file() for c in full.c_files)   # rhs, jac_, fwd1_, adj1_, jacobian
    rhs_only = compiled(toy, "split", cache_dir=tmp_path, jacobian=False)
    assert set(rhs_only) == {"rhs"} and len(rhs_only.c_files) == 4 and rhs_only.digest != full.digest
    x = _states(8, 1, seed=5)[0]
    _assert_rel(np.asarray(rhs_only["rhs"](x, SPEED)).ravel(), np.asarray(toy(x, SPEED)).ravel(), 1e-12)
    o1 = compiled(toy, "split", cache_dir=tmp_path, role_flags={"jacobian": ("-O1",)})
    assert o1.built and o1.digest not in (full.digest, rhs_only.digest)
    _assert_rel(np.asarray(o1["jacobian"](x, SPEED)), np.asarray(full["jacobian"](x, SPEED)), 1e-12)
    assert not compiled(toy, "split", cache_dir=tmp_path, role_flags={"jacobian": ("-O1",)}).built


@needs_cc
def test_a_library_built_for_this_cpu_is_not_reused_on_another(toy, tmp_path, monkeypatch):
    import platform

    from railhunt.model import codegen

    native = compiled(toy, "native", cache_dir=tmp_path, flags=("-O2", "-march=native"))
    portable = compiled(toy, "native", cache_dir=tmp_path, flags=("-O2",))
    assert native.digest != portable.digest
    x = _states(8, 1, seed=7)[0]
    _assert_rel(np.asarray(native["jacobian"](x, SPEED)), np.asarray(portable["jacobian"](x, SPEED)), 1e-12)
    _assert_rel(np.asarray(native["rhs"](x, SPEED)).ravel(), np.asarray(toy(x, SPEED)).ravel(), 1e-12)
    monkeypatch.setattr(codegen, "_CPU_FINGERPRINT", "another-cpu")
    elsewhere = compiled(toy, "native", cache_dir=tmp_path, flags=("-O2", "-march=native"))
    assert elsewhere.built and elsewhere.digest != native.digest
    # the portable library does not depend on the CPU
    assert not compiled(toy, "native", cache_dir=tmp_path, flags=("-O2",)).built
    on_x86_linux = platform.system() == "Linux" and platform.machine() in ("x86_64", "AMD64")
    assert ("-march=native" in codegen.default_flags("cc")) == on_x86_linux
    assert codegen.default_flags("tcc") == ("-O2",)


@needs_cc
def test_parallel_compile_error_names_the_failing_source(tmp_path):
    from railhunt.model.codegen import compile_parallel

    good, bad = tmp_path / "good.c", tmp_path / "bad.c"
    good.write_text("int good(void) { return 1; }\n")
    bad.write_text("int bad(void) { return undeclared_name; }\n")
    with pytest.raises(CompileError, match=r"compiling bad\.c: .*undeclared_name"):
        compile_parallel([(good, ["-O2"]), (bad, ["-O2"])], tmp_path / "lib.so", jobs=2)
    assert not (tmp_path / "lib.so").exists()
    compile_parallel([(good, ["-O1"])], tmp_path / "lib.so")
    assert (tmp_path / "lib.so").is_file() and not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


@needs_cc
def test_warm_start_generates_no_code(toy, tmp_path, monkeypatch):
    from railhunt.model import codegen

    first = compiled(toy, "warm", cache_dir=tmp_path, derivatives="none", source_hash=False)
    assert first.built
    assert compiled(toy, "warm", cache_dir=tmp_path, derivatives="none").digest != first.digest

    def no_codegen(*args, **kwargs):
        raise AssertionError("a cached library must be found without generating C")

    monkeypatch.setattr(codegen, "_generate", no_codegen)
    again = compiled(toy, "warm", cache_dir=tmp_path, derivatives="none", source_hash=False)
    assert not again.built and again.so_path == first.so_path
    x = _states(8, 1, seed=9)[0]
    _assert_rel(np.asarray(again["jacobian"](x, SPEED)), np.asarray(first["jacobian"](x, SPEED)), 1e-12)
    with pytest.raises(AssertionError, match="without generating"):   # another key builds
        compiled(toy, "warm, other key", cache_dir=tmp_path, derivatives="none", source_hash=False)
    with pytest.raises(AssertionError, match="without generating"):   # hashing the source generates it
        compiled(toy, "warm", cache_dir=tmp_path, derivatives="none")
