"""numba's on-disk cache, as the compiled kernels' warm-ups ask about it."""

from __future__ import annotations

from typing import Any


def cache_is_warm(dispatcher: Any) -> bool:
    """Whether numba's on-disk cache holds a compiled version of a ``cache=True`` kernel.

    Reads numba's cache index (its private ``FunctionCache`` API: any failure reads as "not
    warm", which only makes a warm-up print its compile note once too often).
    """
    try:
        return bool(dispatcher._cache._cache_file._load_index())
    except Exception:  # numba internals: a note must never fail a run
        return False
