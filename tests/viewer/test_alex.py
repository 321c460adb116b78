"""Alex in the viewer: its meshes, the 3/4 view, the object, contacts and forces (issue 14.5).

A short real run (:mod:`tests.alex_record`) is drawn offline, exported to one HTML page and
rendered in headless Chromium from ``file://``, and shown on the live server (127.0.0.1).
"""

from __future__ import annotations

import base64
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import umsgpack

from wbqp.model import erd
from wbqp.viewer import ROOT, Viewer, _object_points, export_html, object_spec, row_from_record
from wbqp.viewer_robot import ASPECT, BODY_COLOUR, FIELD_OF_VIEW_DEG, SIDE_COLOURS, framing

from ..alex_record import short_alex_run
from .browser import alex_scene_problems, chromium, screenshot

pytestmark = pytest.mark.skipif(not erd.is_installed(), reason="needs example-robot-data")

MESHES = 44  # Alex's visual meshes (ALEX.md)


@pytest.fixture(scope="module")
def run():
    return short_alex_run()


@pytest.fixture(scope="module")
def offline(run):
    controller, record = run
    return Viewer(controller.grasp.robot, record.meta["parameters"], live=False)


@pytest.fixture(scope="module")
def page(run: Any, tmp_path_factory: pytest.TempPathFactory) -> Path:
    _, record = run
    folder = tmp_path_factory.mktemp("alex")
    return export_html(record.save(folder / "alex.npz"), folder / "alex.html")


def _commands(html: str) -> list[dict]:
    """The Meshcat commands a page replays, decoded."""
    encoded = re.findall(r'atob\("([^"]+)"\)', html)
    return [umsgpack.unpackb(base64.b64decode(text)) for text in encoded]


def test_every_mesh_is_sent_once_as_a_binary_buffer(page):
    commands = _commands(page.read_text(encoding="utf-8"))
    robot = [c for c in commands if c["type"] == "set_object" and "/robot/" in c["path"]]
    assert len(robot) == MESHES
    assert len({c["path"] for c in robot}) == MESHES
    triangles = 0
    for command in robot:
        (geometry,) = command["object"]["geometries"]
        assert geometry["type"] == "BufferGeometry"
        index = geometry["data"]["index"]
        assert index["type"] == "Uint16Array"  # every Alex mesh has < 65536 vertices
        triangles += len(index["array"].data) // 6
    assert triangles == 114404
    # no node gets its object twice; the frames are one animation of transforms
    objects = [c["path"] for c in commands if c["type"] == "set_object"]
    assert len(objects) == len(set(objects))
    assert [c["type"] for c in commands].count("set_animation") == 1


def test_the_hands_are_told_apart_by_colour(offline):
    by_name = {
        g.name: colour
        for g, (colour, _) in zip(
            offline._drawing.visual_model.geometryObjects, offline._drawing.colours
        )
    }
    assert by_name["LeftElbowPitchLink_0"] == by_name["Left_index_L2_0"] == SIDE_COLOURS[0]
    assert by_name["RightShoulderPitchLink_0"] == by_name["Right_thumb_L2_0"] == SIDE_COLOURS[1]
    assert by_name["Torso_0"] == by_name["Head_0"] == by_name["Pelvis_0"] == BODY_COLOUR


def test_a_record_q_in_urdf_order_draws_as_the_robot_coordinates(offline, run):
    controller, record = run
    robot = controller.grasp.robot
    last = len(record) - 1
    q_urdf = record["q"][last]
    assert q_urdf.shape == (39,)
    from_record, visible = offline.frame(q_urdf, row_from_record(record, last))
    from_robot, _ = offline.frame(robot.configuration_from_urdf(q_urdf))
    robot_nodes = [p for p in from_robot if p.startswith(f"{ROOT}/robot/")]
    assert len(robot_nodes) > 30
    for path in robot_nodes:
        np.testing.assert_allclose(from_record[path], from_robot[path], atol=1e-12)
    # the six contacts are shown, each at its point, along its normal, its force 2 cm/N
    assert sum(visible.values()) == 6
    for i in range(6):
        contact = from_record[f"{ROOT}/contacts/{i}"]
        np.testing.assert_allclose(contact[:3, 3], record["contact_pos"][last, i])
        np.testing.assert_allclose(contact[:3, 1], record["contact_normal"][last, i], atol=1e-12)
        length = from_record[f"{ROOT}/contacts/{i}/force"][1, 1]
        assert length == pytest.approx(record["force"][last, i] * offline.force_scale)


def test_the_three_quarter_view_frames_robot_and_object(offline, run):
    _, record = run
    assert not offline.planar
    q0 = np.asarray(record.meta["parameters"]["robot"]["start_q"], dtype=float)
    points = [offline._drawing.points(q0), _object_points(object_spec(record.meta["parameters"]))]
    centre, distance, camera = framing(points)
    np.testing.assert_allclose(offline.scene_offset, -centre)
    offset = camera - centre
    assert offset[0] > 0 and offset[1] < 0 and offset[2] > 0  # in front, to the right, above
    # every framed point is inside the field of view; the farthest on its edge
    back = offset / distance
    right = np.cross(-back, [0, 0, 1])
    right /= np.linalg.norm(right)
    up = np.cross(right, -back)
    relative = np.vstack(points) - centre
    depth = distance - relative @ back
    across = np.maximum(np.abs(relative @ up), np.abs(relative @ right) / ASPECT)
    ratio = across / (depth * math.tan(math.radians(FIELD_OF_VIEW_DEG) / 2))
    assert ratio.max() == pytest.approx(1.0) and np.all(depth > 0)


def test_the_page_is_self_contained(page):
    html = page.read_text(encoding="utf-8")
    script_end = html.index("</script>")  # Meshcat's inlined JavaScript ends there
    head, commands = html[: html.index("<script>")], html[script_end:]
    assert "<script src" not in html and "<link" not in html
    assert "http://" not in head and "https://" not in head
    assert "http" not in commands  # the scene's commands fetch nothing
    assert page.stat().st_size < 4_000_000  # 2.9 MB: 1.5 MB of meshes, base64


def test_exported_page_renders_alex_in_headless_chromium(page, tmp_path):
    chromium()
    image = screenshot(page.resolve().as_uri(), tmp_path / "alex.png", budget_ms=3000, timeout=90)
    assert alex_scene_problems(image) == []
    # the checker sees what is missing: the same page without the robot
    html = page.read_text(encoding="utf-8")
    kept = [line for line in html.splitlines() if not _is_robot_object(line)]
    bare = tmp_path / "bare.html"
    bare.write_text("\n".join(kept), encoding="utf-8")
    problems = alex_scene_problems(screenshot(bare.as_uri(), tmp_path / "bare.png", 3000, 90))
    assert any("left arm" in p for p in problems) and any("right arm" in p for p in problems)
    assert not any("object" in p for p in problems)


def _is_robot_object(line: str) -> bool:
    found = re.search(r'atob\("([^"]+)"\)', line)
    if found is None:
        return False
    command = umsgpack.unpackb(base64.b64decode(found.group(1)))
    return command["type"] == "set_object" and "/robot/" in command["path"]


def test_live_server_page_renders_alex(run, tmp_path):
    chromium()
    controller, record = run
    with Viewer(
        controller.grasp.robot, record.meta["parameters"], live=True, threaded=False, quiet=True
    ) as viewer:
        last = len(record) - 1
        viewer.show(record["q"][last], row_from_record(record, last))
        assert viewer.url is not None and viewer.url.startswith("http://127.0.0.1:")
        # the page loads the scene over a websocket: a short virtual-time budget stalls it
        image = screenshot(viewer.url, tmp_path / "live.png", budget_ms=8000, timeout=90)
    assert alex_scene_problems(image) == []
