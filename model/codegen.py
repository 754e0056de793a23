"""C export of a right-hand side ``f(x, speed) -> xdot`` and the compiled fast backend.

Three layers, and a store of serialised Functions:

* :func:`export_c` writes ONE self-contained C source and a header holding ``f`` and its
  Jacobian ``df/dx`` (built here by CasADi AD), CasADi's standard calling convention,
  the state order (comment block, ``NAME_state_names[]`` and ``NAME_N_STATES``).
* :func:`compile_shared` turns such a source into a shared library with the system
  compiler: ``cc -O2 -shared -fPIC file.c -o file.so -lm``.
* :func:`compiled` code-generates each function into a source of its own, compiles them at
  the same time (one compiler per CPU, :func:`compile_parallel`) into one library and loads
  the functions with ``casadi.external``, cached on disk by a hash of the caller's key, the
  CasADi version, the compiler, and every source with its flags (:func:`default_flags`: ``-O2
  -march=native`` on x86-64 Linux, and then this CPU, :func:`cpu_fingerprint`).  Each library is renamed into place
  complete and carries the SHA-256 of its bytes beside it (``NAME.so.sha256``); a library
  whose bytes do not match (truncated by a full disk or a killed copy: loading it would
  crash the process with SIGBUS) is rebuilt, never loaded.  The rhs is generated together with the
  derivative functions CasADi looks up by name (``jac_NAME``, ``fwd1_NAME``,
  ``adj1_NAME`` and, on request, ``jac_fwd1_NAME``), so the loaded external can sit in
  an MX graph inside ``casadi.integrator`` (CVODES Newton matrices, adjoint and, with
  ``derivatives="sensitivities"``, forward sensitivities).
* Every source goes through ``_generate``, which hands CasADi's C to
  :func:`railhunt.model.spline_c.specialise_bspline_calls`: each 1-D B-spline lookup on a
  uniform grid (the contact tables and their derivatives) becomes a piecewise-polynomial lookup
  (one multiplication for the interval, Horner for all outputs) instead of CasADi's generic
  ``casadi_nd_boor_eval``; ``RAILHUNT_SPLINE_LOOKUP=casadi`` keeps CasADi's, and the mode is
  part of every cache hash.
* :func:`save_function_bundle` / :func:`load_function_bundle` keep CasADi Functions
  (``Function.serialize``) with JSON metadata in one file under a caller's content hash,
  checked by the SHA-256 of its bytes before CasADi sees them (warm starts of the vehicle).

The calling convention of every generated function ``NAME`` (see CasADi's manual,
"Syntax of generated code")::

    int NAME(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem);
    int NAME_work(casadi_int* sz_arg, casadi_int* sz_res, casadi_int* sz_iw, casadi_int* sz_w);
    casadi_int NAME_n_in(void);  const casadi_int* NAME_sparsity_in(casadi_int i);  ...

``casadi_real`` is ``double`` and ``casadi_int`` is ``long long int``.  Inputs of the rhs:
``arg[0]`` = x (n doubles, SI units of each state), ``arg[1]`` = speed (1 double, m/s);
output ``res[0]`` = xdot (n doubles).  The Jacobian ``NAME_jac`` takes the same inputs and
writes, by default, the dense n-by-n matrix in column-major order:
``res[0][i + n*j] = d xdot_i / d x_j`` (``sparse_jacobian=True`` writes only the
structural non-zeros, in the compressed-column pattern given by ``NAME_jac_sparsity_out(0)``).
"""
from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator, Mapping, Sequence

import ctypes

import casadi as ca
import numpy as np

from railhunt.model import spline_c

__all__ = [
    "CExport", "CompileError", "Compiled", "export_c", "compile_shared", "compile_command",
    "compiled", "default_cache_dir", "synthetic_rhs", "CFunction", "DERIVATIVE_LEVELS", "library_verified",
    "hash_path_of", "compile_parallel", "save_function_bundle", "load_function_bundle", "BUNDLE_FORMAT",
    "default_flags", "cpu_fingerprint", "bundle_cache_limit", "trim_bundles", "BUNDLE_CACHE_MAX_MB",
]

_C_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


class CompileError(RuntimeError):
    """The C compiler is missing or failed; ``str(err)`` is one line naming the compiler."""


@dataclass(frozen=True)
class CExport:
    """Files written by :func:`export_c`.

    Attributes
    ----------
    c_file, header : Path
        The self-contained C source and its header.
    n_states : int
        Length of the state vector x.
    state_names : tuple of str
        State order of x (and of xdot, and of the Jacobian's rows and columns).
    functions : dict
        Role -> C function name, at least ``{"rhs": NAME, "jacobian": NAME_jac}``.
    """

    c_file: Path
    header: Path
    n_states: int
    state_names: tuple[str, ...]
    functions: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class Compiled(Mapping):
    """Functions loaded from a compiled shared library; a read-only mapping role -> Function.

    Attributes
    ----------
    functions : dict of casadi.Function
        ``casadi.external`` Functions, e.g. ``{"rhs": ..., "jacobian": ...}``.
    so_path, c_file : Path
        The cached shared library and the source of its rhs.
    built : bool
        True when this call compiled the library, False when it reused the cache.
    digest : str
        The cache hash (hex) naming the files.
    c_files : tuple of Path
        Every source the library was built from (one per function).
    """

    functions: dict[str, ca.Function]
    so_path: Path
    c_file: Path
    built: bool
    digest: str
    c_files: tuple[Path, ...] = ()

    def __getitem__(self, role: str) -> ca.Function:
        return self.functions[role]

    def __iter__(self) -> Iterator[str]:
        return iter(self.functions)

    def __len__(self) -> int:
        return len(self.functions)


# ---------------------------------------------------------------------------------- helpers
def _check_c_name(name: str, what: str) -> str:
    if not _C_NAME.match(name):
        raise ValueError(f"{what} must be a C identifier, got {name!r}")
    return name


def _symbols(rhs: ca.Function) -> tuple[list, ca.SX | ca.MX]:
    """Input symbols and the output expression of ``rhs``; SX when it evaluates with SX."""
    try:
        args = [ca.SX.sym(rhs.name_in(i), rhs.sparsity_in(i)) for i in range(rhs.n_in())]
        out = rhs(*args)
    except Exception:  # MX-only functions (e.g. externals): keep an MX graph
        args = [ca.MX.sym(rhs.name_in(i), rhs.sparsity_in(i)) for i in range(rhs.n_in())]
        out = rhs(*args)
    if isinstance(out, (list, tuple)):
        out = out[0]
    return args, out


def _normalise(functions: ca.Function | Mapping[str, ca.Function]) -> dict[str, ca.Function]:
    if isinstance(functions, ca.Function):
        return {"rhs": functions}
    funcs = dict(functions)
    if "rhs" not in funcs:
        raise ValueError(f"functions must contain an 'rhs' entry, got keys {sorted(funcs)}")
    for role, fn in funcs.items():
        _check_c_name(role, "function role")
        if not isinstance(fn, ca.Function):
            raise TypeError(f"functions[{role!r}] must be a casadi.Function, got {type(fn).__name__}")
    return funcs


def _rhs_and_jacobian(rhs: ca.Function, name: str, input_names: Sequence[str] | None,
                      sparse_jacobian: bool) -> tuple[ca.Function, ca.Function, int]:
    """The rhs renamed to ``name`` and its AD Jacobian ``name_jac`` w.r.t. input 0."""
    if rhs.n_out() < 1:
        raise ValueError(f"rhs {rhs.name()!r} has no output")
    n = rhs.size1_in(0)
    if rhs.size2_in(0) != 1 or rhs.sparsity_in(0).nnz() != n:
        raise ValueError(f"rhs input 0 must be a dense column vector, got {rhs.size_in(0)}")
    if rhs.size_out(0) != (n, 1):
        raise ValueError(f"rhs output 0 must be ({n}, 1) like x, got {rhs.size_out(0)}")
    names = list(input_names) if input_names is not None else [rhs.name_in(i) for i in range(rhs.n_in())]
    if len(names) != rhs.n_in():
        raise ValueError(f"input_names has {len(names)} names, rhs has {rhs.n_in()} inputs")
    args, f = _symbols(rhs)
    x = args[0]
    jac = ca.jacobian(f, x)
    if not sparse_jacobian:
        jac = ca.densify(jac)
    out_name = rhs.name_out(0)
    F = ca.Function(name, args, [f], names, [out_name])
    J = ca.Function(name + "_jac", args, [jac], names, [f"d{out_name}_d{names[0]}"])
    return F, J, n


DERIVATIVE_LEVELS = ("none", "first", "sensitivities")


def _derivative_tower(F: ca.Function, level: str) -> list[ca.Function]:
    """``F`` and the derivative functions ``casadi.external`` looks up by name.

    ``"first"``: ``jac_F`` (CVODES Newton matrices, MX Jacobians), ``fwd1_F``/``adj1_F``
    (AD through MX graphs holding F, adjoint sensitivities of integrators).
    ``"sensitivities"`` adds ``jac_fwd1_F``: CasADi builds the forward-sensitivity
    system of an integrator as an ODE of its own and needs that system's Jacobian.
    It is second-order and by far the largest piece (for the 52-state vehicle: 8 MB of C
    against 1.7 MB for ``jac_F``).  ``jac_adj1_F`` is left out: adjoint sensitivities
    work without it (checked against the SX integrator).
    """
    if level not in DERIVATIVE_LEVELS:
        raise ValueError(f"derivatives must be one of {DERIVATIVE_LEVELS}, got {level!r}")
    if level == "none":
        return [F]
    fwd = F.forward(1)
    funcs = [F, F.jacobian(), fwd, F.reverse(1)]
    if level == "sensitivities":
        funcs.append(fwd.jacobian())
    return funcs


def _state_block(name: str, state_names: Sequence[str], input_names: Sequence[str], doc: str,
                 funcs: Mapping[str, str]) -> str:
    """Header text: doc, the state order as a comment, ``NAME_N_STATES`` and the name array."""
    n = len(state_names)
    lines = ["/* " + "=" * 72]
    for line in (doc.strip().splitlines() if doc.strip() else []):
        lines.append(" * " + line.replace("*/", "* /"))
    if doc.strip():
        lines.append(" *")
    lines += [
        f" * {funcs['rhs']}({', '.join(input_names)}) -> xdot[{n}]",
        f" * {funcs['jacobian']}({', '.join(input_names)}) -> d xdot / d {input_names[0]}",
        " * CasADi calling convention: int NAME(const casadi_real** arg, casadi_real** res,",
        " *   casadi_int* iw, casadi_real* w, int mem); work sizes from NAME_work().",
        " *",
        f" * State order (index: name), {n} states:",
    ]
    lines += [f" *   {i:3d}: {s}" for i, s in enumerate(state_names)]
    lines.append(" * " + "=" * 72 + " */")
    lines.append(f"#define {name}_N_STATES {n}")
    body = ",\n".join(f'  "{s}"' for s in state_names)
    lines.append(f"static const char* const {name}_state_names[{name}_N_STATES] = {{\n{body}\n}};")
    return "\n".join(lines) + "\n"


def _atomic_write(path: Path, text: str) -> None:
    """Write ``text`` via a temporary file in the same folder and ``os.replace``."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.chmod(tmp, 0o644)  # mkstemp makes 0600; these are ordinary output files
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _generate(funcs: Sequence[ca.Function], basename: str) -> tuple[str, str]:
    """C source and header text of ``funcs`` from CasADi's CodeGenerator.

    Every 1-D B-spline lookup on a uniform grid is then rewritten into a piecewise-polynomial
    lookup (:func:`railhunt.model.spline_c.specialise_bspline_calls`; off with
    ``RAILHUNT_SPLINE_LOOKUP=casadi``): every C source this module writes goes through here.
    """
    cg = ca.CodeGenerator(basename + ".c", {"with_header": True})
    for fn in funcs:
        cg.add(fn)
    with tempfile.TemporaryDirectory(prefix="railhunt_cg_") as tmp:
        cg.generate(tmp + os.sep)
        src = Path(tmp, basename + ".c").read_text()
        hdr = Path(tmp, basename + ".h").read_text()
    if spline_c.enabled():
        src = spline_c.specialise_bspline_calls(src).source
    return src, hdr


def _insert_in_header(header: str, block: str, guard: str) -> str:
    """Put ``block`` after CasADi's banner comment and wrap everything in an include guard."""
    end = header.find("*/")
    head, rest = (header[:end + 2] + "\n", header[end + 2:]) if header.startswith("/*") and end >= 0 else ("", header)
    return f"{head}#ifndef {guard}\n#define {guard}\n\n{block}\n{rest.lstrip()}\n#endif /* {guard} */\n"


# ---------------------------------------------------------------------------------- export
def export_c(functions: ca.Function | Mapping[str, ca.Function], out_dir: str | os.PathLike,
             basename: str = "railhunt_rhs", state_names: Sequence[str] | None = None,
             input_names: Sequence[str] | None = ("x", "speed_ms"), doc: str = "",
             sparse_jacobian: bool = False, derivatives: str = "none") -> CExport:
    """Write ``out_dir/basename.c`` and ``.h``: the rhs, its Jacobian and the state order.

    Parameters
    ----------
    functions : casadi.Function or dict of casadi.Function
        The rhs ``(x[n], speed m/s, ...) -> xdot[n]`` (x a dense column), or a dict with
        an ``"rhs"`` entry, an optional ``"jacobian"`` entry (else built here by AD) and
        any further Functions, exported under ``basename_<role>``.
    out_dir : path
        Folder for the two files (created).
    basename : str
        File stem and C name of the rhs; the Jacobian is ``basename_jac``.
    state_names : sequence of str, optional
        Names of the n states in order (default ``x0 ... x{n-1}``).
    input_names : sequence of str, optional
        Names of the rhs inputs in the generated code (default ``("x", "speed_ms")``);
        None keeps the rhs's own names.
    doc : str
        Free text put at the top of the header (model, parameters, units).
    sparse_jacobian : bool
        Write only the Jacobian's structural non-zeros (default: dense column-major).
    derivatives : {"none", "first", "sensitivities"}
        Derivative functions of the rhs emitted for ``casadi.external`` (see
        :func:`compiled`); "none" for a plain export.

    Returns
    -------
    CExport
    """
    prep = _prepared(functions, basename, input_names, sparse_jacobian, derivatives, state_names)
    src, hdr = _generate(prep.tower + [prep.jacobian] + prep.extra, basename)
    F = prep.tower[0]
    in_names = [F.name_in(i) for i in range(F.n_in())]
    block = _state_block(basename, prep.state_names, in_names, doc, prep.roles)
    hdr = _insert_in_header(hdr, block, f"{basename.upper()}_H")
    # the source stays self-contained (no #include of the header) but carries the state
    # order too, so a bare .so can be queried with dlsym
    src += _state_name_code(basename, prep.state_names)
    n, names, roles = len(prep.state_names), prep.state_names, prep.roles

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    c_file, header = out / f"{basename}.c", out / f"{basename}.h"
    _atomic_write(c_file, src)
    _atomic_write(header, hdr)
    return CExport(c_file=c_file, header=header, n_states=n, state_names=names, functions=roles)


@dataclass(frozen=True)
class _Prepared:
    """The Functions of an export: ``tower`` (the rhs first, then its derivative functions),
    the ``jacobian``, the ``extra`` Functions, ``roles`` (role -> C name) and the state names."""

    tower: list
    jacobian: ca.Function
    extra: list
    roles: dict
    state_names: tuple


def _prepared(functions: ca.Function | Mapping[str, ca.Function], basename: str, input_names: Sequence[str] | None,
              sparse_jacobian: bool, derivatives: str, state_names: Sequence[str] | None) -> _Prepared:
    """Check and name the Functions of :func:`export_c` / :func:`compiled` (see export_c's parameters)."""
    _check_c_name(basename, "basename")
    funcs = _normalise(functions)
    rhs = funcs.pop("rhs")
    F, J, n = _rhs_and_jacobian(rhs, basename, input_names, sparse_jacobian)
    if "jacobian" in funcs:  # the caller's own Jacobian, exported under the standard name
        J = _renamed(funcs.pop("jacobian"), basename + "_jac")
    names = tuple(f"x{i}" for i in range(n)) if state_names is None else tuple(str(s) for s in state_names)
    if len(names) != n:
        raise ValueError(f"state_names has {len(names)} names, the rhs has {n} states")
    bad = [s for s in names if '"' in s or "\\" in s or "\n" in s or "*/" in s]
    if bad:
        raise ValueError(f"state names must not contain quotes, backslashes, newlines or '*/': {bad}")
    roles = {"rhs": basename, "jacobian": J.name()}
    extra = []
    for role, fn in funcs.items():
        cname = f"{basename}_{role}"
        extra.append(fn if fn.name() == cname else _renamed(fn, cname))
        roles[role] = cname
    return _Prepared(_derivative_tower(F, derivatives), J, extra, roles, names)


def _state_name_code(basename: str, names: Sequence[str]) -> str:
    """C text of ``basename_n_states()`` and ``basename_state_name(i)`` (the state order, for dlsym)."""
    n = len(names)
    return (f"\n/* State order, also in {basename}.h */\n"
            f"CASADI_SYMBOL_EXPORT casadi_int {basename}_n_states(void) {{ return {n}; }}\n"
            f"CASADI_SYMBOL_EXPORT const char* {basename}_state_name(casadi_int i) {{\n"
            f"  static const char* const names[{n}] = {{\n"
            + ",\n".join(f'    "{s}"' for s in names)
            + f"\n  }};\n  return (i >= 0 && i < {n}) ? names[i] : 0;\n}}\n")


def _renamed(fn: ca.Function, name: str) -> ca.Function:
    """``fn`` under a new name (same inputs, outputs and their names)."""
    args, _ = _symbols(fn)
    outs = fn(*args)
    outs = list(outs) if isinstance(outs, (list, tuple)) else [outs]
    return ca.Function(name, args, outs, fn.name_in(), fn.name_out())


# ---------------------------------------------------------------------------------- compile
def default_flags(cc: str = "cc") -> tuple[str, ...]:
    """Optimisation flags of :func:`compiled` when the caller gives none: ``-O2``, plus ``-march=native`` for
    GCC or Clang on x86-64 Linux.

    ``-march=native`` lets the compiler use this CPU's vector and FMA instructions.  Measured on the vehicle
    (gyro both, rigid tables, AMD EPYC): df/dx 13.5 -> 11.4 us per call, f 1.75 -> 1.62 us, the build time
    unchanged (6.8 s).  The library then runs only on CPUs with those instructions, so
    :func:`compiled` puts this CPU (:func:`cpu_fingerprint`) into the cache hash of such a library.  FMA
    rounds a*b+c once instead of twice: the compiled f differs from the SX evaluation in the last bits, as
    before at ~1e-14.  :func:`compile_shared` and :func:`export_c`'s sources stay portable (``-O2``).
    """
    import platform

    name = Path(cc).name
    gnu_like = name in ("cc", "gcc", "clang") or name.startswith(("gcc-", "clang-"))
    if gnu_like and platform.system() == "Linux" and platform.machine() in ("x86_64", "AMD64"):
        return ("-O2", "-march=native")
    return ("-O2",)


_CPU_FINGERPRINT: str | None = None


def cpu_fingerprint() -> str:
    """A short hash of this CPU's model and instruction-set flags (``/proc/cpuinfo``; else ``platform``)."""
    global _CPU_FINGERPRINT
    if _CPU_FINGERPRINT is None:
        import platform

        try:
            lines = Path("/proc/cpuinfo").read_text(errors="replace").splitlines()
            wanted = [ln for ln in lines if ln.split(":")[0].strip() in ("vendor_id", "model name", "flags",
                                                                          "Features", "CPU part")]
            text = "\n".join(dict.fromkeys(wanted))  # one of each: every core lists the same
        except OSError:
            text = ""
        text = text or f"{platform.machine()}|{platform.processor()}"
        _CPU_FINGERPRINT = hashlib.sha256(text.encode()).hexdigest()[:16]
    return _CPU_FINGERPRINT


def _native(flags: Sequence[str]) -> bool:
    return any(f.startswith(("-march=native", "-mcpu=native", "-mtune=native")) for f in flags)


def compile_command(c_file: str | os.PathLike, out_so: str | os.PathLike, cc: str = "cc",
                    flags: Sequence[str] = ("-O2",)) -> list[str]:
    """The compiler command line :func:`compile_shared` runs (argv list)."""
    return [cc, *flags, "-shared", "-fPIC", str(c_file), "-o", str(out_so), "-lm"]


# LC_ALL=C: plain ASCII messages (no typographic quotes) in the one-line error
_COMPILER_ENV = {**os.environ, "LC_ALL": "C"}


def _raise_on_failure(returncode: int, output: str, cc: str, c_file: Path) -> None:
    """CompileError with the compiler's first error line when ``returncode`` is not 0."""
    if returncode == 0:
        return
    lines = [ln.strip() for ln in output.splitlines() if ln.strip()]
    first = next((ln for ln in lines if re.search(r":\s*(fatal )?error:", ln)),
                 next((ln for ln in lines if "error" in ln.lower()), lines[0] if lines else "no output"))
    raise CompileError(f"{cc} failed (exit {returncode}) compiling {c_file.name}: {first}")


def compile_shared(c_file: str | os.PathLike, out_so: str | os.PathLike, cc: str = "cc",
                   flags: Sequence[str] = ("-O2",)) -> Path:
    """Compile ``c_file`` into the shared library ``out_so`` with the system compiler.

    Runs ``cc -O2 -shared -fPIC c_file -o out_so -lm`` into a temporary name next to
    ``out_so`` and renames it into place, so concurrent builders never see a partial file.

    Raises
    ------
    CompileError
        One line naming the compiler and its first error line, or saying it is missing.
    """
    c_file, out_so = Path(c_file), Path(out_so)
    exe = shutil.which(cc)
    if exe is None:
        raise CompileError(f"C compiler {cc!r} not found on PATH; install one (e.g. gcc) or pass cc=...")
    if not c_file.is_file():
        raise CompileError(f"{cc}: C source {c_file} does not exist")
    out_so.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{out_so.name}.", suffix=".tmp", dir=out_so.parent)
    os.close(fd)
    try:
        proc = subprocess.run(compile_command(c_file, tmp, exe, flags), capture_output=True, text=True,
                              env=_COMPILER_ENV)
        _raise_on_failure(proc.returncode, proc.stderr + proc.stdout, cc, c_file)
        os.chmod(tmp, 0o755)
        os.replace(tmp, out_so)
    finally:
        Path(tmp).unlink(missing_ok=True)
    return out_so


# ---------------------------------------------------------------------------------- backend
def _file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def hash_path_of(so_path: str | os.PathLike) -> Path:
    """The file beside a cached library that holds the SHA-256 (hex) of its bytes."""
    so_path = Path(so_path)
    return so_path.with_name(so_path.name + ".sha256")


def library_verified(so_path: str | os.PathLike) -> bool:
    """True when ``so_path`` exists and its bytes match the SHA-256 recorded beside it."""
    so_path = Path(so_path)
    try:
        recorded = hash_path_of(so_path).read_text(encoding="ascii").strip()
        return so_path.is_file() and recorded == _file_sha256(so_path)
    except (OSError, UnicodeDecodeError):
        return False


def compile_parallel(parts: Sequence[tuple[str | os.PathLike, Sequence[str]]], out_so: str | os.PathLike,
                     cc: str = "cc", jobs: int | None = None) -> Path:
    """Compile several C sources, each with its own flags, at once, and link them into ``out_so``.

    Every ``(c_file, flags)`` of ``parts`` becomes an object ``cc FLAGS -fPIC -c c_file`` in a
    temporary folder, at most ``jobs`` compilers at a time (default: the number of CPUs), so a
    large Jacobian compiles beside the other functions instead of after them; then
    ``cc -shared objects -o out_so -lm`` into a temporary name renamed into place.

    Raises
    ------
    CompileError
        One line naming the compiler and the first error of the first failing source.
    """
    out_so = Path(out_so)
    exe = shutil.which(cc)
    if exe is None:
        raise CompileError(f"C compiler {cc!r} not found on PATH; install one (e.g. gcc) or pass cc=...")
    jobs = max(1, min(int(jobs or os.cpu_count() or 1), len(parts)))
    out_so.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f".{out_so.name}.", dir=out_so.parent) as tmp:
        pending = [(Path(c), list(f), Path(tmp, f"part{i}.o")) for i, (c, f) in enumerate(parts)]
        objects = [str(obj) for *_, obj in pending]
        running: list[tuple[subprocess.Popen, Path]] = []
        failure: tuple[int, str, Path] | None = None
        while pending or running:
            while pending and len(running) < jobs and failure is None:
                c_file, flags, obj = pending.pop(0)
                if not c_file.is_file():
                    raise CompileError(f"{cc}: C source {c_file} does not exist")
                running.append((subprocess.Popen([exe, *flags, "-fPIC", "-c", str(c_file), "-o", str(obj)],
                                                 stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                                 env=_COMPILER_ENV), c_file))
            if not running:
                break
            proc, c_file = running.pop(0)
            output = proc.communicate()[0]
            if proc.returncode != 0 and failure is None:
                failure = (proc.returncode, output, c_file)
        if failure is not None:
            _raise_on_failure(*failure[:2], cc, failure[2])
        link = Path(tmp, "linked.so")
        proc = subprocess.run([exe, "-shared", *objects, "-o", str(link), "-lm"], capture_output=True, text=True,
                              env=_COMPILER_ENV)
        _raise_on_failure(proc.returncode, proc.stderr + proc.stdout, cc, out_so)
        os.chmod(link, 0o755)
        os.replace(link, out_so)
    return out_so


def _build_verified_library(parts: Sequence[tuple[Path, Sequence[str]]], so_path: Path, cc: str,
                            jobs: int | None) -> None:
    """Compile ``parts`` (sources and their flags) to a private name, rename it to ``so_path``, then record its hash.

    Library first, hash second: a crash between the two leaves a library without a
    matching hash, which the next run rebuilds.
    """
    fd, tmp = tempfile.mkstemp(prefix=f".{so_path.name}.", suffix=".build.so", dir=so_path.parent)
    os.close(fd)
    try:
        compile_parallel(parts, tmp, cc=cc, jobs=jobs)
        digest = _file_sha256(Path(tmp))
        os.replace(tmp, so_path)
    finally:
        Path(tmp).unlink(missing_ok=True)
    _atomic_write(hash_path_of(so_path), digest + "\n")


def default_cache_dir() -> Path:
    """``$RAILHUNT_CACHE/compiled`` when the variable is set, else ``~/.cache/railhunt/compiled``."""
    root = os.environ.get("RAILHUNT_CACHE")
    return Path(root) / "compiled" if root else Path.home() / ".cache" / "railhunt" / "compiled"


def compiled(function_or_functions: ca.Function | Mapping[str, ca.Function], key: str,
             cache_dir: str | os.PathLike | None = None, name: str = "railhunt_rhs",
             derivatives: str = "first", cc: str = "cc", flags: Sequence[str] | None = None,
             jacobian: bool = True, role_flags: Mapping[str, Sequence[str]] | None = None,
             jobs: int | None = None, source_hash: bool = True) -> Compiled:
    """Compiled C versions of the rhs (with derivatives) and its Jacobian, cached on disk.

    Every function is generated into a C source of its own (``<stem>.<part>.c`` in the cache:
    ``rhs``, each derivative function, ``jacobian``, each extra role) and the sources are compiled
    at the same time, one per CPU (:func:`compile_parallel`), then linked into one library: the
    wall time is that of the largest function instead of the sum.

    Parameters
    ----------
    function_or_functions : casadi.Function or dict of casadi.Function
        As in :func:`export_c`; the ``"rhs"`` is generated with its derivative functions.
    key : str
        Caller's description of everything that defines the functions (parameter
        values, options).  The cache hash covers ``key``, the CasADi version, the compiler,
        every source and its flags (see ``source_hash``), so any change rebuilds.
    cache_dir : path, optional
        Default :func:`default_cache_dir`.
    name : str
        C name of the rhs (the Jacobian is ``name_jac``).
    derivatives : {"first", "sensitivities", "none"}
        How far the loaded rhs can be differentiated.  ``"first"`` (default): CVODES
        simulation, MX Jacobians and adjoint sensitivities.  ``"sensitivities"``:
        also CVODES forward sensitivities (flow-map Jacobians, monodromy matrices); costs a
        second-order function that dominates the compile time (vehicle at -O2 on 2 cores:
        roughly 0.3 min for "first" and several minutes for "sensitivities").
        With too low a level CasADi raises "Derivatives cannot be calculated for ...".
    cc, flags
        Compiler and the optimisation flags of every function without its own in ``role_flags``
        (default :func:`default_flags`; flags with ``native`` also hash :func:`cpu_fingerprint`).
    jacobian : bool
        Also compile the dense Jacobian ``name_jac`` (role ``"jacobian"``).  A caller that only
        integrates the loaded rhs (CasADi finds ``jac_name`` among the derivatives) passes False
        and saves the second largest function.
    role_flags : mapping role -> flags, optional
        Flags of single functions: ``"rhs"``, ``"jacobian"``, ``"derivatives"`` (every derivative
        function of the rhs) or an extra role.  Measured for the vehicle: the Jacobian at -O1
        compiles in 7 s instead of 16 s but runs 19 % slower (65 vs 54 us), so the default
        keeps -O2 for all.
    jobs : int, optional
        Compilers run at once (default: the number of CPUs).
    source_hash : bool
        True (default): the hash covers the generated C, so any change of the functions
        rebuilds, and every call generates the C (about 0.5 s for the vehicle's f and df/dx).
        False: ``key`` alone stands for the functions, so the caller's key must cover
        everything they depend on (``railhunt.analysis.vehicle_problem`` passes the vehicle's
        content hash: parameters, profiles, options, model source, CasADi version); a cached
        library is then found without generating any code.  The hash always covers this
        module's own source, the CasADi version, the compiler, the parts and their flags.

    Returns
    -------
    Compiled
        Mapping ``{"rhs": Function, "jacobian": Function, ...}`` of ``casadi.external``
        Functions, callable from numpy (``F(x, speed)``) and with MX symbols.
    """
    cache = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    cache.mkdir(parents=True, exist_ok=True)
    given = _normalise(function_or_functions)
    if derivatives not in DERIVATIVE_LEVELS:
        raise ValueError(f"derivatives must be one of {DERIVATIVE_LEVELS}, got {derivatives!r}")
    flags = tuple(default_flags(cc) if flags is None else flags)
    own = dict(role_flags or {})
    extra_roles = [r for r in given if r not in ("rhs", "jacobian")]
    # (part, flags) in generation order; the parts are the C names of the derivative functions
    parts = [("rhs", tuple(own.get("rhs", flags)))]
    parts += [(f"{prefix}{name}", tuple(own.get("derivatives", flags))) for prefix in _TOWER_PREFIXES[derivatives]]
    parts += [("jacobian", tuple(own.get("jacobian", flags)))] if jacobian else []
    parts += [(role, tuple(own.get(role, flags))) for role in extra_roles]
    roles = {"rhs": name, **({"jacobian": f"{name}_jac"} if jacobian else {}),
             **{role: f"{name}_{role}" for role in extra_roles}}
    sources = _part_sources(given, name, derivatives, jacobian, parts) if source_hash else None
    h = hashlib.sha256()
    for text in (key, ca.__version__, cc, name, _CODEGEN_SOURCE_DIGEST, spline_c.generation_tag()):
        h.update(text.encode() + b"\0")
    for part, part_flags in parts:
        source_digest = hashlib.sha256(sources[part].encode()).hexdigest() if sources else ""
        h.update(f"{part}|{' '.join(part_flags)}|{source_digest}".encode() + b"\0")
    if any(_native(part_flags) for _, part_flags in parts):  # built for this CPU only
        h.update(f"cpu|{cpu_fingerprint()}".encode() + b"\0")
    digest = h.hexdigest()[:20]
    stem = f"{name}_{digest}"
    so_path = cache / f"{stem}.so"
    c_files = {part: cache / f"{stem}.{part}.c" for part, _ in parts}
    built = False
    if not library_verified(so_path):
        sources = sources or _part_sources(given, name, derivatives, jacobian, parts)
        for part, c_file in c_files.items():
            if not c_file.is_file() or c_file.read_bytes() != sources[part].encode():
                _atomic_write(c_file, sources[part])
        # the largest first: with two compilers the small ones fill in beside it
        order = sorted(parts, key=lambda item: -len(sources[item[0]]))
        _build_verified_library([(c_files[part], part_flags) for part, part_flags in order], so_path, cc, jobs)
        built = True
    funcs = {role: ca.external(cname, str(so_path)) for role, cname in roles.items()}
    return Compiled(functions=funcs, so_path=so_path, c_file=c_files["rhs"], built=built, digest=digest,
                    c_files=tuple(c_files.values()))


#: names CasADi gives the derivative functions of F per level of :func:`_derivative_tower` (prefix + F's name)
_TOWER_PREFIXES = {"none": (), "first": ("jac_", "fwd1_", "adj1_"), "sensitivities": ("jac_", "fwd1_", "adj1_",
                                                                                        "jac_fwd1_")}
#: what turns Functions into C here: a change of this file changes every library's hash (and so does a change
#: of spline_c.py or of its switch: ``spline_c.generation_tag()`` is hashed beside this)
_CODEGEN_SOURCE_DIGEST = hashlib.sha256(Path(__file__).read_bytes()).hexdigest()


def _part_sources(given: Mapping[str, ca.Function], name: str, derivatives: str, jacobian: bool,
                  parts: Sequence[tuple[str, Sequence[str]]]) -> dict[str, str]:
    """Part -> generated C source (one function each; the rhs with the state-order helpers)."""
    prep = _prepared(dict(given), name, None, False, derivatives, None)
    functions = {"rhs": prep.tower[0], **{fn.name(): fn for fn in prep.tower[1:]}, "jacobian": prep.jacobian,
                 **dict(zip(list(prep.roles)[2:], prep.extra))}
    sources = {part: _generate([functions[part]], f"{name}_{part}")[0] for part, _ in parts}
    sources["rhs"] += _state_name_code(name, prep.state_names)
    return sources


# ---------------------------------------------------------------------------------- serialised Functions
#: first line of a bundle file; bump when the layout below changes
BUNDLE_FORMAT = "railhunt-functions-1"


def save_function_bundle(path: str | os.PathLike, functions: Mapping[str, ca.Function], key: str,
                         meta: Mapping | None = None) -> Path:
    """Store CasADi Functions (``Function.serialize``) and JSON metadata in one verified file.

    Layout: one JSON header line (``BUNDLE_FORMAT``, ``key``, the CasADi version, ``meta``, each
    function's name and length in bytes, the SHA-256 of everything after the header), then the
    serialisations one after the other.  Written to a private name and renamed into place, so
    a reader sees the old file or the complete new one.

    Parameters
    ----------
    path : path of the bundle (its folder is created)
    functions : role -> casadi.Function
    key : the content hash the caller computed for these functions; :func:`load_function_bundle`
        refuses a file stored under another key (e.g. copied over from another vehicle)
    meta : JSON-serialisable data stored beside the functions

    Returns the path.  Afterwards the folder's stored Functions are trimmed to
    :func:`bundle_cache_limit` (:func:`trim_bundles`).
    """
    path = Path(path)
    limit = bundle_cache_limit()
    blobs = [(role, fn.serialize().encode("ascii")) for role, fn in functions.items()]
    payload = b"".join(blob for _, blob in blobs)
    header = {"format": BUNDLE_FORMAT, "key": key, "casadi": ca.__version__, "meta": dict(meta or {}),
              "functions": [[role, len(blob)] for role, blob in blobs],
              "sha256": hashlib.sha256(payload).hexdigest()}
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(json.dumps(header, separators=(",", ":")).encode() + b"\n")
            fh.write(payload)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    if limit is not None:
        trim_bundles(path.parent, limit, keep=path)
    return path


#: MB, default largest total size of the stored Functions (``*.casadi``) in one cache folder
BUNDLE_CACHE_MAX_MB = 2048.0


def bundle_cache_limit() -> int | None:
    """Bytes the stored Functions of a cache folder may take (``$RAILHUNT_CACHE_MAX_MB``, default
    :data:`BUNDLE_CACHE_MAX_MB`); None for no limit (the variable 0 or less)."""
    from railhunt.model.errors import InputError

    text = os.environ.get("RAILHUNT_CACHE_MAX_MB", "").strip()
    try:
        mb = float(text) if text else BUNDLE_CACHE_MAX_MB
    except ValueError:
        raise InputError("RAILHUNT_CACHE_MAX_MB", text, "expected a size in MB (0 or less: no limit)") from None
    return int(mb * 2**20) if mb > 0 else None


def trim_bundles(folder: str | os.PathLike, limit_bytes: int, keep: str | os.PathLike | None = None) -> list[Path]:
    """Delete the least recently used stored Functions (``*.casadi``) of ``folder`` while they take more than
    ``limit_bytes``, down to 80 % of it; never ``keep``.  Returns the deleted paths.

    "Used" is the file's modification time, which :func:`load_function_bundle` renews on every load.  Each
    vehicle (one per parameter set, 5-12 MB) and each Jacobian at its reference state is one file, so a sweep
    over many parameter values would otherwise fill the disk; a deleted one is only built again when needed.
    Only these files go: a compiled library (``.so``) may be mapped by a running process and costs a compile.
    """
    entries = []
    with os.scandir(folder) as it:
        for entry in it:
            if entry.name.endswith(".casadi") and entry.is_file(follow_symlinks=False):
                try:
                    st = entry.stat(follow_symlinks=False)
                except FileNotFoundError:   # deleted meanwhile by another process
                    continue
                entries.append((st.st_mtime, st.st_size, Path(entry.path)))
    total = sum(size for _, size, _ in entries)
    if total <= limit_bytes:
        return []
    keep_path = Path(keep).resolve() if keep is not None else None
    deleted = []
    for _, size, path in sorted(entries, key=lambda e: e[0]):
        if total <= 0.8 * limit_bytes:
            break
        if keep_path is not None and path.resolve() == keep_path:
            continue
        path.unlink(missing_ok=True)
        deleted.append(path)
        total -= size
    return deleted


def load_function_bundle(path: str | os.PathLike, key: str) -> tuple[dict[str, ca.Function], dict] | None:
    """``(functions, meta)`` stored by :func:`save_function_bundle` under ``key``, or None.

    None when the file is missing, unreadable, of another format, key or CasADi version, or
    when its bytes do not match the SHA-256 in its header (truncated, overwritten, flipped):
    the serialisations are handed to CasADi only after that check, since CasADi may crash on
    damaged input instead of raising.
    """
    try:
        data = Path(path).read_bytes()
        end = data.index(b"\n")
        header = json.loads(data[:end])
        payload = data[end + 1:]
        if (header.get("format") != BUNDLE_FORMAT or header.get("key") != key
                or header.get("casadi") != ca.__version__
                or hashlib.sha256(payload).hexdigest() != header.get("sha256")):
            return None
        functions, offset = {}, 0
        for role, size in header["functions"]:
            functions[role] = ca.Function.deserialize(payload[offset:offset + size].decode("ascii"))
            offset += size
        if offset != len(payload):
            return None
        try:
            os.utime(path)  # used now: trim_bundles deletes the least recently used first
        except OSError:     # a read-only cache
            pass
        return functions, header["meta"]
    except (OSError, ValueError, KeyError, TypeError, RuntimeError, UnicodeDecodeError):
        return None


# ---------------------------------------------------------------------------------- ctypes
_REAL_P = ctypes.POINTER(ctypes.c_double)


class CFunction:
    """One generated function of a shared library, called directly through ctypes.

    Reads the sizes from the library's ``NAME_n_in``/``NAME_sparsity_*``/``NAME_work``
    helpers and preallocates every buffer once, so :meth:`call` costs one C call.
    Assumes ``casadi_real`` = double and ``casadi_int`` = long long (CasADi's defaults).

    Parameters
    ----------
    so_path : path
        Shared library built from an exported C file.
    name : str
        C name of the function, e.g. ``CExport.functions["rhs"]``.

    Attributes
    ----------
    inputs, outputs : list of numpy arrays
        Non-zeros of each input / output (column-major); write inputs in place, then :meth:`call`.
    """

    def __init__(self, so_path: str | os.PathLike, name: str) -> None:
        self.lib = ctypes.CDLL(str(Path(so_path).resolve()))
        self.name = name
        cint = ctypes.c_longlong
        sym = lambda suffix, restype, argtypes: self._fn(name + suffix, restype, argtypes)  # noqa: E731
        n_in = sym("_n_in", cint, [])()
        n_out = sym("_n_out", cint, [])()
        sp_in = sym("_sparsity_in", ctypes.POINTER(cint), [cint])
        sp_out = sym("_sparsity_out", ctypes.POINTER(cint), [cint])
        self.shape_in = [self._shape(sp_in(i)) for i in range(n_in)]
        self.shape_out = [self._shape(sp_out(i)) for i in range(n_out)]
        work = sym("_work", ctypes.c_int, [ctypes.POINTER(cint)] * 4)
        sz = [cint() for _ in range(4)]
        if work(*[ctypes.byref(v) for v in sz]) != 0:
            raise RuntimeError(f"{name}_work failed")
        sz_arg, sz_res, sz_iw, sz_w = (v.value for v in sz)
        self.inputs = [np.zeros(nnz) for _, nnz in self.shape_in]
        self.outputs = [np.zeros(nnz) for _, nnz in self.shape_out]
        self._iw = np.zeros(max(sz_iw, 1), dtype=np.int64)
        self._w = np.zeros(max(sz_w, 1))
        self._arg = (_REAL_P * max(sz_arg, 1))(*[a.ctypes.data_as(_REAL_P) for a in self.inputs])
        self._res = (_REAL_P * max(sz_res, 1))(*[r.ctypes.data_as(_REAL_P) for r in self.outputs])
        self._f = sym("", ctypes.c_int, [ctypes.POINTER(_REAL_P), ctypes.POINTER(_REAL_P),
                                         ctypes.POINTER(cint), _REAL_P, ctypes.c_int])
        self._iw_p = self._iw.ctypes.data_as(ctypes.POINTER(cint))
        self._w_p = self._w.ctypes.data_as(_REAL_P)
        # CasADi's generated functions need checkout/release only when they keep memory;
        # the default (no memory) accepts mem = 0
        self._mem = 0

    def _fn(self, cname: str, restype, argtypes):
        try:
            f = getattr(self.lib, cname)
        except AttributeError as err:
            raise RuntimeError(f"symbol {cname!r} not found in {self.lib._name}") from err
        f.restype, f.argtypes = restype, argtypes
        return f

    @staticmethod
    def _shape(sp) -> tuple[tuple[int, int], int]:
        nrow, ncol = int(sp[0]), int(sp[1])
        # CasADi's compressed column format [nrow, ncol, colind[ncol+1], row[nnz]], where
        # colind[0] == 1 (impossible for a real pattern) flags a dense matrix
        nnz = nrow * ncol if sp[2] == 1 else int(sp[2 + ncol])
        return (nrow, ncol), nnz

    def call(self) -> None:
        """Evaluate with the current :attr:`inputs` into :attr:`outputs` (no allocation)."""
        if self._f(self._arg, self._res, self._iw_p, self._w_p, self._mem) != 0:
            raise RuntimeError(f"{self.name} returned an error")

    def __call__(self, *args) -> list[np.ndarray]:
        """Copy ``args`` (non-zeros of each input) in, evaluate, return copies of the outputs."""
        if len(args) != len(self.inputs):
            raise ValueError(f"{self.name} takes {len(self.inputs)} inputs, got {len(args)}")
        for buf, a in zip(self.inputs, args):
            buf[:] = np.asarray(a, dtype=float).reshape(-1, order="F")
        self.call()
        return [r.copy() for r in self.outputs]


# ---------------------------------------------------------------------------------- test system
def synthetic_rhs(n_states: int = 50, n_grid: int = 41) -> ca.Function:
    """A synthetic nonlinear ``(x[n], speed m/s) -> xdot[n]`` with a bspline table, for tests.

    A chain of ``n/2`` unit masses (positions in m, velocities in m/s) with linear and
    cubic coupling springs, a "contact" restoring force from a cubic-bspline table of the
    position (like a contact-geometry table over the lateral shift, |q| <= 10 mm) and
    creep-like damping ``tanh(q' / (eps V)) / V``.  Not a physical model: only its cost
    and structure resemble the vehicle's.
    """
    if n_states < 2 or n_states % 2:
        raise ValueError(f"n_states must be even and >= 2, got {n_states!r}")
    m = n_states // 2
    grid = np.linspace(-0.01, 0.01, n_grid)
    table = ca.interpolant("contact_table", "bspline", [grid], 0.05 * np.tanh(grid / 0.004) + 2.0 * grid ** 3 / 0.01 ** 2)
    x = ca.SX.sym("x", n_states)
    v = ca.SX.sym("speed_ms")
    q, qd = x[:m], x[m:]
    acc = []
    for i in range(m):
        left = q[i - 1] if i > 0 else 0
        right = q[i + 1] if i < m - 1 else 0
        d1, d2 = q[i] - left, q[i] - right
        spring = -4e3 * (d1 + d2) - 1e7 * (d1 ** 3 + d2 ** 3)
        contact = -1e5 * table(q[i])
        creep = -2e2 * ca.tanh(qd[i] / (1e-3 * v)) / (1 + 0.01 * v) - 5.0 * qd[i]
        acc.append(spring + contact + creep)
    f = ca.vertcat(qd, ca.vertcat(*acc))
    return ca.Function("synthetic_rhs", [x, v], [f], ["x", "speed_ms"], ["xdot"])
