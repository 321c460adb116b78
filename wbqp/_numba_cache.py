"""numba for the compiled kernels: the decorators, the default switch, the on-disk cache.

Both kernel modules (:mod:`wbqp.hierarchy.kernels`, :mod:`wbqp.model.kernels`) compile
through :func:`jit` and :func:`jit_inner`, read ``WBQP_COMPILED`` through
:func:`compiled_by_default` and ask about their cache through :func:`cache_is_warm`.
"""

from __future__ import annotations

import importlib.util
import os
from collections.abc import Callable
from typing import Any, TypeVar

_F = TypeVar("_F", bound=Callable[..., Any])

CACHED = True
"""Whether the kernels are cached on disk (False when no cache directory is writable)."""


def compiled_by_default() -> bool:
    """Whether the compiled paths are on unless asked: numba, and no ``WBQP_COMPILED=0``."""
    wanted = os.environ.get("WBQP_COMPILED", "1").strip() != "0"
    return wanted and importlib.util.find_spec("numba") is not None


def jit(function: _F, **options: Any) -> _F:
    """``numba.njit(cache=True, nogil=True)``: compiled on first call, cached on disk.

    The cache sits in ``__pycache__`` beside the kernel's file, or numba's user-wide cache
    directory when the package directory is read-only; without any writable location the
    kernel is compiled in every process (:data:`CACHED` False). The identity without numba.
    """
    global CACHED
    try:
        import numba
    except ImportError:  # pragma: no cover - numba is a dependency; kept optional here
        return function
    try:
        return numba.njit(cache=True, nogil=True, **options)(function)
    except RuntimeError:  # pragma: no cover - no writable cache location
        CACHED = False
        return numba.njit(nogil=True, **options)(function)


def jit_inner(function: _F) -> _F:
    """:func:`jit` for a kernel called only by other kernels (never from Python).

    Without the CPython and C wrappers numba would generate for it (the unboxing of every
    argument from Python objects): they are never used and cost compile time.
    """
    return jit(function, no_cpython_wrapper=True, no_cfunc_wrapper=True)


def cache_is_warm(dispatcher: Any) -> bool:
    """Whether numba's on-disk cache holds a compiled version of a ``cache=True`` kernel.

    Reads numba's cache index (its private ``FunctionCache`` API: any failure reads as "not
    warm", which only makes a warm-up print its compile note once too often).
    """
    try:
        return bool(dispatcher._cache._cache_file._load_index())
    except Exception:  # numba internals: a note must never fail a run
        return False
