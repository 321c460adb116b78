"""Fixtures of the viewer tests: a small synthetic run record (no simulation needed)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("meshcat", reason="the viewer tests need meshcat (pip install '.[viewer]')")

from wbqp.record import REQUIRED_FIELDS, Record

START_Q = [
    0.587,
    -1.177,
    0.306,
    1.404,
    -1.658,
    -0.887,
    1.597,
    -0.903,
    1.391,
    -0.013,
    -1.094,
    1.658,
    0.757,
    -1.206,
]
PARAMETERS = {
    "robot": {"name": "planar_bimanual", "start_q": START_Q},
    "object": {
        "shape": "rounded_rectangle",
        "flat_half_x": 0.05,
        "flat_half_y": 0.02,
        "radius": 0.02,
        "height": 0.04,
    },
    "limits": {"palm_semi_axes": [0.10, 0.07]},
}
DT = 0.002
TICKS = 200  # 0.4 s of simulated time


def synthetic_record(ticks: int = TICKS) -> Record:
    """A record with every documented field: the start pose, a slow object yaw, 4 contacts."""
    t = DT * np.arange(1, ticks + 1)
    n = 4
    q = np.tile(START_Q, (ticks, 1)) + 0.05 * np.sin(2 * np.pi * t)[:, None]
    yaw = 0.1 * t
    pose = np.zeros((ticks, 7))
    pose[:, 5], pose[:, 6] = np.sin(yaw / 2), np.cos(yaw / 2)
    normals = np.array([[0.0, 1.0, 0.0], [0.0, -1.0, 0.0], [0.0, 1.0, 0.0], [0.0, -1.0, 0.0]])
    points = np.array([[-0.035, 0.04, 0], [-0.035, -0.04, 0], [0.05, 0.04, 0], [0.05, -0.04, 0]])
    active = np.ones((ticks, n), bool)
    active[: ticks // 4, 2:] = False  # tips 3, 4 touch later
    values = {
        "t": t,
        "q": q,
        "q_ref": q,
        "eta": np.full((ticks, n, 5), np.nan),
        "object_pose": pose,
        "object_pose_ref": pose,
        "contact_active": active,
        "tip_pos": np.zeros((ticks, n, 3)),
        "contact_pos": np.where(active[..., None], points, np.nan),
        "contact_normal": np.where(active[..., None], normals, np.nan),
        "pose_error": np.zeros((ticks, n, 2)),
        "force": np.where(active, [2.0, 2.0, 0.5, 0.5], 0.0),
        "force_ref": np.full((ticks, n), 2.0),
        "eps_f": np.zeros(ticks),
        "eps_m": np.zeros(ticks),
        "manipulability": np.ones((ticks, n)),
        "palm_sigma": np.ones((ticks, 2)),
        "task_active": np.ones((ticks, 1)),
        "finger_distance_min": np.ones(ticks),
        "link_clearance_min": np.ones(ticks),
        "joint_band_margin": np.ones(ticks),
        "tick_time": np.full(ticks, 1e-3),
    }
    assert set(values) == set(REQUIRED_FIELDS)
    record = Record(
        {"scenario": "synthetic", "dt": DT, "parameters": PARAMETERS},
        {"task_names": np.array(["object_pose"])},
    )
    for k in range(ticks):
        record.append(**{key: value[k] for key, value in values.items()})
    return record


@pytest.fixture(scope="module")
def record() -> Record:
    return synthetic_record()


@pytest.fixture(scope="module")
def record_file(record: Record, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return record.save(tmp_path_factory.mktemp("records") / "run.npz")
