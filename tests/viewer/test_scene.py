"""The viewer's geometry helpers and scene frames, without a browser or a server."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wbqp.errors import RecordError, WbqpError
from wbqp.record import Record
from wbqp.viewer import (
    ROOT,
    Viewer,
    frame_with_y_along,
    pose_matrix,
    prism_obj,
    replay_indices,
    rounded_rectangle_outline,
)

from .conftest import PARAMETERS


def test_outline_spans_the_outer_half_sizes():
    outline = rounded_rectangle_outline(0.05, 0.02, 0.02)
    assert np.allclose(outline.max(axis=0), [0.07, 0.04])
    assert np.allclose(outline.min(axis=0), [-0.07, -0.04])
    # counter-clockwise: positive signed area, close to the exact rounded-rectangle area
    x, y = outline[:, 0], outline[:, 1]
    area = 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
    exact = 4 * 0.05 * 0.02 + 2 * 0.02 * (2 * 0.05 + 2 * 0.02) + math.pi * 0.02**2
    assert 0 < exact - area < 1e-4


def test_prism_obj_is_a_closed_triangle_mesh():
    outline = rounded_rectangle_outline(0.05, 0.02, 0.02, segments_per_arc=4)
    text = prism_obj(outline, 0.04)
    vertices = [line for line in text.splitlines() if line.startswith("v ")]
    faces = [line for line in text.splitlines() if line.startswith("f ")]
    n = len(outline)
    assert len(vertices) == 2 * n + 2 and len(faces) == 4 * n
    z = sorted({float(v.split()[3]) for v in vertices})
    assert z == [-0.02, 0.02]
    edges: dict[tuple[int, int], int] = {}
    for face in faces:
        ids = [int(c.split("//")[0]) for c in face.split()[1:]]
        for a, b in zip(ids, ids[1:] + ids[:1]):
            edges[(a, b)] = edges.get((a, b), 0) + 1
    # closed and consistently oriented: every directed edge has its reverse exactly once
    assert all(edges.get((b, a)) == 1 for (a, b) in edges)


def test_pose_matrix_of_a_yaw():
    T = pose_matrix([1.0, 2.0, 3.0, 0.0, 0.0, math.sin(0.25), math.cos(0.25)])
    assert np.allclose(T[:3, 3], [1, 2, 3])
    assert np.allclose(T[:3, :3] @ [1, 0, 0], [math.cos(0.5), math.sin(0.5), 0])


def test_frame_with_y_along_a_direction():
    T = frame_with_y_along(np.array([0.1, 0.2, 0.0]), np.array([0.0, -2.0, 0.0]))
    assert np.allclose(T[:3, 1], [0, -1, 0])
    assert np.allclose(T[:3, :3].T @ T[:3, :3], np.eye(3))
    assert np.isclose(np.linalg.det(T[:3, :3]), 1.0)


def test_replay_subsamples_to_at_most_30_fps(record):
    indices = replay_indices(record, 30.0)
    t = record["t"][indices]
    assert indices[0] == 0 and indices[-1] == len(record) - 1
    assert np.all(np.diff(t)[:-1] >= 1 / 30 - 1e-9)
    assert len(indices) <= math.ceil((t[-1] - t[0]) * 30) + 2


def test_replay_of_an_empty_record_is_a_record_error():
    with pytest.raises(RecordError, match="no ticks"):
        replay_indices(Record({}, {}))


@pytest.fixture(scope="module")
def offline() -> Viewer:
    return Viewer(parameters=PARAMETERS, live=False)


def test_offline_viewer_is_planar_top_view(offline):
    assert offline.planar and offline.url is None


def test_frame_places_object_contacts_and_scales_forces(offline, record):
    from wbqp.viewer import row_from_record

    last = len(record) - 1
    transforms, visible = offline.frame(record["q"][last], row_from_record(record, last))
    assert np.allclose(transforms[f"{ROOT}/object"], pose_matrix(record["object_pose"][last]))
    assert all(visible.values()) and len(visible) == 4
    assert np.isclose(transforms[f"{ROOT}/contacts/0/force"][1, 1], 2.0 * offline.force_scale)
    contact = transforms[f"{ROOT}/contacts/0"]
    assert np.allclose(contact[:3, 3], record["contact_pos"][last, 0])
    assert np.allclose(contact[:3, 1], record["contact_normal"][last, 0])
    _, early = offline.frame(record["q"][0], row_from_record(record, 0))
    assert early[f"{ROOT}/contacts/2"] is False and early[f"{ROOT}/contacts/0"] is True


def test_robot_nodes_follow_forward_kinematics(offline, record):
    import pinocchio as pin

    model = offline.robot.model
    data = model.createData()
    q = record["q"][10]
    pin.forwardKinematics(model, data, q)
    transforms, _ = offline.frame(q)
    for joint in (1, 7, 14):
        assert np.allclose(transforms[f"{ROOT}/robot/joint_{joint}"], data.oMi[joint].homogeneous)


def test_static_html_is_self_contained_with_the_animation(offline, record):
    html = offline.static_html(record)
    assert "<script src" not in html and "http://" not in html.split("<script>")[0]
    assert "MeshCat.Viewer" in html and html.count("handle_command_bytearray") > 40
    assert len(html) < 3_000_000


def test_maybe_update_drops_frames_faster_than_the_display_rate(record):
    viewer = Viewer(parameters=PARAMETERS, live=False, rate_hz=60.0)
    sent = viewer.frames_sent
    taken = [viewer.maybe_update(0.0, record["q"][0]) for _ in range(50)]
    assert taken[0] and sum(taken) <= 2  # 50 calls in far less than 2/60 s
    assert viewer.frames_sent - sent == sum(taken)
    assert viewer.frames_dropped == 50 - sum(taken)


def test_bad_arguments_are_wbqp_errors():
    with pytest.raises(WbqpError, match="rate_hz"):
        Viewer(live=False, rate_hz=120.0)
    with pytest.raises(WbqpError, match="view"):
        Viewer(live=False, view="side")
    with pytest.raises(WbqpError, match="shape"):
        Viewer(parameters={"object": {"shape": "torus"}}, live=False)
