"""On-disk caches verified before use (issue 13, items 4 and 11).

* A truncated compiled library in ``~/.cache/railhunt/compiled`` crashed every later run
  with SIGBUS (exit 135) and was never rebuilt.  The loads run in a subprocess so that the
  old behaviour fails the test instead of killing pytest.
* A contact-table cache file replaced by another profile pair's (valid) table was used.
"""
from __future__ import annotations

import shutil
import subprocess
import sys

import numpy as np
import pytest

from railhunt.model import contact
from railhunt.model.codegen import hash_path_of, library_verified, synthetic_rhs
from railhunt.model.contact import cached_contact_table, contact_table_key
from railhunt.model.contact_geometry import build_contact_table
from railhunt.model.params import with_params

needs_cc = pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler 'cc' on PATH")

_LOAD = ("import sys; from railhunt.model.codegen import compiled, synthetic_rhs; "
         "c = compiled(synthetic_rhs(4, 11), 'integrity', cache_dir=sys.argv[1], derivatives='none'); "
         "print(c.built, float(c['rhs']([0.001, 0, 0, 0.01], 30.0)[2]))")


def _load_in_subprocess(cache) -> tuple[bool, float]:
    proc = subprocess.run([sys.executable, "-c", _LOAD, str(cache)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, f"exit {proc.returncode}: {proc.stderr[-500:]}"
    built, value = proc.stdout.split()
    return built == "True", float(value)


@needs_cc
@pytest.mark.parametrize("damage", ["truncate", "flip a byte", "remove the hash"])
def test_damaged_compiled_library_is_rebuilt_not_loaded(tmp_path, damage):
    # built in a subprocess too: damaging a library this process has mapped would crash it
    built, _ = _load_in_subprocess(tmp_path)
    [so] = tmp_path.glob("*.so")
    assert built and library_verified(so)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]      # no temp files left
    data = so.read_bytes()
    if damage == "truncate":           # what a full disk or a killed copy leaves
        so.write_bytes(data[: len(data) // 2])
    elif damage == "flip a byte":
        middle = len(data) // 2
        so.write_bytes(data[:middle] + bytes([data[middle] ^ 0xFF]) + data[middle + 1:])
    else:                              # a library from before the hashes, or a crash before the hash was written
        hash_path_of(so).unlink()
    assert not library_verified(so)
    expected = float(synthetic_rhs(4, 11)([0.001, 0, 0, 0.01], 30.0)[2])
    built, value = _load_in_subprocess(tmp_path)
    assert built and value == pytest.approx(expected, rel=1e-12)
    assert library_verified(so) and so.read_bytes() == data    # the compiler is deterministic here
    assert _load_in_subprocess(tmp_path) == (False, pytest.approx(expected, rel=1e-12))   # and reused


def test_contact_cache_file_of_another_profile_is_detected(params, tmp_path, monkeypatch):
    monkeypatch.setattr(contact, "_TABLE_MEMO", {})
    s1002 = with_params(params, {"wheel_profile": "profiles/s1002_wheel.csv", "flange_back": 1.360})
    _, source = cached_contact_table(params, tmp_path)
    assert source == "built"
    cached_contact_table(s1002, tmp_path)
    lma_file = tmp_path / f"{contact_table_key(params)}.npz"
    s1002_file = tmp_path / f"{contact_table_key(s1002)}.npz"
    shutil.copyfile(s1002_file, lma_file)             # a valid table, of the wrong profile pair
    monkeypatch.setattr(contact, "_TABLE_MEMO", {})
    table, source = cached_contact_table(params, tmp_path)
    assert source == "built"
    reference = build_contact_table(params)
    np.testing.assert_array_equal(table.r_L, reference.r_L)
    # the rebuilt file is the right one again, and is then trusted
    monkeypatch.setattr(contact, "_TABLE_MEMO", {})
    table, source = cached_contact_table(params, tmp_path)
    assert source == "disk"
    np.testing.assert_array_equal(table.delta_L, reference.delta_L)


def _bundle(tmp_path):
    from railhunt.model.codegen import save_function_bundle

    f = synthetic_rhs(4, 11)
    path = save_function_bundle(tmp_path / "f.casadi", {"rhs": f}, "key-a", {"n": 4})
    return f, path


def test_function_bundle_round_trip(tmp_path):
    from railhunt.model.codegen import load_function_bundle

    f, path = _bundle(tmp_path)
    functions, meta = load_function_bundle(path, "key-a")
    assert meta == {"n": 4} and functions["rhs"].name() == f.name()
    x = [0.001, -0.002, 0.01, 0.03]
    assert float(functions["rhs"](x, 30.0)[2]) == float(f(x, 30.0)[2])
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]      # no temp files left


@pytest.mark.parametrize("damage", ["truncate", "flip a byte", "another key", "empty", "missing"])
def test_damaged_function_bundle_is_refused(tmp_path, damage):
    from railhunt.model.codegen import load_function_bundle

    _, path = _bundle(tmp_path)
    data = path.read_bytes()
    key = "key-a"
    if damage == "truncate":
        path.write_bytes(data[: len(data) - 100])
    elif damage == "flip a byte":
        middle = len(data) // 2
        path.write_bytes(data[:middle] + bytes([data[middle] ^ 0x01]) + data[middle + 1:])
    elif damage == "another key":     # a valid bundle, stored for other functions
        key = "key-b"
    elif damage == "empty":
        path.write_bytes(b"")
    else:
        path.unlink()
    assert load_function_bundle(path, key) is None


def test_stored_functions_are_trimmed_least_recently_used_first(tmp_path, monkeypatch):
    """A sweep stores one vehicle per parameter set (5-12 MB each): past RAILHUNT_CACHE_MAX_MB the least
    recently stored or loaded ones go, down to 80 % of the limit, never the one just written; compiled
    libraries and other files stay."""
    import os

    from railhunt.model.codegen import load_function_bundle, save_function_bundle
    from railhunt.model.errors import InputError

    f = synthetic_rhs(4, 11)
    size = len(save_function_bundle(tmp_path / "probe.casadi", {"rhs": f}, "k").read_bytes())
    (tmp_path / "probe.casadi").unlink()
    (tmp_path / "library.so").write_bytes(b"x" * (10 * size))   # not a stored Function: never trimmed
    monkeypatch.setenv("RAILHUNT_CACHE_MAX_MB", str(4.5 * size / 2**20))   # room for four
    paths = []
    for i in range(4):
        paths.append(save_function_bundle(tmp_path / f"v{i}.casadi", {"rhs": f}, f"k{i}"))
        os.utime(paths[-1], (1000.0 + i, 1000.0 + i))   # stored in this order
    assert load_function_bundle(paths[0], "k0") is not None   # v0 used again: now the most recent
    paths.append(save_function_bundle(tmp_path / "v4.casadi", {"rhs": f}, "k4"))
    left = sorted(p.name for p in tmp_path.glob("*.casadi"))
    # five would exceed the limit: the oldest go until at most 80 % of it (3.6 files) is used
    assert left == ["v0.casadi", "v3.casadi", "v4.casadi"]
    assert (tmp_path / "library.so").exists()
    monkeypatch.setenv("RAILHUNT_CACHE_MAX_MB", "0")    # no limit
    for i in range(5, 8):
        save_function_bundle(tmp_path / f"v{i}.casadi", {"rhs": f}, f"k{i}")
    assert len(list(tmp_path.glob("*.casadi"))) == 6
    monkeypatch.setenv("RAILHUNT_CACHE_MAX_MB", "lots")
    with pytest.raises(InputError, match="RAILHUNT_CACHE_MAX_MB: lots: expected a size in MB"):
        save_function_bundle(tmp_path / "v9.casadi", {"rhs": f}, "k9")
