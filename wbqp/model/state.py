"""The configuration of the whole system at one control tick."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np
from numpy.typing import ArrayLike

from .._validate import FloatArray, as_matrix, as_vector
from ..errors import InvalidInput

T = TypeVar("T")


@dataclass
class SystemState:
    """Joint positions, contact variables, pad compressions and the desired object motion.

    Stage 1 works on its own references, so in the controller this holds ``q_d``, ``eta_d``
    and ``dl_d = f_d / k``. One state per control tick (and per Runge-Kutta stage): derived
    kinematic quantities are cached in :attr:`cache` and are never recomputed for it.

    Attributes:
        q: Active joint positions (nq,), URDF joint order (rad).
        eta: Contact variables of every contact of the grasp (N, 5): u, v, theta1-3.
            Entries of inactive contacts are ignored (they may be NaN); the grasp checks
            that those of active contacts are finite.
        compression: Pad compressions ``dl`` (N,) (m).
        object_rotation: Desired object orientation ``R_d`` (3, 3), world frame.
        object_position: Desired object position ``o_d`` (3,) (m).
        object_velocity: Desired object twist ``[v; omega]`` (6,) (m/s, rad/s).
        time: Time of the tick (s).
    """

    q: FloatArray
    eta: FloatArray
    compression: FloatArray
    object_rotation: FloatArray = field(default_factory=lambda: np.eye(3))
    object_position: FloatArray = field(default_factory=lambda: np.zeros(3))
    object_velocity: FloatArray = field(default_factory=lambda: np.zeros(6))
    time: float = 0.0
    cache: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def create(
        cls,
        q: ArrayLike,
        eta: ArrayLike,
        compression: ArrayLike,
        object_rotation: ArrayLike | None = None,
        object_position: ArrayLike | None = None,
        object_velocity: ArrayLike | None = None,
        time: float = 0.0,
    ) -> SystemState:
        """Build a state from array-likes, validating shapes and finiteness.

        Raises:
            InvalidInput: naming the offending argument.
        """
        eta_array = np.asarray(eta, dtype=float)
        if eta_array.ndim != 2 or eta_array.shape[1] != 5:
            raise InvalidInput(f"eta must have shape (N, 5), got {eta_array.shape}")
        n = eta_array.shape[0]
        return cls(
            q=as_vector("q", q),
            eta=eta_array.copy(),
            compression=as_vector("compression", compression, n),
            object_rotation=np.eye(3)
            if object_rotation is None
            else as_matrix("object_rotation", object_rotation, (3, 3)),
            object_position=np.zeros(3)
            if object_position is None
            else as_vector("object_position", object_position, 3),
            object_velocity=np.zeros(6)
            if object_velocity is None
            else as_vector("object_velocity", object_velocity, 6),
            time=float(time),
        )

    def replace(self, **changes: Any) -> SystemState:
        """A copy with some fields replaced and an empty cache."""
        return dataclasses.replace(self, cache={}, **changes)

    def with_object_reference(
        self, rotation: FloatArray, position: FloatArray, velocity: FloatArray
    ) -> SystemState:
        """A copy with a new desired object motion that keeps the object-free cache entries.

        The entries cached with ``object_free=True`` (see :meth:`memo`: the contact kinematics,
        residuals, manipulabilities and finger distances, functions of ``q``, ``eta`` and
        ``compression`` alone) stay valid and are carried over; every other entry is dropped.
        The arrays are used as given (the caller validates them).
        """
        kept = {key: entry for key, entry in self.cache.items() if entry[2]}
        return dataclasses.replace(
            self,
            object_rotation=rotation,
            object_position=position,
            object_velocity=velocity,
            cache=kept,
        )

    def cached(self, key: str, owner: object) -> Any:
        """The value :meth:`memo` holds for ``key`` and ``owner``, or None (computes nothing)."""
        hit = self.cache.get(key)
        return hit[1] if hit is not None and hit[0] is owner else None

    def memo(
        self, key: str, owner: object, compute: Callable[[], T], *, object_free: bool = False
    ) -> T:
        """``compute()`` once per state and ``owner``: the cached value on later calls.

        The value is stored in :attr:`cache` under ``key`` with ``owner`` (a grasp, a robot,
        a constraint): a different owner asking for the same key recomputes and takes the
        entry over, so quantities of one grasp are never served to another.

        Args:
            key: Name of the quantity in the cache.
            owner: The object the value belongs to (compared by identity).
            compute: Computes the value (called at most once per state and owner).
            object_free: The value does not depend on the desired object motion
                (``object_rotation``, ``object_position``, ``object_velocity``), so
                :meth:`with_object_reference` keeps it. Only declare what is true:
                ``tests/control/test_tick_caches.py`` checks every such entry of a tick
                against a fresh computation at a moved reference.
        """
        hit = self.cache.get(key)
        if hit is not None and hit[0] is owner:
            return hit[1]
        value = compute()
        self.cache[key] = (owner, value, object_free)
        return value
