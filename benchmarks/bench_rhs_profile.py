"""Where the compiled right-hand side spends its time: the contact lookups against everything else.

    python3 benchmarks/bench_rhs_profile.py [--models tables elastic] [--n-calls N] [--repeat R]

For each contact model (rigid one-point ``"tables"``, quasi-elastic two-point ``"elastic"``)
it builds the vehicle (gyro "both") and generates C for two functions, compiled together
at -O2 into one temporary library:

* ``rhs_f``: the vehicle's f(x, speed), as the compiled backend runs it;
* ``lookups``: only the contact lookups f makes, y_w of the four wheelsets -> every contact
  geometry output and the slaved derivatives (the same B-spline interpolants, continued
  linearly outside the grid, as ``model.vehicle`` evaluates them per wheelset).

The C comes from ``railhunt.model.codegen._generate``, as every compiled library of the
package, twice per model in this one run: with CasADi's generic B-spline evaluation
(``casadi``: ``casadi_nd_boor_eval``, i.e. ``RAILHUNT_SPLINE_LOOKUP=casadi``) and with the
piecewise-polynomial lookups that replace it by default (``pp``: ``railhunt.model.spline_c``).

Printed per model and lookup form: SX instructions of f and of the lookups; B-spline
evaluations per call of f (counted in the generated C: every call of a function whose body
evaluates a B-spline or a piecewise-polynomial lookup); valgrind callgrind instructions per call
(``Ir``, exact and repeatable under load) of f, inside its lookups (``nd_boor_eval``, or every
``railhunt_pp_eval_*``) and of the lookups function; the best wall time per call (ctypes,
alternating, best of R: noisy on a shared machine); and the largest relative difference of the
compiled f from the SX one.  The last lines are the share of f's instructions inside the lookups
and the Ir per call of f and inside its lookups, casadi -> pp.  callgrind needs valgrind and a C
compiler; without valgrind only the wall times are given.

``--lookup-variants`` also measures one stacked lookup (23 cubic columns on a uniform grid of
185 nodes, value and slope, as the rigid tables) in the forms tried for issue 14, item 2:
CasADi's ``bspline`` interpolant (binary knot search; what the model's generated C used before
``railhunt.model.spline_c``, generated here without it), the same spline
on uniform knots with ``lookup_mode="exact"`` (``Function.bspline``: the interval by one
division), and a degree-0 lookup of each interval's polynomial coefficients evaluated by
Horner in SX; with whether CasADi can differentiate each one degree further than its degree
(l1 needs the fourth derivative of the cubic tables, which is 0).
"""
from __future__ import annotations

import argparse
import multiprocessing
import os
import re
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

from railhunt.model import spline_c
from railhunt.model.codegen import CFunction, _generate, compile_shared
from railhunt.model.contact import build_contact_model
from railhunt.model.params import load_params, with_params
from railhunt.model.vehicle import WHEELSETS, _slaved_derivatives, build_vehicle

HERE = Path(__file__).resolve().parent


def lookup_function(contact) -> ca.Function:
    """y_w of the four wheelsets (4,) -> every lookup f makes, as the vehicle makes them."""
    ysym = ca.SX.sym("y")
    g_sym = contact.geometry(ysym)
    keys = sorted(g_sym)
    gfun = ca.Function("contact_geometry", [ysym], [ca.SX(g_sym[k]) for k in keys], ["y"], keys)
    slaved = _slaved_derivatives(contact, ysym, g_sym)
    y4 = ca.SX.sym("y_w", len(WHEELSETS))
    outs = []
    for i in range(len(WHEELSETS)):
        outs += [ca.vec(v) for v in dict(gfun(y=y4[i])).values()]
        outs += [ca.vec(v) for v in dict(slaved(y=y4[i])).values()]
    return ca.Function("lookups", [y4], [ca.vertcat(*outs)])


#: what the callgrind report calls the lookups, per form of the generated C
LOOKUP_SYMBOLS = {"casadi": "nd_boor_eval", "pp": "railhunt_pp_eval_"}


def bspline_calls(c_source: str, entry: str) -> int:
    """B-spline evaluations (either form) per call of ``entry`` in CasADi-generated C (one level of helpers)."""
    bodies = dict(re.findall(r"^static int (casadi_f\d+)\(.*?\{(.*?)^\}", c_source, re.S | re.M))
    spline = {name for name, body in bodies.items() if "nd_boor_eval" in body or "railhunt_pp_eval_" in body}
    main = re.search(rf"^CASADI_SYMBOL_EXPORT int {entry}\(.*?\{{(.*?)^\}}", c_source, re.S | re.M).group(1)
    impl = re.search(r"return (casadi_f\d+)\(", main).group(1)
    return sum(len(re.findall(rf"\b{s}\(", bodies[impl])) for s in spline)


def callgrind_ir(driver: Path, so: Path, name: str, inputs: bytes, n_calls: int, tmp: Path,
                 lookup_symbol: str = "nd_boor_eval") -> tuple:
    """(all, inside the lookups) instructions per call of ``name``, by valgrind's callgrind.

    The lookups are every function whose name contains ``lookup_symbol`` (their inclusive counts
    summed); None when the report names none.
    """
    out = tmp / f"cg.{name}.out"
    cmd = ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", f"--toggle-collect={name}",
           str(driver), str(so), name, str(n_calls)]
    subprocess.run(cmd, input=inputs, capture_output=True, check=True)
    text = subprocess.run(["callgrind_annotate", "--inclusive=yes", str(out)], capture_output=True, text=True,
                          check=True).stdout
    total = re.search(r"^\s*([\d,]+)\s*(?:\(\s*[\d.]+%\))?\s+PROGRAM TOTALS", text, re.M)
    inside = [int(v.replace(",", "")) for v in
              re.findall(rf"^\s*([\d,]+)\s*(?:\(\s*[\d.]+%\))?\s+\S*{re.escape(lookup_symbol)}", text, re.M)]
    count = lambda m: int(m.group(1).replace(",", "")) / n_calls if m else None  # noqa: E731
    return count(total), (sum(inside) / n_calls if inside else None)


def best_per_call(fns: dict[str, CFunction], n: int, repeat: int) -> dict[str, float]:
    """Best seconds per call of each, the functions alternating within every repeat."""
    best = {k: np.inf for k in fns}
    for _ in range(repeat):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            for _ in range(n):
                fn.call()
            best[k] = min(best[k], (time.perf_counter() - t0) / n)
    return best


def profile(model: str, args, tmp: Path, driver: Path | None) -> list[dict]:
    """One row per lookup form ("casadi", "pp") of the vehicle with this contact model."""
    params = with_params(load_params(), {"model": model})
    contact = build_contact_model(params)
    t0 = time.perf_counter()
    veh = build_vehicle(params, gyro="both", contact=contact)
    t_build = time.perf_counter() - t0
    xs, vs = ca.SX.sym("x", veh.n_states), ca.SX.sym("v")
    f = ca.Function("rhs_f", [xs, vs], [veh.rhs(xs, vs)])
    lk = lookup_function(contact)
    rng = np.random.default_rng(0)
    x = rng.uniform(-1e-3, 1e-3, veh.n_states)
    speed = 80.0  # m/s
    y4 = np.array([x[veh.index(f"y_{w}")] for w in WHEELSETS])
    ref = np.asarray(f(x, speed)).ravel()
    rows, fns = [], {}
    for form in ("casadi", "pp"):
        saved = os.environ.get(spline_c.ENV_SWITCH)
        os.environ[spline_c.ENV_SWITCH] = form
        try:
            src, _ = _generate([f, lk], f"prof_{model}_{form}")
        finally:
            os.environ.pop(spline_c.ENV_SWITCH) if saved is None else os.environ.__setitem__(spline_c.ENV_SWITCH, saved)
        c_file = tmp / f"prof_{model}_{form}.c"
        c_file.write_text(src)
        so = compile_shared(c_file, tmp / f"prof_{model}_{form}.so", flags=("-O2",))
        cf, cl = CFunction(so, "rhs_f"), CFunction(so, "lookups")
        cf.inputs[0][:], cf.inputs[1][:] = x, speed
        cl.inputs[0][:] = y4
        cf.call()
        cl.call()
        err = np.max(np.abs(cf.outputs[0] - ref)) / np.max(np.abs(ref))
        fns[f"f {form}"], fns[f"lookups {form}"] = cf, cl
        row = {"model": model, "form": form, "build_s": t_build, "sx_f": f.n_instructions(),
               "sx_lookups": lk.n_instructions(), "splines_f": bspline_calls(src, "rhs_f"),
               "splines_lookups": bspline_calls(src, "lookups"), "err": err, "ir_f": None, "ir_f_splines": None,
               "ir_lookups": None}
        if driver is not None:
            row["ir_f"], row["ir_f_splines"] = callgrind_ir(driver, so, "rhs_f",
                                                            np.concatenate([x, [speed]]).tobytes(), args.cg_calls,
                                                            tmp, LOOKUP_SYMBOLS[form])
            row["ir_lookups"], _ = callgrind_ir(driver, so, "lookups", y4.tobytes(), args.cg_calls, tmp)
        rows.append(row)
    t = best_per_call(fns, args.n_calls, args.repeat)
    for row in rows:
        row["us_f"], row["us_lookups"] = t[f"f {row['form']}"] * 1e6, t[f"lookups {row['form']}"] * 1e6
    return rows


def lookup_variants(tmp: Path, driver: Path, n_calls: int) -> list[tuple[str, float, float, str]]:
    """(form, Ir per value call, Ir per value + slope call, derivative beyond the degree) of each lookup form."""
    import math

    grid = -0.0092 + 1e-4 * np.arange(185)
    m, d, h = 23, 3, 1e-4
    vals = np.sin(np.outer(np.arange(1, m + 1), grid * 300)).T
    fit = ca.interpolant("fit", "bspline", [grid.tolist()], vals.ravel(order="C").tolist(), {"degree": [d]})
    ys = ca.SX.sym("y")
    # uniform knots, the coefficients by collocation at the nodes and inside the end intervals
    knots = grid[0] + h * np.arange(-d, len(grid) + d)
    nb = len(knots) - d - 1
    basis = ca.Function.bspline("basis", [knots.tolist()], np.eye(nb).ravel().tolist(), [d], nb)
    pts = np.concatenate([grid, [grid[0] + h / 2, grid[-1] - h / 2]])
    coef = np.linalg.solve(np.asarray(basis.map(len(pts))(ca.DM(pts).T)).T,
                           np.asarray(fit.map(len(pts))(ca.DM(pts).T)).T)
    exact = ca.Function.bspline("exact", [knots.tolist()], coef.ravel(order="C").tolist(), [d], m,
                                {"lookup_mode": ["exact"]})
    # degree 0: per interval the Taylor coefficients at its left node (from derivatives at its middle)
    ders = [fit(ys)]
    for _ in range(d):
        ders.append(ca.jacobian(ders[-1], ys))
    at = ca.Function("at", [ys], ders)
    table = np.zeros((len(grid) - 1, 1 + m * (d + 1)))
    for i in range(len(grid) - 1):
        a = h / 2
        dv = [np.asarray(v).ravel() for v in at(grid[i] + a)]
        table[i, 0] = grid[i]
        for k in range(d + 1):
            for j in range(k + 1):
                table[i, 1 + j::d + 1] += dv[k] / math.factorial(k) * math.comb(k, j) * (-a) ** (k - j)
    const = ca.Function.bspline("const", [grid.tolist()], table.ravel(order="C").tolist(), [0], table.shape[1])
    y = ca.MX.sym("y")
    wrap = {"interpolant (model)": fit, "uniform knots, exact lookup": ca.Function("w1", [y], [exact(y)],
                                                                                 {"never_inline": True}),
            "degree-0 coefficients + Horner": ca.Function("w2", [y], [const(y)], {"never_inline": True})}

    def value(form: str, s):
        out = wrap[form](s)
        if form != "degree-0 coefficients + Horner":
            return out
        t = s - out[0]
        cols = []
        for j in range(m):
            c = [out[1 + j * (d + 1) + k] for k in range(d + 1)]
            v = c[d]
            for k in range(d - 1, -1, -1):
                v = v * t + c[k]
            cols.append(v)
        return ca.vertcat(*cols)

    cg = ca.CodeGenerator("lookups_variants.c", {"with_header": False})
    names = {}
    for k, form in enumerate(wrap):
        v = value(form, ys)
        names[form] = (f"lk{k}_value", f"lk{k}_slope")
        cg.add(ca.Function(names[form][0], [ys], [v]))
        cg.add(ca.Function(names[form][1], [ys], [v, ca.jacobian(v, ys)]))
        ref = np.asarray(fit(0.00123)).ravel()
        got = np.asarray(ca.Function("chk", [ys], [v])(0.00123)).ravel()
        assert np.max(np.abs(got - ref)) <= 1e-12 * np.max(np.abs(ref)), form
    cg.generate(str(tmp) + "/")
    so = compile_shared(tmp / "lookups_variants.c", tmp / "lookups_variants.so", flags=("-O2",))
    rows = []
    def differentiate_beyond(form: str) -> None:
        """Exit 0 when the derivative of order degree + 1 evaluates, 3 when CasADi raises."""
        try:
            e = value(form, ys)
            for _ in range(d + 1):
                e = ca.jacobian(e, ys)
            ca.Function("beyond", [ys], [e])(0.00123)
        except RuntimeError:
            os._exit(3)
        os._exit(0)

    for form in wrap:
        # in a forked child: CasADi may abort the process instead of raising
        child = multiprocessing.get_context("fork").Process(target=differentiate_beyond, args=(form,))
        child.start()
        child.join()
        beyond = {0: "ok", 3: "CasADi raises"}.get(child.exitcode, f"CasADi aborts (exit {child.exitcode})")
        ir_v, _ = callgrind_ir(driver, so, names[form][0], np.array([0.00123]).tobytes(), n_calls, tmp)
        ir_s, _ = callgrind_ir(driver, so, names[form][1], np.array([0.00123]).tobytes(), n_calls, tmp)
        rows.append((form, ir_v, ir_s, beyond))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", nargs="+", default=["tables", "elastic"])
    ap.add_argument("--n-calls", type=int, default=2000, help="calls per wall-time repeat")
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--cg-calls", type=int, default=200, help="calls under callgrind")
    ap.add_argument("--lookup-variants", action="store_true",
                    help="also measure the lookup forms tried for issue 14, item 2 (needs valgrind)")
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory(prefix="railhunt-prof-") as d:
        tmp = Path(d)
        driver = None
        if shutil.which("valgrind") and shutil.which("callgrind_annotate"):
            driver = tmp / "callgrind_driver"
            subprocess.run(["cc", "-O2", "-o", str(driver), str(HERE / "callgrind_driver.c"), "-ldl"], check=True)
        else:
            print("(valgrind not found: wall times only)")
        for model in args.models:
            rows += profile(model, args, tmp, driver)
        variants = lookup_variants(tmp, driver, args.cg_calls) if args.lookup_variants and driver else []
    if variants:
        print("one stacked lookup, 23 cubic columns, 185 uniform nodes (callgrind Ir per call):")
        for form, ir_v, ir_s, beyond in variants:
            print(f"  {form:32s} value {ir_v:7.0f}  value+slope {ir_s:7.0f}  derivative beyond the degree: {beyond}")
    print(f"{'contact':8s} {'lookup':6s} {'SX f':>6s} {'SX lk':>6s} {'splines':>7s} {'Ir/call f':>10s} "
          f"{'Ir splines':>10s} {'share':>6s} {'Ir lookups':>10s} {'us f':>7s} {'us lk':>7s}  (C vs SX)")
    dash = lambda v, w: f"{v:{w}.0f}" if v else f"{'-':>{w}s}"  # noqa: E731
    for r in rows:
        share = f"{r['ir_f_splines'] / r['ir_f']:6.2f}" if r["ir_f"] and r.get("ir_f_splines") else f"{'-':>6s}"
        print(f"{r['model']:8s} {r['form']:6s} {r['sx_f']:6d} {r['sx_lookups']:6d} {r['splines_f']:7d} "
              f"{dash(r['ir_f'], 10)} {dash(r.get('ir_f_splines'), 10)} {share} {dash(r['ir_lookups'], 10)} "
              f"{r['us_f']:7.2f} {r['us_lookups']:7.2f}  ({r['err']:.1e})")
    shares = ", ".join(f"{r['model']} {r['form']} {r['ir_f_splines'] / r['ir_f']:.2f}"
                       if r["ir_f"] and r.get("ir_f_splines")
                       else f"{r['model']} {r['form']} {r['us_lookups'] / r['us_f']:.2f} (wall, lookups alone / f)"
                       for r in rows)
    print(f"share of f's instructions inside the B-spline evaluations (callgrind): {shares}")
    by = {(r["model"], r["form"]): r for r in rows}
    gains = []
    for model in dict.fromkeys(r["model"] for r in rows):
        old, new = by[(model, "casadi")], by[(model, "pp")]
        if old["ir_f"] and new["ir_f"]:
            inside = (f", inside the lookups {old['ir_f_splines']:.0f} -> {new['ir_f_splines']:.0f}"
                      if old["ir_f_splines"] and new["ir_f_splines"] else "")
            gains.append(f"{model} {old['ir_f']:.0f} -> {new['ir_f']:.0f}{inside}")
        else:
            gains.append(f"{model} {old['us_f']:.2f} -> {new['us_f']:.2f} us (wall)")
    print(f"Ir per call of f, casadi -> pp lookups: {'; '.join(gains)}")


if __name__ == "__main__":
    main()
