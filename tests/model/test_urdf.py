"""The bundled planar bimanual URDF: regenerated identically, loads in Pinocchio and PyBullet."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

ROBOT_DIR = Path(__file__).resolve().parents[2] / "robots" / "planar_bimanual"
URDF = ROBOT_DIR / "planar_bimanual.urdf"

EXPECTED_JOINTS = [
    f"{g}_{j}"
    for g in ("A", "B")
    for j in ("arm_1", "arm_2", "arm_3", "finger1_1", "finger1_2", "finger2_1", "finger2_2")
]
TIPS = {"tip_1": "A_finger1", "tip_2": "A_finger2", "tip_3": "B_finger1", "tip_4": "B_finger2"}


def _builder():
    spec = importlib.util.spec_from_file_location("_planar_builder", ROBOT_DIR / "build_urdf.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses resolve their module through sys.modules
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def builder():
    return _builder()


@pytest.fixture(scope="module")
def models():
    return pin.buildModelsFromUrdf(
        str(URDF), geometry_types=[pin.GeometryType.COLLISION, pin.GeometryType.VISUAL]
    )


def test_committed_urdf_is_the_builder_output(builder):
    assert URDF.read_text(encoding="utf-8") == builder.build_urdf()
    assert builder.build_urdf() == builder.build_urdf(builder.PlanarBimanualParams())


def test_main_writes_the_same_bytes(builder, tmp_path):
    out = tmp_path / "robot.urdf"
    builder.main(["--out", str(out)])
    assert out.read_bytes() == URDF.read_bytes()


def test_params_change_the_output(builder):
    params = builder.PlanarBimanualParams(arm_lengths=(0.3, 0.16, 0.06))
    assert builder.build_urdf(params) != builder.build_urdf()


def test_joint_order_in_q(models):
    model = models[0]
    assert model.nq == model.nv == 14
    assert list(model.names)[1:] == EXPECTED_JOINTS
    for joint_id in range(1, model.njoints):
        assert model.joints[joint_id].shortname() == "JointModelRZ"
        assert model.joints[joint_id].idx_q == joint_id - 1


def test_limits(models):
    model = models[0]
    np.testing.assert_allclose(model.lowerPositionLimit, -2.618)
    np.testing.assert_allclose(model.upperPositionLimit, 2.618)
    np.testing.assert_allclose(model.velocityLimit, 3.0)
    np.testing.assert_allclose(model.effortLimit, 20.0)
    assert np.all(model.upperPositionLimit > math.radians(110.0))


def test_frames_present(models):
    model = models[0]
    for name in (*TIPS, "palm_A", "palm_B", "world", "A_base", "B_base"):
        assert model.getFrameId(name) < model.nframes, name


def test_link_lengths_and_base_placement(models):
    model, data = models[0], models[0].createData()
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    # straight arm + finger: 0.20 + 0.16 + 0.06 + 0.09 + 0.08 = 0.59 m from the base
    for tip, base in (("tip_1", -0.5), ("tip_2", -0.5), ("tip_3", 0.5), ("tip_4", 0.5)):
        p = data.oMf[model.getFrameId(tip)].translation
        np.testing.assert_allclose(p, [base - math.copysign(0.59, base), 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(
        data.oMf[model.getFrameId("palm_A")].translation, [-0.08, 0, 0], atol=1e-12
    )
    np.testing.assert_allclose(
        data.oMf[model.getFrameId("palm_B")].translation, [0.08, 0, 0], atol=1e-12
    )


def test_masses_on_every_link(models):
    model = models[0]
    expected = {
        "A_arm_1": 0.4,
        "A_arm_2": 0.3,
        "A_arm_3": 0.1 + 0.05,  # arm link 3 + palm (fixed joint: merged)
        "A_finger1_1": 0.03,
        "A_finger1_2": 0.02 + 0.005,  # finger link 2 + tip
    }
    for joint, mass in expected.items():
        assert model.inertias[model.getJointId(joint)].mass == pytest.approx(mass)
    for inertia in list(model.inertias)[1:]:
        assert np.all(np.linalg.eigvalsh(inertia.inertia) > 0.0)


def test_collision_geometry(models):
    model, collision, _ = models
    data, cdata = model.createData(), collision.createData()
    assert collision.ngeoms == 18  # 6 arm links + 8 finger links + 4 pads
    q = np.random.default_rng(3).uniform(-1.0, 1.0, model.nq)
    pin.framesForwardKinematics(model, data, q)
    pin.updateGeometryPlacements(model, data, collision, cdata)
    by_frame = {}
    for index, obj in enumerate(collision.geometryObjects):
        by_frame.setdefault(model.frames[obj.parentFrame].name, []).append(index)
    for tip, finger in TIPS.items():
        # the pad: a sphere of radius 5 mm centred at the tip frame
        (pad,) = by_frame[tip]
        sphere = collision.geometryObjects[pad].geometry
        assert type(sphere).__name__ == "Sphere"
        assert sphere.radius == pytest.approx(0.005)
        np.testing.assert_allclose(
            cdata.oMg[pad].translation, data.oMf[model.getFrameId(tip)].translation, atol=1e-12
        )
        # the last finger link's cylinder ends 6 mm short of the tip, along the link
        (last,) = by_frame[f"{finger}_link_2"]
        cylinder = collision.geometryObjects[last].geometry
        assert type(cylinder).__name__ == "Cylinder"
        assert cylinder.radius == pytest.approx(0.004)
        placement = cdata.oMg[last]
        end = placement.translation + placement.rotation[:, 2] * cylinder.halfLength
        start = placement.translation - placement.rotation[:, 2] * cylinder.halfLength
        tip_position = data.oMf[model.getFrameId(tip)].translation
        near, far = sorted((end, start), key=lambda e: np.linalg.norm(e - tip_position))
        assert np.linalg.norm(near - tip_position) == pytest.approx(0.006, abs=1e-12)
        assert np.linalg.norm(far - tip_position) == pytest.approx(0.08, abs=1e-12)
    for arm_link in ("A_arm_link_1", "B_arm_link_3"):
        (index,) = by_frame[arm_link]
        assert collision.geometryObjects[index].geometry.radius == pytest.approx(0.012)


def test_visual_materials(models):
    visual = models[2]
    colours = {obj.name: tuple(obj.meshColor) for obj in visual.geometryObjects}
    a = {c for n, c in colours.items() if n.startswith("A_")}
    b = {c for n, c in colours.items() if n.startswith("B_")}
    pads = {c for n, c in colours.items() if n.startswith("tip_")}
    assert len(a) == len(b) == len(pads) == 1
    assert a != b and a != pads and b != pads


def test_pybullet_loads_with_real_masses(q_start):
    pybullet = pytest.importorskip("pybullet")
    client = pybullet.connect(pybullet.DIRECT)
    try:
        body = pybullet.loadURDF(str(URDF), useFixedBase=True, physicsClientId=client)
        n = pybullet.getNumJoints(body, physicsClientId=client)
        infos = [pybullet.getJointInfo(body, j, physicsClientId=client) for j in range(n)]
        link_masses = {
            info[12].decode(): pybullet.getDynamicsInfo(body, j, physicsClientId=client)[0]
            for j, info in enumerate(infos)
        }
        assert len(link_masses) == 22
        assert link_masses["A_base"] == pytest.approx(0.5)
        assert link_masses["palm_B"] == pytest.approx(0.05)
        assert link_masses["tip_3"] == pytest.approx(0.005)
        assert link_masses["B_finger2_link_1"] == pytest.approx(0.03)
        assert all(m != 1.0 for m in link_masses.values())  # no link got PyBullet's default
        revolute = [info for info in infos if info[2] == pybullet.JOINT_REVOLUTE]
        assert [info[1].decode() for info in revolute] == EXPECTED_JOINTS
        # same kinematics as Pinocchio at the case-study start configuration
        for value, info in zip(q_start, revolute):
            pybullet.resetJointState(body, info[0], value, physicsClientId=client)
        model = pin.buildModelFromUrdf(str(URDF))
        data = model.createData()
        pin.framesForwardKinematics(model, data, q_start)
        for j, info in enumerate(infos):
            name = info[12].decode()
            if name in TIPS:
                state = pybullet.getLinkState(
                    body, j, computeForwardKinematics=True, physicsClientId=client
                )
                np.testing.assert_allclose(
                    state[4], data.oMf[model.getFrameId(name)].translation, atol=1e-6
                )
    finally:
        pybullet.disconnect(client)
