"""A bounded dict for the module-level caches of built CasADi Functions.

railhunt keeps what is expensive to build per right-hand side (augmented Hopf systems, maps,
flow maps, Jacobians at the reference state) in module-level caches keyed by the Function's
``id()``, each entry holding the Function itself so that the id cannot be reused while it is
cached.  Unbounded, such a cache keeps every right-hand side of a process alive: a sweep that
builds a new vehicle per parameter value grew by about 35 MB per point.  :class:`LRUCache` keeps
at most ``size`` entries and drops the least recently used first.
"""
from __future__ import annotations

from collections import OrderedDict
from typing import Any, Hashable, Iterator

__all__ = ["LRUCache"]


class LRUCache:
    """A dict with at most ``size`` entries; reading or writing an entry makes it the most recent, and a
    write past ``size`` drops the least recently used one.

    Supports ``cache.get(key[, default])``, ``cache[key]``, ``cache[key] = value``, ``key in cache``,
    ``len(cache)``, ``del cache[key]``, ``pop``, ``clear`` and iteration over the keys (oldest first).
    """

    def __init__(self, size: int) -> None:
        if not isinstance(size, int) or size < 1:
            raise ValueError(f"LRUCache size must be an int >= 1, got {size!r}")
        self.size = size
        self._d: OrderedDict[Hashable, Any] = OrderedDict()

    def get(self, key: Hashable, default: Any = None) -> Any:
        if key not in self._d:
            return default
        self._d.move_to_end(key)
        return self._d[key]

    def __getitem__(self, key: Hashable) -> Any:
        value = self._d[key]
        self._d.move_to_end(key)
        return value

    def __setitem__(self, key: Hashable, value: Any) -> None:
        self._d[key] = value
        self._d.move_to_end(key)
        while len(self._d) > self.size:
            self._d.popitem(last=False)

    def put(self, key: Hashable, value: Any) -> None:
        self[key] = value

    def __delitem__(self, key: Hashable) -> None:
        del self._d[key]

    def pop(self, key: Hashable, *default: Any) -> Any:
        return self._d.pop(key, *default)

    def __contains__(self, key: object) -> bool:
        return key in self._d

    def __len__(self) -> int:
        return len(self._d)

    def __iter__(self) -> Iterator[Hashable]:
        return iter(list(self._d))

    def clear(self) -> None:
        self._d.clear()
