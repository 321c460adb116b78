"""Robot profiles (``robots/<name>.toml``): what a URDF does not say about a robot.

A profile names the description file (a URDF next to the profile, or an example-robot-data
robot), the fingertip frames and the pad frame of each, the palm frames, joint couplings,
joints to lock, whether the root is a free flyer, and a default posture. Files are parsed
with :mod:`tomllib` (no code is evaluated) and validated as scenarios are: an unknown key, a
wrong type, a non-finite number or a name the model does not have raises
:class:`ProfileError` naming the file, the key, the value and what is allowed.

File layout (every section but ``[robot]`` optional)::

    [robot]
    description = "..."                       # optional, shown by `wbqp robots`
    example_robot_data = "alex_psyonic_hands"  # or: urdf = "dir/file.urdf" (relative to the file)
    free_flyer = false                        # optional: a free-flyer root joint "root_joint"
    fingertips = ["Left_index_anchor", ...]   # optional (default none)
    palms = ["Left_thumb_base", ...]          # optional (default none)

    [locked_joints]                           # joint = value (rad or m); a multi-coordinate
    NeckYaw = 0.0                             # joint takes its nq numbers (free flyer:
                                              # [x, y, z, qx, qy, qz, qw])
    [[couplings]]                             # q_joint = ratio * q_driver + offset
    joint = "Left_index_q2"
    driver = "Left_index_q1"
    ratio = 1.05851325
    offset = 0.72349796                       # optional (default 0)

    [pads.Left_index_anchor]                  # the pad frame in the fingertip frame
    normal = [0.47073, 0.881367, -0.040062]   # its z axis (unit), or: rpy = [r, p, y]
    offset = [0.0, 0.0, 0.0]                  # optional (default 0), m

    [default_posture]                         # joint = value; unnamed joints neutral (0),
    SpineYaw = 0.035                          # coupled ones on their coupling curve

    [collision]                               # simpler shapes for the distance queries
    capsules = ["*_L1", "*_L2"]               # meshes -> their enclosing capsules
    convex = ["*"]                            # meshes -> their convex hulls

The pad frame's z axis is the outward pad normal. Given as ``rpy`` (URDF convention,
``R = Rz(yaw) Ry(pitch) Rx(roll)``) its rotation is exact; given as ``normal`` it is the
smallest rotation taking the fingertip frame's z axis onto the normal (a half turn about x
for ``-z``), so the tangent axes follow the fingertip frame's.

``[collision]`` replaces collision meshes by shapes fitted to them once at load time
(:mod:`wbqp.model.collision`): each entry of ``capsules`` and ``convex`` is a geometry-object
or link name, or a shell-style pattern of one (``*``, ``?``, ``[..]``); each must match at
least one geometry of the model. A geometry matched by both lists becomes a capsule;
geometries that are not meshes stay as they are, and so does every geometry no entry
matches. Without the section (or with ``load_collision=False``) the meshes are used as they
are.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .._toml import load_named_toml
from .._validate import FloatArray
from ..errors import InvalidInput, ScenarioError, UnknownFrame, UnknownJoint, UnknownRobot
from .coupling import JointCoupling
from .rotations import rot_x, rot_y, rot_z

if TYPE_CHECKING:
    import pinocchio as pin

    from .robot import Robot

__all__ = [
    "FREE_FLYER_JOINT",
    "PadFrame",
    "ProfileError",
    "RobotProfile",
    "bundled_profiles",
    "load_profile",
    "lock_coordinates",
    "profile_from_dict",
]

FREE_FLYER_JOINT = "root_joint"
"""The name Pinocchio gives a free-flyer root joint added to a URDF."""

_UNIT_TOLERANCE = 1e-5  # |normal| may differ from 1 by this much (it is then normalised)
_LIMIT_TOLERANCE = 1e-12  # rad or m, round-off allowed outside a joint's limits
_QUATERNION_TOLERANCE = 1e-6

_ROBOT_KEYS: dict[str, Any] = {
    "description": str,
    "urdf": str,
    "example_robot_data": str,
    "free_flyer": bool,
    "fingertips": "names",
    "palms": "names",
}
_COUPLING_KEYS: dict[str, Any] = {
    "joint": str,
    "driver": str,
    "ratio": "number",
    "offset": "number",
}
_PAD_KEYS: dict[str, Any] = {"normal": "vector3", "rpy": "vector3", "offset": "vector3"}
_COLLISION_KEYS: dict[str, Any] = {"capsules": "names", "convex": "names"}
_SECTIONS = ("robot", "locked_joints", "couplings", "pads", "default_posture", "collision")


class ProfileError(ScenarioError):
    """A robot profile is malformed, or names what its model does not have.

    A :class:`~wbqp.errors.ScenarioError` (so code catching malformed data files catches it
    too); the message names the file, the key, the value and what is allowed.
    """


@dataclass(frozen=True)
class PadFrame:
    """The pad frame of a fingertip, fixed in the fingertip frame.

    Attributes:
        rotation: Rotation of the pad frame in the fingertip frame (3, 3); its third column
            (z axis) is the outward pad normal.
        offset: Position of the pad frame's origin in the fingertip frame (3,), m.
    """

    rotation: FloatArray
    offset: FloatArray

    @property
    def normal(self) -> FloatArray:
        """The outward pad normal in the fingertip frame (3,), unit."""
        return np.array(self.rotation[:, 2])

    @property
    def homogeneous(self) -> FloatArray:
        """The pad frame's placement in the fingertip frame as a 4 x 4 matrix."""
        H = np.eye(4)
        H[:3, :3] = self.rotation
        H[:3, 3] = self.offset
        return H

    @staticmethod
    def identity() -> PadFrame:
        """The fingertip frame itself (pad normal = the fingertip frame's z axis)."""
        return PadFrame(np.eye(3), np.zeros(3))


@dataclass(frozen=True)
class RobotProfile:
    """A validated robot profile.

    Attributes:
        name: The profile's name (the file's stem).
        path: The file it was read from, or None for a profile built in code.
        description: One line shown by ``wbqp robots``.
        urdf: The description file, when the profile names one (absolute path).
        example_robot_data: The example-robot-data robot, when the profile names one.
        free_flyer: Whether the root is a free flyer (joint :data:`FREE_FLYER_JOINT`).
        fingertips: Fingertip frame names.
        palms: Palm frame names.
        pads: The pad frame of each fingertip that has one given (the others: identity).
        couplings: Joint couplings ``q_joint = ratio q_driver + offset``.
        locked_joints: Joints removed from the model, each with its model coordinates.
        default_posture: Joint values of the default posture (rad or m).
        collision_capsules: Geometry or link names (or patterns) whose meshes become their
            enclosing capsules (``[collision] capsules``).
        collision_convex: Those whose meshes become their convex hulls (``convex``).
    """

    name: str
    path: Path | None
    description: str = ""
    urdf: Path | None = None
    example_robot_data: str | None = None
    free_flyer: bool = False
    fingertips: tuple[str, ...] = ()
    palms: tuple[str, ...] = ()
    pads: Mapping[str, PadFrame] = field(default_factory=dict)
    couplings: tuple[JointCoupling, ...] = ()
    locked_joints: Mapping[str, tuple[float, ...]] = field(default_factory=dict)
    default_posture: Mapping[str, float] = field(default_factory=dict)
    collision_capsules: tuple[str, ...] = ()
    collision_convex: tuple[str, ...] = ()

    @property
    def source(self) -> str:
        """Where the description comes from, for listings: a path or ``example-robot-data X``."""
        if self.example_robot_data is not None:
            return f"example-robot-data {self.example_robot_data}"
        return str(self.urdf)

    def urdf_path(self) -> Path:
        """The description file (an example-robot-data robot is looked up).

        Raises:
            UnknownRobot: if the example-robot-data robot is not installed.
        """
        if self.urdf is not None:
            return self.urdf
        from . import erd

        return erd.urdf_path(str(self.example_robot_data))

    def pad_frame(self, tip: str) -> PadFrame:
        """The pad frame of a fingertip (identity when the profile gives none).

        Raises:
            UnknownFrame: if ``tip`` is not one of the profile's fingertips.
        """
        if tip not in self.fingertips:
            raise UnknownFrame(tip, self.fingertips)
        return self.pads.get(tip, PadFrame.identity())

    # ------------------------------------------------------------------ model checks

    def check_model(self, model: pin.Model) -> None:
        """Check the names the profile uses against the model built from its URDF.

        ``model`` is the model before locking (with the free-flyer root if the profile has
        one): locked and coupled joints must be among its joints (coupled ones 1-DOF), lock
        values must fit the joint and lie within its limits, and fingertips, palms and pads
        must be frames of it.

        Raises:
            ProfileError: naming the key, the value and what is allowed.
        """
        joints = _joint_table(model)
        moving = sorted(joints)
        for index, coupling in enumerate(self.couplings):
            for role in ("joint", "driver"):
                name = getattr(coupling, role)
                key = f"couplings[{index}].{role}"
                if name not in joints:
                    raise self._error(key, name, f"no such joint (known: {', '.join(moving)})")
                nq, nv = joints[name][1:3]
                if (nq, nv) != (1, 1):
                    raise self._error(
                        key, name, f"a coupling needs 1-DOF joints; it has nq={nq}, nv={nv}"
                    )
        for name, value in self.locked_joints.items():
            key = f"locked_joints.{name}"
            if name not in joints:
                raise self._error(key, _plain(value), f"no such joint (known: {', '.join(moving)})")
            try:
                lock_coordinates(model, name, value)
            except InvalidInput as exc:
                raise self._error(key, _plain(value), str(exc)) from None
        frames = sorted({str(frame.name) for frame in model.frames})
        known = set(frames)
        for section, names in (
            ("robot.fingertips", self.fingertips),
            ("robot.palms", self.palms),
        ):
            for index, name in enumerate(names):
                if name not in known:
                    raise self._error(
                        f"{section}[{index}]", name, f"no such frame (known: {', '.join(frames)})"
                    )

    def check_collision(self, model: pin.Model, geometry_model: pin.GeometryModel) -> None:
        """Check that every ``[collision]`` entry matches a geometry of the collision model.

        Raises:
            ProfileError: naming the entry (``collision.capsules[i]``) and the known links.
        """
        from .collision import matching_geometries

        for key, patterns in (
            ("capsules", self.collision_capsules),
            ("convex", self.collision_convex),
        ):
            for index, pattern in enumerate(patterns):
                if not matching_geometries(model, geometry_model, pattern):
                    links = sorted(
                        {
                            str(model.frames[int(g.parentFrame)].name)
                            for g in geometry_model.geometryObjects
                        }
                    )
                    raise self._error(
                        f"collision.{key}[{index}]",
                        pattern,
                        f"matches no geometry or link name (links: {', '.join(links)})",
                    )

    def model_posture(
        self, model: pin.Model, couplings: Sequence[JointCoupling] | None = None
    ) -> FloatArray:
        """The default posture as a configuration of ``model`` (model nq,).

        Unnamed joints take their neutral value (0 for revolute and prismatic joints, the
        identity placement for a free flyer); coupled joints are put on their coupling curve.

        Args:
            model: The model after locking (the robot's).
            couplings: The couplings in force on ``model`` (default: the profile's, less those
                of joints ``model`` no longer has).

        Raises:
            ProfileError: for a posture joint the model does not have, a coupled or locked
                one, or a value outside the joint's limits.
        """
        import pinocchio as pin

        joints = _joint_table(model)
        if couplings is None:
            couplings = [c for c in self.couplings if c.joint in joints and c.driver in joints]
        coupled = {c.joint: c for c in couplings}
        q = np.array(pin.neutral(model), dtype=float)
        for name, value in self.default_posture.items():
            key = f"default_posture.{name}"
            if name in self.locked_joints:
                raise self._error(key, value, f"{name!r} is locked at {self.locked_joints[name]}")
            if name in coupled:
                raise self._error(
                    key, value, f"{name!r} follows {coupled[name].driver!r}: give the driver"
                )
            if name not in joints:
                names = ", ".join(sorted(joints))
                raise self._error(key, value, f"no such joint (known: {names})")
            joint_id, nq, nv, lower, upper, _ = joints[name]
            if (nq, nv) != (1, 1):
                raise self._error(key, value, "a posture value needs a 1-DOF joint")
            _check_within(self, key, value, lower[0], upper[0])
            q[int(model.joints[joint_id].idx_q)] = value
        for c in couplings:
            joint_id, _, _, lower, upper, _ = joints[c.joint]
            driver_q = q[int(model.joints[joints[c.driver][0]].idx_q)]
            value = c.ratio * driver_q + c.offset
            _check_within(self, f"default_posture (coupled {c.joint})", value, lower[0], upper[0])
            q[int(model.joints[joint_id].idx_q)] = value
        return q

    def default_configuration(self, robot: Robot) -> FloatArray:
        """The default posture in the robot's (controller) coordinates (robot.nq,).

        Raises:
            ProfileError: as :meth:`model_posture`.
        """
        q_model = self.model_posture(robot.model, robot.couplings)
        return np.array(robot.actuation.reduce_configuration(q_model), dtype=float)

    def _error(self, key: str, value: object, allowed: str) -> ProfileError:
        return ProfileError(f"{_where(self.path, self.name)}: {key} = {value!r}: {allowed}")


# --------------------------------------------------------------------------- loading


def bundled_profiles() -> dict[str, Path]:
    """Names and paths of the robot profiles shipped with wbqp (``robots/*.toml``), sorted."""
    found: dict[str, Path] = {}
    for directory in _profile_dirs():
        for path in sorted(directory.glob("*.toml")):
            found.setdefault(path.stem, path)
    return dict(sorted(found.items()))


def load_profile(name_or_path: str | Path) -> RobotProfile:
    """Load a bundled profile by name, or a profile file by path.

    Raises:
        UnknownRobot: if it is neither a bundled profile nor an existing file (the message
            lists the bundled profiles).
        ProfileError: if the file is not valid TOML or does not match the schema.
    """
    path, data = load_named_toml(name_or_path, bundled_profiles(), UnknownRobot, ProfileError)
    return profile_from_dict(data, path)


def profile_from_dict(
    data: Mapping[str, Any], path: Path | None = None, name: str | None = None
) -> RobotProfile:
    """Validate parsed profile data (as :func:`tomllib.load` returns it) into a profile.

    Args:
        data: The file's tables.
        path: The file (names it in messages; a relative ``urdf`` is resolved against its
            folder, else against the working directory).
        name: The profile's name (default: the file's stem).

    Raises:
        ProfileError: for an unknown section or key, a wrong type, a non-finite number, a
            missing or doubled description source, or inconsistent entries.
    """
    where = _where(path, name)
    name = name if name is not None else (path.stem if path is not None else "profile")
    for section in data:
        if section not in _SECTIONS:
            raise ProfileError(
                f"{where}: unknown section [{section}] (known: {', '.join(_SECTIONS)})"
            )
    robot = _table(where, "robot", data.get("robot"), required=True)
    _check_table(where, "robot", robot, _ROBOT_KEYS)
    sources = [key for key in ("urdf", "example_robot_data") if key in robot]
    if len(sources) != 1:
        raise ProfileError(
            f"{where}: [robot] needs exactly one of urdf (a file) or example_robot_data "
            f"(a robot name), got {', '.join(sources) if sources else 'neither'}"
        )
    urdf: Path | None = None
    if "urdf" in robot:
        urdf = Path(robot["urdf"])
        if not urdf.is_absolute():
            urdf = (path.parent if path is not None else Path.cwd()) / urdf
        urdf = urdf.resolve()
    fingertips = tuple(robot.get("fingertips", ()))
    palms = tuple(robot.get("palms", ()))
    for key, names in (("robot.fingertips", fingertips), ("robot.palms", palms)):
        doubled = sorted({n for n in names if names.count(n) > 1})
        if doubled:
            raise ProfileError(f"{where}: {key} names {', '.join(doubled)} more than once")
    couplings = _couplings(where, data.get("couplings", []))
    locked = _locked_joints(where, data.get("locked_joints", {}))
    for index, coupling in enumerate(couplings):
        for role in ("joint", "driver"):
            joint = getattr(coupling, role)
            if joint in locked:
                raise ProfileError(
                    f"{where}: couplings[{index}].{role} = {joint!r}: the joint is locked "
                    f"(locked_joints.{joint}); unlock it or drop the coupling"
                )
    pads = _pads(where, data.get("pads", {}), fingertips)
    posture = _posture(where, data.get("default_posture", {}))
    collision = _table(where, "collision", data.get("collision"))
    _check_table(where, "collision", collision, _COLLISION_KEYS)
    return RobotProfile(
        name=name,
        path=path,
        description=str(robot.get("description", "")),
        urdf=urdf,
        example_robot_data=robot.get("example_robot_data"),
        free_flyer=bool(robot.get("free_flyer", False)),
        fingertips=fingertips,
        palms=palms,
        pads=pads,
        couplings=couplings,
        locked_joints=locked,
        default_posture=posture,
        collision_capsules=tuple(collision.get("capsules", ())),
        collision_convex=tuple(collision.get("convex", ())),
    )


def lock_coordinates(model: pin.Model, name: str, value: float | Sequence[float]) -> FloatArray:
    """The model coordinates (nq,) that lock joint ``name`` at ``value``.

    A 1-DOF joint takes one number within its limits; a continuous joint (nq = 2, nv = 1) an
    angle or a unit ``(cos, sin)``; a free flyer ``[x, y, z, qx, qy, qz, qw]`` with a unit
    quaternion (normalised); any other joint its nq numbers.

    Raises:
        UnknownJoint: if the model has no such moving joint (lists its joints).
        InvalidInput: if the value does not fit the joint (the message says what does).
    """
    joints = _joint_table(model)
    if name not in joints:
        raise UnknownJoint(name, joints)
    _, nq, nv, lower, upper, kind = joints[name]
    values = np.atleast_1d(np.asarray(value, dtype=float)).ravel()
    if not np.all(np.isfinite(values)):
        raise InvalidInput(f"lock value of {name!r} must be finite, got {list(values)}")
    if kind == "JointModelFreeFlyer":
        norm = float(np.linalg.norm(values[3:])) if values.size == 7 else 0.0
        if values.size != 7 or abs(norm - 1.0) > _QUATERNION_TOLERANCE:
            raise InvalidInput(
                f"a free flyer ({name!r}) is locked at [x, y, z, qx, qy, qz, qw] with a unit "
                f"quaternion, got {list(values)}"
            )
        values = values.copy()
        values[3:] /= norm
        return values
    if nq == 2 and nv == 1:  # continuous joint: an angle, or (cos, sin)
        if values.size == 1:
            return np.array([math.cos(values[0]), math.sin(values[0])])
        if values.size == 2 and abs(math.hypot(*values) - 1.0) <= _QUATERNION_TOLERANCE:
            return values / math.hypot(*values)
        raise InvalidInput(
            f"continuous joint {name!r} is locked at an angle or a unit (cos, sin), "
            f"got {list(values)}"
        )
    if values.size != nq:
        raise InvalidInput(f"joint {name!r} takes {nq} number(s), got {list(values)}")
    if nq == 1 and not (lower[0] - _LIMIT_TOLERANCE <= values[0] <= upper[0] + _LIMIT_TOLERANCE):
        raise InvalidInput(
            f"lock value {values[0]:.6g} of {name!r} is outside its limits "
            f"[{lower[0]:.6g}, {upper[0]:.6g}]"
        )
    return values


# ----------------------------------------------------------------------------- internal


def _profile_dirs() -> list[Path]:
    """``wbqp.robots`` of the installed package, then the source tree's ``robots/``."""
    dirs = []
    try:
        dirs.append(Path(str(resources.files("wbqp.robots"))))
    except (ModuleNotFoundError, TypeError):  # pragma: no cover - no package mapping
        pass
    dirs.append(Path(__file__).resolve().parents[2] / "robots")
    unique: list[Path] = []
    for directory in dirs:
        if directory.is_dir() and directory.resolve() not in [d.resolve() for d in unique]:
            unique.append(directory)
    return unique


def _where(path: Path | None, name: str | None) -> str:
    if path is not None:
        return str(path)
    return f"profile {name!r}" if name is not None else "profile"


def _table(where: str, key: str, value: Any, *, required: bool = False) -> dict[str, Any]:
    if value is None:
        if required:
            raise ProfileError(f"{where}: missing section [{key}]")
        return {}
    if not isinstance(value, dict):
        raise ProfileError(f"{where}: [{key}] must be a table, got {value!r}")
    return value


def _check_table(
    where: str, prefix: str, table: Mapping[str, Any], known: Mapping[str, Any]
) -> None:
    """Every key of ``table`` is one of ``known`` and of its declared type."""
    for key, value in table.items():
        if key not in known:
            raise ProfileError(f"{where}: unknown key {prefix}.{key} (known: {', '.join(known)})")
        _check_type(where, f"{prefix}.{key}", value, known[key])


def _check_type(where: str, key: str, value: Any, kind: Any) -> None:
    if kind == "number":
        _number(where, key, value)
    elif kind == "names":
        if not isinstance(value, list) or not all(isinstance(v, str) and v for v in value):
            raise ProfileError(f"{where}: {key} must be a list of names (strings), got {value!r}")
    elif kind == "vector3":
        _vector3(where, key, value)
    elif not isinstance(value, kind) or (kind is str and not value):
        article = "an" if kind.__name__[0] in "aeiou" else "a"
        what = "a non-empty str" if kind is str else f"{article} {kind.__name__}"
        raise ProfileError(f"{where}: {key} must be {what}, got {value!r}")


def _number(where: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ProfileError(f"{where}: {key} must be a finite number, got {value!r}")
    return float(value)


def _numbers(where: str, key: str, value: Any) -> tuple[float, ...]:
    if not isinstance(value, list) or not value:
        raise ProfileError(f"{where}: {key} must be a non-empty list of numbers, got {value!r}")
    return tuple(_number(where, f"{key}[{i}]", v) for i, v in enumerate(value))


def _vector3(where: str, key: str, value: Any) -> FloatArray:
    numbers = _numbers(where, key, value)
    if len(numbers) != 3:
        raise ProfileError(f"{where}: {key} must have 3 numbers, got {len(numbers)}: {value!r}")
    return np.array(numbers, dtype=float)


def _couplings(where: str, value: Any) -> tuple[JointCoupling, ...]:
    if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
        raise ProfileError(f"{where}: couplings must be an array of tables ([[couplings]])")
    couplings: list[JointCoupling] = []
    seen: dict[str, int] = {}
    for index, entry in enumerate(value):
        prefix = f"couplings[{index}]"
        _check_table(where, prefix, entry, _COUPLING_KEYS)
        for key in ("joint", "driver", "ratio"):
            if key not in entry:
                raise ProfileError(f"{where}: missing key {prefix}.{key}")
        joint, driver = entry["joint"], entry["driver"]
        ratio, offset = float(entry["ratio"]), float(entry.get("offset", 0.0))
        if ratio == 0.0:
            raise ProfileError(
                f"{where}: {prefix}.ratio = 0: must be non-zero (to fix a joint, lock it)"
            )
        if joint == driver:
            raise ProfileError(f"{where}: {prefix}: joint {joint!r} cannot drive itself")
        if joint in seen:
            raise ProfileError(
                f"{where}: {prefix}.joint = {joint!r} is already coupled by "
                f"couplings[{seen[joint]}]"
            )
        seen[joint] = index
        couplings.append(JointCoupling(joint, driver, ratio, offset))
    coupled = {c.joint for c in couplings}
    for index, coupling in enumerate(couplings):
        if coupling.driver in coupled:
            raise ProfileError(
                f"{where}: couplings[{index}].driver = {coupling.driver!r} is itself coupled "
                f"(couplings[{seen[coupling.driver]}]); drive both from the same joint"
            )
    return tuple(couplings)


def _locked_joints(where: str, value: Any) -> dict[str, tuple[float, ...]]:
    table = _table(where, "locked_joints", value)
    locked: dict[str, tuple[float, ...]] = {}
    for name, item in table.items():
        key = f"locked_joints.{name}"
        if isinstance(item, list):
            locked[name] = _numbers(where, key, item)
        else:
            locked[name] = (_number(where, key, item),)
    return locked


def _pads(where: str, value: Any, fingertips: tuple[str, ...]) -> dict[str, PadFrame]:
    table = _table(where, "pads", value)
    pads: dict[str, PadFrame] = {}
    for tip, entry in table.items():
        prefix = f"pads.{tip}"
        if tip not in fingertips:
            raise ProfileError(
                f"{where}: [{prefix}]: {tip!r} is not a fingertip "
                f"(robot.fingertips: {', '.join(fingertips) if fingertips else 'none'})"
            )
        if not isinstance(entry, dict):
            raise ProfileError(f"{where}: [{prefix}] must be a table, got {entry!r}")
        _check_table(where, prefix, entry, _PAD_KEYS)
        given = [key for key in ("normal", "rpy") if key in entry]
        if len(given) != 1:
            raise ProfileError(
                f"{where}: [{prefix}] needs exactly one of normal or rpy, got "
                f"{', '.join(given) if given else 'neither'}"
            )
        if "rpy" in entry:
            roll, pitch, yaw = (float(v) for v in entry["rpy"])
            rotation = rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)
        else:
            normal = np.array(entry["normal"], dtype=float)
            norm = float(np.linalg.norm(normal))
            if abs(norm - 1.0) > _UNIT_TOLERANCE:
                raise ProfileError(
                    f"{where}: {prefix}.normal = {entry['normal']!r}: must be a unit vector "
                    f"(|n| = {norm:.6g}; allowed 1 +- {_UNIT_TOLERANCE:g})"
                )
            rotation = _rotation_onto(normal / norm)
        offset = np.array(entry.get("offset", (0.0, 0.0, 0.0)), dtype=float)
        rotation.setflags(write=False)
        offset.setflags(write=False)
        pads[tip] = PadFrame(rotation, offset)
    return pads


def _posture(where: str, value: Any) -> dict[str, float]:
    table = _table(where, "default_posture", value)
    return {name: _number(where, f"default_posture.{name}", v) for name, v in table.items()}


def _rotation_onto(normal: FloatArray) -> FloatArray:
    """The smallest rotation taking ``e_z`` onto the unit ``normal`` (Rodrigues' formula).

    ``R = I + [v]x + [v]x^2 (1 - c) / |v|^2`` with ``v = e_z x n``, ``c = e_z . n`` (the
    usual ``1 / (1 + c)``, written so that it stays accurate near ``n = -e_z``); the
    identity for ``n = e_z`` and a half turn about x for ``n = -e_z``.
    """
    vx, vy = -float(normal[1]), float(normal[0])  # e_z x n = (-n_y, n_x, 0)
    sin2 = vx * vx + vy * vy
    if sin2 == 0.0:
        return np.eye(3) if normal[2] > 0.0 else np.diag([1.0, -1.0, -1.0])
    K = np.array([[0.0, 0.0, vy], [0.0, 0.0, -vx], [-vy, vx, 0.0]])
    return np.eye(3) + K + (K @ K) * ((1.0 - float(normal[2])) / sin2)


def _joint_table(
    model: pin.Model,
) -> dict[str, tuple[int, int, int, FloatArray, FloatArray, str]]:
    """``{name: (joint id, nq, nv, lower (nq,), upper (nq,), kind)}`` of the moving joints."""
    table = {}
    lower_all = np.asarray(model.lowerPositionLimit, dtype=float)
    upper_all = np.asarray(model.upperPositionLimit, dtype=float)
    for joint_id in range(1, int(model.njoints)):
        joint = model.joints[joint_id]
        iq, nq = int(joint.idx_q), int(joint.nq)
        table[str(model.names[joint_id])] = (
            joint_id,
            nq,
            int(joint.nv),
            lower_all[iq : iq + nq],
            upper_all[iq : iq + nq],
            str(joint.shortname()),
        )
    return table


def _plain(value: tuple[float, ...]) -> float | list[float]:
    return value[0] if len(value) == 1 else list(value)


def _check_within(
    profile: RobotProfile, key: str, value: float, lower: float, upper: float
) -> None:
    if not lower - _LIMIT_TOLERANCE <= value <= upper + _LIMIT_TOLERANCE:
        raise profile._error(key, value, f"outside the joint's limits [{lower:.6g}, {upper:.6g}]")
