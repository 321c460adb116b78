"""Model mismatch between the controller and the plant: the plant's own scenario and robot.

The controller keeps the nominal model; the plant is built from a copy of the scenario
whose object sits ``object_pose_error`` away and whose pads are ``1 + pad_stiffness_error``
as stiff, and (PyBullet) from a copy of the robot's URDF whose joint origins are
``link_length_error`` longer or shorter (a random sign per joint).
"""

from __future__ import annotations

import tempfile
import xml.etree.ElementTree as ET
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ModelFileError
from .plan import FaultPlan


def plant_scenario(scenario: Any, plan: FaultPlan) -> Any:
    """The scenario the plant is built from: object pose and pad stiffness with their errors.

    ``object_pose_error = (dx, dy, dyaw)`` moves ``[object] position`` by ``(dx, dy, 0)``
    and turns its ``orientation`` by ``dyaw`` about z (its yaw); ``pad_stiffness_error``
    scales ``[pads] stiffness``.
    """
    dx, dy, dyaw = plan.object_pose_error
    if not (dx or dy or dyaw or plan.pad_stiffness_error):
        return scenario
    data = scenario.copied_data()
    position = [float(v) for v in data["object"]["position"]]
    data["object"]["position"] = [position[0] + dx, position[1] + dy, position[2]]
    roll, pitch, yaw = (float(v) for v in data["object"]["orientation"])
    data["object"]["orientation"] = [roll, pitch, yaw + dyaw]
    data["pads"]["stiffness"] = float(data["pads"]["stiffness"]) * (1.0 + plan.pad_stiffness_error)
    return replace(scenario, data=data)


def perturbed_urdf(urdf: Path, error: float, seed: int, folder: Path | None = None) -> Path:
    """A copy of ``urdf`` whose moving joints sit ``+-error`` (m) farther from their parents.

    Each revolute, continuous or prismatic joint whose ``<origin xyz>`` is not zero has it
    scaled to length ``|xyz| + s error`` with a sign ``s`` drawn per joint from ``seed``;
    relative and ``package://`` mesh file names are made absolute (:func:`_absolute_mesh`),
    so the copy loads from anywhere, in Pinocchio and in PyBullet.

    Args:
        urdf: The URDF file.
        error: Length error (m), >= 0.
        seed: Seed of the signs.
        folder: Where the copy goes (default: a new temporary folder).

    Raises:
        ModelFileError: if the file cannot be parsed.
    """
    try:
        tree = ET.parse(urdf)
    except (OSError, ET.ParseError) as exc:
        raise ModelFileError(f"{urdf}: cannot perturb its link lengths: {exc}") from exc
    rng = np.random.default_rng(seed)
    for joint in tree.getroot().iter("joint"):
        origin = joint.find("origin")
        if joint.get("type") not in ("revolute", "continuous", "prismatic") or origin is None:
            continue
        xyz = np.array([float(v) for v in origin.get("xyz", "0 0 0").split()])
        length = float(np.linalg.norm(xyz))
        if length < 1e-9:
            continue
        sign = 1.0 if rng.random() < 0.5 else -1.0
        scaled = xyz * (length + sign * error) / length
        origin.set("xyz", " ".join(repr(float(v)) for v in scaled))
    for mesh in tree.getroot().iter("mesh"):
        found = _absolute_mesh(urdf, mesh.get("filename", ""))
        if found is not None:
            mesh.set("filename", found)
    target = Path(tempfile.mkdtemp(prefix="wbqp-mismatch-")) if folder is None else folder
    out = target / f"{urdf.stem}_mismatch.urdf"
    tree.write(out, encoding="utf-8", xml_declaration=True)
    return out


def _absolute_mesh(urdf: Path, name: str) -> str | None:
    """The absolute path of a mesh file name of ``urdf``, or None to leave the name as it is.

    A relative name is taken from the URDF's folder; a ``package://PKG/path`` name is looked
    for as ``PKG/path`` in the URDF's folder and each folder above it (as PyBullet does,
    which cannot find it from a copy elsewhere: ALEX.md section 3); other URLs, absolute
    names and packages found nowhere there are left to the loaders' own search.
    """
    if not name or Path(name).is_absolute():
        return None
    if name.startswith("package://"):
        relative = name.removeprefix("package://")
        for folder in urdf.resolve().parents:
            if (folder / relative).is_file():
                return str(folder / relative)
        return None
    if "://" in name:
        return None
    return str((urdf.parent / name).resolve())


def plant_robot(robot: Any, plan: FaultPlan) -> tuple[Any, Path | None]:
    """The plant's robot and URDF: ``robot`` itself, or one with perturbed link lengths."""
    if plan.link_length_error == 0.0:
        return robot, None
    from ..model.robot import Robot

    source = robot.urdf_path
    if source is None:
        raise ModelFileError(f"robot {robot.name!r} has no URDF file to perturb")
    path = perturbed_urdf(Path(source), plan.link_length_error, plan.seed)
    profile = robot.profile
    if profile is None:
        return Robot.from_urdf(path, robot.fingertips, robot.palms), path
    return Robot.load(robot.name, profile=replace(profile, urdf=path)), path


__all__ = ["perturbed_urdf", "plant_robot", "plant_scenario"]
