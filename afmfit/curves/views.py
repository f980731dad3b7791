"""A live, read-only sequence over a registry's names (what ``--onset`` and the suffixes read)."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from typing import Any


class LiveNames(Sequence):
    """The names `names()` gives now: recomputed on every use, so that entries registered
    later appear (a click Choice built from it at import time sees them)."""

    def __init__(self, names: Callable[[], tuple[str, ...]]):
        self._names = names

    def __getitem__(self, i: Any) -> Any:
        return self._names()[i]

    def __len__(self) -> int:
        return len(self._names())

    def __iter__(self) -> Iterator[str]:
        return iter(self._names())

    def __contains__(self, name: object) -> bool:
        return name in self._names()

    def __repr__(self) -> str:
        return repr(self._names())
