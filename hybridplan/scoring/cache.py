"""`IdentityCache`: the last few values built from objects, keyed by the objects' identity and by plain values.

Scenes, maps and forecasts are immutable, so identity is a cheap and exact key: the cache holds the
key objects alive, so an id is never reused by another object while its entry lives.
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Callable, Generic, Hashable, TypeVar

V = TypeVar("V")


class IdentityCache(Generic[V]):
    """`get(objects, build, values=())`: the value built for these very objects (and equal values)."""

    def __init__(self, size: int):
        self._items: OrderedDict = OrderedDict()
        self._size = max(1, int(size))

    def get(self, objects: tuple, build: Callable[[], V], values: tuple[Hashable, ...] = ()) -> V:
        key = (*(id(o) for o in objects), *values)
        hit = self._items.get(key)
        if hit is not None and all(a is b for a, b in zip(hit[0], objects)):
            self._items.move_to_end(key)
            return hit[1]
        value = build()
        self._items[key] = (objects, value)
        if len(self._items) > self._size:
            self._items.popitem(last=False)
        return value

    def clear(self) -> None:
        self._items.clear()

    def __len__(self) -> int:
        return len(self._items)
