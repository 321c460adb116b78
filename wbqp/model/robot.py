"""The robot: Pinocchio model and data, named fingertip and palm frames, finger chains.

A :class:`Robot` wraps one fixed-base Pinocchio model (possibly a tree: several arms, each
branching into fingers at a palm) and one ``data`` it reuses for every query. Kinematic
queries work on the configuration of the last :meth:`Robot.update` (initially the neutral
configuration); each query also accepts ``q=`` as a shortcut for ``update(q)`` followed by
the query. :meth:`Robot.update` is cheap when called again with an unchanged ``q``.

Conventions: Jacobians are ``LOCAL_WORLD_ALIGNED`` (the velocity of the frame origin and the
angular velocity, both in world coordinates), rows ``[linear (0:3); angular (3:6)]``, columns
in velocity (``v``) order. For the 1-DOF joints of wbqp's robots, ``q`` and ``v`` indices
coincide. Lengths in m, angles in rad.

The extended finger ``i`` of the paper is the chain of all joints supporting fingertip frame
``i`` (arm and finger joints); its positional Jacobian ``J_i`` and manipulability
``w_i = sqrt(det(J_i J_i^T))`` are those of eq. 24.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from itertools import accumulate
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from .._validate import FloatArray, as_vector
from ..errors import (
    InvalidInput,
    UnknownFrame,
    UnknownJoint,
)
from . import kernels
from .coupling import ActuationMap, JointCoupling
from .urdf_layout import UrdfLayout

if TYPE_CHECKING:
    from .collision import ShapeFit
    from .profile import RobotProfile

__all__ = ["Robot"]

IntArray = np.ndarray[Any, np.dtype[np.intp]]

_TWIST_ROWS = 6


@dataclass(frozen=True)
class _RowPlan:
    """Precomputed index arrays for one (frame, rows) Jacobian restriction."""

    chain: IntArray  # v indices of the chain, ascending
    rows: IntArray  # selected rows of the 6-row twist Jacobian
    lin_rows: IntArray  # positions (in `rows`) of linear rows, and their axes 0..2
    lin_axes: IntArray
    ang_rows: IntArray  # positions of angular rows, and their axes 0..2
    ang_axes: IntArray
    lower: IntArray  # (n, n): min(j, k) over chain positions
    upper: IntArray  # (n, n): max(j, k)
    strictly_below: FloatArray  # (n, n): 1 where k < j (column j, derivative k)
    multi_dof_joint: str | None  # a joint of the chain with nv != 1, if any
    partial_sums: FloatArray  # (3n, 2n) 0/1 blocks [[j<k, 0], [0, j>=k], [0, j>k]]
    lin_axes_tuple: tuple[int, ...]
    ang_axes_tuple: tuple[int, ...]
    # a chain with coupled joints: the formulas run on the model's chain columns (the index
    # arrays above are sized for it), then map to the controller's by the chain rule
    model_chain: IntArray | None = None  # model v indices of the chain
    chain_selection: FloatArray | None = None  # S restricted: (model chain, chain)


@dataclass(frozen=True)
class _BatchPlan:
    """Index arrays of several (frame, rows) restrictions evaluated together (same rows)."""

    plans: tuple[_RowPlan, ...]
    tips: tuple[str, ...]
    frame_ids: tuple[int, ...]
    rows: IntArray  # selected rows of the 6-row twist Jacobian (as every plan's)
    columns: tuple[IntArray, ...]  # chain columns of each frame
    finger: IntArray  # (N,) frame index of each batched column
    chain: IntArray  # (N,) v index of each batched column
    indicator: FloatArray  # (N, F) 1 where column c belongs to frame f
    pair_rows: tuple[IntArray, IntArray]  # (r, s), r <= s: the Gram entries computed
    pair_list: tuple[tuple[int, int], ...]
    partial_sums: FloatArray  # (3N, 2N) block-diagonal partial_sums of the frames
    lifted_rows: IntArray  # rows of [E; F] (6, N) that hold A^-1 J
    # a robot with coupled joints: the sums run over the model's chain columns (N_m of
    # them; partial_sums is then (3 N_m, 2 N_m)) and S maps them to the controller's
    starts: IntArray  # (F + 1,) int64: first batched column of each frame (the kernel's)
    chain_int64: IntArray  # chain as int64 (the kernel's)
    rows_int64: IntArray  # rows as int64 (the kernel's)
    model_columns: IntArray | None = None  # (N_m,) model v index of each model column
    model_finger: IntArray | None = None  # (N_m,) frame index of each model column
    selection: FloatArray | None = None  # (N_m, N) block-diagonal S of the chains
    # the coupled kernel's S, one entry per model column (None: a row of S has two)
    model_starts: IntArray | None = None  # (F + 1,) int64: first model column of each frame
    model_columns_int64: IntArray | None = None
    driver: IntArray | None = None  # (N_m,) int64: controller v index of each model column
    ratio: FloatArray | None = None  # (N_m,): its entry of S


class Robot:
    """A fixed-base robot with named fingertip and palm frames.

    Attributes:
        model: The Pinocchio model (read-only by convention).
        data: The Pinocchio data every query reuses (holds the last :meth:`update`).
        collision_model: Collision geometry, if loaded.
        collision_fits: The shape fitted to each mesh of ``collision_model`` that a profile's
            ``[collision]`` section replaced, by geometry name (:mod:`wbqp.model.collision`;
            empty when the meshes are used as they are).
        urdf_path: The description file the model came from, if any.
        name: A label for messages and summaries.
        nq: Dimension of the configuration vector.
        nv: Dimension of the velocity vector.
        joint_names: Names of the moving joints, in configuration order.
        lower_limits: Lower position limits, shape (nq,) [rad or m].
        upper_limits: Upper position limits, shape (nq,) [rad or m].
        velocity_limits: Velocity limits, shape (nv,) [rad/s or m/s].
        fingertips: Fingertip frame names.
        palms: Palm frame names.
        urdf_layout: Where the model's coordinates sit in the URDF's full configuration
            (locked joints put back; :mod:`wbqp.model.urdf_layout`): see
            :meth:`urdf_configuration`.
    """

    def __init__(
        self,
        model: pin.Model,
        fingertips: Sequence[str],
        palms: Sequence[str] = (),
        collision_model: pin.GeometryModel | None = None,
        urdf_path: Path | None = None,
        name: str = "robot",
        *,
        couplings: Sequence[JointCoupling] = (),
        profile: RobotProfile | None = None,
    ):
        """Wrap a Pinocchio model.

        Args:
            model: A Pinocchio model (fixed base, or a free-flyer root).
            fingertips: Names of the fingertip frames (the rigid fingertip points).
            palms: Names of the palm frames (the branch points of the grippers).
            collision_model: Collision geometry matching ``model``, if any.
            urdf_path: The file the model was built from, if any.
            name: A label for messages and summaries.
            couplings: Joint couplings ``q_joint = ratio q_driver + offset``; the coupled
                joints leave the controller's coordinates (see :mod:`wbqp.model.coupling`).
            profile: The robot profile it was loaded with, if any (pad frames, default
                posture; see :mod:`wbqp.model.profile`).

        Raises:
            UnknownFrame: if a fingertip or palm frame is not in the model.
            UnknownJoint: if a coupling names a joint the model does not have.
            InvalidInput: for a coupling of a multi-DOF joint, or a chained coupling.
        """
        self.model = model
        self.data = model.createData()
        self.collision_model = collision_model
        self.collision_fits: dict[str, ShapeFit] = {}
        self.urdf_path = urdf_path
        self.name = name
        self.profile = profile
        self.urdf_layout = UrdfLayout.identity(model)  # the loaders set the locked one
        self.actuation = ActuationMap(model, couplings)
        self.couplings: tuple[JointCoupling, ...] = self.actuation.couplings
        self.nq: int = self.actuation.nq
        self.nv: int = self.actuation.nv
        self.joint_names: list[str] = [str(model.names[j]) for j in self.actuation.joint_ids]
        model_lower, model_upper = _position_limits(model)
        self.lower_limits, self.upper_limits = self.actuation.position_limits(
            model_lower, model_upper
        )
        self.velocity_limits: FloatArray = self.actuation.velocity_limits(
            np.array(model.velocityLimit, dtype=float)
        )
        self._scalar_joints = self._scalar_joint_indices()
        self._joint_selections: dict[int, FloatArray] = {}

        self._frame_ids: dict[str, int] = {}
        for index, frame in enumerate(model.frames):
            self._frame_ids.setdefault(str(frame.name), index)  # first match, as getFrameId
        self._joint_ids: dict[str, int] = {str(model.names[j]): j for j in self.actuation.joint_ids}
        # controller column of each model velocity coordinate (its driver's, if coupled)
        self._v_of_model = np.full(int(model.nv), -1, dtype=np.intp)
        rows, columns = np.nonzero(self.actuation.selection)
        self._v_of_model[rows] = columns

        self.fingertips: tuple[str, ...] = tuple(str(t) for t in fingertips)
        self.palms: tuple[str, ...] = tuple(str(p) for p in palms)
        for frame_name in (*self.fingertips, *self.palms):
            self.frame_id(frame_name)

        self._chains: dict[str, IntArray] = {}
        self._plans: dict[tuple[str, tuple[int, ...]], _RowPlan] = {}
        self._batch_plans: dict[tuple[tuple[str, ...], tuple[int, ...]], _BatchPlan] = {}
        self._masks: FloatArray | None = None
        self._q: FloatArray = np.empty(self.nq)
        self._q_bytes = b""
        self._q_valid = False
        self._frames: dict[int, tuple[FloatArray, FloatArray, FloatArray]] = {}
        self.update(self.neutral())

    # ----------------------------------------------------------------------------- loading

    @classmethod
    def from_urdf(
        cls,
        path: str | Path,
        fingertips: Sequence[str] = (),
        palms: Sequence[str] = (),
        *,
        package_dirs: Sequence[str | Path] = (),
        load_collision: bool = True,
        name: str | None = None,
        free_flyer: bool = False,
        locked_joints: dict[str, float | Sequence[float]] | None = None,
        couplings: Sequence[JointCoupling] | None = None,
        use_mimic: bool = True,
    ) -> Robot:
        """Build a robot from a URDF file (see :mod:`wbqp.model.loading`).

        Args:
            path: The URDF file.
            fingertips: Fingertip frame names (default none).
            palms: Palm frame names.
            package_dirs: Folders that resolve ``package://`` and relative mesh URIs, searched
                before the defaults: the URDF's folder and its ancestors, then
                example-robot-data's ``share`` folder when it is installed.
            load_collision: Also build the collision geometry (reads every collision mesh:
                about 0.7 s for Alex's 44; False for the kinematics only).
            name: Label; defaults to the file's stem.
            free_flyer: Give the model a free-flyer root joint ``root_joint`` (nq 7, nv 6).
            locked_joints: Joints removed from the model (``pinocchio.buildReducedModel``, on
                the collision model too), each with its value: a number for a 1-DOF joint,
                ``[x, y, z, qx, qy, qz, qw]`` for the free flyer (a fixed base there).
            couplings: Joint couplings; each replaces the URDF mimic tag of the same joint.
            use_mimic: Turn the URDF's ``<mimic>`` tags into couplings (tags naming joints
                the model does not have are reported with :func:`warnings.warn` and ignored).

        Raises:
            ModelFileError: if the file is missing or cannot be parsed, or its collision
                meshes cannot be loaded (the message names the file and the reason).
            UnknownFrame: if a fingertip or palm frame is not in the model.
            UnknownJoint: if a locked or coupled joint is not in the model.
            InvalidInput: if a lock value does not fit its joint, or a coupling is invalid.
        """
        from .loading import robot_from_urdf

        robot, _ = robot_from_urdf(
            cls,
            path,
            fingertips,
            palms,
            name=name,
            package_dirs=package_dirs,
            load_collision=load_collision,
            free_flyer=free_flyer,
            locked_joints=locked_joints,
            couplings=couplings,
            use_mimic=use_mimic,
        )
        return robot

    @classmethod
    def load(
        cls,
        name: str,
        *,
        fingertips: Sequence[str] | None = None,
        palms: Sequence[str] | None = None,
        profile: RobotProfile | str | Path | None = "auto",
        load_collision: bool = True,
        free_flyer: bool | None = None,
        locked_joints: dict[str, float | Sequence[float]] | None = None,
        couplings: Sequence[JointCoupling] | None = None,
        package_dirs: Sequence[str | Path] = (),
    ) -> Robot:
        """Load a robot by name: a bundled profile, else an example-robot-data URDF.

        A bundled profile ``robots/<name>.toml`` (``planar_bimanual``, ``alex_psyonic_hands``;
        see :mod:`wbqp.model.profile`) gives the description file, fingertips and their pad
        frames, palms, couplings, locked joints, free flyer and default posture; the profile
        is kept as ``robot.profile``. Any other name is an example-robot-data URDF stem
        (``ur5_robot`` or ``ur5``, ``panda``, ``talos_reduced``; ``wbqp robots`` lists them),
        loaded bare (``robot.profile`` None). Each argument left None takes the profile's
        value; given, it replaces it.

        Args:
            name: Robot name.
            fingertips: Fingertip frame names (default: the profile's, else none).
            palms: Palm frame names (default: the profile's, else none).
            profile: ``"auto"`` (the bundled profile ``name`` if there is one), a
                :class:`~wbqp.model.profile.RobotProfile`, a bundled profile's name or a
                profile file, or None for the bare URDF (``Robot.load("alex_psyonic_hands",
                profile=None)`` is the 39-joint model without couplings or locks).
            load_collision: Also build the collision geometry (about 0.7 s for Alex).
            free_flyer: Give the model a free-flyer root joint.
            locked_joints: Joints to lock, as in :meth:`from_urdf`.
            couplings: Joint couplings, as in :meth:`from_urdf`.
            package_dirs: Extra folders that resolve mesh URIs.

        Raises:
            UnknownRobot: if the name is neither a bundled profile nor an example-robot-data
                robot (the message lists both; it says when example-robot-data is missing).
            ProfileError: if the profile is malformed or names what the model does not have.
            ModelFileError: if the description file or its meshes cannot be loaded.
        """
        from .loading import load_robot

        robot, _ = load_robot(
            cls,
            name,
            profile=profile,
            fingertips=fingertips,
            palms=palms,
            load_collision=load_collision,
            free_flyer=free_flyer,
            locked_joints=locked_joints,
            couplings=couplings,
            package_dirs=package_dirs,
        )
        return robot

    # ------------------------------------------------------------------------------- names

    def frame_id(self, name: str) -> int:
        """Index of a frame in ``model.frames``.

        Raises:
            UnknownFrame: if there is no such frame (lists the known frames).
        """
        try:
            return self._frame_ids[name]
        except (KeyError, TypeError):
            raise UnknownFrame(name, self._frame_ids) from None

    def joint_index(self, name: str) -> int:
        """Index of a controller joint's (first) coordinate in ``v``.

        Raises:
            UnknownJoint: if there is no such joint among the controller's (a coupled joint
                is not one: its driver is; the message lists the known joints).
        """
        try:
            joint_id = self._joint_ids[name]
        except (KeyError, TypeError):
            raise UnknownJoint(name, self.joint_names) from None
        return int(self._v_of_model[int(self.model.joints[joint_id].idx_v)])

    def joint_q_index(self, name: str) -> int:
        """Index of a controller joint's (first) coordinate in ``q``.

        Raises:
            UnknownJoint: as :meth:`joint_index`.
        """
        index = self.joint_index(name)
        position = int(np.searchsorted(self._scalar_joints[1], index))
        if position < self._scalar_joints[1].size and self._scalar_joints[1][position] == index:
            return int(self._scalar_joints[0][position])
        joint_id = self._joint_ids[name]
        return self._q_offset_of_joint(joint_id)

    @property
    def scalar_joints(self) -> tuple[IntArray, IntArray]:
        """``(q indices, v indices)`` of the controller's 1-DOF joints (``nq = nv = 1``).

        These are the joints that have position limits and a posture; a free-flyer root (or
        another multi-coordinate joint) is not among them. Read-only arrays.
        """
        return self._scalar_joints

    def joint_selection(self, columns: int) -> FloatArray:
        """``[I 0]`` on the 1-DOF joints: (k, columns), row i is 1 at the i-th one's column.

        The rows of the joint limits and the posture over ``q~`` (``columns >= nv``); one
        read-only array per width, made once.
        """
        matrix = self._joint_selections.get(columns)
        if matrix is None:
            if columns < self.nv:
                raise InvalidInput(f"columns must be >= nv = {self.nv}, got {columns}")
            v_indices = self._scalar_joints[1]
            matrix = np.zeros((v_indices.size, columns))
            matrix[np.arange(v_indices.size), v_indices] = 1.0
            matrix.setflags(write=False)
            self._joint_selections[columns] = matrix
        return matrix

    @property
    def has_floating_base(self) -> bool:
        """Whether the root joint is a free flyer (``nq = 7``, ``nv = 6``)."""
        return (
            int(self.model.njoints) > 1
            and self.model.joints[1].shortname() == "JointModelFreeFlyer"
        )

    def _q_offset_of_joint(self, joint_id: int) -> int:
        offset = 0
        for j in self.actuation.joint_ids:
            if j == joint_id:
                return offset
            offset += int(self.model.joints[j].nq)
        raise UnknownJoint(str(self.model.names[joint_id]), self.joint_names)

    def _scalar_joint_indices(self) -> tuple[IntArray, IntArray]:
        q_indices: list[int] = []
        v_indices: list[int] = []
        iq = iv = 0
        for j in self.actuation.joint_ids:
            joint = self.model.joints[j]
            if int(joint.nq) == 1 and int(joint.nv) == 1:
                q_indices.append(iq)
                v_indices.append(iv)
            iq += int(joint.nq)
            iv += int(joint.nv)
        q_array = np.array(q_indices, dtype=np.intp)
        v_array = np.array(v_indices, dtype=np.intp)
        q_array.setflags(write=False)
        v_array.setflags(write=False)
        return q_array, v_array

    def chain_indices(self, tip: str) -> IntArray:
        """Velocity indices of all joints supporting a frame (arm and finger), ascending.

        This is the extended finger of the paper: ``J_i`` of eq. 24 is the frame's
        positional Jacobian restricted to these columns. Do not modify the returned array.

        Raises:
            UnknownFrame: if there is no such frame.
        """
        chain = self._chains.get(tip)
        if chain is None:
            joint_id = int(self.model.frames[self.frame_id(tip)].parentJoint)
            columns: set[int] = set()
            for support in list(self.model.supports[joint_id])[1:]:
                joint = self.model.joints[support]
                for v in range(int(joint.idx_v), int(joint.idx_v) + int(joint.nv)):
                    columns.update(np.flatnonzero(self.actuation.selection[v]).tolist())
            chain = np.array(sorted(columns), dtype=np.intp)
            chain.setflags(write=False)
            self._chains[tip] = chain
        return chain

    def palm_of(self, tip: str) -> str | None:
        """The palm frame on a fingertip's chain, or None if no palm is on it.

        A palm is on the chain when its supporting joints are a prefix of the tip's. If
        several palms qualify, the one with the longest chain (closest to the tip) is returned.

        Raises:
            UnknownFrame: if there is no such frame.
        """
        tip_chain = self.chain_indices(tip)
        best: str | None = None
        best_length = -1
        for palm in self.palms:
            palm_chain = self.chain_indices(palm)
            n = palm_chain.size
            if (
                n <= tip_chain.size
                and np.array_equal(tip_chain[:n], palm_chain)
                and n > best_length
            ):
                best, best_length = palm, n
        return best

    # -------------------------------------------------------------------------- kinematics

    def neutral(self) -> FloatArray:
        """The neutral configuration (zeros for revolute joints), shape (nq,)."""
        return np.array(self.actuation.reduce_configuration(pin.neutral(self.model)), dtype=float)

    def check_configuration(self, q: FloatArray, tolerance: float = 1e-6) -> None:
        """Check a configuration's free-flyer quaternion (if any) is a unit quaternion.

        Raises:
            InvalidInput: naming the quaternion's entries and its norm.
        """
        if not self.has_floating_base:
            return
        quaternion = np.asarray(q[3:7], dtype=float)
        norm = float(np.linalg.norm(quaternion))
        if not abs(norm - 1.0) <= tolerance:
            raise InvalidInput(
                f"q[3:7] is the free flyer's quaternion (x, y, z, w) and must have unit norm "
                f"(within {tolerance:g}), got norm {norm:.6g}"
            )

    def default_posture(self) -> FloatArray:
        """The profile's default posture (nq,), on the coupling curves; else :meth:`neutral`."""
        if self.profile is None:
            return self.neutral()
        return self.profile.default_configuration(self)

    def model_configuration(self, q: ArrayLike) -> FloatArray:
        """The Pinocchio model's configuration ``S q + o`` (model nq,) of a configuration.

        Raises:
            InvalidInput: if ``q`` has the wrong shape or a non-finite entry.
        """
        return self.actuation.model_configuration(as_vector("q", q, self.nq))

    @property
    def urdf_joint_names(self) -> tuple[str, ...]:
        """The URDF's moving joints in URDF order (Pinocchio's), locked ones included."""
        return self.urdf_layout.joint_names

    def urdf_configuration(self, q: ArrayLike) -> FloatArray:
        """The URDF's full configuration of a configuration: every joint, in URDF order.

        Coupled joints follow their drivers (``S q + o``), locked joints take their locked
        values; the order is :attr:`urdf_joint_names` (each joint's coordinates at its
        ``idx_q`` in ``pinocchio.buildModelFromUrdf``). On a robot with neither couplings nor
        locks it is ``q`` itself. Alex: 29 coordinates in, 39 out (neck included).

        Raises:
            InvalidInput: if ``q`` has the wrong shape or a non-finite entry.
        """
        return self.urdf_layout.full_configuration(self.model_configuration(q))

    def configuration_from_urdf(self, q_urdf: ArrayLike) -> FloatArray:
        """The robot's configuration (nq,) of a full URDF configuration (the inverse map).

        Keeps the drivers' entries; the coupled and locked joints' entries are not read.

        Raises:
            InvalidInput: if ``q_urdf`` has the wrong shape or a non-finite entry.
        """
        q_model = self.urdf_layout.model_configuration(q_urdf)
        return np.array(self.actuation.reduce_configuration(q_model), dtype=float)

    def actuated_columns(self, J: FloatArray) -> FloatArray:
        """A (k, model nv) Jacobian in the controller's columns, ``J S`` (chain rule).

        Returns ``J`` itself when the robot has no coupling.
        """
        return self.actuation.actuated_columns(J)

    def integrate(self, q: ArrayLike, v: ArrayLike, dt: float = 1.0) -> FloatArray:
        """The configuration reached from ``q`` at velocity ``v`` after ``dt``: ``q (+) v dt``.

        ``q + dt v`` for robots whose joints all have ``nq = nv = 1``; otherwise
        ``pinocchio.integrate`` on the model configuration (a free flyer moves on SE(3), its
        quaternion stays unit), mapped back to the controller's coordinates.

        Args:
            q: Configuration (nq,).
            v: Velocity (nv,).
            dt: Duration (s).
        """
        q_arr = np.asarray(q, dtype=float)
        v_arr = np.asarray(v, dtype=float)
        if self.nq == self.nv and self._scalar_joints[0].size == self.nq:
            return q_arr + dt * v_arr
        q_model = self.actuation.model_configuration(q_arr)
        v_model = self.actuation.model_velocity(dt * v_arr)
        return np.array(
            self.actuation.reduce_configuration(pin.integrate(self.model, q_model, v_model)),
            dtype=float,
        )

    def difference(self, q0: ArrayLike, q1: ArrayLike) -> FloatArray:
        """The velocity ``v`` (nv,) with ``integrate(q0, v) = q1`` (``q1 - q0``: 1-DOF joints)."""
        q0_arr = np.asarray(q0, dtype=float)
        q1_arr = np.asarray(q1, dtype=float)
        if self.nq == self.nv and self._scalar_joints[0].size == self.nq:
            return q1_arr - q0_arr
        v_model = pin.difference(
            self.model,
            self.actuation.model_configuration(q0_arr),
            self.actuation.model_configuration(q1_arr),
        )
        return np.array(self.actuation.reduce_velocity(v_model), dtype=float)

    def update(self, q: ArrayLike) -> None:
        """Compute the kinematics every query reads: placements, frames, joint Jacobians.

        Runs ``computeJointJacobians`` (which includes the forward kinematics) and
        ``updateFramePlacements`` on the shared ``data``. Does nothing when ``q`` equals the
        configuration of the previous call (a copy is kept). If you run Pinocchio
        algorithms on :attr:`data` yourself, call :meth:`invalidate` afterwards.

        Args:
            q: Configuration, shape (nq,).

        Raises:
            InvalidInput: if ``q`` has the wrong shape or a non-finite entry.
        """
        if (
            self._q_valid
            and type(q) is np.ndarray
            and q.dtype == np.float64
            and q.shape == self._q.shape
            and q.tobytes() == self._q_bytes
        ):
            return  # bitwise the configuration of the last call (so finite and of shape nq)
        if (
            type(q) is np.ndarray
            and q.dtype == np.float64
            and q.shape == self._q.shape
            and math.isfinite(float(q.sum()))  # every entry finite (else the sum is not)
        ):
            pass  # checked; other bits than the last q (at most a signed zero's): recompute
        else:
            q = as_vector("q", q, self.nq)
            if self._q_valid and np.array_equal(q, self._q):
                return
        pin.computeJointJacobians(self.model, self.data, self.actuation.model_configuration(q))
        pin.updateFramePlacements(self.model, self.data)
        self._frames.clear()
        np.copyto(self._q, q)
        self._q_bytes = self._q.tobytes()
        self._q_valid = True

    def invalidate(self) -> None:
        """Forget the cached configuration: the next :meth:`update` recomputes everything."""
        self._q_valid = False
        self._frames.clear()

    @property
    def q(self) -> FloatArray:
        """A copy of the configuration of the last :meth:`update`, shape (nq,)."""
        return self._q.copy()

    def frame_pose(self, name: str, q: ArrayLike | None = None) -> tuple[FloatArray, FloatArray]:
        """World pose of a frame at the last update (or at ``q``, if given).

        Returns:
            ``(R, p)``: rotation (3, 3) and position (3,) in the world frame, both copies.

        Raises:
            UnknownFrame: if there is no such frame.
        """
        if q is not None:
            self.update(q)
        R, p, _ = self._frame(self.frame_id(name))
        return R.copy(), p.copy()

    def frame_position(self, name: str, q: ArrayLike | None = None) -> FloatArray:
        """World position (3,) of a frame origin at the last update (or at ``q``) [m]."""
        if q is not None:
            self.update(q)
        return self._frame(self.frame_id(name))[1].copy()

    def frame_positions(self, names: Sequence[str], q: ArrayLike | None = None) -> FloatArray:
        """World positions (len(names), 3) of frame origins at the last update (or at ``q``) [m].

        :meth:`frame_position` of each name, from the frame placements alone: the frames'
        Jacobians are not computed (those already computed at this update are read).

        Raises:
            UnknownFrame: if a name is not a frame.
        """
        if q is not None:
            self.update(q)
        frames, oMf = self._frames, self.data.oMf
        out = np.empty((len(names), 3))
        for row, name in enumerate(names):
            frame_id = self.frame_id(name)
            known = frames.get(frame_id)
            out[row] = known[1] if known is not None else oMf[frame_id].translation
        return out

    def frame_jacobian(self, name: str, q: ArrayLike | None = None) -> FloatArray:
        """Frame Jacobian at the last update (or at ``q``), ``LOCAL_WORLD_ALIGNED``.

        Returns:
            ``J`` of shape (6, nv) with ``[v; omega] = J qdot``: the velocity of the frame
            origin and the angular velocity, both in world coordinates.
        """
        if q is not None:
            self.update(q)
        return self._frame(self.frame_id(name))[2].copy()

    def _frame(self, frame_id: int) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(R, p, J)`` of a frame at the last update, read-only, computed once per update.

        The rotation (3, 3), the position (3,) and the ``LOCAL_WORLD_ALIGNED`` Jacobian
        (6, nv) that :meth:`frame_pose` and :meth:`frame_jacobian` return copies of: every
        task and constraint of a tick reads the same frames, Pinocchio is asked once.
        """
        frame = self._frames.get(frame_id)
        if frame is None:
            H = self.data.oMf[frame_id].homogeneous  # a new array of its own
            J = self.actuation.actuated_columns(
                pin.getFrameJacobian(self.model, self.data, frame_id, pin.LOCAL_WORLD_ALIGNED)
            )
            H.setflags(write=False)
            J.setflags(write=False)
            frame = self._frames[frame_id] = (H[:3, :3], H[:3, 3], J)
        return frame

    def finger_position_jacobian(
        self, tip: str, rows: Sequence[int] = (0, 1, 2), q: ArrayLike | None = None
    ) -> FloatArray:
        """Jacobian ``J_i`` of extended finger ``i`` (eq. 24): selected rows, chain columns.

        Args:
            tip: Fingertip (or any) frame name.
            rows: Rows of the 6-row ``LOCAL_WORLD_ALIGNED`` frame Jacobian to keep (0-2
                linear x, y, z; 3-5 angular). ``(0, 1)`` is the planar positional Jacobian.
            q: Optional configuration to update to first.

        Returns:
            Array of shape (len(rows), len(chain_indices(tip))).
        """
        if q is not None:
            self.update(q)
        plan = self._plan(tip, rows)
        J = self._frame(self.frame_id(tip))[2]
        return J[plan.rows[:, None], plan.chain[None, :]]

    def manipulability(
        self, tip: str, rows: Sequence[int] = (0, 1, 2), q: ArrayLike | None = None
    ) -> float:
        """Manipulability ``w_i = sqrt(det(J_i J_i^T))`` of extended finger ``i`` (eq. 24).

        Units: the product of the singular values of ``J_i`` (m^len(rows) for linear rows of
        a revolute chain). Round-off that makes ``det`` slightly negative gives 0.
        """
        J = self.finger_position_jacobian(tip, rows, q)
        return float(np.sqrt(max(_det_and_inverse(J @ J.T, invert=False)[0], 0.0)))

    def manipulabilities(
        self, tips: Sequence[str], rows: Sequence[int] = (0, 1, 2), q: ArrayLike | None = None
    ) -> list[float]:
        """:meth:`manipulability` of several frames, in one batched pass where it can.

        The batch of the manipulability tasks (``w`` of every chain at once, compiled where
        numba is): the same ``w`` to round-off. Chains with a joint of more than one degree
        of freedom, or more than three rows, take :meth:`manipulability` one by one.
        """
        if q is not None:
            self.update(q)
        names = tuple(tips)
        if not names:
            return []
        if len(rows) <= 3 and all(self._plan(t, rows).multi_dof_joint is None for t in names):
            return self._manipulability_batch(names, rows)[0]
        return [self.manipulability(t, rows) for t in names]

    def manipulability_gradient(
        self,
        tip: str,
        rows: Sequence[int] = (0, 1, 2),
        q: ArrayLike | None = None,
        *,
        min_manipulability: float = 1e-12,
    ) -> FloatArray:
        """Exact gradient ``dw_i/dq`` of the manipulability of eq. 24, shape (nv,).

        With ``A = J J^T`` and ``J = J_i``,
        ``dw/dq_k = w tr(A^-1 (dJ/dq_k) J^T) = w sum_{r,j} (dJ/dq_k)[r, j] (A^-1 J)[r, j]``.
        ``dJ/dq_k`` is exact: for chain positions ``j, k`` with world joint twists
        ``(v_j, omega_j)`` and frame origin ``p``, the point Jacobian column
        ``Jp_j = v_j + omega_j x p`` has ``d Jp_j / d q_k = omega_min(j,k) x Jp_max(j,k)``
        (symmetric in j, k) and the angular column ``omega_j`` has
        ``d omega_j / d q_k = omega_k x omega_j`` for ``k < j`` and 0 otherwise. This holds
        for chains of 1-DOF joints (revolute, prismatic). Entries off the chain are zero.

        The contraction is done in O(n) rather than through the (m, n, n) tensor: with
        ``P = A^-1 J`` lifted to 3-vectors ``E_j`` (linear rows) and ``F_j`` (angular rows),
        ``dw/dq_k = w [Jp_k . sum_{j<k} E_j x omega_j + omega_k . (sum_{j>=k} Jp_j x E_j
        + sum_{j>k} omega_j x F_j)]`` (chain positions are ordered root to tip). On a chain
        with coupled joints (``q = S q_a + o``, ``J_a = J S``) the same sums run over the
        model's chain with ``P = A^-1 J_a S^T``, and ``dw/dq_a = S^T dw/dq``.

        The gradient of ``w`` does not exist where ``w = 0`` (``w`` behaves like ``|s|``
        there); below ``min_manipulability`` this method raises instead of returning
        unbounded values.

        Args:
            tip: Fingertip (or any) frame name.
            rows: Rows of the 6-row frame Jacobian, as in :meth:`finger_position_jacobian`.
            q: Optional configuration to update to first.
            min_manipulability: Smallest ``w`` for which the gradient is returned.

        Raises:
            InvalidInput: if ``w < min_manipulability`` (singular configuration) or the chain
                contains a joint with more than one degree of freedom.
        """
        if q is not None:
            self.update(q)
        return self._manipulability_and_gradient(tip, rows, min_manipulability)[1]

    def _manipulability_and_gradient(
        self, tip: str, rows: Sequence[int], min_manipulability: float = 1e-12
    ) -> tuple[float, FloatArray]:
        """``(w, dw/dq)`` at the last update: :meth:`manipulability` and its gradient."""
        plan = self._plan(tip, rows)
        if plan.multi_dof_joint is not None:
            raise InvalidInput(
                f"the exact Jacobian derivative needs 1-DOF joints; {plan.multi_dof_joint!r} "
                f"on the chain of {tip!r} is not"
            )
        S = plan.chain_selection
        if S is None:
            chain_columns = self._frame(self.frame_id(tip))[2][:, plan.chain]  # (6, n): [Jp; omega]
            J = chain_columns[plan.rows]
        else:  # the model chain's columns; J_a = J S in the controller's coordinates
            chain_columns = np.concatenate(self._chain_columns(tip, plan))
            J = chain_columns[plan.rows] @ S
        det, A_inv = _det_and_inverse(J @ J.T, invert=True)
        w = float(np.sqrt(max(det, 0.0)))
        if not w >= min_manipulability or A_inv is None:
            raise InvalidInput(
                f"configuration is singular for frame {tip!r} rows {tuple(plan.rows.tolist())}: "
                f"w = {w:.3e} < min_manipulability = {min_manipulability:.1e}; "
                "the gradient of w does not exist there"
            )
        # On a coupled chain (q = S q_a + o) the same contraction runs over the model chain
        # with P = A^-1 J_a S^T, since dw/dq_b = w tr(A^-1 (dJ/dq_b) S J_a^T); then
        # dw/dq_a = S^T dw/dq.
        P = A_inv @ J if S is None else A_inv @ J @ S.T
        n = P.shape[1]
        lifted = np.zeros((_TWIST_ROWS, n))  # [E; F]: P placed on its rows
        lifted[plan.rows] = P
        point, angular = chain_columns[:3], chain_columns[3:]
        # one batched cross product [E x omega | Jp x E | omega x F], (3, 3n), then the three
        # partial sums over j as one product with the 0/1 matrix plan.partial_sums (3n, 2n):
        # [sum_{j<k} E_j x omega_j | sum_{j>=k} Jp_j x E_j + sum_{j>k} omega_j x F_j]
        products = _cross3(
            np.concatenate((lifted[:3], point, angular), axis=1),
            np.concatenate((angular, lifted[:3], lifted[3:]), axis=1),
        )
        sums = products @ plan.partial_sums
        terms = (np.concatenate((point, angular), axis=1) * sums).sum(axis=0)
        chain_gradient = w * (terms[:n] + terms[n:])
        gradient = np.zeros(self.nv)
        gradient[plan.chain] = chain_gradient if S is None else S.T @ chain_gradient
        return w, gradient

    def _manipulability_batch(
        self, tips: Sequence[str], rows: Sequence[int], min_manipulability: float = 1e-12
    ) -> tuple[list[float], FloatArray, list[bool]]:
        """:meth:`_manipulability_and_gradient` of several frames in one vectorised pass.

        Returns ``(w, gradients, valid)``: ``w`` per frame, the gradients (F, nv) (one row
        per frame) and whether each gradient exists (``w >= min_manipulability``); the row of
        an invalid frame is meaningless (ask :meth:`manipulability_gradient` for its error).
        The same formulas as the single-frame path, with the columns of every chain side by
        side (``tests/model/test_fast_paths.py`` checks it against that path).

        Raises:
            InvalidInput: if a chain contains a joint with more than one degree of freedom.
        """
        bp = self._batch_plan(tuple(tips), rows)
        F = len(bp.plans)
        S = bp.selection
        if S is None and kernels.ENABLED and bp.rows.size <= 3:
            ws_array, gradients, valid_array = kernels.manipulability_batch(
                np.concatenate([self._frame(fid)[2] for fid in bp.frame_ids]),
                bp.starts, bp.chain_int64, bp.rows_int64, self.nv, min_manipulability,
            )  # fmt: skip
            return ws_array.tolist(), gradients, (valid_array != 0).tolist()
        if bp.driver is not None and kernels.ENABLED and bp.rows.size <= 3:
            assert bp.model_starts is not None and bp.model_columns_int64 is not None
            assert bp.ratio is not None
            ws_array, gradients, valid_array = kernels.manipulability_batch_coupled(
                self.data.J, self.frame_positions(bp.tips),
                bp.model_starts, bp.model_columns_int64, bp.driver, bp.ratio, bp.rows_int64,
                self.nv, min_manipulability,
            )  # fmt: skip
            return ws_array.tolist(), gradients, (valid_array != 0).tolist()
        if S is None:
            cols = np.concatenate(
                [self._frame(fid)[2][:, c] for fid, c in zip(bp.frame_ids, bp.columns)], axis=1
            )  # (6, N): [Jp; omega] of every chain
            J = cols[bp.rows]  # (m, N)
        else:  # the model's chain columns (N_m), then J_a = J S
            assert bp.model_columns is not None and bp.model_finger is not None
            twists = self.data.J[:, bp.model_columns]  # world joint twists, Pinocchio WORLD
            origins = np.array([self._frame(fid)[1] for fid in bp.frame_ids]).T
            cols = np.concatenate(
                (twists[:3] + _cross3(twists[3:], origins[:, bp.model_finger]), twists[3:])
            )
            J = cols[bp.rows] @ S  # (m, N)
        m = bp.rows.size
        r_idx, s_idx = bp.pair_rows
        gram = ((J[r_idx] * J[s_idx]) @ bp.indicator).T.tolist()  # F lists of Gram entries
        ws: list[float] = []
        valid: list[bool] = []
        inverses: list[list[float]] = []
        pairs = bp.pair_list
        for f in range(F):
            A = [[0.0] * m for _ in range(m)]
            for (r, c), value in zip(pairs, gram[f]):
                A[r][c] = A[c][r] = value
            det, inverse = _det_and_inverse_lists(A)
            w = math.sqrt(max(det, 0.0))
            ok = w >= min_manipulability and inverse is not None
            ws.append(w)
            valid.append(ok)
            inverses.append(inverse if ok and inverse is not None else [0.0] * (m * m))
        # every column's A^-1 (m*m, N) (the 0/1 indicator copies it exactly), then A^-1 J
        inv_cols = (np.array(inverses).T @ bp.indicator.T).reshape(m, m, -1)
        P = (inv_cols * J).sum(axis=1)
        finger = bp.finger
        if S is not None:  # P = A^-1 J_a S^T on the model columns (see the single path)
            assert bp.model_finger is not None
            P, finger = P @ S.T, bp.model_finger
        N = P.shape[1]
        lifted = np.zeros((_TWIST_ROWS, N))
        lifted[bp.lifted_rows] = P
        point, angular = cols[:3], cols[3:]
        products = _cross3(
            np.concatenate((lifted[:3], point, angular), axis=1),
            np.concatenate((angular, lifted[:3], lifted[3:]), axis=1),
        )
        sums = products @ bp.partial_sums
        terms = (np.concatenate((point, angular), axis=1) * sums).sum(axis=0)
        chain_gradient = np.array(ws)[finger] * (terms[:N] + terms[N:])
        gradients = np.zeros((F, self.nv))
        gradients[bp.finger, bp.chain] = chain_gradient if S is None else chain_gradient @ S
        return ws, gradients, valid

    def _support_masks(self) -> FloatArray:
        """(njoints, nv) 0/1, read-only: entry ``[j, v]`` is 1 when ``v`` supports joint ``j``.

        Masks the world joint twists ``data.J`` (every joint's column) down to the columns of
        one joint's chain, as ``getJointJacobian`` does.
        """
        if self._masks is None:
            model = self.model
            masks = np.zeros((int(model.njoints), int(model.nv)))
            for joint in range(1, int(model.njoints)):
                for support in list(model.supports[joint])[1:]:
                    start = int(model.joints[support].idx_v)
                    masks[joint, start : start + int(model.joints[support].nv)] = 1.0
            masks.setflags(write=False)
            self._masks = masks
        return self._masks

    def _batch_plan(self, tips: tuple[str, ...], rows: Sequence[int]) -> _BatchPlan:
        key = (tips, tuple(int(r) for r in rows))
        bp = self._batch_plans.get(key)
        if bp is not None:
            return bp
        plans = tuple(self._plan(tip, rows) for tip in tips)
        for tip, plan in zip(tips, plans):
            if plan.multi_dof_joint is not None:
                raise InvalidInput(
                    f"the exact Jacobian derivative needs 1-DOF joints; "
                    f"{plan.multi_dof_joint!r} on the chain of {tip!r} is not"
                )
        sizes = [p.chain.size for p in plans]
        N = sum(sizes)
        finger = np.repeat(np.arange(len(tips)), sizes).astype(np.intp)
        chain = np.concatenate([p.chain for p in plans]).astype(np.intp)
        indicator = np.zeros((N, len(tips)))
        indicator[np.arange(N), finger] = 1.0
        row_array = plans[0].rows if plans else np.array(key[1], dtype=np.intp)
        m = row_array.size
        r_idx, s_idx = np.triu_indices(m)
        model_columns = model_finger = selection = None
        coupled: dict[str, Any] = {}
        if not self.actuation.identity:
            blocks = [
                (self.actuation.model_columns(p.chain), np.eye(p.chain.size))
                if p.model_chain is None
                else (p.model_chain, p.chain_selection)
                for p in plans
            ]
            model_columns = np.concatenate([c for c, _ in blocks]).astype(np.intp)
            model_sizes = [c.size for c, _ in blocks]
            model_finger = np.repeat(np.arange(len(tips)), model_sizes).astype(np.intp)
            selection = np.zeros((model_columns.size, N))
            row = col = 0
            for (c, block), n in zip(blocks, sizes):
                selection[row : row + c.size, col : col + n] = block
                row, col = row + c.size, col + n
            sizes = model_sizes
            entries = np.count_nonzero(selection, axis=1)
            if (entries <= 1).all():  # the coupled kernel's form of S
                picked = np.argmax(selection != 0.0, axis=1)
                coupled = {
                    "model_starts": np.array([0, *accumulate(model_sizes)], dtype=np.int64),
                    "model_columns_int64": model_columns.astype(np.int64),
                    "driver": np.where(entries == 1, chain[picked], -1).astype(np.int64),
                    "ratio": selection[np.arange(selection.shape[0]), picked].copy(),
                }
        partial = _block_partial_sums(sizes)
        bp = _BatchPlan(
            plans=plans,
            tips=tips,
            frame_ids=tuple(self.frame_id(t) for t in tips),
            rows=row_array,
            columns=tuple(p.chain for p in plans),
            finger=finger,
            chain=chain,
            indicator=indicator,
            pair_rows=(r_idx.astype(np.intp), s_idx.astype(np.intp)),
            pair_list=tuple(zip(r_idx.tolist(), s_idx.tolist())),
            partial_sums=partial,
            lifted_rows=row_array,
            starts=np.array([0, *accumulate(p.chain.size for p in plans)], dtype=np.int64),
            chain_int64=chain.astype(np.int64),
            rows_int64=row_array.astype(np.int64),
            model_columns=model_columns,
            model_finger=model_finger,
            selection=selection,
            **coupled,
        )
        self._batch_plans[key] = bp
        return bp

    def jacobian_derivative(
        self, tip: str, rows: Sequence[int] = (0, 1, 2), q: ArrayLike | None = None
    ) -> FloatArray:
        """Exact derivative of ``J_i`` (eq. 24) with respect to the chain's coordinates.

        Returns:
            ``dJ`` of shape (len(rows), n, n), ``dJ[:, :, k] = dJ_i/dq_chain[k]`` (see
            :meth:`manipulability_gradient` for the formula; 1-DOF joints only).
        """
        if q is not None:
            self.update(q)
        return self._jacobian_derivative(tip, self._plan(tip, rows))[0]

    # ----------------------------------------------------------------------------- summary

    def summary(self) -> str:
        """A human-readable description: joints with limits, fingertips with chains, palms."""
        lines = [f"Robot {self.name!r}: nq = {self.nq}, nv = {self.nv}"]
        if self.urdf_path is not None:
            lines.append(f"  file: {self.urdf_path}")
        lines.append("  joints (q order): name [lower, upper] rad, |v| max rad/s")
        for joint_name in self.joint_names:
            joint = self.model.joints[self._joint_ids[joint_name]]
            iq, iv = self.joint_q_index(joint_name), self.joint_index(joint_name)
            lo = self.lower_limits[iq : iq + joint.nq]
            up = self.upper_limits[iq : iq + joint.nq]
            vel = self.velocity_limits[iv : iv + joint.nv]
            lines.append(
                f"    {iq:3d} {joint_name:<16s} [{_fmt(lo)}, {_fmt(up)}], {_fmt(vel)}"
                f"  ({joint.shortname()})"
            )
        for c in self.couplings:
            lines.append(f"  coupled: {c.joint} = {c.ratio:g} {c.driver} {c.offset:+g}")
        lines.append("  fingertips: frame -> chain (joint names), palm")
        for tip in self.fingertips:
            chain_names = ", ".join(self._joint_name_of_v(int(i)) for i in self.chain_indices(tip))
            lines.append(f"    {tip}: [{chain_names}], palm: {self.palm_of(tip)}")
        lines.append(f"  palms: {', '.join(self.palms) if self.palms else 'none'}")
        return "\n".join(lines)

    def __repr__(self) -> str:
        return (
            f"Robot(name={self.name!r}, nq={self.nq}, fingertips={self.fingertips}, "
            f"palms={self.palms})"
        )

    # ---------------------------------------------------------------------------- internal

    def _joint_name_of_v(self, index: int) -> str:
        for name in self.joint_names:
            start = self.joint_index(name)
            if start <= index < start + int(self.model.joints[self._joint_ids[name]].nv):
                return name
        return f"v[{index}]"

    def _plan(self, tip: str, rows: Sequence[int]) -> _RowPlan:
        key = (tip, tuple(int(r) for r in rows))
        plan = self._plans.get(key)
        if plan is not None:
            return plan
        row_array = np.array(key[1], dtype=np.intp)
        if (
            row_array.ndim != 1
            or row_array.size == 0
            or np.any(row_array < 0)
            or np.any(row_array >= _TWIST_ROWS)
            or np.unique(row_array).size != row_array.size
        ):
            raise InvalidInput(f"rows must be distinct indices in 0..5, got {key[1]}")
        chain = self.chain_indices(tip)
        model_chain, chain_selection = self._model_chain(tip, chain)
        n = chain.size if model_chain is None else model_chain.size
        positions = np.arange(n)
        is_linear = row_array < 3
        plan = _RowPlan(
            chain=chain,
            rows=row_array,
            lin_rows=np.flatnonzero(is_linear),
            lin_axes=row_array[is_linear],
            ang_rows=np.flatnonzero(~is_linear),
            ang_axes=row_array[~is_linear] - 3,
            lower=np.minimum.outer(positions, positions),
            upper=np.maximum.outer(positions, positions),
            strictly_below=np.tril(np.ones((n, n)), -1),
            multi_dof_joint=next(iter(self._multi_dof_joints(tip)), None),
            partial_sums=_partial_sum_matrix(n),
            lin_axes_tuple=tuple(int(a) for a in row_array[is_linear]),
            ang_axes_tuple=tuple(int(a) - 3 for a in row_array[~is_linear]),
            model_chain=model_chain,
            chain_selection=chain_selection,
        )
        self._plans[key] = plan
        return plan

    def _model_chain(self, tip: str, chain: IntArray) -> tuple[IntArray | None, FloatArray | None]:
        """The model's chain of a tip and ``S`` on it, when a coupled joint is on the chain."""
        if self.actuation.identity:
            return None, None
        joint_id = int(self.model.frames[self.frame_id(tip)].parentJoint)
        columns: list[int] = []
        for support in list(self.model.supports[joint_id])[1:]:
            joint = self.model.joints[support]
            columns.extend(range(int(joint.idx_v), int(joint.idx_v) + int(joint.nv)))
        model_chain = np.array(sorted(columns), dtype=np.intp)
        selection = self.actuation.selection[model_chain][:, chain]
        if np.array_equal(selection, np.eye(chain.size)):
            return None, None  # no coupled joint on this chain
        selection = np.array(selection)
        selection.setflags(write=False)
        model_chain.setflags(write=False)
        return model_chain, selection

    def _chain_columns(self, tip: str, plan: _RowPlan) -> tuple[FloatArray, FloatArray]:
        """Point and angular Jacobian columns of the chain, ``(Jp (3, n), omega (3, n))``."""
        if plan.multi_dof_joint is not None:
            raise InvalidInput(
                f"the exact Jacobian derivative needs 1-DOF joints; {plan.multi_dof_joint!r} "
                f"on the chain of {tip!r} is not"
            )
        # the model's columns: a chain without coupled joints may still sit after some
        # (Alex's thumbs), so its controller columns are not the model's
        columns = (
            self.actuation.model_columns(plan.chain)
            if plan.model_chain is None
            else plan.model_chain
        )
        twists = self.data.J[:, columns]  # world-frame joint twists (6, n), Pinocchio WORLD
        angular = twists[3:]  # (3, n); twists[:3] is the velocity of the point at the origin
        origin = self._frame(self.frame_id(tip))[1]
        point = twists[:3] + _cross3(angular, np.asarray(origin)[:, None])  # v_j + w_j x p
        return point, angular

    def _jacobian_derivative(self, tip: str, plan: _RowPlan) -> tuple[FloatArray, FloatArray]:
        """Return ``(dJ (m, n, n), J (m, n))`` for the plan's rows and chain columns.

        On a chain with coupled joints, ``J_a = J S`` and, ``q = S q_a + o`` being affine,
        ``dJ_a/dq_a_k = sum_(a, b) S[a, j] (dJ/dq_b)[:, a] S[b, k]`` from the model chain's
        ``dJ`` (the chain rule twice).
        """
        dJ, J = self._model_jacobian_derivative(tip, plan)
        S = plan.chain_selection
        if S is None:
            return dJ, J
        return np.einsum("rab,aj,bk->rjk", dJ, S, S), J @ S

    def _model_jacobian_derivative(self, tip: str, plan: _RowPlan) -> tuple[FloatArray, FloatArray]:
        """``(dJ, J)`` over the model's chain columns (the controller's when uncoupled)."""
        point, angular = self._chain_columns(tip, plan)
        m, n = plan.rows.size, point.shape[1]
        dJ = np.empty((m, n, n))
        J = np.empty((m, n))
        if plan.lin_rows.size:
            # dJp_j/dq_k = w_min(j,k) x Jp_max(j,k), laid out [axis, j, k]
            dJ[plan.lin_rows] = _cross_axes(
                angular[:, plan.lower], point[:, plan.upper], plan.lin_axes_tuple
            )
            J[plan.lin_rows] = point[plan.lin_axes]
        if plan.ang_rows.size:
            # dw_j/dq_k = w_k x w_j for k < j, else 0
            d_angular = _cross_axes(angular[:, None, :], angular[:, :, None], plan.ang_axes_tuple)
            d_angular *= plan.strictly_below
            dJ[plan.ang_rows] = d_angular
            J[plan.ang_rows] = angular[plan.ang_axes]
        return dJ, J

    def _multi_dof_joints(self, tip: str) -> Iterable[str]:
        """Joints on the tip's chain with more than one degree of freedom.

        The exact derivative formulas cover 1-DOF joints, coupled or not.
        """
        joint_id = int(self.model.frames[self.frame_id(tip)].parentJoint)
        for support in list(self.model.supports[joint_id])[1:]:
            if int(self.model.joints[support].nv) != 1:
                yield str(self.model.names[support])


def _position_limits(model: pin.Model) -> tuple[FloatArray, FloatArray]:
    """The model's position limits (nq,), with ``-inf``/``+inf`` on a free-flyer root.

    (Pinocchio gives a free flyer finite placeholder bounds: it has no position limit.)
    """
    lower = np.array(model.lowerPositionLimit, dtype=float)
    upper = np.array(model.upperPositionLimit, dtype=float)
    for j in range(1, int(model.njoints)):
        joint = model.joints[j]
        if joint.shortname() == "JointModelFreeFlyer":
            lower[int(joint.idx_q) : int(joint.idx_q) + 7] = -np.inf
            upper[int(joint.idx_q) : int(joint.idx_q) + 7] = np.inf
    return lower, upper


def _cross_axes(a: FloatArray, b: FloatArray, axes: tuple[int, ...]) -> FloatArray:
    """Selected components of the cross product of 3-vectors stored along axis 0.

    ``a`` and ``b`` have shapes ``(3, ...)`` that broadcast; returns ``(len(axes), ...)``.
    (``np.cross`` costs ~10x more on these small arrays.)
    """
    shape = np.broadcast_shapes(a.shape[1:], b.shape[1:])
    out = np.empty((len(axes), *shape))
    for index, axis in enumerate(axes):
        u, v = (axis + 1) % 3, (axis + 2) % 3
        np.multiply(a[u], b[v], out=out[index])
        out[index] -= a[v] * b[u]
    return out


def _cross3(a: FloatArray, b: FloatArray) -> FloatArray:
    """Cross products of 3-vectors stored as columns: (3, n) x (3, n or 1) -> (3, n)."""
    a2, b2 = np.concatenate((a, a)), np.concatenate((b, b))  # rows x y z x y z
    return a2[1:4] * b2[2:5] - a2[2:5] * b2[1:4]


def _partial_sum_matrix(n: int) -> FloatArray:
    """The (3n, 2n) 0/1 matrix of the partial sums in :meth:`Robot.manipulability_gradient`.

    ``[a | b | c] @ M = [sum_{j<k} a_j | sum_{j>=k} b_j + sum_{j>k} c_j]`` for column blocks
    of width n (j is the row, k the column of each block).
    """
    j, k = np.indices((n, n))
    matrix = np.zeros((3 * n, 2 * n))
    matrix[:n, :n] = j < k
    matrix[n : 2 * n, n:] = j >= k
    matrix[2 * n :, n:] = j > k
    return matrix


def _block_partial_sums(sizes: Sequence[int]) -> FloatArray:
    """:func:`_partial_sum_matrix` of chains side by side: (3N, 2N), block-diagonal per chain."""
    N = sum(sizes)
    partial = np.zeros((3 * N, 2 * N))
    offset = 0
    for n in sizes:
        block = _partial_sum_matrix(n)
        for b, out in ((0, 0), (1, 1), (2, 1)):
            partial[
                b * N + offset : b * N + offset + n, out * N + offset : out * N + offset + n
            ] = block[b * n : (b + 1) * n, out * n : (out + 1) * n]
        offset += n
    return partial


def _det_and_inverse(A: FloatArray, *, invert: bool) -> tuple[float, FloatArray | None]:
    """Determinant and (if asked and det != 0) inverse of a small square matrix.

    Closed forms for sizes 1-3 (the 2 x 2 and 3 x 3 Gram matrices of eq. 24), LAPACK beyond.
    """
    m = A.shape[0]
    if m == 1:
        det = float(A[0, 0])
        inverse = np.array([[1.0 / det]]) if invert and det != 0.0 else None
        return det, inverse
    if m == 2:
        (a, b), (c, d) = A.tolist()
        det = a * d - b * c
        inverse = np.array([[d, -b], [-c, a]]) / det if invert and det != 0.0 else None
        return det, inverse
    if m == 3:
        (a, b, c), (d, e, f), (g, h, i) = A.tolist()
        adjugate = np.array(
            [
                [e * i - f * h, c * h - b * i, b * f - c * e],
                [f * g - d * i, a * i - c * g, c * d - a * f],
                [d * h - e * g, b * g - a * h, a * e - b * d],
            ]
        )
        det = a * (e * i - f * h) + b * (f * g - d * i) + c * (d * h - e * g)
        return det, (adjugate / det if invert and det != 0.0 else None)
    det = float(np.linalg.det(A))
    return det, (np.asarray(np.linalg.inv(A), dtype=np.float64) if invert and det != 0.0 else None)


def _det_and_inverse_lists(A: list[list[float]]) -> tuple[float, list[float] | None]:
    """:func:`_det_and_inverse` on a list matrix: ``det`` and the row-major inverse as a list.

    The same closed forms (sizes 1-3, the same float operations) without building arrays;
    LAPACK beyond. The inverse is None when ``det == 0``.
    """
    m = len(A)
    if m == 1:
        det = A[0][0]
        return det, ([1.0 / det] if det != 0.0 else None)
    if m == 2:
        (a, b), (c, d) = A
        det = a * d - b * c
        return det, ([d / det, -b / det, -c / det, a / det] if det != 0.0 else None)
    if m == 3:
        (a, b, c), (d, e, f), (g, h, i) = A
        adjugate = (
            e * i - f * h,
            c * h - b * i,
            b * f - c * e,
            f * g - d * i,
            a * i - c * g,
            c * d - a * f,
            d * h - e * g,
            b * g - a * h,
            a * e - b * d,
        )
        det = a * (e * i - f * h) + b * (f * g - d * i) + c * (d * h - e * g)
        return det, ([x / det for x in adjugate] if det != 0.0 else None)
    det_m, inverse = _det_and_inverse(np.array(A), invert=True)
    return det_m, (None if inverse is None else inverse.ravel().tolist())


def _fmt(values: FloatArray) -> str:
    return " ".join(f"{v:+.3f}" for v in values)
