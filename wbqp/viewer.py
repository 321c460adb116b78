"""Meshcat viewer: live view of a run, replay of a record, self-contained HTML export.

The scene, in the world frame (Meshcat's up axis is +z, as Pinocchio's):

- the robot, from the visual geometry of its URDF (cylinders, spheres, boxes, capsules and
  meshes, in the URDF's colours: :mod:`wbqp.viewer_robot`), one Meshcat node per joint so
  that a frame is one transform per joint; Alex's 44 meshes come from example-robot-data's
  installed files (no network), each sent once;
- the object (:mod:`wbqp.viewer_shapes`: rounded rectangle, sphere, spheroid, cylinder,
  rounded box) at ``object_pose``;
- the desired object pose ``object_pose_ref`` as a translucent ghost, carrying the palm
  surface ``S`` (``limits.palm_semi_axes`` in the desired object frame: an ellipse, or the
  three principal ellipses of the ellipsoid with 3-D contacts);
- per fingertip contact: a sphere at ``contact_pos``, the outward normal ``contact_normal``
  (a thin cyan line) and the sensed normal force ``force`` as an arrow pushing on the object
  (magenta, ``force_scale`` metres per newton), shown only while ``contact_active``.

Planar robots are seen from above; others from a 3/4 view (in front of the robot, to its
right, above) that frames its joints, fingertips and the object.

``q`` may be the robot's coordinates (a controller's ``state.q``) or every URDF joint in
URDF order (a record's ``q``): :meth:`RobotDrawing.model_configuration
<wbqp.viewer_robot.RobotDrawing.model_configuration>`.

Three ways to show it:

- live, from a running simulation (``wbqp run --view``): :class:`Viewer` starts a Meshcat
  server bound to 127.0.0.1, prints its URL, and :meth:`Viewer.maybe_update` sends at most
  ``rate_hz`` frames per second of wall time from a background thread, whatever the control
  rate (frames that come faster are dropped, never queued);
- replay of a record on the live server (``wbqp replay FILE.npz``): :meth:`Viewer.play`;
- a self-contained HTML page (``wbqp replay FILE.npz --html OUT.html``): :func:`export_html`
  writes a Meshcat animation of the whole record (at most ``fps`` frames per second of
  simulated time) with Meshcat's JavaScript inlined; it plays from ``file://`` with no
  server and has Meshcat's animation controls (play/pause, time, speed).

Meshcat (and Pinocchio's geometry parser) are imported only by the viewer's modules (this
one, :mod:`wbqp.viewer_robot`, :mod:`wbqp.viewer_shapes`), never by ``import wbqp``.
Meshcat's own ``zmqserver`` binds its web server on every interface; the server started here
(``python -m wbqp.viewer``) forces 127.0.0.1, and the ngrok tunnel is never used.
"""

from __future__ import annotations

import argparse
import atexit
import base64
import math
import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .errors import InvalidInput, RecordError, WbqpError
from .viewer_robot import RobotDrawing, ViewerError, framing
from .viewer_shapes import (  # noqa: F401 - rounded_rectangle_outline, prism_obj: API
    ellipse_loops,
    object_geometry,
    prism_obj,
    rounded_rectangle_outline,
)

if TYPE_CHECKING:
    from .record import Record

FloatArray = np.ndarray
Row = Mapping[str, Any]
"""One tick of record fields (a subset of the README's run-record table)."""

ROOT = "wbqp"
"""Meshcat path under which the whole scene is drawn."""

OBJECT_COLOR = 0x2E8B57
"""Object colour (sea green), distinct from gripper A (steel blue) and B (orange)."""
GHOST_COLOR = 0x7FD8A0
PALM_SURFACE_COLOR = 0x6A5ACD
CONTACT_COLOR = 0xFFD700
NORMAL_COLOR = 0x00CED1
FORCE_COLOR = 0xC71585

DEFAULT_OBJECT = {
    "shape": "rounded_rectangle",
    "flat_half_x": 0.05,
    "flat_half_y": 0.02,
    "radius": 0.02,
    "height": 0.04,
}
"""Object used when a record's parameters give none (the bundled scenario's)."""
DEFAULT_PALM_SEMI_AXES = (0.10, 0.07)

SERVER_START_TIMEOUT = 20.0
"""Seconds to wait for the Meshcat server to print its URLs."""


# ---------------------------------------------------------------------------------------------
# Geometry helpers (pure numpy)
# ---------------------------------------------------------------------------------------------


def pose_matrix(pose: ArrayLikeF) -> FloatArray:
    """Homogeneous transform of a pose ``[x, y, z, qx, qy, qz, qw]``."""
    p = np.asarray(pose, dtype=float)
    x, y, z, w = p[3:7] / np.linalg.norm(p[3:7])
    T = np.eye(4)
    T[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    T[:3, 3] = p[:3]
    return T


ArrayLikeF = Any


def frame_with_y_along(point: FloatArray, direction: FloatArray) -> FloatArray:
    """Transform with origin ``point`` and local y axis along ``direction``.

    Meshcat's cylinders lie along their local y axis, so the normal and force arrows of a
    contact are drawn in this frame.
    """
    y = np.asarray(direction, dtype=float)
    y = y / np.linalg.norm(y)
    helper = np.array([0.0, 0.0, 1.0]) if abs(y[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(y, helper)
    x /= np.linalg.norm(x)
    z = np.cross(x, y)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, point
    return T


def object_spec(parameters: Mapping[str, Any] | None) -> dict[str, Any]:
    """The object section of a run's parameters, defaults filled in."""
    section = dict(DEFAULT_OBJECT)
    if parameters and isinstance(parameters.get("object"), Mapping):
        section.update(parameters["object"])
    return section


def palm_semi_axes(parameters: Mapping[str, Any] | None) -> tuple[float, ...]:
    """``limits.palm_semi_axes`` of a run's parameters (default 0.10, 0.07 m).

    Two semi-axes (the planar case: an ellipse in the object's x-y plane) or three (3-D
    contacts: an ellipsoid).
    """
    limits = (parameters or {}).get("limits") or {}
    axes = limits.get("palm_semi_axes", DEFAULT_PALM_SEMI_AXES)
    return tuple(float(a) for a in axes[:3]) if len(axes) >= 3 else (float(axes[0]), float(axes[1]))


# ---------------------------------------------------------------------------------------------
# Scene content from a robot and a record row
# ---------------------------------------------------------------------------------------------


class _Frames:
    """Per-frame transforms of the scene (shared by the viewer and the live server)."""

    def __init__(self, robot: Any, force_scale: float):
        self.drawing = RobotDrawing(robot)
        self.n_contacts = len(getattr(robot, "fingertips", ())) or 4  # contacts <= fingertips
        self.force_scale = float(force_scale)

    def frame(
        self, q: FloatArray, row: Row | None = None
    ) -> tuple[dict[str, FloatArray], dict[str, bool]]:
        """Transforms and visibilities at ``q`` and a record row (see :meth:`Viewer.frame`)."""
        transforms = self.drawing.joint_transforms(q)
        visible: dict[str, bool] = {}
        if row is None:
            return transforms, visible
        if "object_pose" in row:
            transforms[f"{ROOT}/object"] = pose_matrix(row["object_pose"])
        if "object_pose_ref" in row:
            transforms[f"{ROOT}/object_ref"] = pose_matrix(row["object_pose_ref"])
        active = np.asarray(row.get("contact_active", np.zeros(self.n_contacts, bool)), bool)
        positions = np.asarray(row.get("contact_pos", np.full((self.n_contacts, 3), np.nan)))
        normals = np.asarray(row.get("contact_normal", np.full((self.n_contacts, 3), np.nan)))
        forces = np.asarray(row.get("force", np.zeros(self.n_contacts)), dtype=float)
        for i in range(min(self.n_contacts, len(active))):
            base = f"{ROOT}/contacts/{i}"
            ok = (
                bool(active[i])
                and bool(np.all(np.isfinite(positions[i])))
                and bool(np.all(np.isfinite(normals[i])))
                and bool(np.linalg.norm(normals[i]) > 0)
            )
            visible[base] = ok
            if not ok:
                continue
            transforms[base] = frame_with_y_along(positions[i], normals[i])
            length = (
                max(abs(float(forces[i])) * self.force_scale, 1e-4)
                if np.isfinite(forces[i])
                else 1e-4
            )
            scale = np.eye(4)
            scale[1, 1] = length
            transforms[f"{base}/force"] = scale
        return transforms, visible


def row_from_record(record: Record, index: int) -> dict[str, Any]:
    """The fields the viewer draws, of tick ``index`` of a record."""
    fields = (
        "t",
        "q",
        "object_pose",
        "object_pose_ref",
        "contact_active",
        "contact_pos",
        "contact_normal",
        "force",
    )
    return {k: record[k][index] for k in fields if k in record}


def live_row(controller: Any, measurement: Any = None) -> dict[str, Any]:
    """A viewer row from a running controller (and, if given, the plant's measurement).

    ``q``, the object pose and the forces are the measured ones when a measurement is
    given, else the controller's references; contact points follow the controller's contact
    variables on the (measured) object, as the record's ``contact_pos`` does.

    Args:
        controller: A :class:`wbqp.control.Controller` (reads ``state`` and ``grasp``).
        measurement: The plant's last :class:`~wbqp.plants.kinematic.Measurement`, or None.
    """
    state = controller.state
    grasp = controller.grasp
    R_ref, o_ref = np.asarray(state.object_rotation), np.asarray(state.object_position)
    ref = np.eye(4)
    ref[:3, :3], ref[:3, 3] = R_ref, o_ref
    pose_ref = np.concatenate([o_ref, _quaternion_xyzw(R_ref)])
    if measurement is not None:
        q = np.asarray(measurement.q)
        pose = np.concatenate([measurement.object_position, measurement.object_quaternion])
        forces = np.asarray(measurement.forces, dtype=float)
    else:
        q = np.asarray(state.q)
        pose = pose_ref
        forces = np.asarray(getattr(controller, "desired_forces", np.zeros(len(grasp.contacts))))
    T = pose_matrix(pose)
    n = len(grasp.contacts)
    contact_pos, contact_normal = np.full((n, 3), np.nan), np.full((n, 3), np.nan)
    for i in range(n):
        if not grasp.active[i]:
            continue
        sp = grasp.contacts[i].surface.evaluate(state.eta[i, :2])
        contact_pos[i] = T[:3, :3] @ sp.point + T[:3, 3]
        contact_normal[i] = T[:3, :3] @ sp.normal
    return {
        "t": float(state.time),
        "q": q,
        "object_pose": pose,
        "object_pose_ref": pose_ref,
        "contact_active": np.array(grasp.active, dtype=bool),
        "contact_pos": contact_pos,
        "contact_normal": contact_normal,
        "force": forces,
    }


def _quaternion_xyzw(R: FloatArray) -> FloatArray:
    """Unit quaternion ``[x, y, z, w]`` of a rotation matrix (Shepperd's method)."""
    w2 = 1.0 + np.trace(R)
    if w2 > 1e-6:
        w = math.sqrt(w2) / 2
        return np.array(
            [
                (R[2, 1] - R[1, 2]) / (4 * w),
                (R[0, 2] - R[2, 0]) / (4 * w),
                (R[1, 0] - R[0, 1]) / (4 * w),
                w,
            ]
        )
    i = int(np.argmax(np.diag(R)))
    j, k = (i + 1) % 3, (i + 2) % 3
    s = math.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k]) * 2
    q = np.zeros(4)
    q[i] = s / 4
    q[j] = (R[j, i] + R[i, j]) / s
    q[k] = (R[k, i] + R[i, k]) / s
    q[3] = (R[k, j] - R[j, k]) / s
    return q


# ---------------------------------------------------------------------------------------------
# Offline window (HTML export) and the loopback server
# ---------------------------------------------------------------------------------------------


class _HtmlWindow:
    """A stand-in for Meshcat's ``ViewerWindow`` that keeps the scene for a static page.

    ``meshcat.Visualizer(window=_HtmlWindow())`` accepts every drawing command; the page
    replays them in order (objects, properties, transforms), then the animation, so that the
    animation binds to the final objects.
    """

    web_url = None

    def __init__(self) -> None:
        self._nodes: dict[str, dict[str, Any]] = {}
        self._animation: bytes | None = None

    def send(self, command: Any) -> None:
        import umsgpack

        data = command.lower()
        packed = umsgpack.packb(data)
        kind, path = data["type"], data["path"]
        if kind == "set_animation":
            self._animation = packed
            return
        if kind == "delete":
            prefix = path.rstrip("/") + "/"
            for key in [k for k in self._nodes if k == path or k.startswith(prefix)]:
                del self._nodes[key]
            return
        node = self._nodes.setdefault(path, {"object": None, "properties": [], "transform": None})
        if kind == "set_object":
            node["object"], node["properties"] = packed, []
        elif kind == "set_transform":
            node["transform"] = packed
        elif kind == "set_property":
            node["properties"].append(packed)

    def get_scene(self) -> str:
        """The self-contained HTML page (Meshcat's JavaScript inlined)."""
        import meshcat

        chunks: list[bytes] = []
        for node in self._nodes.values():
            if node["object"] is not None:
                chunks.append(node["object"])
        for node in self._nodes.values():
            chunks.extend(node["properties"])
            if node["transform"] is not None:
                chunks.append(node["transform"])
        if self._animation is not None:
            chunks.append(self._animation)
        commands = "\n".join(_js_command(c) for c in chunks)
        js_path = Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js"
        if not js_path.is_file():
            raise ViewerError(f"meshcat's viewer JavaScript is missing: {js_path}")
        script = js_path.read_text(encoding="utf-8").replace("</script>", "<\\/script>")
        return _PAGE.format(mainminjs=script, commands=commands)


def _js_command(data: bytes) -> str:
    encoded = base64.b64encode(data).decode("ascii")
    return (
        f'viewer.handle_command_bytearray(Uint8Array.from(atob("{encoded}"), '
        "c => c.charCodeAt(0)));"
    )


_PAGE = """<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>wbqp replay</title>
<style>body {{ margin: 0; }} #meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
</style></head>
<body>
<div id="meshcat-pane"></div>
<script>
{mainminjs}
</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
{commands}
</script>
</body>
</html>
"""


class LoopbackServer:
    """A Meshcat zmq + web server in a subprocess, listening on 127.0.0.1 only.

    Runs ``python -m wbqp.viewer --serve``; stops with :meth:`close` (or at exit).

    Attributes:
        zmq_url: Where drawing commands go (``tcp://127.0.0.1:PORT``).
        web_url: The page to open (``http://127.0.0.1:PORT/static/``).
        process: The server process.
    """

    def __init__(self, timeout: float = SERVER_START_TIMEOUT):
        package_parent = str(Path(__file__).resolve().parent.parent)
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(p for p in (package_parent, env.get("PYTHONPATH")) if p)
        self.process = subprocess.Popen(
            [sys.executable, "-u", "-m", "wbqp.viewer", "--serve"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            env=env,
            start_new_session=True,
            text=True,
        )
        atexit.register(self.close)
        urls = self._read_urls(timeout)
        self.zmq_url, self.web_url = urls["zmq_url"], urls["web_url"]

    def _read_urls(self, timeout: float) -> dict[str, str]:
        urls: dict[str, str] = {}
        found = threading.Event()

        def read() -> None:
            assert self.process.stdout is not None
            for line in self.process.stdout:
                key, _, value = line.strip().partition("=")
                if key in ("zmq_url", "web_url"):
                    urls[key] = value
                if len(urls) == 2:
                    found.set()
                    return

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        if not found.wait(timeout):
            self.close()
            raise ViewerError(f"the Meshcat server did not start within {timeout:.0f} s")
        return urls

    def close(self) -> None:
        """Stop the server process."""
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(5)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        for stream in (self.process.stdin, self.process.stdout):
            if stream is not None and not stream.closed:
                stream.close()


def _serve() -> None:
    """Run Meshcat's zmq/web bridge with every listening socket on 127.0.0.1.

    Besides Meshcat's commands it takes ``wbqp_setup`` (robot and parameters, JSON) and
    ``wbqp_frame`` (``q`` and a record row, msgpack): the frame's transforms are computed
    here, so the process running the control loop pays one small message per frame. The
    server runs at a lower priority (nice 10) and exits when its parent closes its stdin.
    """
    import json

    import tornado.web
    import umsgpack
    from meshcat.commands import SetProperty, SetTransform
    from meshcat.path import Path as MeshcatPath
    from meshcat.servers import zmqserver

    try:
        os.nice(10)
    except OSError:  # pragma: no cover - not permitted
        pass

    def watch_parent() -> None:
        sys.stdin.read()  # returns at EOF: the parent closed the pipe or died
        os._exit(0)

    threading.Thread(target=watch_parent, daemon=True).start()

    class _Mute:
        def send(self, data: bytes) -> None:
            del data

    class LoopbackApplication(tornado.web.Application):
        def listen(self, port: int, address: str | None = None, **kwargs: Any) -> Any:
            return super().listen(port, address="127.0.0.1", **kwargs)

    class LoopbackBridge(zmqserver.ZMQWebSocketBridge):
        def make_app(self) -> tornado.web.Application:
            handlers = super().make_app().wildcard_router.rules
            return LoopbackApplication(
                [(r.matcher.regex.pattern, r.target, r.target_kwargs) for r in handlers]
            )

        zmq_socket: Any
        frames_of: _Frames | None = None
        visible: dict[str, bool] = {}  # noqa: RUF012 - one bridge per process

        def handle_zmq(self, frames: list[bytes]) -> None:
            command = frames[0].decode("utf-8")
            if command == "wbqp_setup":
                from .model.robot import Robot

                setup = json.loads(frames[2].decode("utf-8"))
                robot = Robot.load(setup["robot"], load_collision=False)
                LoopbackBridge.frames_of = _Frames(robot, setup["force_scale"])
                LoopbackBridge.visible = {}
                self.zmq_socket.send(b"ok")
            elif command == "wbqp_frame":
                try:
                    self._frame(umsgpack.unpackb(frames[2]))
                    self.zmq_socket.send(b"ok")
                except Exception as exc:
                    self.zmq_socket.send(f"error: {type(exc).__name__}: {exc}".encode())
            else:
                super().handle_zmq(frames)

        def _frame(self, message: dict[str, Any]) -> None:
            if self.frames_of is None:
                raise ViewerError("wbqp_frame before wbqp_setup")
            row = message.get("row")
            if row is not None:
                row = {
                    k: np.array(v, dtype=bool if k == "contact_active" else float)
                    for k, v in row.items()
                }
            transforms, visible = self.frames_of.frame(np.array(message["q"], float), row)
            commands: list[Any] = [
                SetTransform(T, MeshcatPath(("meshcat", *p.split("/"))))
                for p, T in transforms.items()
            ]
            for p, on in visible.items():
                if self.visible.get(p) != on:
                    commands.append(
                        SetProperty("visible", on, MeshcatPath(("meshcat", *p.split("/"))))
                    )
                    self.visible[p] = on
            socket, self.zmq_socket = self.zmq_socket, _Mute()
            try:
                for command in commands:
                    data = command.lower()
                    super().handle_zmq(
                        [data["type"].encode(), data["path"].encode(), umsgpack.packb(data)]
                    )
            finally:
                self.zmq_socket = socket

    bridge = LoopbackBridge(host="127.0.0.1", ngrok_http_tunnel=False)
    print(f"zmq_url={bridge.zmq_url}", flush=True)
    print(f"web_url={bridge.web_url}", flush=True)
    try:
        bridge.run()
    except KeyboardInterrupt:
        pass


# ---------------------------------------------------------------------------------------------
# The viewer
# ---------------------------------------------------------------------------------------------


class Viewer:
    """The Meshcat scene of a wbqp run: robot, object, ghost, palm surface, contacts, forces.

    Args:
        robot: A :class:`wbqp.model.robot.Robot`, or a bundled robot name.
        parameters: The run's parameters (a scenario's sections, or a record's
            ``meta["parameters"]``): the object and ``limits.palm_semi_axes``.
        live: Start a Meshcat server on 127.0.0.1 (True), or keep the scene for
            :meth:`static_html` only (False).
        rate_hz: Highest display rate of :meth:`maybe_update` (frames per second of wall
            time, at most 60).
        force_scale: Length of the force arrows per newton (m/N).
        view: ``"top"`` (looking down on the x-y plane), ``"three_quarter"`` or ``"auto"``
            (top for a planar robot). The 3/4 view frames the robot at its start
            (``parameters["robot"]["start_q"]``) and the object.
        threaded: Send live frames from a background thread (the control loop only swaps a
            reference); False sends them in the caller's thread.
        quiet: Do not print the URL.

    Attributes:
        planar: Whether the top view is used.
        scene_offset: Translation of the ``wbqp`` node in Meshcat (m): zero in the top
            view, minus the framed centre in the 3/4 view (Meshcat's camera looks at the
            origin). The transforms of :meth:`frame` are in the world frame either way.
    """

    def __init__(
        self,
        robot: Any = "planar_bimanual",
        parameters: Mapping[str, Any] | None = None,
        *,
        live: bool = True,
        rate_hz: float = 60.0,
        force_scale: float = 0.02,
        view: str = "auto",
        threaded: bool = True,
        quiet: bool = False,
    ):
        if not 0 < rate_hz <= 60:
            raise InvalidInput(f"rate_hz must be in (0, 60], got {rate_hz!r}")
        if view not in ("auto", "top", "three_quarter"):
            raise InvalidInput(f"unknown view {view!r} (known: auto, three_quarter, top)")
        try:
            import meshcat
        except ImportError as exc:  # pragma: no cover - depends on the install
            raise ViewerError("the viewer needs meshcat: pip install 'wbqp[viewer]'") from exc
        if isinstance(robot, str):
            from .model.robot import Robot

            robot = Robot.load(robot, load_collision=False)  # drawing only
        self.robot = robot
        self.parameters = dict(parameters or {})
        self.force_scale = float(force_scale)
        self.min_interval = 1.0 / rate_hz
        self.server: LoopbackServer | None = None
        window: _HtmlWindow | None = None
        if live:
            import contextlib
            import io

            self.server = LoopbackServer()
            with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints its own banner
                self.vis = meshcat.Visualizer(zmq_url=self.server.zmq_url)
            if not quiet:
                print(f"wbqp viewer: open {self.server.web_url}", flush=True)
        else:
            window = _HtmlWindow()
            self.vis = meshcat.Visualizer(window=window)
        self._html_window = window
        self._frames = _Frames(robot, force_scale)
        self._drawing = self._frames.drawing
        self.n_contacts = self._frames.n_contacts
        self._visible: dict[str, bool] = {}
        self._last_sent = -math.inf
        self._lock = threading.Lock()
        self._pending: tuple[FloatArray, Row | None] | None = None
        self._wake = threading.Event()
        self._closed = False
        self._error: BaseException | None = None
        self.frames_sent = 0
        self.frames_dropped = 0
        self._thread: threading.Thread | None = None
        self.planar = self._is_planar() if view == "auto" else view == "top"
        self.scene_offset = np.zeros(3)
        self._remote = False
        self._build_scene()
        if self.server is not None:
            import json

            name = getattr(robot, "name", None)
            if isinstance(name, str) and _is_bundled(name):
                self._request(
                    b"wbqp_setup",
                    json.dumps({"robot": name, "force_scale": self.force_scale}).encode(),
                )
                self._remote = True
        if live and threaded:
            self._thread = threading.Thread(target=self._sender, name="wbqp-viewer", daemon=True)
            self._thread.start()

    # -- scene ---------------------------------------------------------------------------------

    @property
    def url(self) -> str | None:
        """The page of the live server (``http://127.0.0.1:PORT/static/``), None offline."""
        return self.server.web_url if self.server is not None else None

    def _is_planar(self) -> bool:
        """Whether every frame stays in one horizontal plane (sampled configurations)."""
        import pinocchio as pin

        model = self.robot.model
        data = model.createData()
        rng = np.random.default_rng(0)
        heights: list[float] = []
        for _ in range(3):
            pin.framesForwardKinematics(model, data, rng.uniform(-1.0, 1.0, model.nq))
            heights.extend(data.oMf[i].translation[2] for i in range(model.nframes))
        return bool(np.ptp(heights) < 1e-9)

    def _build_scene(self) -> None:
        import meshcat.geometry as mg

        vis = self.vis
        vis[ROOT].delete()
        self._drawing.send_geometry(vis)
        spec = object_spec(self.parameters)
        shape = object_geometry(spec)
        vis[f"{ROOT}/object"].set_object(shape, mg.MeshPhongMaterial(color=OBJECT_COLOR))
        vis[f"{ROOT}/object_ref/ghost"].set_object(
            shape, mg.MeshPhongMaterial(color=GHOST_COLOR, opacity=0.3, depthWrite=False)
        )
        loops = ellipse_loops(palm_semi_axes(self.parameters))
        for k, loop in enumerate(loops):  # planar: one ellipse; 3-D: the ellipsoid's three
            path = f"{ROOT}/object_ref/palm_surface" + (f"/{k}" if len(loops) > 1 else "")
            vis[path].set_object(
                mg.LineLoop(
                    mg.PointsGeometry(loop.astype(np.float32)),
                    mg.LineBasicMaterial(color=PALM_SURFACE_COLOR),
                )
            )
        shaft_radius, head_radius = 0.0025, 0.006
        for i in range(self.n_contacts):
            base = f"{ROOT}/contacts/{i}"
            vis[f"{base}/point"].set_object(
                mg.Sphere(0.005), mg.MeshPhongMaterial(color=CONTACT_COLOR)
            )
            normal = vis[f"{base}/normal"]
            normal.set_object(mg.Cylinder(0.06, 0.001), mg.MeshBasicMaterial(color=NORMAL_COLOR))
            normal.set_transform(_translation(0.0, 0.03, 0.0))
            force = f"{base}/force"  # unit length along +y, scaled by f * force_scale
            vis[f"{force}/shaft"].set_object(
                mg.Cylinder(0.75, shaft_radius), mg.MeshPhongMaterial(color=FORCE_COLOR)
            )
            vis[f"{force}/shaft"].set_transform(_translation(0.0, 0.625, 0.0))
            vis[f"{force}/head"].set_object(
                mg.Cylinder(0.25, radiusTop=head_radius, radiusBottom=0.0),
                mg.MeshPhongMaterial(color=FORCE_COLOR),
            )
            vis[f"{force}/head"].set_transform(_translation(0.0, 0.125, 0.0))
            vis[base].set_property("visible", False)
            self._visible[base] = False
        q0 = np.asarray(getattr(self.robot, "neutral", lambda: np.zeros(self.robot.model.nq))())
        start = self.parameters.get("robot", {}).get("start_q") if self.parameters else None
        if start is not None and len(start) == len(q0):
            q0 = np.asarray(start, dtype=float)
        self._set_camera(q0, spec)
        self.show(q0)

    def _set_camera(self, q0: FloatArray, spec: Mapping[str, Any]) -> None:
        """Background, grid and camera: the top view, or the 3/4 view framing the scene.

        Meshcat's camera always looks at the origin of the scene (its orbit controls'
        target), so the 3/4 view shifts the whole scene (the ``wbqp`` node and the grid) by
        minus the centre of what it frames: the robot's joints and fingertips at ``q0`` and
        the object at its start (:func:`~wbqp.viewer_robot.framing`). Transforms below
        ``wbqp`` stay in the world frame.
        """
        vis = self.vis
        vis["/Background"].set_property("top_color", [0.97, 0.97, 0.97])
        vis["/Background"].set_property("bottom_color", [0.85, 0.86, 0.88])
        vis["/Axes"].set_property("visible", False)
        vis["/Cameras/default"].set_transform(np.eye(4))
        if self.planar:
            vis["/Grid"].set_transform(_translation(0.0, 0.0, -0.05))
            camera = np.array([0.0, -1e-3, 0.7])  # above the origin, screen up = world +y
        else:
            points = self._drawing.points(q0)
            centre, _, camera_world = framing([points, _object_points(spec)])
            vis[ROOT].set_transform(_translation(*(-centre)))
            self.scene_offset = -centre
            floor = float(points[:, 2].min()) - centre[2] - 0.05
            vis["/Grid"].set_transform(_translation(0.0, 0.0, floor))
            camera = camera_world - centre
        # The camera's position is in Meshcat's y-up frame: (x, y, z)_world -> (x, z, -y).
        position = [float(camera[0]), float(camera[2]), float(-camera[1])]
        vis["/Cameras/default/rotated/<object>"].set_property("position", position)

    def frame(
        self, q: FloatArray, row: Row | None = None
    ) -> tuple[dict[str, FloatArray], dict[str, bool]]:
        """Transforms and visibilities of the scene at ``q`` and a record row.

        Returns:
            ``(transforms, visible)``: Meshcat path to 4x4 world (or parent) transform, and
            the contact nodes' visibility.
        """
        return self._frames.frame(q, row)

    def show(self, q: FloatArray, row: Row | None = None) -> None:
        """Send one frame now (in the caller's thread)."""
        if self.server is not None and self._remote:
            self._send_remote(q, row)
            self.frames_sent += 1
            return
        transforms, visible = self.frame(q, row)
        for path, T in transforms.items():
            self.vis[path].set_transform(T)
        for path, on in visible.items():
            if self._visible.get(path) != on:
                self.vis[path].set_property("visible", on)
                self._visible[path] = on
        self.frames_sent += 1

    # -- live ----------------------------------------------------------------------------------

    def _request(self, command: bytes, payload: bytes) -> None:
        socket = self.vis.window.zmq_socket
        socket.send_multipart([command, b"", payload])
        reply = socket.recv()
        if reply != b"ok":
            raise ViewerError(f"the Meshcat server answered {reply.decode(errors='replace')}")

    def _send_remote(self, q: FloatArray, row: Row | None) -> None:
        import umsgpack

        message: dict[str, Any] = {"q": np.asarray(q, dtype=float).tolist()}
        if row is not None:
            message["row"] = {k: np.asarray(row[k]).tolist() for k in _FRAME_FIELDS if k in row}
        self._request(b"wbqp_frame", umsgpack.packb(message))

    def maybe_update(
        self, t: float, q: FloatArray, row: Row | Callable[[], Row] | None = None
    ) -> bool:
        """Show the state if at least ``1 / rate_hz`` of wall time passed since the last frame.

        Cheap when the frame is dropped (one clock read). ``row`` may be a callable returning
        the row, called only for frames that are shown. With a background thread the frame is
        handed over (the latest one wins) and sent there.

        Args:
            t: Simulated time (s) (for the caller's bookkeeping; the rate is wall time).
            q: Joint positions: the robot's coordinates (nq,), or every URDF joint in URDF
                order (a record's ``q``).
            row: Record fields of this tick (see :func:`row_from_record`), a callable giving
                them, or None (robot only).

        Returns:
            Whether the frame was taken.
        """
        del t
        now = time.perf_counter()
        if now - self._last_sent < self.min_interval:
            self.frames_dropped += 1
            return False
        self._last_sent = now
        if self._error is not None:
            error, self._error = self._error, None
            raise ViewerError(f"the viewer stopped sending frames: {error}") from error
        if self._thread is None:
            self.show(q, row() if callable(row) else row)
            return True
        resolved = row() if callable(row) else row
        with self._lock:
            if self._pending is not None:
                self.frames_dropped += 1
            self._pending = (np.array(q, dtype=float), resolved)
        self._wake.set()
        return True

    def on_tick(self, measure: Callable[[], Any] | None = None) -> Callable[[float, Any], None]:
        """A ``simulate(on_tick=...)`` hook that shows the run live.

        Args:
            measure: The plant's ``measure`` method (measured q, object pose, forces); None
                shows the controller's references.
        """

        def hook(t: float, controller: Any) -> None:
            self.maybe_update(
                t, controller.state.q, lambda: live_row(controller, measure() if measure else None)
            )

        return hook

    def on_record(self) -> Callable[[Row], None]:
        """A ``simulate(on_record=...)`` hook: shows the recorded rows, recomputing nothing."""

        def hook(row: Row) -> None:
            self.maybe_update(float(row["t"]), row["q"], row)

        return hook

    def _sender(self) -> None:
        while True:
            self._wake.wait()
            self._wake.clear()
            with self._lock:
                pending, self._pending = self._pending, None
            if self._closed:
                return
            if pending is None:
                continue
            try:
                self.show(*pending)
            except BaseException as exc:  # reported to the control loop by maybe_update
                self._error = exc
                return

    def flush(self, timeout: float = 5.0) -> None:
        """Wait until the background thread has sent the last handed-over frame."""
        deadline = time.perf_counter() + timeout
        while self._thread is not None and time.perf_counter() < deadline:
            with self._lock:
                if self._pending is None:
                    break
            time.sleep(0.005)

    # -- replay --------------------------------------------------------------------------------

    def animation(self, record: Record, fps: float = 30.0) -> Any:
        """A Meshcat animation of a whole record, subsampled to at most ``fps`` (sim time).

        Args:
            record: The run record.
            fps: Frames per second of simulated time (the last tick is always included).

        Returns:
            The :class:`meshcat.animation.Animation` (30 animation frames per second of
            simulated time, so it plays at real speed).
        """
        from meshcat.animation import Animation

        indices = replay_indices(record, fps)
        t = np.asarray(record["t"], dtype=float)
        anim = Animation(default_framerate=30)
        for index in indices:
            transforms, visible = self.frame(record["q"][index], row_from_record(record, index))
            number = round((t[index] - t[indices[0]]) * 30)
            with anim.at_frame(self.vis, number) as frame:
                for path, T in transforms.items():
                    if path.endswith("/force"):
                        frame[path].set_property("scale", "vector3", [1.0, float(T[1, 1]), 1.0])
                    else:
                        frame[path].set_transform(T)
                for path, on in visible.items():
                    frame[path].set_property("visible", "boolean", on)
        return anim

    def play(
        self, record: Record, speed: float = 1.0, fps: float = 30.0, loop: bool = False
    ) -> None:
        """Stream a record to the live server in (scaled) real time.

        Every browser that connects sees the current frame; nothing depends on when it
        connects.

        Args:
            record: The run record.
            speed: Playback speed (1 = real time).
            fps: Frames per second of simulated time.
            loop: Start again at the end (until interrupted).
        """
        if speed <= 0:
            raise InvalidInput(f"speed must be positive, got {speed!r}")
        indices = replay_indices(record, fps)
        t = np.asarray(record["t"], dtype=float)
        while True:
            start = time.perf_counter()
            for index in indices:
                delay = (t[index] - t[indices[0]]) / speed - (time.perf_counter() - start)
                if delay > 0:
                    time.sleep(delay)
                self.show(record["q"][index], row_from_record(record, index))
            if not loop:
                return

    def static_html(self, record: Record | None = None, fps: float = 30.0) -> str:
        """The self-contained page of the scene, with the record's animation if given."""
        if self._html_window is None:
            raise ViewerError("static_html needs an offline viewer (Viewer(live=False))")
        if record is not None:
            self.show(record["q"][0], row_from_record(record, 0))
            self.vis.set_animation(self.animation(record, fps), play=True, repetitions=1)
        return self._html_window.get_scene()

    def close(self) -> None:
        """Stop the background thread and the server."""
        self._closed = True
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        if self.server is not None:
            self.server.close()
            self.server = None

    def __enter__(self) -> Viewer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


_FRAME_FIELDS = (
    "object_pose",
    "object_pose_ref",
    "contact_active",
    "contact_pos",
    "contact_normal",
    "force",
)


def _object_points(spec: Mapping[str, Any]) -> FloatArray:
    """Corners of a box around the scenario's object at its start position (for framing)."""
    sizes = [float(v) for k, v in spec.items() if k != "mass" and isinstance(v, (int, float))]
    extent = sum(sorted(sizes)[-2:]) if sizes else 0.05  # the two largest: a loose bound
    centre = np.asarray(spec.get("position", (0.0, 0.0, 0.0)), dtype=float)
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    return centre + extent * corners


def _is_bundled(name: str) -> bool:
    """Whether the live server can load the robot by name (else frames go one by one)."""
    from .model.robot import Robot

    try:
        robot = Robot.load(name, load_collision=False)
    except WbqpError:
        return False
    return robot.urdf_path is not None


def _translation(x: float, y: float, z: float) -> FloatArray:
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def replay_indices(record: Record, fps: float = 30.0) -> list[int]:
    """Ticks of a record to show at most ``fps`` frames per second of simulated time.

    Raises:
        RecordError: if the record has no ticks or its times are not finite and increasing.
    """
    if not fps > 0:
        raise InvalidInput(f"fps must be positive, got {fps!r}")
    if "t" not in record or len(record) == 0:
        raise RecordError("the record has no ticks: nothing to show")
    t = np.asarray(record["t"], dtype=float)
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0):
        raise RecordError("the record's times 't' are not finite and increasing")
    indices, next_time = [], -math.inf
    for i, ti in enumerate(t):
        if ti >= next_time - 1e-9:
            indices.append(i)
            next_time = ti + 1.0 / fps
    if indices[-1] != len(t) - 1:
        indices.append(len(t) - 1)
    return indices


def _robot_of(record: Record) -> Any:
    """The record's robot, from its ``[robot]`` parameters (paths: from the current folder)."""
    from .scenario import Scenario

    parameters = record.meta.get("parameters") or {}
    spec = {"name": "", "urdf": "", "profile": "", **(parameters.get("robot") or {})}
    if not (spec["name"] or spec["urdf"]):
        spec["name"] = "planar_bimanual"  # records written before [robot] said
    name = spec["name"] or spec["urdf"]
    scenario = Scenario("record", Path.cwd() / "record.toml", {"robot": spec})
    robot = scenario.load_robot(load_collision=False)  # the drawing needs no collision
    q = record["q"]
    sizes = {robot.urdf_layout.nq, robot.nq}  # every URDF joint, or (older records) the robot's
    if q.ndim != 2 or q.shape[1] not in sizes:
        raise RecordError(
            f"the record's q has shape {q.shape}; robot {name!r} has {robot.urdf_layout.nq} "
            f"joint coordinates in its URDF ({robot.nq} without its coupled and locked joints)"
        )
    return robot


def export_html(
    record: Record | str | Path,
    path: str | Path,
    fps: float = 30.0,
    force_scale: float = 0.02,
    view: str = "auto",
) -> Path:
    """Write a record as one self-contained HTML page (Meshcat animation, no server needed).

    Args:
        record: A :class:`~wbqp.record.Record` or the path of a record file.
        path: The ``.html`` file to write (parent folders are created).
        fps: Frames per second of simulated time (at most 30 keeps files small).
        force_scale: Force arrow length per newton (m/N).
        view: Camera: ``"auto"``, ``"top"`` or ``"three_quarter"``.

    Returns:
        The path written.

    Raises:
        RecordError: if the record file is missing, truncated or malformed.
    """
    record = _load(record)
    viewer = Viewer(
        _robot_of(record),
        record.meta.get("parameters"),
        live=False,
        force_scale=force_scale,
        view=view,
    )
    html = viewer.static_html(record, fps=min(fps, 30.0))
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(html, encoding="utf-8")
    return out


def replay(
    record: Record | str | Path,
    speed: float = 1.0,
    loop: bool = True,
    force_scale: float = 0.02,
    view: str = "auto",
) -> None:
    """Play a record on a live Meshcat server (127.0.0.1) until interrupted (or once)."""
    record = _load(record)
    with Viewer(
        _robot_of(record),
        record.meta.get("parameters"),
        live=True,
        force_scale=force_scale,
        view=view,
        threaded=False,
    ) as viewer:
        viewer.show(record["q"][0], row_from_record(record, 0))
        print("open the URL above; Ctrl-C stops" if loop else "playing once", flush=True)
        try:
            viewer.play(record, speed=speed, loop=loop)
        except KeyboardInterrupt:
            pass


def _load(record: Record | str | Path) -> Record:
    from .record import Record

    if isinstance(record, Record):
        return record
    loaded = Record.load(record)
    for key in ("q", "t"):
        if loaded[key].ndim == 0 or len(loaded[key]) == 0:
            raise RecordError(f"{record}: field {key!r} is empty: nothing to show")
    return loaded


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m wbqp.viewer --serve``: the loopback Meshcat server."""
    parser = argparse.ArgumentParser(prog="python -m wbqp.viewer")
    parser.add_argument("--serve", action="store_true", help="run the 127.0.0.1 server")
    args = parser.parse_args(argv)
    if args.serve:
        _serve()
    else:
        parser.print_help()


if __name__ == "__main__":  # pragma: no cover
    main()
