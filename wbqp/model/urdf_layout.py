"""The URDF's full configuration and the model's: locked joints put back, in URDF order.

A robot's Pinocchio model may have joints locked out of it (``pinocchio.buildReducedModel``:
Alex's neck), and its controller coordinates leave out coupled joints as well
(:mod:`wbqp.model.coupling`). Readers of a run record, a viewer or another tool that loads
the URDF itself want every joint: :class:`UrdfLayout` maps a configuration of the (reduced)
model to the configuration of the model built from the URDF before locking, and back.

"URDF order" is the order of the joints of ``pinocchio.buildModelFromUrdf`` (depth first
from the root link, as every Pinocchio user sees it), each joint's coordinates at its
``idx_q``; a free-flyer root comes first with its 7 coordinates.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from .._validate import as_vector
from ..errors import InvalidInput

FloatArray = np.ndarray
IntArray = np.ndarray


@dataclass(frozen=True)
class UrdfLayout:
    """Where each coordinate of a reduced model sits in the URDF's full configuration.

    Attributes:
        joint_names: The URDF model's moving joints, in URDF order.
        joint_nq: The configuration size of each of them.
        nq: Size of the full configuration (the sum of ``joint_nq``).
        model_indices: For each coordinate of the reduced model, its index in the full
            configuration, shape (model nq,).
        locked_indices: Indices of the locked joints' coordinates in the full configuration.
        locked_values: Their values (what the joints are locked at).
    """

    joint_names: tuple[str, ...]
    joint_nq: tuple[int, ...]
    nq: int
    model_indices: IntArray
    locked_indices: IntArray
    locked_values: FloatArray

    @classmethod
    def identity(cls, model: pin.Model) -> UrdfLayout:
        """The layout of a model with no joint locked (its configuration is the full one)."""
        return cls.of_models(model, model, {})

    @classmethod
    def of_models(
        cls,
        full: pin.Model,
        model: pin.Model,
        locked: Mapping[str, Sequence[float]],
    ) -> UrdfLayout:
        """The layout of ``model``, built from ``full`` by locking the joints ``locked``.

        Args:
            full: The model built from the URDF (before locking).
            model: The model after locking (its joints keep their names and order).
            locked: Each locked joint and the coordinates it is locked at.

        Raises:
            InvalidInput: if a joint of ``model`` is not in ``full``, or a lock value does
                not have its joint's size.
        """
        names = tuple(str(full.names[j]) for j in range(1, int(full.njoints)))
        sizes = tuple(int(full.joints[j].nq) for j in range(1, int(full.njoints)))
        starts = {
            str(full.names[j]): int(full.joints[j].idx_q) for j in range(1, int(full.njoints))
        }
        model_indices = np.empty(int(model.nq), dtype=np.intp)
        for j in range(1, int(model.njoints)):
            name = str(model.names[j])
            if name not in starts:
                raise InvalidInput(f"joint {name!r} of the model is not in the URDF's model")
            first, size = int(model.joints[j].idx_q), int(model.joints[j].nq)
            model_indices[first : first + size] = np.arange(starts[name], starts[name] + size)
        locked_indices: list[int] = []
        locked_values: list[float] = []
        for name, value in locked.items():
            size = sizes[names.index(name)]
            if len(value) != size:
                raise InvalidInput(
                    f"joint {name!r} has {size} coordinates, locked at {len(value)} values"
                )
            locked_indices.extend(range(starts[name], starts[name] + size))
            locked_values.extend(float(v) for v in value)
        return cls(
            joint_names=names,
            joint_nq=sizes,
            nq=int(full.nq),
            model_indices=model_indices,
            locked_indices=np.array(locked_indices, dtype=np.intp),
            locked_values=np.array(locked_values, dtype=float),
        )

    @functools.cached_property
    def is_identity(self) -> bool:
        """Whether the model's configuration is the full one (no joint locked)."""
        return self.locked_indices.size == 0 and bool(
            np.array_equal(self.model_indices, np.arange(self.nq))
        )

    @functools.cached_property
    def locked_joints(self) -> dict[str, tuple[float, ...]]:
        """Each locked joint of the URDF and the coordinates it is locked at (URDF order)."""
        locked = dict(zip(self.locked_indices.tolist(), self.locked_values.tolist()))
        out: dict[str, tuple[float, ...]] = {}
        start = 0
        for name, size in zip(self.joint_names, self.joint_nq):
            if start in locked:
                out[name] = tuple(locked[i] for i in range(start, start + size))
            start += size
        return out

    def full_configuration(self, q_model: ArrayLike) -> FloatArray:
        """The URDF's configuration (nq,) of a reduced-model configuration (model nq,).

        Locked joints take their locked values.

        Raises:
            InvalidInput: if ``q_model`` has the wrong shape or a non-finite entry.
        """
        values = as_vector("q_model", q_model, len(self.model_indices))
        if self.is_identity:
            return values.copy()
        q = np.empty(self.nq)
        q[self.model_indices] = values
        q[self.locked_indices] = self.locked_values
        return q

    def model_configuration(self, q_full: ArrayLike) -> FloatArray:
        """The reduced model's configuration (model nq,) of a URDF configuration (nq,).

        The locked joints' entries are dropped (whatever their values).

        Raises:
            InvalidInput: if ``q_full`` has the wrong shape or a non-finite entry.
        """
        values = as_vector("q_full", q_full, self.nq)
        return values[self.model_indices]
