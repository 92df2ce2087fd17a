"""The one cache shape NIT uses: a few recent entries, the least recently used one dropped first."""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Generic, TypeVar

T = TypeVar("T")


class LRUCache(Generic[T]):
    """Up to ``size`` values by key. ``get(key, make)`` returns the stored value, or calls
    ``make()`` once, stores its result and returns it; a failing ``make`` stores nothing."""

    def __init__(self, size: int):
        if size < 1:
            raise ValueError(f"a cache holds at least one entry, got size {size}")
        self.size = size
        self._items: OrderedDict[Hashable, T] = OrderedDict()

    def get(self, key: Hashable, make: Callable[[], T]) -> T:
        if key in self._items:
            return self[key]
        value = make()
        self.put(key, value)
        return value

    def __getitem__(self, key: Hashable) -> T:
        """The stored value (KeyError where there is none), counted as a use."""
        self._items.move_to_end(key)
        return self._items[key]

    def put(self, key: Hashable, value: T) -> None:
        """Store ``value`` under ``key`` (replacing what was there), as the newest entry."""
        self._items[key] = value
        self._items.move_to_end(key)
        while len(self._items) > self.size:
            self._items.popitem(last=False)

    def clear(self) -> None:
        self._items.clear()

    def __len__(self) -> int:
        return len(self._items)

    def __contains__(self, key: Hashable) -> bool:
        return key in self._items
