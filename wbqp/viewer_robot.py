"""The robot in the Meshcat scene: its URDF's visual geometry, meshes included, per joint.

:class:`RobotDrawing` builds the robot's visual model with Pinocchio
(``pinocchio.buildGeomFromUrdf``, mesh files resolved offline from the URDF's folders and
example-robot-data's installed ``share`` folder; :func:`wbqp.model.loading.default_package_dirs`),
sends each geometry once, fixed in the node of its joint, and gives per frame one transform
per joint. Primitives (boxes, spheres, cylinders, capsules) are Meshcat primitives; meshes
(Alex's 44 OBJ files, loaded by Pinocchio as coal ``BVHModel``) are sent as binary triangle
meshes (:func:`wbqp.viewer_shapes.triangle_mesh`): 60804 vertices and 114404 triangles,
1.4 MB, once per scene; frames carry transforms only.

Colours: the URDF's materials. A URDF without any (every geometry Pinocchio's default
grey, as Alex's) is coloured as the planar grippers are: steel blue for the joints that move
only the fingertips of the first palm (``robot.palms[0]``: Alex's left arm and hand), orange
for the second's, light grey for the rest (torso, head).

:func:`framing` places the camera of the 3/4 view: the scene's centre, and the distance that
shows the robot's joints, fingertips and the object in Meshcat's 75 degree field of view.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterable
from typing import Any

import numpy as np

from .errors import InvalidInput, WbqpError

FloatArray = np.ndarray

ROBOT_PATH = "wbqp/robot"
"""Meshcat path of the robot's nodes (``wbqp/robot/joint_<id>``)."""

SIDE_COLOURS = (0x4582B5, 0xFF8C00)
"""Colours of the two hands' joints when the URDF gives none (the planar grippers' colours:
steel blue, orange)."""
BODY_COLOUR = 0xC8CBD0
"""Colour of the other joints' geometry when the URDF gives none (light grey)."""

_DEFAULT_GREY = (0.9, 0.9, 0.9, 1.0)  # Pinocchio's meshColor of a geometry without material
FIELD_OF_VIEW_DEG = 75.0
"""Meshcat's default camera: vertical field of view (degrees)."""
ASPECT = 4.0 / 3.0
"""Width over height of the narrowest window the 3/4 view frames the scene for."""
THREE_QUARTER = np.array([0.9, -0.9, 0.7]) / np.linalg.norm([0.9, -0.9, 0.7])
"""Direction from the scene's centre to the camera of the 3/4 view (world frame): in front
of the robot (+x), to its right (-y), above (+z)."""


class ViewerError(WbqpError):
    """The viewer could not draw the scene, start or reach its Meshcat server."""


class RobotDrawing:
    """The visual geometry of a robot as Meshcat nodes, one node per joint.

    Args:
        robot: A :class:`~wbqp.model.robot.Robot` with a URDF file.

    Attributes:
        robot: The robot.
        visual_model: Its Pinocchio visual model (on ``robot.model``: locked joints' links
            are fixed to their parents at the locked values).
        moving_joints: Model joint ids that carry geometry.
        colours: Colour (``0xRRGGBB``) and opacity of each visual geometry.

    Raises:
        ViewerError: if the robot has no URDF file.
    """

    def __init__(self, robot: Any):
        import pinocchio as pin

        from .model.loading import default_package_dirs

        self.pin = pin
        self.robot = robot
        self.model = robot.model
        self.data = self.model.createData()
        if robot.urdf_path is None:
            raise ViewerError(f"robot {robot.name!r} has no URDF file: nothing to draw")
        self.visual_model = pin.buildGeomFromUrdf(
            self.model,
            str(robot.urdf_path),
            pin.GeometryType.VISUAL,
            package_dirs=[str(d) for d in default_package_dirs(robot.urdf_path)],
        )
        geometries = list(self.visual_model.geometryObjects)
        self.moving_joints = sorted({g.parentJoint for g in geometries if g.parentJoint > 0})
        self.colours = _colours(robot, geometries)

    @staticmethod
    def joint_path(joint: int) -> str:
        """The Meshcat node of a model joint."""
        return f"{ROBOT_PATH}/joint_{joint}"

    def send_geometry(self, vis: Any) -> int:
        """Set every visual geometry once, at its fixed placement in its joint's node.

        Returns:
            How many geometries were sent (those Meshcat cannot draw are left out).
        """
        import meshcat.geometry as mg

        sent = 0
        for index, geom in enumerate(self.visual_model.geometryObjects):
            shape, correction = meshcat_shape(geom.geometry)
            if shape is None:
                continue
            colour, opacity = self.colours[index]
            material = mg.MeshPhongMaterial(color=colour, opacity=opacity)
            node = vis[f"{self.joint_path(geom.parentJoint)}/{index}_{geom.name}"]
            node.set_object(shape, material)
            node.set_transform(geom.placement.homogeneous @ correction)
            sent += 1
        return sent

    def model_configuration(self, q: FloatArray) -> FloatArray:
        """The model's configuration of ``q``: the robot's coordinates or the URDF's.

        A record's ``q`` holds every URDF joint (:meth:`Robot.urdf_configuration
        <wbqp.model.robot.Robot.urdf_configuration>`), a controller's the robot's own
        coordinates (coupled and locked joints left out); the size tells them apart (they
        differ unless the two orders are the same).

        Raises:
            InvalidInput: if ``q`` has neither size.
        """
        q = np.asarray(q, dtype=float)
        robot = self.robot
        if q.shape == (robot.nq,):
            return np.asarray(robot.model_configuration(q), dtype=float)
        layout = robot.urdf_layout
        if q.shape == (layout.nq,):
            return np.asarray(layout.model_configuration(q), dtype=float)
        raise InvalidInput(
            f"q has shape {q.shape}: robot {robot.name!r} has {robot.nq} coordinates, its URDF "
            f"{layout.nq}"
        )

    def joint_transforms(self, q: FloatArray) -> dict[str, FloatArray]:
        """World transform of every joint node that carries geometry, at ``q``.

        ``q`` is in the robot's coordinates (coupled joints follow their drivers) or every
        URDF joint in URDF order (see :meth:`model_configuration`).
        """
        self.pin.forwardKinematics(self.model, self.data, self.model_configuration(q))
        return {self.joint_path(j): self.data.oMi[j].homogeneous for j in self.moving_joints}

    def points(self, q: FloatArray) -> FloatArray:
        """Points that outline the robot at ``q``, world frame, ``(k, 3)``.

        The joints' origins, the fingertip and palm frames, and the corners of each mesh's
        bounding box (a head on a locked neck has no joint of its own).
        """
        q_model = self.model_configuration(q)
        self.pin.framesForwardKinematics(self.model, self.data, q_model)
        points = [self.data.oMi[j].translation for j in self.moving_joints]
        points += [
            self.data.oMf[self.robot.frame_id(name)].translation
            for name in (*self.robot.fingertips, *self.robot.palms)
        ]
        for geom, corners in zip(self.visual_model.geometryObjects, self._mesh_corners):
            if corners is not None:
                placement = self.data.oMi[geom.parentJoint] * geom.placement
                points += list(corners @ placement.rotation.T + placement.translation)
        return np.array(points, dtype=float).reshape(-1, 3)

    @functools.cached_property
    def _mesh_corners(self) -> list[FloatArray | None]:
        """The 8 corners of each mesh's bounding box in its geometry frame (None: not a mesh)."""
        out: list[FloatArray | None] = []
        for geom in self.visual_model.geometryObjects:
            shape = geom.geometry
            if not (type(shape).__name__.startswith("BVHModel") and shape.num_vertices > 0):
                out.append(None)
                continue
            vertices = np.asarray(shape.vertices(), dtype=float).reshape(-1, 3)
            low, high = vertices.min(axis=0), vertices.max(axis=0)
            out.append(
                np.array(
                    [
                        [x, y, z]
                        for x in (low[0], high[0])
                        for y in (low[1], high[1])
                        for z in (low[2], high[2])
                    ]
                )
            )
        return out


def framing(
    points: Iterable[FloatArray], fill: float = 1.0
) -> tuple[FloatArray, float, FloatArray]:
    """Centre, distance and position of the 3/4 view's camera that shows ``points``.

    The camera looks at the middle of the points' bounding box from the direction
    :data:`THREE_QUARTER`, with the world's z axis up on the screen. Its distance is the
    smallest at which every point lies within ``fill`` of the half-height of the image
    (Meshcat's 75 degree vertical field of view) and of its half-width, for a window at
    least :data:`ASPECT` times as wide as it is tall (a 4:3 or wider browser window).

    Args:
        points: World points to show, each ``(3,)`` (or arrays of them, ``(k, 3)``).
        fill: Fraction of the half-image the farthest point may reach, in (0, 1].

    Returns:
        ``(centre, distance, camera)``: the centre (m), the camera's distance from it (m) and
        its position, ``centre + distance * THREE_QUARTER``.
    """
    stacked = np.vstack([np.asarray(p, dtype=float).reshape(-1, 3) for p in points])
    lower, upper = stacked.min(axis=0), stacked.max(axis=0)
    centre = (lower + upper) / 2
    back = THREE_QUARTER
    right = np.cross(-back, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, -back)
    relative = stacked - centre
    across = np.maximum(np.abs(relative @ up), np.abs(relative @ right) / ASPECT)
    slope = fill * math.tan(math.radians(FIELD_OF_VIEW_DEG) / 2)
    # a point at depth (distance - p . back) is in view when |across| <= slope * depth
    distance = max(float(np.max(relative @ back + across / slope)), 0.1)
    return centre, distance, centre + distance * back


def meshcat_shape(shape: Any) -> tuple[Any, FloatArray]:
    """Meshcat geometry of a coal shape and the fix-up transform (Meshcat's y-axis cylinders).

    Boxes, spheres, cylinders and capsules become Meshcat primitives; triangle meshes
    (coal ``BVHModel``: a URDF's ``<mesh>``, already scaled by Pinocchio) binary meshes.
    Anything else gives ``(None, identity)``.
    """
    import meshcat.geometry as mg

    from .viewer_shapes import triangle_mesh

    name = type(shape).__name__
    identity = np.eye(4)
    y_to_z = np.array([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])
    if name == "Cylinder":
        return mg.Cylinder(2 * shape.halfLength, shape.radius), y_to_z
    if name == "Sphere":
        return mg.Sphere(shape.radius), identity
    if name == "Box":
        return mg.Box(list(2 * np.asarray(shape.halfSide))), identity
    if name == "Capsule":  # drawn as its cylinder: the caps are within the pads' tolerance
        return mg.Cylinder(2 * shape.halfLength + 2 * shape.radius, shape.radius), y_to_z
    if name.startswith("BVHModel") and shape.num_tris > 0:
        vertices, faces = mesh_arrays(shape)
        return triangle_mesh(vertices, faces), identity
    return None, identity


def mesh_arrays(shape: Any) -> tuple[FloatArray, np.ndarray]:
    """Vertices ``(n, 3)`` and triangles ``(m, 3)`` of a coal ``BVHModel``."""
    vertices = np.asarray(shape.vertices(), dtype=float).reshape(-1, 3)
    triangles = (shape.tri_indices(k) for k in range(int(shape.num_tris)))
    faces = np.array([(t[0], t[1], t[2]) for t in triangles], dtype=np.int64).reshape(-1, 3)
    return vertices, faces


def _colours(robot: Any, geometries: list[Any]) -> list[tuple[int, float]]:
    """Each geometry's colour and opacity: its URDF material, else by hand (module doc)."""
    given = [tuple(float(c) for c in g.meshColor) for g in geometries]
    if any(not np.allclose(colour, _DEFAULT_GREY) for colour in given):
        return [(_rgb_int(*colour[:3]), colour[3]) for colour in given]
    side = _joint_sides(robot)
    return [
        (SIDE_COLOURS[side[g.parentJoint]] if g.parentJoint in side else BODY_COLOUR, 1.0)
        for g in geometries
    ]


def _joint_sides(robot: Any) -> dict[int, int]:
    """Model joints that move only the fingertips of one palm: joint id -> palm index (0, 1).

    Joints that carry the fingertips of both palms (a torso) or none (a head) are left out.
    """
    model = robot.model
    palms = list(robot.palms)[:2]
    carried: dict[int, set[int]] = {}
    for tip in robot.fingertips:
        palm = robot.palm_of(tip)
        if palm not in palms:
            continue
        joint = int(model.frames[robot.frame_id(tip)].parentJoint)
        for ancestor in model.supports[joint]:
            carried.setdefault(int(ancestor), set()).add(palms.index(palm))
    for k, palm in enumerate(palms):  # a palm's own joints (and geometry between them)
        joint = int(model.frames[robot.frame_id(palm)].parentJoint)
        for ancestor in model.supports[joint]:
            carried.setdefault(int(ancestor), set()).add(k)
    return {joint: sides.pop() for joint, sides in carried.items() if len(sides) == 1}


def _rgb_int(r: float, g: float, b: float) -> int:
    return (round(255 * r) << 16) | (round(255 * g) << 8) | round(255 * b)
