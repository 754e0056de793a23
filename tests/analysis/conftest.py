"""Fixtures shared by the analysis tests."""
from __future__ import annotations

import pytest


@pytest.fixture
def private_cache(tmp_path, monkeypatch):
    """An empty disk cache of this test's own (``$RAILHUNT_CACHE``) and an empty in-process vehicle cache;
    yields the folder of the compiled code and serialised vehicles."""
    from railhunt.analysis import vehicle_problem as vp

    monkeypatch.setenv("RAILHUNT_CACHE", str(tmp_path))
    vp.clear_cache()
    yield tmp_path / "compiled"
    vp.clear_cache()
