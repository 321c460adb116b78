"""The record names what its axes hold: robot, fingertips, contacts, URDF joints (issue 14.5)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from wbqp.control import Controller
from wbqp.errors import RecordError
from wbqp.model import erd
from wbqp.plants import KinematicPlant
from wbqp.record import Record
from wbqp.scenario import load_scenario
from wbqp.simulation import simulate
from wbqp.stress import _limit_excursion

from .alex_record import short_alex_run

needs_erd = pytest.mark.skipif(not erd.is_installed(), reason="needs example-robot-data")


@pytest.fixture(scope="module")
def planar() -> Record:
    scenario = load_scenario("object_exchange")
    controller = Controller.from_scenario(scenario)
    return simulate(scenario, controller, KinematicPlant(scenario), duration=0.01, progress=False)


def test_a_planar_record_names_its_robot_fingertips_and_joints(planar):
    meta = planar.meta
    assert meta["robot"] == "planar_bimanual"
    assert meta["fingertips"] == ["tip_1", "tip_2", "tip_3", "tip_4"]
    assert meta["contacts"] == ["tip_1", "tip_2", "tip_3", "tip_4"]
    assert len(meta["joint_names"]) == planar["q"].shape[1] == 14
    assert meta["twist_rows"] == [0, 1, 5]


@needs_erd
def test_an_alex_record_has_every_urdf_joint_and_names_its_axes(tmp_path: Path) -> None:
    controller, record = short_alex_run()
    robot = controller.grasp.robot
    meta = record.meta
    assert meta["robot"] == "alex_psyonic_hands"
    assert meta["fingertips"] == list(robot.fingertips) and len(meta["fingertips"]) == 10
    assert meta["contacts"] == [
        f"{side}_{finger}_anchor"
        for side in ("Left", "Right")
        for finger in ("thumb", "index", "middle")
    ]
    assert meta["joint_names"] == list(robot.urdf_joint_names) and len(meta["joint_names"]) == 39
    assert meta["twist_rows"] == [0, 1, 2, 3, 4, 5]
    T = len(record)
    shapes = {
        "q": (T, 39),
        "q_ref": (T, 39),
        "tip_pos": (T, 10, 3),
        "manipulability": (T, 10),
        "contact_pos": (T, 6, 3),
        "contact_normal": (T, 6, 3),
        "force": (T, 6),
        "eta": (T, 6, 5),
    }
    assert {k: record[k].shape for k in shapes} == shapes
    # q holds every URDF joint: the neck at its lock, each coupled q2 on its curve, and
    # forward kinematics of those q give the recorded fingertips
    names = meta["joint_names"]
    q = record["q"]
    assert np.all(q[:, names.index("NeckYaw")] == 0.0)
    q1, q2 = q[:, names.index("Right_index_q1")], q[:, names.index("Right_index_q2")]
    np.testing.assert_allclose(q2, 1.05851325 * q1 + 0.72349796, atol=1e-14)
    for k in (0, T - 1):
        robot.update(robot.configuration_from_urdf(q[k]))
        for i, tip in enumerate(meta["fingertips"]):
            np.testing.assert_allclose(record["tip_pos"][k, i], robot.frame_position(tip))
    # the contact points lie on the sphere (radius 0.10 m) around the recorded object
    distance = np.linalg.norm(record["contact_pos"] - record["object_pose"][:, None, :3], axis=2)
    np.testing.assert_allclose(distance, 0.10, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(record["contact_normal"], axis=2), 1.0, atol=1e-12)
    # readers that want the controller's coordinates get them back (the stress campaign's
    # joint-limit excursion compares them with the robot's limits)
    assert _limit_excursion(record, controller) < 1e-9
    loaded = Record.load(record.save(tmp_path / "alex.npz"))
    assert loaded.meta["fingertips"] == meta["fingertips"]
    np.testing.assert_array_equal(loaded["q"], q)


def _rewrite_meta(record: Record, tmp_path: Path, **changes: object) -> Path:
    path = record.save(tmp_path / "run.npz")
    with np.load(path, allow_pickle=False) as archive:
        arrays = {k: archive[k] for k in archive.files}
    meta = json.loads(str(arrays["meta"]))
    meta.update(changes)
    arrays["meta"] = np.array(json.dumps(meta))
    out = tmp_path / "changed.npz"
    np.savez(out, **arrays)
    return out


@pytest.mark.parametrize(
    ("changes", "fragment"),
    [
        ({"fingertips": ["tip_1", "tip_2"]}, "'fingertips' has 2 names, but field 'tip_pos' has 4"),
        ({"contacts": ["tip_1"] * 5}, "meta 'contacts' has 5 names"),
        ({"fingertips": [1, 2, 3, 4]}, "must be a list of strings"),
        ({"robot": 3}, "meta 'robot' must be a string"),
        ({"joint_names": "q1"}, "meta 'joint_names' must be a list"),
    ],
)
def test_names_that_do_not_fit_the_fields_are_refused(planar, tmp_path, changes, fragment):
    with pytest.raises(RecordError, match=fragment):
        Record.load(_rewrite_meta(planar, tmp_path, **changes))
