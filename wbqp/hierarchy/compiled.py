r"""The compiled path of the cascade (numba kernels, cached on disk): the Python side.

The pure-Python modules stay the reference (:mod:`.cascade`, :mod:`.fast`, :mod:`.linalg`,
:mod:`.search`); the kernels themselves are in :mod:`.kernels` (one module, one on-disk
cache). Two entry points:

* :func:`find_active_set`: the bounded dual active-set search of a level without inequality
  rows of its own (Goldfarb and Idnani, Math. Programming 27, 1983), the compiled
  :func:`.search.find_active_set`: the same working set, the same partial steps, the same
  choice of the most violated row (first index on ties, as ``numpy.argmax``), the same
  Cholesky factor of ``N^T N`` grown by one row when a row joins and refactored when one
  leaves; only the summation order of the dot products differs (loops instead of BLAS).
  The Python cascade (``compiled=True`` when it goes on in Python after a QP) calls it.
* :func:`.kernels.cascade_kernel`, called by :class:`~wbqp.hierarchy.HierarchySolver`: a
  whole tick's cascade in one call (every level's factorisations, closed forms, KKT checks,
  null-space and binding-row updates, the final step, the violations), the same algorithm
  as the lean pure path. The stored active sets of the levels live in a :class:`SetMemory`
  (arrays the kernel updates); when a level needs a QP, the kernel stops before it and the
  cascade goes on in Python from there (:meth:`SetMemory.load` / :meth:`SetMemory.save`
  hand the sets over).

numba is optional: :data:`AVAILABLE` says whether it is installed; the kernels are
compiled on first use (``cache=True``: later processes load them from ``__pycache__``).
"""

from __future__ import annotations

import sys
import time
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .. import _numba_cache
from . import kernels
from .active_set import ActiveSet
from .fast import InForce
from .search import _least_distance

if TYPE_CHECKING:  # pragma: no cover
    from .cascade import HierarchySolver

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

AVAILABLE = kernels.numba is not None
"""Whether numba is installed (the compiled path can be switched on)."""

CACHED = _numba_cache.CACHED
"""Whether the kernels are cached on disk (False when no cache directory is writable: numba
then compiles them in every process; ``NUMBA_CACHE_DIR`` chooses another directory)."""
_warm = False
WARM_UP_SECONDS = 0.0
"""How long this process's :func:`warm_up` took (compiling, or loading from the cache)."""


COMPILE_NOTE = (
    "wbqp: compiling the hierarchy's numba kernels, once per install (about a minute; later "
    "processes load them from the cache in about 0.5 s; WBQP_COMPILED=0 runs the pure-Python "
    "path instead)"
)
"""Printed to stderr before a compile that the on-disk cache will not spare."""


def cache_is_warm() -> bool:
    """Whether the on-disk cache holds the cascade kernel compiled from its current source.

    Reads numba's cache index (its private ``FunctionCache`` API: any failure reads as
    "not warm", which only prints :data:`COMPILE_NOTE` once too often).
    """
    return _numba_cache.cache_is_warm(kernels.cascade_kernel)


def warm_up() -> float:
    """Compile (or load from the on-disk cache) every kernel once per process.

    :class:`~wbqp.hierarchy.HierarchySolver` calls it when it is built with the compiled
    path, so that no solve pays for it. Returns the seconds it took (0 when already done).
    """
    global _warm, WARM_UP_SECONDS
    if _warm:
        return 0.0
    _warm = True
    if not cache_is_warm():
        print(COMPILE_NOTE, file=sys.stderr, flush=True)
    start = time.perf_counter()
    U = np.eye(2)
    bounds = np.array([1.0, -np.inf])
    up = np.array([np.inf, np.inf])
    work = np.zeros(2, dtype=np.int64)
    sides = np.zeros(2, dtype=np.int64)
    kernels.search_kernel(U, np.zeros(2), bounds, up, bounds, up, work, sides, 0, 10)
    # The cascade on a two-variable problem: the argument types of every real call.
    n = 2
    A = np.array([[1.0, 0.0], [0.0, 1.0]])
    memory = SetMemory()
    memory.ensure(3, 16)
    run_kernel(
        A, np.array([1.0, -np.inf]), np.array([1.0, 0.5]), np.array([0, 1, 2], dtype=np.int64),
        np.eye(n), np.full(n, -2.0), np.full(n, 2.0), np.empty((3, n)), np.empty((3, 2)),
        np.empty((2, 3)), memory, 1e-9, 1e-9, 1e-9 + 1e-10, 4, True,
    )  # fmt: skip
    WARM_UP_SECONDS = time.perf_counter() - start
    return WARM_UP_SECONDS


class KernelResult:
    """What :func:`run_kernel` returns (arrays owned by the caller afterwards).

    Attributes:
        status: :data:`.kernels.DONE`, :data:`.kernels.STOPPED` or
            :data:`.kernels.NOT_STARTED`.
        level: The level the kernel stopped before (``len(levels)``: the final step).
        x: The solution (done), or ``x`` before ``level``.
        Z: The basis before ``level`` (``n x r``).
        k: Rows in force before ``level`` (in the run buffers).
        feasible: Whether ``x`` is known to meet every row in force.
        closed_form: Levels solved in closed form so far.
        at_origin: ``x`` is still the starting ``x = 0`` (no level moved it).
        violations: Per level, its violation norm at ``x`` (done only).
        hard: Largest violation of a hard row (done only).
    """

    __slots__ = (
        "Z", "at_origin", "closed_form", "feasible", "hard", "k", "level", "status",
        "violations", "x",
    )  # fmt: skip

    def __init__(self, info: IntArray, x: FloatArray, Zt: FloatArray, violations: FloatArray,
                 hard: float) -> None:  # fmt: skip
        self.status = int(info[0])
        self.level = int(info[1])
        r = int(info[2])
        self.Z = Zt[:r].T
        self.k = int(info[3])
        self.feasible = bool(info[4])
        self.closed_form = int(info[5])
        self.at_origin = bool(info[6])
        self.x = x
        self.violations = violations
        self.hard = hard


def run_kernel(
    A: FloatArray,
    lower: FloatArray,
    upper: FloatArray,
    starts: IntArray,
    HA: FloatArray,
    hard_lower: FloatArray,
    hard_upper: FloatArray,
    C: FloatArray,
    LU: FloatArray,
    chk: FloatArray,
    memory: SetMemory,
    sv_tol: float,
    fix: float,
    wide: float,
    steps: int,
    regularize: bool,
) -> KernelResult:
    """One call of :func:`.kernels.cascade_kernel` (argument types fixed: one compilation).

    Args:
        A: The levels' rows stacked, C-contiguous float64.
        lower: Their lower bounds.
        upper: Their upper bounds.
        starts: Level ``j`` has rows ``starts[j]:starts[j + 1]`` (int64).
        HA: The hard rows stacked.
        hard_lower: Their lower bounds.
        hard_upper: Their upper bounds.
        C: The run buffer of the rows in force (written).
        LU: Their widened bounds (written).
        chk: Their check bounds (written).
        memory: The stored active sets (updated).
        sv_tol: Absolute singular-value cutoff.
        fix: Widening of the rows in force.
        wide: Widening of their check bounds.
        steps: Corrections of a stored set.
        regularize: Run the final ``min |x|^2`` step.
    """
    n = A.shape[1]
    x = np.empty(n)
    Zt = np.empty((n, n))
    info = np.zeros(7, dtype=np.int64)
    violations = np.zeros(starts.shape[0] - 1)
    hard = np.zeros(1)
    kernels.cascade_kernel(
        A, lower, upper, starts, HA, hard_lower, hard_upper, C, LU, chk, x, Zt, info,
        violations, hard, memory.arrays, float(sv_tol), float(fix), float(wide), int(steps),
        bool(regularize),
    )  # fmt: skip
    return KernelResult(info, x, Zt, violations, float(hard[0]))


class SetMemory:
    """The stored active sets of a solver's levels, as arrays the kernel reads and updates.

    Per slot (level index; the final step's slot is ``len(levels)``): the set of its last
    solve with its signature ``(r, k, equality rows, inequality rows)``, the set it replaced
    (the older one), and whether the slot's set is moving (:mod:`.cascade`). A set is one
    int64 row ``[n_lower, n_upper, n_below, n_above, lower..., upper..., below...,
    above...]``.
    """

    def __init__(self) -> None:
        self.arrays: tuple[Any, ...] = ()
        self._allocate(0, 4)

    def _allocate(self, slots: int, cap: int) -> None:
        old = self.arrays
        sig_a = np.zeros((slots, 4), dtype=np.int64)
        valid_a = np.zeros(slots, dtype=np.bool_)
        sets_a = np.zeros((slots, cap), dtype=np.int64)
        sig_o = np.zeros((slots, 4), dtype=np.int64)
        valid_o = np.zeros(slots, dtype=np.bool_)
        sets_o = np.zeros((slots, cap), dtype=np.int64)
        unsettled = np.zeros(slots, dtype=np.bool_)
        new = (sig_a, valid_a, sets_a, sig_o, valid_o, sets_o, unsettled)
        for target, source in zip(new, old):
            target[tuple(slice(0, size) for size in source.shape)] = source
        self.arrays = new

    @property
    def slots(self) -> int:
        """Number of slots held."""
        return int(self.arrays[1].shape[0])

    @property
    def capacity(self) -> int:
        """Length of a set row."""
        return int(self.arrays[2].shape[1])

    def ensure(self, slots: int, cap: int) -> None:
        """Grow to at least ``slots`` slots and sets of ``cap`` entries (keeping the sets)."""
        if slots > self.slots or cap > self.capacity:
            self._allocate(max(slots, self.slots), max(cap, self.capacity))

    def clear(self) -> None:
        """Forget every set."""
        for array in self.arrays:
            array[...] = 0

    @staticmethod
    def _to_set(row: IntArray) -> ActiveSet:
        counts = row[:4].tolist()
        parts = []
        start = 4
        for count in counts:
            parts.append(row[start : start + count].astype(np.intp))
            start += count
        return ActiveSet(*parts)

    def _from_set(self, guess: ActiveSet) -> IntArray:
        parts = (guess.lower, guess.upper, guess.below, guess.above)
        sizes = [p.size for p in parts]
        need = 4 + sum(sizes)
        if need > self.capacity:
            self._allocate(self.slots, need)
        row = np.zeros(self.capacity, dtype=np.int64)
        row[:4] = sizes
        if need > 4:
            row[4:need] = np.concatenate(parts)
        return row

    def load(self, solver: HierarchySolver, first: int) -> None:
        """Hand the sets of slots ``first..`` to the solver's Python path (its dicts)."""
        sig_a, valid_a, sets_a, sig_o, valid_o, sets_o, unsettled = self.arrays
        for store in (solver._active_sets, solver._older_sets, solver._unsettled):
            for slot in [s for s in store if s >= first]:
                del store[slot]
        for slot in range(first, self.slots):
            if valid_a[slot]:
                signature = tuple(sig_a[slot].tolist())
                solver._active_sets[slot] = (signature, self._to_set(sets_a[slot]))
            if valid_o[slot]:
                signature = tuple(sig_o[slot].tolist())
                solver._older_sets[slot] = (signature, self._to_set(sets_o[slot]))
            if unsettled[slot]:
                solver._unsettled[slot] = True

    def save(self, solver: HierarchySolver, first: int) -> None:
        """Take the sets of slots ``first..`` back from the solver's dicts (then cleared)."""
        top = max([first - 1, *solver._active_sets, *solver._older_sets, *solver._unsettled])
        self.ensure(top + 1, self.capacity)
        stores = (
            (solver._active_sets, 0),
            (solver._older_sets, 3),
        )
        for store, offset in stores:
            sig, valid, sets = self.arrays[offset : offset + 3]
            valid[first:] = False
            for slot, (signature, guess) in store.items():
                if slot < first:
                    continue
                row = self._from_set(guess)
                sig, valid, sets = self.arrays[offset : offset + 3]  # (grown by _from_set)
                sig[slot] = signature
                sets[slot] = row
                valid[slot] = True
        unsettled = self.arrays[6]
        unsettled[first:] = False
        for slot, moving in solver._unsettled.items():
            if slot >= first:
                unsettled[slot] = bool(moving)
        solver._active_sets.clear()
        solver._older_sets.clear()
        solver._unsettled.clear()


def find_active_set(
    rows: InForce,
    cx0: FloatArray,
    M: FloatArray | None,
    rhs: FloatArray,
    Z: FloatArray,
    warm: ActiveSet | None,
    max_steps: int,
) -> ActiveSet | None:
    """Compiled :func:`.search.find_active_set` (same arguments, same result semantics)."""
    r = Z.shape[1]
    k = rows.C.shape[0]
    if not k or not r:
        return None
    problem = _least_distance(rows, cx0, M, rhs, Z)
    if problem is None:
        return None
    U, c = problem
    hold_lo = rows.LU[:, 0] - cx0
    hold_up = rows.LU[:, 1] - cx0
    check_lo = rows.lower - cx0
    check_up = rows.upper - cx0
    work = np.zeros(k, dtype=np.int64)
    sides = np.zeros(k, dtype=np.int64)
    count = 0
    if warm is not None and warm.size:
        n_lo = warm.lower.size
        count = warm.size
        work[:n_lo] = warm.lower
        work[n_lo:count] = warm.upper
        sides[n_lo:count] = 1
    found = kernels.search_kernel(
        np.ascontiguousarray(U.T),  # (k, r): one layout, one compilation
        np.ascontiguousarray(c),
        hold_lo,
        hold_up,
        check_lo,
        check_up,
        work,
        sides,
        count,
        max_steps,
    )
    if found < 0:
        return None
    held = work[:found]
    at = sides[:found]
    return ActiveSet(np.sort(held[at == 0]).astype(np.intp), np.sort(held[at == 1]).astype(np.intp))
