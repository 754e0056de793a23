"""The one binding of the railway model to the generic numerics: the vehicle as a ``Problem``.

``railhunt.model`` builds the vehicle's CasADi function; ``railhunt.continuation`` works on
any ``Problem``.  :func:`vehicle_problem` is the one place that turns one into the other
(every study gets its vehicle here), with the speed as parameter ``"speed"`` (m/s inside;
km/h at the user interface) followed by the ``symbolic`` vehicle parameters.

Backends
--------
``"sx"``
    The CasADi SX right-hand side (virtual machine; no compiler needed).
``"c"``
    The right-hand side compiled to C and loaded through ``casadi.external`` (faster RK4
    time integration; cached on disk by a hash of parameters and options).
``"fast"``
    The SX problem (for Hopf points, l1, phase conditions, Floquet checks) plus ``f`` and
    its dense ``df/dx`` compiled to C without a derivative tower and called through
    ctypes: :meth:`VehicleSetup.flow` gives the RK4 flow map with exact discrete
    sensitivities (:class:`railhunt.continuation.integrators.CompiledRK4Flow`) that the
    periodic-orbit shooting uses.

Cache
-----
Building the vehicle and compiling the derivatives of the Hopf system costs seconds, a
sweep of 50 speeds well under one, so set-ups are kept in one bounded (least recently
used) cache keyed by (parameters, gyro, build options, symbolic names, backend).  The
values of the symbolic parameters are inputs of the function, not part of it: they are
left out of the key, and a hit with other values returns the same function with other
reference values (``problem.p0``), so one build (and one compilation) serves a whole table.

Disk cache (warm starts)
------------------------
A built vehicle's CasADi Functions (``rhs_p``, ``outputs`` and the contact geometry) are
serialised into ``railhunt.model.codegen.default_cache_dir()`` (beside the compiled C) as
``railhunt_vehicle_<hash>.casadi``, so a new process restores them in tens of milliseconds
instead of building the contact tables and the equations (seconds).  The hash
(:func:`vehicle_cache_key`) covers every parameter value except the symbolic ones, the
profile files' bytes, the gyro case, symbolic names and build options, the bytes of every
source file of ``railhunt.model``, of the contact data files and of this module, the CasADi
version and ``_VEHICLE_FORMAT``: any change builds again.  A damaged or foreign file fails its SHA-256
(or key) check and is rebuilt and overwritten, never loaded.  A restored vehicle's contact
model is the stored one without its raw table (``contact.table`` is None, as for the
conical contact); :func:`contact_for` gives the full model.
"""
from __future__ import annotations

import hashlib
import json
import time
import warnings
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from railhunt.continuation.integrators import CompiledRK4Flow, IntegratorSettings
from railhunt.continuation.problem import Problem
from railhunt.continuation.lru import LRUCache
from railhunt.model.errors import InputError
from railhunt.model.params import Params, load_params
from railhunt.model.units import kmh_to_ms

__all__ = ["VehicleSetup", "vehicle_problem", "contact_for", "clear_cache", "vehicle_cache_key", "BACKENDS",
           "GYRO_OPTIONS", "MAX_SETUPS"]

BACKENDS = ("sx", "c", "fast")
GYRO_OPTIONS = ("none", "x", "z", "both")
#: set-ups kept (a long sweep must not keep every vehicle it built)
MAX_SETUPS = 8
_MAX_CONTACTS = 4


_SETUPS = LRUCache(MAX_SETUPS)
_CONTACTS = LRUCache(_MAX_CONTACTS)

#: vehicle fields the contact model reads (besides the contact, conical and track sections)
_CONTACT_VEHICLE_FIELDS = ("R_0", "d_0", "W")


def contact_for(params: Params):
    """The contact model for ``params`` (built once per process for equal contact data)."""
    from railhunt.model.contact import build_contact_model

    d = {"contact": asdict(params.contact), "conical": asdict(params.conical), "track": asdict(params.track),
         "vehicle": {k: getattr(params.vehicle, k) for k in _CONTACT_VEHICLE_FIELDS}, "base": params.base_dir}
    key = json.dumps(d, sort_keys=True, default=str)
    hit = _CONTACTS.get(key)
    if hit is None:
        hit = build_contact_model(params)
        _CONTACTS.put(key, hit)
    return hit


def clear_cache() -> None:
    """Forget every cached set-up and contact model (files compiled on disk stay)."""
    _SETUPS.clear()
    _CONTACTS.clear()
    _BUILT.clear()


@dataclass(frozen=True, eq=False)
class VehicleSetup:
    """A built vehicle and its continuation ``Problem``.

    Attributes
    ----------
    vehicle : railhunt.model.vehicle.Vehicle
    problem : Problem
        Parameters ``(speed m/s, *symbolic)``; states in ``vehicle.state_names`` order (52,).
    params : Params
        The parameters asked for (their symbolic values are ``problem.p0[1:]``).
    gyro : str
    backend : {"sx", "c", "fast"}
    symbolic : tuple of str
    f_c, J_c : CFunction or None
        Compiled ``f(x, p)`` and ``df/dx(x, p)`` (backend "fast" only).
    compile_s : float, s
        Wall time spent building or loading compiled code.
    """

    vehicle: Any
    problem: Problem
    params: Params
    gyro: str
    backend: str
    symbolic: tuple[str, ...] = ()
    f_c: Any = None
    J_c: Any = None
    compile_s: float = 0.0

    def p(self, speed_kmh: float, **values: float) -> np.ndarray:
        """Parameter vector (m,) at ``speed_kmh`` (km/h) with symbolic parameters by name (SI)."""
        return self.problem.params(speed=kmh_to_ms(speed_kmh), **values)

    def index(self, name: str) -> int:
        """State index of ``name`` (e.g. ``"y_w1"``)."""
        return self.problem.state_names.index(name)

    def with_values(self, **values: float) -> "VehicleSetup":
        """The same set-up with other reference values of symbolic parameters (SI)."""
        return replace(self, problem=self.problem.with_params(**values)) if values else self

    def flow(self, steps: int) -> CompiledRK4Flow:
        """The compiled RK4 flow map, ``steps`` steps per call (for ``ShootingSettings(flow=...)``)."""
        if self.f_c is None:
            raise ValueError(f"the compiled flow needs backend='fast', this set-up has backend={self.backend!r}")
        return CompiledRK4Flow(self.problem, IntegratorSettings(method="rk4", steps=int(steps)), self.f_c, self.J_c)


def _compile_key(params: Params, gyro: str, symbolic: tuple[str, ...], build: dict[str, str], contact_key: str,
                 what: str | None) -> str:
    """Text naming a compiled library: parameters, options, the contact's key and the library's role."""
    d = {k: v for k, v in params.as_dict().items() if k not in symbolic}
    key: dict[str, Any] = {"params": d, "gyro": gyro, "symbolic": list(symbolic), **build, "contact": contact_key}
    if what is not None:
        key["what"] = what
    return json.dumps(key, sort_keys=True, default=str)


def vehicle_problem(params: Params | None = None, gyro: str = "both", symbolic: Iterable[str] = (),
                    backend: str = "sx", roll_rate: str = "exact", saturation: str = "she",
                    speed_kmh: float = 300.0, printed: Iterable[str] = ()) -> VehicleSetup:
    """The vehicle as a ``Problem``, built once per process for equal inputs.

    Parameters
    ----------
    params : Params, optional
        Default: the nominal file.  Values of ``symbolic`` parameters become the reference
        values in ``problem.p0``.
    gyro : {"none", "x", "z", "both"}
        Wheelset gyroscopic moments included.
    symbolic : iterable of str
        Vehicle parameters that become continuation parameters after ``speed`` (e.g.
        ``("k_px", "c_sx")``).
    backend : {"sx", "c", "fast"}
        See the module docstring.
    roll_rate, saturation : str
        Passed to :func:`railhunt.model.vehicle.build_vehicle`.
    printed : iterable of str or "a,b" or "all"
        Printed-equation switches (:mod:`railhunt.model.printed`), passed to ``build_vehicle``.
    speed_kmh : float, km/h
        Reference speed stored in ``problem.p0``.

    Returns
    -------
    VehicleSetup
    """
    if gyro not in GYRO_OPTIONS:
        raise InputError("--gyro", gyro, f"expected one of {', '.join(GYRO_OPTIONS)}")
    if backend not in BACKENDS:
        raise InputError("backend", backend, f"expected one of {', '.join(BACKENDS)}")
    params = params if params is not None else load_params()
    symbolic = tuple(symbolic)
    from railhunt.model.printed import parse_printed

    build: dict[str, Any] = {"roll_rate": roll_rate, "saturation": saturation}
    switches = parse_printed(printed)
    if switches:  # absent when off, so that the keys (and compiled files on disk) of the default stay the same
        build["printed"] = list(switches)
    d = {k: v for k, v in params.as_dict().items() if k not in symbolic}
    key = json.dumps({"p": d, "base": params.base_dir, "gyro": gyro, "build": build, "symbolic": list(symbolic),
                      "backend": backend}, sort_keys=True, default=str)
    ref = {k: float(params.get(k)) for k in symbolic}
    p0 = np.concatenate([[kmh_to_ms(speed_kmh)], [ref[k] for k in symbolic]])
    hit = _SETUPS.get(key)
    if hit is not None:
        if np.array_equal(hit.problem.p0, p0):
            return replace(hit, params=params) if hit.params is not params else hit
        return replace(hit, problem=_with_reference(hit.problem, speed=p0[0], **ref), params=params)
    setup = _build(params, gyro, symbolic, backend, build, speed_kmh)
    _SETUPS.put(key, setup)
    return setup


#: the Problem's cached derivative Functions that depend on its rhs alone, not on p0 or x0
_RHS_ONLY_FUNCTIONS = ("symbols", "jac_x_function", "jac_p_function")


def _with_reference(problem: Problem, **values: float) -> Problem:
    """``problem.with_params(**values)`` keeping the derivative Functions it has already built.

    They are functions of ``problem.rhs`` alone, the same for every reference value: a set-up
    reused at other symbolic values (every conicity of a conical study) builds them once
    instead of once per value (about 10 ms each for the vehicle).
    """
    moved = problem.with_params(**values)
    for name in _RHS_ONLY_FUNCTIONS:
        if name in problem.__dict__:  # functools.cached_property keeps its value in the instance dict
            moved.__dict__[name] = problem.__dict__[name]
    return moved


#: bump when what :func:`_store_vehicle` writes changes
_VEHICLE_FORMAT = "vehicle-1"
_CONTACT_CLASSES = {"tables": "TableContactModel", "elastic": "ElasticContactModel", "conical": "ConicalContactModel"}


def _source_digest() -> str:
    """SHA-256 (hex) of every source file of ``railhunt.model``, its contact data files and this module."""
    import railhunt.model as model_package
    from railhunt.model.params import data_path

    h = hashlib.sha256()
    # this module too: it writes and reads the stored layout
    files = (sorted(Path(model_package.__file__).parent.glob("*.py")) + sorted(data_path("contact").glob("*"))
             + [Path(__file__)])
    for path in files:
        h.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


def vehicle_cache_key(params: Params, gyro: str, symbolic: tuple[str, ...], build: dict[str, Any]) -> str:
    """Content hash (hex, 24 characters) naming a vehicle's serialised Functions in the disk cache.

    Covers what :func:`railhunt.model.contact.contact_table_key` covers (the profile files'
    bytes, the table parameters, the solver source) and more: every non-symbolic parameter
    value, the gyro case, the symbolic names, the build options ``build``, the bytes of every
    source file of ``railhunt.model``, of its contact data files and of this module, the CasADi
    version and ``_VEHICLE_FORMAT``.
    """
    import casadi as ca

    d = {k: v for k, v in params.as_dict().items() if k not in symbolic}
    h = hashlib.sha256(json.dumps({"format": _VEHICLE_FORMAT, "casadi": ca.__version__, "params": d, "gyro": gyro,
                                   "symbolic": list(symbolic), "build": build, "source": _source_digest()},
                                  sort_keys=True, default=str).encode())
    for value in (params.contact.wheel_profile, params.contact.rail_profile):
        path = params.resolve_path(value)
        try:
            h.update(b"\0" + path.read_bytes())
        except OSError:  # the contact build will report the missing file
            h.update(b"\0missing " + str(path).encode())
    return h.hexdigest()[:24]


def _vehicle_cache_path(key: str) -> Path:
    from railhunt.model.codegen import default_cache_dir

    return default_cache_dir() / f"railhunt_vehicle_{key}.casadi"


def _store_vehicle(vehicle: Any, key: str) -> None:
    """Serialise the Functions and the small data of a built vehicle (best effort: a full disk only costs speed)."""
    from railhunt.model.codegen import save_function_bundle

    c = vehicle.contact
    meta = {"vehicle": {"roll_rate": vehicle.roll_rate, "saturation": vehicle.saturation,
                        "normal_loads": vehicle.normal_loads, "par_names": list(vehicle.par_names)},
            "contact": {"kind": c.kind, "y_min": c.y_min, "y_max": c.y_max, "N_ref": c.N_ref, "points": list(c.points),
                        "warnings": list(c.warnings), "key": c.cache_key(),
                        "meta": json.loads(json.dumps(c.meta, default=_json_value))}}
    try:
        funcs = {"rhs_p": vehicle.rhs_p, "outputs": vehicle.outputs, "contact": c.function}
        if vehicle.built_jac_x_p is not None:  # stored once built (it is built on first use)
            funcs["jac_x_p"] = vehicle.built_jac_x_p
        save_function_bundle(_vehicle_cache_path(key), funcs, key, meta)
    except OSError:
        pass


def _json_value(obj: Any) -> Any:
    """Numpy arrays and scalars as plain JSON values (anything else as its text)."""
    return obj.tolist() if isinstance(obj, (np.ndarray, np.generic)) else str(obj)


def _restored_vehicle(params: Params, gyro: str, symbolic: tuple[str, ...], key: str) -> Any:
    """The vehicle stored under ``key`` in the disk cache, or None (missing, damaged or foreign file)."""
    from railhunt.model.codegen import load_function_bundle

    stored = load_function_bundle(_vehicle_cache_path(key), key)
    if stored is None:
        return None
    import casadi as ca

    from railhunt.model.vehicle import Vehicle, suspension_elements, symbolic_parameter_names

    funcs, meta = stored
    try:  # a file of another layout under the same key (it should not happen: the key covers this module)
        mv = meta["vehicle"]
        contact = _StoredContact(funcs["contact"], meta["contact"])
        p_nominal = np.array([0.0] + [float(params.get(n)) for n in symbolic])
        rhs_p, outputs = funcs["rhs_p"], funcs["outputs"]
        par_names, roll_rate, saturation = tuple(mv["par_names"]), mv["roll_rate"], mv["saturation"]
        normal_loads = mv["normal_loads"]
    except (KeyError, TypeError, ValueError):
        return None
    xs, vs = ca.SX.sym("x", rhs_p.size1_in(0)), ca.SX.sym("speed_ms")
    rhs = ca.Function("railhunt_rhs", [xs, vs], [rhs_p(xs, ca.vertcat(vs, *p_nominal[1:]))], ["x", "speed_ms"],
                      ["xdot"])
    return Vehicle(rhs=rhs, rhs_p=rhs_p, par_names=par_names, p_nominal=p_nominal, outputs=outputs, params=params,
                   gyro=gyro, roll_rate=roll_rate, saturation=saturation, contact=contact, normal_loads=normal_loads,
                   elements=tuple(suspension_elements({k: params.get(k) for k in symbolic_parameter_names()})),
                   built_jac_x_p=funcs.get("jac_x_p"))


class _StoredContact:
    """A stored contact model, made a :class:`railhunt.model.contact.ContactModel` on first use.

    ``kind``, ``points``, ``y_min``, ``y_max`` (m), ``N_ref`` (N) and :meth:`cache_key` are its own; any
    other attribute (``geometry``, ``evaluate``, ``meta``, ``table`` = None, ...) comes
    from the ContactModel built from the stored Function and data when first asked for, so that a
    warm start that never asks does not import ``railhunt.model.contact`` (0.5-1 s: its Hertz
    module imports ``scipy.optimize``).
    """

    def __init__(self, function: Any, data: dict[str, Any]) -> None:
        missing = {"kind", "points", "y_min", "y_max", "N_ref", "key", "meta", "warnings"} - set(data)
        if missing:
            raise KeyError(f"stored contact without {sorted(missing)}")
        self._function, self._data, self._model = function, data, None
        self.kind, self.points = data["kind"], tuple(data["points"])
        self.y_min, self.y_max, self.N_ref = float(data["y_min"]), float(data["y_max"]), float(data["N_ref"])

    def cache_key(self) -> str:
        """The built model's :meth:`~railhunt.model.contact.ContactModel.cache_key` (names the compiled libraries)."""
        return self._data["key"]

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__") or name in ("_function", "_data", "_model"):
            raise AttributeError(name)
        if self._model is None:
            from railhunt.model import contact as contact_module

            d = self._data
            model = getattr(contact_module, _CONTACT_CLASSES[d["kind"]])(
                y_min=d["y_min"], y_max=d["y_max"], N_ref=d["N_ref"], table=None, function=self._function,
                key_material=b"", meta=d["meta"], warnings_=d["warnings"], points=d["points"])
            model._key = d["key"]  # the built model's key (the compiled libraries on disk are named by it)
            self._model = model
        return getattr(self._model, name)

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(kind={self.kind!r}, y=[{self.y_min * 1e3:g}, {self.y_max * 1e3:g}] mm, "
                f"N_ref={self.N_ref:.6g} N, key={self._data['key']})")


#: vehicles built in this process by their content hash: their chain-rule Jacobian can still be built
_BUILT = LRUCache(_MAX_CONTACTS)


def _vehicle(params: Params, gyro: str, symbolic: tuple[str, ...], build: dict[str, Any],
             need_jacobian: bool = False) -> tuple[Any, str]:
    """The vehicle from the disk cache, else built (and stored), and its content hash.

    ``need_jacobian``: with its chain-rule Jacobian ``jac_x_p`` (the "fast" backend).  A build
    stores the vehicle without it unless it was asked for (it costs about half the build and
    only the compiled backend uses it); a stored vehicle without it is taken from this process's
    builds or built again, and stored again with it.
    """
    from railhunt.model.vehicle import build_vehicle

    key = vehicle_cache_key(params, gyro, symbolic, build)
    vehicle = _restored_vehicle(params, gyro, symbolic, key)
    if vehicle is not None and need_jacobian and vehicle.jac_x_p is None:
        built = _BUILT.get(key)
        vehicle = None
        if built is not None:
            built.jac_x_p  # noqa: B018 -- built now, then stored with the vehicle
            _store_vehicle(built, key)
            vehicle = built if built.params is params else replace(built, params=params)
    if vehicle is None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)  # casadi's numpy-mode notice
            vehicle = build_vehicle(params, gyro=gyro, contact=contact_for(params), symbolic=symbolic, **build)
        if need_jacobian:
            vehicle.jac_x_p  # noqa: B018 -- built before storing, so that the file has it
        _store_vehicle(vehicle, key)
        _BUILT.put(key, vehicle)
    return vehicle, key


def _build(params: Params, gyro: str, symbolic: tuple[str, ...], backend: str, build: dict[str, str],
           speed_kmh: float) -> VehicleSetup:
    vehicle, content = _vehicle(params, gyro, symbolic, build, need_jacobian=backend == "fast")
    rhs = vehicle.rhs_p
    f_c = J_c = None
    t0 = time.perf_counter()
    if backend == "c":
        from railhunt.model.codegen import compiled

        # the vehicle's content hash stands for the functions: a cached library loads without codegen
        key = _compile_key(params, gyro, symbolic, build, vehicle.contact.cache_key(), None) + content
        # only the rhs and the derivatives CasADi looks up (jac_, fwd1_, adj1_): no separate Jacobian
        rhs = compiled({"rhs": vehicle.rhs_p}, key=key, name="railhunt_vehicle", jacobian=False,
                       source_hash=False)["rhs"]
    elif backend == "fast":
        from railhunt.model.codegen import CFunction, compiled

        key = _compile_key(params, gyro, symbolic, build, vehicle.contact.cache_key(), "rhs+jac") + content
        functions = {"rhs": vehicle.rhs_p}
        if vehicle.jac_x_p is not None:  # the chain-rule Jacobian: the same values, several times faster
            functions["jacobian"] = vehicle.jac_x_p
        comp = compiled(functions, key=key, name="railhunt_vehicle_fj", derivatives="none", source_hash=False)
        f_c = CFunction(comp.so_path, "railhunt_vehicle_fj")
        J_c = CFunction(comp.so_path, "railhunt_vehicle_fj_jac")
    compile_s = time.perf_counter() - t0
    problem = Problem(rhs, np.zeros(vehicle.n_states), vehicle.p(kmh_to_ms(speed_kmh)), vehicle.par_names,
                      vehicle.state_names, compiled_rhs=f_c)
    return VehicleSetup(vehicle=vehicle, problem=problem, params=params, gyro=gyro, backend=backend,
                        symbolic=symbolic, f_c=f_c, J_c=J_c, compile_s=compile_s)
