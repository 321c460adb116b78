"""Loading robots: URDF files, example-robot-data robots and bundled profiles.

:func:`load_urdf_model` builds the Pinocchio model (and collision model) of a URDF with its
meshes resolved, an optional free-flyer root, locked joints removed, and the URDF's
``<mimic>`` tags turned into :class:`~wbqp.model.coupling.JointCoupling` s.
:func:`load_robot` resolves a robot name (a bundled profile ``robots/<name>.toml``, else an
example-robot-data URDF) and applies the profile. ``Robot.from_urdf`` and ``Robot.load`` are
thin wrappers over these; :func:`loadable_robots` and :func:`describe_model` serve the
``wbqp robots`` and ``wbqp model`` commands.

Mesh URIs: ``package://pkg/rest`` and relative file names resolve against each folder of
``package_dirs`` (Pinocchio looks for ``<dir>/pkg/rest`` and ``<dir>/<relative>``). The
default folders are the URDF's own folder and all its ancestors (so meshes relative to the
URDF, and ``package://`` URIs naming a folder above it, resolve), then example-robot-data's
``share`` folder when it is installed.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import tempfile
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin

from ..errors import InvalidInput, ModelFileError, UnknownJoint, UnknownRobot
from . import erd
from .collision import ShapeFit, simplify_collision_model
from .coupling import ActuationMap, JointCoupling
from .profile import (
    RobotProfile,
    bundled_profiles,
    load_profile,
    lock_coordinates,
)
from .urdf_layout import UrdfLayout

if TYPE_CHECKING:
    from .robot import Robot

__all__ = [
    "AUTO_PROFILE",
    "LoadableRobot",
    "LoadedModel",
    "MimicTag",
    "default_package_dirs",
    "describe_model",
    "load_robot",
    "load_urdf_model",
    "loadable_robots",
    "read_mimic_tags",
    "resolve_profile",
    "robot_from_urdf",
]

AUTO_PROFILE = "auto"
"""``Robot.load(name, profile=AUTO_PROFILE)``: the bundled profile ``name`` if there is one."""

LockValue = float | Sequence[float]


@dataclass(frozen=True)
class MimicTag:
    """A URDF ``<mimic>`` tag: ``q_joint = multiplier * q_driver + offset``."""

    joint: str
    driver: str
    multiplier: float = 1.0
    offset: float = 0.0


@dataclass(frozen=True)
class LoadedModel:
    """A URDF built into Pinocchio models, with what was done to it.

    Attributes:
        urdf_path: The description file.
        model: The Pinocchio model after locking.
        collision_model: Its collision geometry, or None when not loaded.
        couplings: The couplings in force on ``model`` (mimic tags and explicit ones).
        locked_joints: Each locked joint and the model coordinates it is locked at.
        free_flyer: Whether the model was built with a free-flyer root.
        package_dirs: The folders mesh URIs were resolved against.
        ignored_mimic: Mimic tags that were ignored (and warned about), each with the reason.
        replaced_mimic: Mimic tags of joints an explicit coupling covers (not warned about).
        full_joint_names: The moving joints before locking, in model order.
        full_nq: Configuration size before locking.
        full_nv: Velocity size before locking.
        full_nframes: Number of frames before locking.
        unlocked_nq: Controller configuration size the couplings leave without the locks.
        unlocked_nv: Controller velocity size the couplings leave without the locks.
        collision_fits: The shape fitted to each collision mesh the profile's
            ``[collision]`` section replaced (:mod:`wbqp.model.collision`), by geometry name.
        urdf_layout: Where the coordinates of ``model`` sit in the configuration of the
            model before locking (:class:`~wbqp.model.urdf_layout.UrdfLayout`); None: the
            same (no lock).
    """

    urdf_path: Path
    model: pin.Model
    collision_model: pin.GeometryModel | None
    couplings: tuple[JointCoupling, ...]
    locked_joints: Mapping[str, tuple[float, ...]]
    free_flyer: bool
    package_dirs: tuple[Path, ...]
    ignored_mimic: tuple[tuple[MimicTag, str], ...]
    replaced_mimic: tuple[MimicTag, ...]
    full_joint_names: tuple[str, ...]
    full_nq: int
    full_nv: int
    full_nframes: int
    unlocked_nq: int
    unlocked_nv: int
    collision_fits: Mapping[str, ShapeFit] = field(default_factory=dict)
    urdf_layout: UrdfLayout | None = None


@dataclass(frozen=True)
class LoadableRobot:
    """One entry of :func:`loadable_robots`.

    Attributes:
        name: What ``Robot.load`` takes.
        kind: ``"profile"`` (a bundled ``robots/<name>.toml``) or ``"example-robot-data"``.
        path: The profile file, or the URDF.
        source: For a profile, its description source; for a URDF, its folder in the
            example-robot-data tree.
        description: The profile's description (empty for a bare URDF).
        shadowed: For a URDF whose name is also a profile's: ``Robot.load(name)`` applies the
            profile, ``Robot.load(name, profile=None)`` gives the bare URDF.
    """

    name: str
    kind: str
    path: Path
    source: str
    description: str = ""
    shadowed: bool = field(default=False)


# ----------------------------------------------------------------------------- URDFs


def default_package_dirs(urdf_path: Path) -> list[Path]:
    """The URDF's folder and its ancestors, then example-robot-data's ``share`` folder."""
    folders = [urdf_path.resolve().parent, *urdf_path.resolve().parent.parents]
    for extra in erd.package_dirs():
        if extra not in folders:
            folders.append(extra)
    return folders


def read_mimic_tags(path: str | Path) -> tuple[MimicTag, ...]:
    """The ``<mimic>`` tags of a URDF's joints, in file order.

    Raises:
        ModelFileError: if the file is not well-formed XML or a tag has a non-numeric or
            non-finite multiplier/offset, or no ``joint`` attribute (the message names it).
    """
    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise ModelFileError(f"cannot read mimic tags of {path}: {exc}") from exc
    tags: list[MimicTag] = []
    for joint in root.iter("joint"):
        mimic = joint.find("mimic")
        if mimic is None:
            continue
        name, driver = joint.get("name"), mimic.get("joint")
        if not name or not driver:
            raise ModelFileError(f"{path}: a <mimic> tag of joint {name!r} has no joint attribute")
        numbers = []
        for attribute, default in (("multiplier", 1.0), ("offset", 0.0)):
            text = mimic.get(attribute)
            try:
                number = default if text is None else float(text)
            except ValueError:
                number = math.nan
            if not math.isfinite(number):
                raise ModelFileError(
                    f"{path}: <mimic> of joint {name!r}: {attribute} = {text!r} is not a "
                    f"finite number"
                )
            numbers.append(number)
        tags.append(MimicTag(name, driver, numbers[0], numbers[1]))
    return tuple(tags)


def load_urdf_model(
    path: str | Path,
    *,
    package_dirs: Sequence[str | Path] = (),
    load_collision: bool = True,
    free_flyer: bool = False,
    locked_joints: Mapping[str, LockValue] | None = None,
    couplings: Sequence[JointCoupling] | None = None,
    use_mimic: bool = True,
    profile: RobotProfile | None = None,
) -> LoadedModel:
    """Build the Pinocchio models of a URDF file.

    Args:
        path: The URDF file.
        package_dirs: Folders that resolve mesh URIs, searched before the defaults of
            :func:`default_package_dirs`.
        load_collision: Also build the collision geometry (reads every collision mesh: on
            Alex, 44 meshes, about 0.7 s).
        free_flyer: Give the model a free-flyer root joint (``root_joint``, nq 7, nv 6).
        locked_joints: Joints to remove, each with the value it is locked at (see
            :func:`~wbqp.model.profile.lock_coordinates`; locking ``root_joint`` of a free
            flyer gives a fixed base at that placement). A coupled joint whose driver is
            locked is locked on its coupling curve.
        couplings: Explicit couplings; they replace the mimic tag of the same joint.
        use_mimic: Turn the URDF's ``<mimic>`` tags into couplings. A tag naming a joint the
            model does not have, or a joint that is not 1-DOF, is reported with
            :func:`warnings.warn` and ignored; a tag on a fixed joint is ignored silently.
        profile: A profile whose names are checked on the model (before locking) and whose
            default posture is checked on the model after locking.

    Raises:
        ModelFileError: if the file is missing or unparsable, or its collision meshes cannot
            be loaded (the message names the file and the reason).
        ProfileError: if ``profile`` names what the model does not have.
        UnknownJoint: if a locked joint is not in the model.
        InvalidInput: if a lock value does not fit its joint, or couplings form a cycle.
    """
    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f"robot description not found: {path}")
    full = _parse_urdf(path, free_flyer)
    if profile is not None:
        profile.check_model(full)
    dirs = [Path(d) for d in package_dirs]
    dirs += [d for d in default_package_dirs(path) if d not in dirs]
    collision = None
    if load_collision:
        try:
            collision = pin.buildGeomFromUrdf(
                full, str(path), pin.GeometryType.COLLISION, package_dirs=[str(d) for d in dirs]
            )
        except (ValueError, RuntimeError) as exc:
            raise ModelFileError(
                f"cannot load the collision geometry of {path}: {exc} (searched: "
                f"{', '.join(str(d) for d in dirs[:3])}{', ...' if len(dirs) > 3 else ''}; "
                f"pass load_collision=False for the kinematics only)"
            ) from exc

    joint_ids = {str(full.names[j]): j for j in range(1, int(full.njoints))}
    merged: dict[str, JointCoupling] = {}
    ignored: list[tuple[MimicTag, str]] = []
    explicit = {c.joint: c for c in couplings or ()}
    for coupling in explicit.values():
        for joint in (coupling.joint, coupling.driver):
            if joint not in joint_ids:
                raise UnknownJoint(joint, joint_ids)
    replaced: tuple[MimicTag, ...] = ()
    if use_mimic:
        merged, ignored, replaced = _mimic_couplings(full, path, joint_ids, set(explicit))
    merged.update(explicit)
    resolved = _resolve_chains(merged)
    try:
        unlocked = ActuationMap(full, tuple(resolved.values()))
    except InvalidInput:
        unlocked = None  # an explicit coupling the Robot constructor will report

    locks: dict[str, tuple[float, ...]] = {}
    for name, value in (locked_joints or {}).items():
        locks[name] = tuple(float(v) for v in lock_coordinates(full, name, value))
    for coupling in resolved.values():  # a locked driver locks what it drives
        if coupling.driver in locks and coupling.joint not in locks:
            driver_value = locks[coupling.driver][0]
            locks[coupling.joint] = (coupling.ratio * driver_value + coupling.offset,)
    in_force = tuple(c for c in resolved.values() if c.joint not in locks)

    model, collision_model = full, collision
    if locks:
        q_reference = np.array(pin.neutral(full), dtype=float)
        for name, value in locks.items():
            start = int(full.joints[joint_ids[name]].idx_q)
            q_reference[start : start + len(value)] = value
        lock_ids = sorted(joint_ids[name] for name in locks)
        if collision is not None:
            model, collision_model = pin.buildReducedModel(full, collision, lock_ids, q_reference)
        else:
            model = pin.buildReducedModel(full, lock_ids, q_reference)
    if profile is not None:
        profile.model_posture(model, in_force)
    collision_fits: dict[str, ShapeFit] = {}
    if (
        profile is not None
        and collision_model is not None
        and (profile.collision_capsules or profile.collision_convex)
    ):
        profile.check_collision(model, collision_model)
        collision_fits = simplify_collision_model(
            model, collision_model, profile.collision_capsules, profile.collision_convex
        )
    return LoadedModel(
        urdf_path=path,
        model=model,
        collision_model=collision_model,
        couplings=in_force,
        locked_joints=dict(sorted(locks.items(), key=lambda item: joint_ids[item[0]])),
        free_flyer=free_flyer,
        package_dirs=tuple(dirs),
        ignored_mimic=tuple(ignored),
        replaced_mimic=replaced,
        full_joint_names=tuple(joint_ids),
        full_nq=int(full.nq),
        full_nv=int(full.nv),
        full_nframes=int(full.nframes),
        unlocked_nq=unlocked.nq if unlocked is not None else int(full.nq),
        unlocked_nv=unlocked.nv if unlocked is not None else int(full.nv),
        collision_fits=collision_fits,
        urdf_layout=UrdfLayout.of_models(full, model, locks) if locks else None,
    )


def robot_from_urdf(
    cls: type[Robot],
    path: str | Path,
    fingertips: Sequence[str] = (),
    palms: Sequence[str] = (),
    *,
    name: str | None = None,
    profile: RobotProfile | None = None,
    **options: Any,
) -> tuple[Robot, LoadedModel]:
    """Build a ``cls`` robot from a URDF (the body of ``Robot.from_urdf``).

    Args:
        cls: The robot class.
        path: The URDF file.
        fingertips: Fingertip frame names.
        palms: Palm frame names.
        name: Label; defaults to the file's stem.
        profile: Kept on the robot as ``robot.profile``; its names and posture are checked
            on the model.
        **options: The other keyword arguments of :func:`load_urdf_model`.

    Returns:
        The robot and the :class:`LoadedModel` it was built from.

    Raises:
        ModelFileError: as :func:`load_urdf_model`, and for a model without a moving joint.
    """
    loaded = load_urdf_model(path, profile=profile, **options)
    if int(loaded.model.nv) == 0:
        hint = "" if loaded.free_flyer else "; free_flyer=True makes its root body move"
        raise ModelFileError(
            f"{loaded.urdf_path}: the model has no moving joint left to control "
            f"({len(loaded.full_joint_names)} in the file, {len(loaded.locked_joints)} locked)"
            f"{hint}"
        )
    robot = cls(
        loaded.model,
        fingertips,
        palms,
        collision_model=loaded.collision_model,
        urdf_path=loaded.urdf_path,
        name=name if name is not None else loaded.urdf_path.stem,
        couplings=loaded.couplings,
        profile=profile,
    )
    robot.collision_fits = dict(loaded.collision_fits)
    if loaded.urdf_layout is not None:
        robot.urdf_layout = loaded.urdf_layout
    return robot, loaded


# ---------------------------------------------------------------------------- by name


def resolve_profile(
    name: str, profile: RobotProfile | str | Path | None = AUTO_PROFILE
) -> tuple[Path, RobotProfile | None]:
    """The URDF and the profile ``Robot.load(name, profile=...)`` uses.

    Args:
        name: A bundled profile's name or an example-robot-data robot's.
        profile: :data:`AUTO_PROFILE` (the bundled profile ``name`` if there is one), a
            profile, a bundled profile's name or a profile file, or None for no profile (the
            bare URDF: a bundled profile's own file, else example-robot-data's).

    Raises:
        UnknownRobot: if ``name`` is neither (the message lists both kinds).
        ProfileError: if a profile file is malformed.
    """
    bundled = bundled_profiles()
    chosen: RobotProfile | None
    if isinstance(profile, RobotProfile):
        chosen = profile
    elif profile is None:
        chosen = None
    elif isinstance(profile, str) and profile == AUTO_PROFILE:
        chosen = load_profile(bundled[name]) if name in bundled else None
    else:
        chosen = load_profile(profile)
    if chosen is not None:
        return chosen.urdf_path(), chosen
    if name in bundled:
        return load_profile(bundled[name]).urdf_path(), None
    try:
        return erd.urdf_path(name), None
    except UnknownRobot as exc:
        if not erd.is_installed():
            raise UnknownRobot(name, bundled) from exc
        raise UnknownRobot(name, {*bundled, *erd.installed_urdfs()}) from exc


def load_robot(
    cls: type[Robot],
    name: str,
    *,
    profile: RobotProfile | str | Path | None = AUTO_PROFILE,
    fingertips: Sequence[str] | None = None,
    palms: Sequence[str] | None = None,
    load_collision: bool = True,
    free_flyer: bool | None = None,
    locked_joints: Mapping[str, LockValue] | None = None,
    couplings: Sequence[JointCoupling] | None = None,
    package_dirs: Sequence[str | Path] = (),
    use_mimic: bool = True,
) -> tuple[Robot, LoadedModel]:
    """Load a robot by name (the body of ``Robot.load``).

    Each argument left None takes the profile's value (none: no fingertips or palms, fixed
    base, no lock, no explicit coupling); given, it replaces it.

    Returns:
        The robot (``robot.profile`` set) and the :class:`LoadedModel` it was built from.

    Raises:
        UnknownRobot: as :func:`resolve_profile`.
        ProfileError: if the profile is malformed or names what the model does not have.
        ModelFileError: if the URDF or its meshes cannot be loaded.
    """
    urdf, chosen = resolve_profile(name, profile)
    if chosen is None:
        chosen_tips: Sequence[str] = ()
        chosen_palms: Sequence[str] = ()
        chosen_locks: Mapping[str, LockValue] | None = None
        chosen_couplings: Sequence[JointCoupling] | None = None
        chosen_free_flyer = False
    else:
        chosen_tips, chosen_palms = chosen.fingertips, chosen.palms
        chosen_locks, chosen_couplings = chosen.locked_joints, chosen.couplings
        chosen_free_flyer = chosen.free_flyer
    return robot_from_urdf(
        cls,
        urdf,
        tuple(chosen_tips if fingertips is None else fingertips),
        tuple(chosen_palms if palms is None else palms),
        name=name,
        profile=chosen,
        package_dirs=package_dirs,
        load_collision=load_collision,
        free_flyer=chosen_free_flyer if free_flyer is None else free_flyer,
        locked_joints=chosen_locks if locked_joints is None else locked_joints,
        couplings=chosen_couplings if couplings is None else couplings,
        use_mimic=use_mimic,
    )


def loadable_robots() -> list[LoadableRobot]:
    """Every robot ``Robot.load`` can load: bundled profiles, then example-robot-data URDFs.

    Raises:
        ProfileError: if a bundled profile is malformed.
    """
    entries: list[LoadableRobot] = []
    profiles = bundled_profiles()
    for name, path in profiles.items():
        profile = load_profile(path)
        entries.append(LoadableRobot(name, "profile", path, profile.source, profile.description))
    for name, path in erd.installed_urdfs().items():
        folder = path.parent.parent.name if path.parent.name in ("urdf", "robots") else ""
        entries.append(
            LoadableRobot(
                name, "example-robot-data", path, folder or path.parent.name, "", name in profiles
            )
        )
    return entries


# ---------------------------------------------------------------------------- summary


def describe_model(robot: Robot, loaded: LoadedModel) -> str:
    """What loading did: file, base, joints and coordinates before and after, locks, mimic.

    The counts are computed from the models: ``model joints`` before locking (and after),
    the controller's coordinates (after couplings and locks), and what the couplings alone
    would leave without the locks.
    """
    model = loaded.model
    lines = [f"Model of {robot.name!r}: {loaded.urdf_path}"]
    profile = getattr(robot, "profile", None)
    if profile is not None:
        lines.append(f"  profile: {profile.path or profile.name} ({profile.source})")
    root_link = next((str(f.name) for f in model.frames if f.type == pin.FrameType.BODY), "")
    if int(model.njoints) > 1 and model.joints[1].shortname() == "JointModelFreeFlyer":
        base = f"free flyer ({model.names[1]}, carrying {root_link})"
    else:
        base = f"fixed ({root_link or 'universe'})"
    lines.append(f"  base: {base}")
    n_full, n_model = len(loaded.full_joint_names), int(model.njoints) - 1
    after = f" (after locking {n_model})" if loaded.locked_joints else ""
    lines.append(
        f"  model joints: {n_full}{after}; model nq = {loaded.full_nq}, nv = {loaded.full_nv}"
        + (f" (after locking {model.nq}, {model.nv})" if loaded.locked_joints else "")
    )
    lines.append(
        f"  frames: {loaded.full_nframes}"
        + (f" (after locking {model.nframes})" if model.nframes != loaded.full_nframes else "")
    )
    if loaded.collision_model is not None:
        fitted = [fit.kind for fit in loaded.collision_fits.values()]
        shapes = (
            f" ({fitted.count('capsule')} meshes as capsules, {fitted.count('convex')} as "
            f"convex hulls: [collision])"
            if fitted
            else ""
        )
        lines.append(f"  collision geometries: {loaded.collision_model.ngeoms}{shapes}")
    else:
        lines.append("  collision geometries: not loaded")
    if loaded.locked_joints:
        locks = ", ".join(f"{n} = {_fmt(v)}" for n, v in loaded.locked_joints.items())
        lines.append(f"  locked joints ({len(loaded.locked_joints)}): {locks}")
    else:
        lines.append("  locked joints: none")
    lines.append(f"  couplings: {len(robot.couplings)}" + ("" if robot.couplings else " (none)"))
    for tag, reason in loaded.ignored_mimic:
        lines.append(f"  ignored URDF mimic tag: {tag.joint} <- {tag.driver!r} ({reason})")
    if loaded.replaced_mimic:
        lines.append(
            f"  URDF mimic tags replaced by explicit couplings: {len(loaded.replaced_mimic)} ("
            + ", ".join(f"{t.joint} <- {t.driver!r}" for t in loaded.replaced_mimic)
            + ")"
        )
    unlocked = (
        f"; without the locks {loaded.unlocked_nq}, {loaded.unlocked_nv}"
        if loaded.locked_joints
        else ""
    )
    lines.append(
        f"  controller coordinates: nq = {robot.nq}, nv = {robot.nv}"
        f" (model {model.nq}, {model.nv} less {len(robot.couplings)} coupled{unlocked})"
    )
    lines.append(f"  fingertips ({len(robot.fingertips)}): {', '.join(robot.fingertips) or 'none'}")
    if profile is not None:
        for tip in robot.fingertips:
            pad = profile.pad_frame(tip)
            lines.append(
                f"    pad of {tip}: normal ({_fmt(pad.normal)}), offset ({_fmt(pad.offset)}) m"
            )
    lines.append(f"  palms ({len(robot.palms)}): {', '.join(robot.palms) or 'none'}")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- internal


def _parse_urdf(path: Path, free_flyer: bool) -> pin.Model:
    """``pinocchio.buildModelFromUrdf``, with urdfdom's reasons in the error message.

    urdfdom prints why it refuses a file on the process's stderr (file descriptor 2) and
    Pinocchio raises a generic error; the parse runs with descriptor 2 sent to a temporary
    file, whose text goes into the :class:`ModelFileError` (or, on success, into a
    :func:`warnings.warn`: what urdfdom says about a file it accepts is a warning).

    Raises:
        ModelFileError: naming the file and urdfdom's reasons.
    """
    error: Exception | None = None
    model = None
    with _stderr_captured() as captured:
        try:
            if free_flyer:
                model = pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer())
            else:
                model = pin.buildModelFromUrdf(str(path))
        except (ValueError, RuntimeError) as exc:
            error = exc
    text = "".join(captured)
    if error is None and model is not None:
        if text.strip():
            warnings.warn(f"{path}: urdfdom: {text.strip()}", UserWarning, stacklevel=3)
        return model
    reasons = [
        line.removeprefix("Error:").strip()
        for line in text.splitlines()
        if line.strip() and not line.strip().startswith("at line")
    ]
    detail = f" (urdfdom: {'; '.join(reasons)})" if reasons else ""
    raise ModelFileError(f"cannot parse robot description {path}: {error}{detail}") from error


@contextlib.contextmanager
def _stderr_captured() -> Iterator[list[str]]:
    """Send file descriptor 2 to a temporary file; yield a list that receives its text."""
    captured: list[str] = []
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):  # no usable descriptor 2: nothing to capture
        yield captured
        return
    with tempfile.TemporaryFile() as sink:
        os.dup2(sink.fileno(), 2)
        try:
            yield captured
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            sink.seek(0)
            captured.append(sink.read().decode("utf-8", errors="replace"))


def _mimic_couplings(
    model: pin.Model, path: Path, joint_ids: Mapping[str, int], explicit: set[str]
) -> tuple[dict[str, JointCoupling], list[tuple[MimicTag, str]], tuple[MimicTag, ...]]:
    """The URDF's mimic tags as couplings: ``(valid ones, ignored ones + reason, replaced)``.

    Tags of joints in ``explicit`` are replaced by those couplings, valid or not, without a
    warning; the other invalid tags are warned about.
    """
    couplings: dict[str, JointCoupling] = {}
    ignored: list[tuple[MimicTag, str]] = []
    replaced: list[MimicTag] = []
    for tag in read_mimic_tags(path):
        if tag.joint not in joint_ids:  # a fixed joint (or absent): nothing moves
            continue
        if tag.joint in explicit:
            replaced.append(tag)
            continue
        reason = None
        if tag.driver not in joint_ids:
            reason = f"the driver {tag.driver!r} is not a joint of the model"
        elif tag.multiplier == 0.0:
            reason = "multiplier 0 (lock the joint instead)"
        elif tag.driver == tag.joint:
            reason = "a joint cannot mimic itself"
        else:
            for role, name in (("joint", tag.joint), ("driver", tag.driver)):
                joint = model.joints[joint_ids[name]]
                if (int(joint.nq), int(joint.nv)) != (1, 1):
                    reason = f"the {role} {name!r} is not a 1-DOF joint ({joint.shortname()})"
                    break
        if reason is not None:
            ignored.append((tag, reason))
            continue
        couplings[tag.joint] = JointCoupling(tag.joint, tag.driver, tag.multiplier, tag.offset)
    if ignored:
        listing = "; ".join(f"{t.joint} <- {t.driver!r}: {r}" for t, r in ignored)
        warnings.warn(
            f"{path}: {len(ignored)} <mimic> tag(s) ignored: {listing}", UserWarning, stacklevel=2
        )
    return couplings, ignored, tuple(replaced)


def _resolve_chains(couplings: Mapping[str, JointCoupling]) -> dict[str, JointCoupling]:
    """Couplings with every driver actuated: ``a <- b <- c`` becomes ``a <- c``.

    Raises:
        InvalidInput: if the couplings form a cycle.
    """
    resolved: dict[str, JointCoupling] = {}
    for joint, coupling in couplings.items():
        ratio, offset, driver = coupling.ratio, coupling.offset, coupling.driver
        seen = [joint]
        while driver in couplings:
            if driver in seen:
                raise InvalidInput(f"couplings form a cycle: {' <- '.join([*seen, driver])}")
            seen.append(driver)
            upstream = couplings[driver]
            ratio, offset = ratio * upstream.ratio, ratio * upstream.offset + offset
            driver = upstream.driver
        resolved[joint] = JointCoupling(joint, driver, ratio, offset)
    return resolved


def _fmt(values: Sequence[float] | np.ndarray) -> str:
    return ", ".join(f"{float(v):.6g}" for v in values)
