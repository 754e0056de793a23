"""The bounded caches of built Functions: least recently used first, and a long run stays bounded."""
from __future__ import annotations

import casadi as ca
import pytest

from railhunt.continuation import Problem
from railhunt.continuation.lru import LRUCache


def test_the_cache_is_bounded_least_recently_used_first():
    c = LRUCache(2)
    c["a"] = 1
    c.put("b", 2)
    assert c.get("a") == 1  # a is now the most recent
    c["c"] = 3
    assert len(c) == 2 and c.get("b") is None and c["a"] == 1 and c.get("c") == 3
    assert "b" not in c and list(c) == ["a", "c"] and c.get("b", "gone") == "gone"
    assert c.pop("a") == 1 and list(c) == ["c"]
    with pytest.raises(KeyError):
        c["b"]
    with pytest.raises(ValueError, match="size must be an int >= 1"):
        LRUCache(0)


def _stuart_landau(k: int) -> Problem:
    """A Stuart-Landau oscillator of its own right-hand side Function (frequency 1 + k / 100)."""
    x, p = ca.SX.sym("x", 2), ca.SX.sym("p", 1)
    w = 1.0 + k / 100.0
    r2 = x[0] ** 2 + x[1] ** 2
    f = ca.vertcat(p[0] * x[0] - w * x[1] - r2 * x[0], w * x[0] + p[0] * x[1] - r2 * x[1])
    return Problem(ca.Function(f"sl{k}", [x, p], [f]), [0.0, 0.0], [0.0], ["mu"])


def test_many_right_hand_sides_do_not_pile_up_in_the_hopf_caches():
    """A sweep builds a new right-hand side per point; the Functions built for each (augmented Hopf systems,
    their maps) must not keep every one alive (unbounded, the vehicle grew by ~35 MB per point)."""
    from railhunt.continuation import hopf

    for k in range(3 * hopf._FUNCTIONS.size):
        problem = _stuart_landau(k)
        h = hopf.solve_hopf(problem, "mu", [0.01], [0.0, 0.0], 1.0)
        assert h.converged and h.omega == pytest.approx(1.0 + k / 100.0, rel=1e-10)
        assert hopf.first_lyapunov(problem, h) < 0  # supercritical
    assert len(hopf._FUNCTIONS) <= hopf._FUNCTIONS.size
    for cache in (hopf._BUFFERED, hopf._MAPS, hopf._STATE_MAPS):
        assert len(cache) <= cache.size
