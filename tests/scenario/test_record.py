import json
import zipfile

import numpy as np
import pytest

from wbqp.control import Controller
from wbqp.errors import RecordError
from wbqp.plants import KinematicPlant
from wbqp.record import REQUIRED_FIELDS, Record
from wbqp.scenario import load_scenario
from wbqp.simulation import simulate


@pytest.fixture(scope="module")
def short_run():
    scenario = load_scenario("object_exchange")
    controller = Controller.from_scenario(scenario)
    record = simulate(scenario, controller, KinematicPlant(scenario), duration=0.06, progress=False)
    return scenario, controller, record


def test_record_has_every_documented_field(short_run):
    _, controller, record = short_run
    T, N = 30, 4
    shapes = {
        "t": (T,),
        "q": (T, 14),
        "q_ref": (T, 14),
        "eta": (T, N, 5),
        "object_pose": (T, 7),
        "object_pose_ref": (T, 7),
        "contact_active": (T, N),
        "tip_pos": (T, N, 3),
        "contact_pos": (T, N, 3),
        "contact_normal": (T, N, 3),
        "pose_error": (T, N, 2),
        "force": (T, N),
        "force_ref": (T, N),
        "eps_f": (T,),
        "eps_m": (T,),
        "manipulability": (T, N),
        "palm_sigma": (T, 2),
        "finger_distance_min": (T,),
        "link_clearance_min": (T,),
        "joint_band_margin": (T,),
        "tick_time": (T,),
    }
    assert set(shapes) == set(REQUIRED_FIELDS) - {"task_active"}
    for key, shape in shapes.items():
        assert record[key].shape == shape, key
    names = list(record["task_names"])
    assert names == [t.name for t in controller.stack.tasks]
    assert record["task_active"].shape == (T, len(names))
    assert record["contact_active"].dtype == bool
    # planar contacts: only u (sliding) and theta2 are free; the rest is NaN
    eta = record["eta"][-1]
    assert np.all(np.isnan(eta[:, [1, 2, 4]]))
    assert np.all(np.isfinite(eta[2:, [0, 3]])) and np.all(np.isnan(eta[:2, 0]))


def test_record_geometry_is_self_consistent(short_run):
    scenario, controller, record = short_run
    robot = controller.grasp.robot
    surface = controller.grasp.contacts[0].surface
    rest = scenario["pads"]["rest_length"]
    stiffness = scenario["pads"]["stiffness"]
    for k in (0, len(record) // 2, len(record) - 1):
        robot.update(record["q"][k])
        for i, tip in enumerate(robot.fingertips):
            np.testing.assert_allclose(
                record["tip_pos"][k, i], robot.frame_position(tip), atol=1e-15
            )
            if not record["contact_active"][k, i]:
                assert np.all(np.isnan(record["contact_pos"][k, i]))
                continue
            point, normal = record["contact_pos"][k, i], record["contact_normal"][k, i]
            assert abs(surface.signed_distance_2d(point)) < 1e-12  # object at the origin
            dl = record["force_ref"][k, i] / stiffness
            offset = record["tip_pos"][k, i] - point
            # the fingertip sits l - dl out along the outward normal (to the pose error)
            np.testing.assert_allclose(
                offset, (rest - dl) * normal, atol=2 * record["pose_error"][k, i, 0] + 1e-9
            )


def test_save_load_round_trip(short_run, tmp_path):
    _, _, record = short_run
    path = record.save(tmp_path / "run.npz")
    loaded = Record.load(path)
    assert loaded.keys() == record.keys()
    for key in record.keys():
        np.testing.assert_array_equal(loaded[key], record[key])
    assert loaded.meta["solver"] == "hqp" and loaded.meta["scenario"] == "object_exchange"
    assert loaded.meta["parameters"]["pads"]["stiffness"] == 5e4
    assert "numpy" in loaded.meta["versions"]


def test_bad_records_raise(short_run, tmp_path):
    _, _, record = short_run
    with pytest.raises(RecordError, match="no such record file"):
        Record.load(tmp_path / "missing.npz")
    (tmp_path / "text.npz").write_text("not a zip")
    with pytest.raises(RecordError, match="not a readable record file"):
        Record.load(tmp_path / "text.npz")
    good = record.save(tmp_path / "good.npz")
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(RecordError, match="not a readable record file"):
        Record.load(truncated)
    partial = tmp_path / "partial.npz"
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(partial, "w") as dst:
        for item in src.namelist():
            if item != "eps_f.npy":
                dst.writestr(item, src.read(item))
    with pytest.raises(RecordError, match="missing fields \\['eps_f'\\]"):
        Record.load(partial)
    pickled = tmp_path / "pickled.npz"
    arrays = {k: record[k] for k in record.keys()}
    arrays["eps_f"] = np.array([object()] * len(record), dtype=object)
    np.savez(pickled, meta=np.array(json.dumps({})), **arrays)
    with pytest.raises(RecordError, match="not a readable record file"):
        Record.load(pickled)  # object arrays need pickle: refused
