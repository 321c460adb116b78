"""Write ``planar_bimanual.urdf``: two planar 7-DOF grippers of the object-exchange case study.

The geometry is the one of ``docs/case-study.md`` (paper section V): two identical grippers in the
world x-y plane (z up), every joint revolute about z. Each gripper has three arm joints, a
palm (the branch point) and two fingers of two joints each, ending in a fingertip link
``tip_i`` whose origin is the centre of the soft pad (the rigid fingertip point of the paper).

Tree, per gripper ``G`` (A at (-0.5, 0, 0) heading 0, B at (+0.5, 0, 0) heading pi)::

    world -> G_base -> G_arm_1 -> G_arm_2 -> G_arm_3 -> palm_G -+- G_finger1_1 -> G_finger1_2 -> tip
                                                                +- G_finger2_1 -> G_finger2_2 -> tip

Elements are written depth first in exactly this order, so that Pinocchio's configuration
vector comes out as ``A_arm_1 A_arm_2 A_arm_3 A_finger1_1 A_finger1_2 A_finger2_1 A_finger2_2``
followed by the same seven joints of B.

Every link (also ``world``, the bases, palms and tips) carries an ``<inertial>``: PyBullet
would give 1 kg to a link without one. Collision bodies are cylinders (urdfdom, hence
Pinocchio, does not parse ``<capsule>``); the last finger link's cylinder stops
``pad_clearance`` short of the tip so that only the pad sphere sits at the fingertip.

Run ``python robots/planar_bimanual/build_urdf.py`` to regenerate the committed file; the
output is deterministic (a test checks that it is byte-identical to the committed one).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

URDF_PATH = Path(__file__).with_name("planar_bimanual.urdf")

RGBA = tuple[float, float, float, float]


@dataclass(frozen=True)
class GripperPlacement:
    """Where one gripper's base sits in the world frame.

    Attributes:
        name: Gripper label used in link and joint names ("A", "B").
        base_xyz: Base position in the world frame [m].
        base_yaw: Base heading about world z [rad].
        color: Visual colour of the gripper's links (RGBA, 0-1).
        first_tip: Index of the fingertip of finger one (finger two gets ``first_tip + 1``).
    """

    name: str
    base_xyz: tuple[float, float, float]
    base_yaw: float
    color: RGBA
    first_tip: int


def _default_grippers() -> tuple[GripperPlacement, ...]:
    return (
        GripperPlacement("A", (-0.5, 0.0, 0.0), 0.0, (0.27, 0.51, 0.71, 1.0), 1),  # steel blue
        GripperPlacement("B", (0.5, 0.0, 0.0), math.pi, (1.0, 0.55, 0.0, 1.0), 3),  # orange
    )


@dataclass(frozen=True)
class PlanarBimanualParams:
    """Parameters of the planar bimanual robot (defaults: the case study, SI units).

    Attributes:
        robot_name: ``<robot name=...>``.
        grippers: Base placement, colour and fingertip numbering of each gripper.
        arm_lengths: Arm link lengths along the local x axis [m].
        finger_lengths: Finger link lengths along the local x axis [m].
        arm_masses: Arm link masses [kg].
        finger_masses: Finger link masses [kg].
        palm_mass: Palm link mass [kg].
        tip_mass: Fingertip (pad) link mass [kg].
        base_mass: Mass of each world-fixed base link [kg] (never moves; avoids PyBullet's 1 kg).
        world_mass: Mass of the ``world`` root link [kg] (placeholder, same reason).
        arm_radius: Arm collision/visual cylinder radius [m].
        finger_radius: Finger collision/visual cylinder radius [m].
        pad_radius: Fingertip pad sphere radius [m] (the pad rest length l = 5 mm).
        pad_clearance: Gap between the last finger link's cylinder end and the tip [m].
        palm_radius: Palm visual sphere radius, also used for its inertia [m].
        base_radius: Base visual disk radius [m].
        base_height: Base visual disk height [m].
        lower_limit: Lower mechanical joint limit [rad] (wider than the +-110 deg safe band).
        upper_limit: Upper mechanical joint limit [rad].
        velocity_limit: Joint velocity limit [rad/s].
        effort_limit: Joint torque limit [N m].
        damping: Viscous joint damping [N m s/rad].
        pad_color: Visual colour of the pads (RGBA, 0-1).
    """

    robot_name: str = "planar_bimanual"
    grippers: tuple[GripperPlacement, ...] = field(default_factory=_default_grippers)
    arm_lengths: tuple[float, float, float] = (0.20, 0.16, 0.06)  # m
    finger_lengths: tuple[float, float] = (0.09, 0.08)  # m
    arm_masses: tuple[float, float, float] = (0.4, 0.3, 0.1)  # kg
    finger_masses: tuple[float, float] = (0.03, 0.02)  # kg
    palm_mass: float = 0.05  # kg
    tip_mass: float = 0.005  # kg
    base_mass: float = 0.5  # kg
    world_mass: float = 0.001  # kg
    arm_radius: float = 0.012  # m
    finger_radius: float = 0.004  # m
    pad_radius: float = 0.005  # m
    pad_clearance: float = 0.006  # m
    palm_radius: float = 0.012  # m
    base_radius: float = 0.03  # m
    base_height: float = 0.02  # m
    lower_limit: float = -2.618  # rad (-150 deg)
    upper_limit: float = 2.618  # rad (+150 deg)
    velocity_limit: float = 3.0  # rad/s
    effort_limit: float = 20.0  # N m
    damping: float = 0.01  # N m s/rad
    pad_color: RGBA = (0.25, 0.25, 0.25, 1.0)  # dark grey


def _num(value: float) -> str:
    """Shortest round-trip text of a float, without a negative zero."""
    value = float(value)
    if value == 0.0:
        return "0"
    text = repr(value)
    return text[:-2] if text.endswith(".0") else text


def _vec(values: Sequence[float]) -> str:
    return " ".join(_num(v) for v in values)


def _origin(xyz: Sequence[float] = (0.0, 0.0, 0.0), rpy: Sequence[float] = (0.0, 0.0, 0.0)) -> str:
    return f'<origin xyz="{_vec(xyz)}" rpy="{_vec(rpy)}"/>'


def _inertial(mass: float, com_x: float, ixx: float, iyy: float, izz: float) -> list[str]:
    return [
        "    <inertial>",
        f"      {_origin((com_x, 0.0, 0.0))}",
        f'      <mass value="{_num(mass)}"/>',
        f'      <inertia ixx="{_num(ixx)}" ixy="0" ixz="0" iyy="{_num(iyy)}" iyz="0" '
        f'izz="{_num(izz)}"/>',
        "    </inertial>",
    ]


def _rod_inertial(mass: float, length: float, radius: float) -> list[str]:
    """Solid cylinder along local x, centre of mass at mid-link."""
    axial = 0.5 * mass * radius**2
    transverse = mass * (3.0 * radius**2 + length**2) / 12.0
    return _inertial(mass, 0.5 * length, axial, transverse, transverse)


def _sphere_inertial(mass: float, radius: float) -> list[str]:
    moment = 0.4 * mass * radius**2
    return _inertial(mass, 0.0, moment, moment, moment)


def _x_cylinder(tag: str, start: float, stop: float, radius: float, material: str) -> list[str]:
    """A cylinder from x = start to x = stop (URDF cylinders lie along z: pitch by pi/2)."""
    lines = [
        f"    <{tag}>",
        f"      {_origin((0.5 * (start + stop), 0.0, 0.0), (0.0, 0.5 * math.pi, 0.0))}",
        f'      <geometry><cylinder radius="{_num(radius)}" length="{_num(stop - start)}"/>'
        "</geometry>",
    ]
    if tag == "visual":
        lines.append(f'      <material name="{material}"/>')
    lines.append(f"    </{tag}>")
    return lines


def _sphere(tag: str, radius: float, material: str) -> list[str]:
    lines = [
        f"    <{tag}>",
        f"      {_origin()}",
        f'      <geometry><sphere radius="{_num(radius)}"/></geometry>',
    ]
    if tag == "visual":
        lines.append(f'      <material name="{material}"/>')
    lines.append(f"    </{tag}>")
    return lines


def _link(name: str, body: list[str]) -> list[str]:
    return [f'  <link name="{name}">', *body, "  </link>"]


def _fixed_joint(name: str, parent: str, child: str, xyz: Sequence[float], yaw: float) -> list[str]:
    return [
        f'  <joint name="{name}" type="fixed">',
        f"    {_origin(xyz, (0.0, 0.0, yaw))}",
        f'    <parent link="{parent}"/>',
        f'    <child link="{child}"/>',
        "  </joint>",
    ]


def _revolute_joint(
    name: str, parent: str, child: str, offset_x: float, params: PlanarBimanualParams
) -> list[str]:
    return [
        f'  <joint name="{name}" type="revolute">',
        f"    {_origin((offset_x, 0.0, 0.0))}",
        f'    <parent link="{parent}"/>',
        f'    <child link="{child}"/>',
        '    <axis xyz="0 0 1"/>',
        f'    <limit lower="{_num(params.lower_limit)}" upper="{_num(params.upper_limit)}" '
        f'effort="{_num(params.effort_limit)}" velocity="{_num(params.velocity_limit)}"/>',
        f'    <dynamics damping="{_num(params.damping)}" friction="0"/>',
        "  </joint>",
    ]


def _gripper(g: GripperPlacement, params: PlanarBimanualParams) -> list[str]:
    material = f"gripper_{g.name}"
    lines: list[str] = []
    base = f"{g.name}_base"
    lines += _fixed_joint(f"{g.name}_base_joint", "world", base, g.base_xyz, g.base_yaw)
    base_body = _inertial(
        params.base_mass,
        0.0,
        params.base_mass * (3 * params.base_radius**2 + params.base_height**2) / 12.0,
        params.base_mass * (3 * params.base_radius**2 + params.base_height**2) / 12.0,
        0.5 * params.base_mass * params.base_radius**2,
    )
    base_body += [
        "    <visual>",
        f"      {_origin((0.0, 0.0, -0.5 * params.base_height))}",
        f'      <geometry><cylinder radius="{_num(params.base_radius)}" '
        f'length="{_num(params.base_height)}"/></geometry>',
        f'      <material name="{material}"/>',
        "    </visual>",
    ]
    lines += _link(base, base_body)

    parent, offset = base, 0.0
    for k, (length, mass) in enumerate(zip(params.arm_lengths, params.arm_masses), start=1):
        link = f"{g.name}_arm_link_{k}"
        lines += _revolute_joint(f"{g.name}_arm_{k}", parent, link, offset, params)
        body = _rod_inertial(mass, length, params.arm_radius)
        body += _x_cylinder("visual", 0.0, length, params.arm_radius, material)
        body += _x_cylinder("collision", 0.0, length, params.arm_radius, "")
        lines += _link(link, body)
        parent, offset = link, length

    palm = f"palm_{g.name}"
    lines += _fixed_joint(f"{g.name}_palm_joint", parent, palm, (offset, 0.0, 0.0), 0.0)
    palm_body = _sphere_inertial(params.palm_mass, params.palm_radius)
    palm_body += _sphere("visual", params.palm_radius, material)
    lines += _link(palm, palm_body)

    n_links = len(params.finger_lengths)
    for finger in (1, 2):
        parent, offset = palm, 0.0
        for k, (length, mass) in enumerate(zip(params.finger_lengths, params.finger_masses), 1):
            link = f"{g.name}_finger{finger}_link_{k}"
            lines += _revolute_joint(f"{g.name}_finger{finger}_{k}", parent, link, offset, params)
            stop = length - params.pad_clearance if k == n_links else length
            body = _rod_inertial(mass, length, params.finger_radius)
            body += _x_cylinder("visual", 0.0, stop, params.finger_radius, material)
            body += _x_cylinder("collision", 0.0, stop, params.finger_radius, "")
            lines += _link(link, body)
            parent, offset = link, length
        tip = f"tip_{g.first_tip + finger - 1}"
        lines += _fixed_joint(f"{tip}_joint", parent, tip, (offset, 0.0, 0.0), 0.0)
        tip_body = _sphere_inertial(params.tip_mass, params.pad_radius)
        tip_body += _sphere("visual", params.pad_radius, "pad")
        tip_body += _sphere("collision", params.pad_radius, "pad")
        lines += _link(tip, tip_body)
    return lines


def build_urdf(params: PlanarBimanualParams | None = None) -> str:
    """Return the URDF text of the planar bimanual robot.

    Args:
        params: Geometry, masses, limits and colours; ``None`` for the case-study defaults.

    Returns:
        The URDF document (deterministic: same parameters, same bytes), ending in a newline.
    """
    params = PlanarBimanualParams() if params is None else params
    lines = [
        '<?xml version="1.0"?>',
        "<!-- Generated by robots/planar_bimanual/build_urdf.py: do not edit by hand. -->",
        f'<robot name="{params.robot_name}">',
    ]
    for g in params.grippers:
        lines.append(
            f'  <material name="gripper_{g.name}"><color rgba="{_vec(g.color)}"/></material>'
        )
    lines.append(f'  <material name="pad"><color rgba="{_vec(params.pad_color)}"/></material>')
    world_moment = 1e-6
    lines += _link(
        "world", _inertial(params.world_mass, 0.0, world_moment, world_moment, world_moment)
    )
    for g in params.grippers:
        lines += _gripper(g, params)
    lines.append("</robot>")
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> None:
    """Write the URDF (default: ``planar_bimanual.urdf`` next to this script)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--out", type=Path, default=URDF_PATH, help="output file")
    args = parser.parse_args(argv)
    args.out.write_text(build_urdf(), encoding="utf-8")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
