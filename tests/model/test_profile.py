"""Robot profiles (robots/<name>.toml): schema checks, pad frames, the bundled profiles."""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from wbqp.errors import ScenarioError, UnknownFrame, UnknownRobot, WbqpError
from wbqp.model import erd
from wbqp.model.coupling import JointCoupling
from wbqp.model.profile import (
    PadFrame,
    ProfileError,
    _rotation_onto,
    bundled_profiles,
    load_profile,
    profile_from_dict,
)
from wbqp.model.robot import Robot
from wbqp.model.rotations import rot_x, rot_y, rot_z

ROBOTS = Path(__file__).resolve().parents[2] / "robots"
PLANAR_URDF = ROBOTS / "planar_bimanual" / "planar_bimanual.urdf"
needs_erd = pytest.mark.skipif(
    "alex_psyonic_hands" not in erd.installed_urdfs(), reason="example-robot-data not installed"
)

# A valid profile of the planar robot; each test below breaks one thing in it.
VALID = f"""
[robot]
description = "test"
urdf = "{PLANAR_URDF}"
fingertips = ["tip_1", "tip_2"]
palms = ["palm_A"]

[locked_joints]
B_arm_1 = 0.25

[[couplings]]
joint = "A_finger1_2"
driver = "A_finger1_1"
ratio = -0.5
offset = 0.1

[pads.tip_1]
normal = [1.0, 0.0, 0.0]
offset = [0.0, 0.0, 0.001]

[pads.tip_2]
rpy = [0.0, 1.5707963267948966, 0.0]

[default_posture]
A_arm_1 = 0.5
A_finger1_1 = 0.2
"""


def write(tmp_path: Path, text: str, name: str = "test_robot.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def variant(tmp_path: Path, old: str, new: str) -> Path:
    assert old in VALID, old
    return write(tmp_path, VALID.replace(old, new, 1))


# ------------------------------------------------------------------------ the valid one


def test_valid_profile_fields(tmp_path):
    profile = load_profile(write(tmp_path, VALID))
    assert profile.name == "test_robot"
    assert profile.urdf == PLANAR_URDF.resolve()
    assert profile.example_robot_data is None
    assert profile.fingertips == ("tip_1", "tip_2") and profile.palms == ("palm_A",)
    assert profile.couplings == (JointCoupling("A_finger1_2", "A_finger1_1", -0.5, 0.1),)
    assert profile.locked_joints == {"B_arm_1": (0.25,)}
    assert profile.default_posture == {"A_arm_1": 0.5, "A_finger1_1": 0.2}
    assert not profile.free_flyer


def test_valid_profile_applies(tmp_path):
    path = write(tmp_path, VALID)
    robot = Robot.load("test_robot", profile=path, load_collision=False)
    assert robot.profile.path == path
    assert robot.model.nq == 13  # B_arm_1 locked
    assert robot.nq == 12  # and A_finger1_2 coupled
    assert "B_arm_1" not in [str(n) for n in robot.model.names]
    q = robot.profile.default_configuration(robot)
    q_model = robot.model_configuration(q)
    names = [str(n) for n in robot.model.names]
    index = {n: int(robot.model.joints[names.index(n)].idx_q) for n in names[1:]}
    assert q_model[index["A_arm_1"]] == 0.5
    assert q_model[index["A_finger1_1"]] == 0.2
    assert q_model[index["A_finger1_2"]] == pytest.approx(-0.5 * 0.2 + 0.1, abs=1e-15)
    assert q_model[index["B_arm_2"]] == 0.0  # unnamed: neutral


def test_relative_urdf_resolves_against_the_profile_folder(tmp_path):
    (tmp_path / "sub").mkdir()
    text = VALID.replace(f'urdf = "{PLANAR_URDF}"', 'urdf = "../robot.urdf"')
    (tmp_path / "robot.urdf").write_text(PLANAR_URDF.read_text(encoding="utf-8"))
    profile = load_profile(write(tmp_path / "sub", text))
    assert profile.urdf == (tmp_path / "robot.urdf").resolve()


# ------------------------------------------------------------------------- pad frames


def test_pad_from_normal_is_the_smallest_rotation(tmp_path):
    profile = load_profile(write(tmp_path, VALID))
    pad = profile.pad_frame("tip_1")
    np.testing.assert_allclose(pad.normal, [1.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(pad.offset, [0.0, 0.0, 0.001])
    np.testing.assert_allclose(pad.rotation, rot_y(math.pi / 2), atol=1e-15)
    np.testing.assert_allclose(pad.homogeneous[:3, 3], [0.0, 0.0, 0.001])


def test_pad_from_rpy_uses_the_urdf_convention(tmp_path):
    text = VALID.replace("rpy = [0.0, 1.5707963267948966, 0.0]", "rpy = [0.3, -0.2, 1.1]")
    pad = load_profile(write(tmp_path, text)).pad_frame("tip_2")
    np.testing.assert_allclose(pad.rotation, rot_z(1.1) @ rot_y(-0.2) @ rot_x(0.3), atol=1e-15)
    np.testing.assert_allclose(pad.normal, pad.rotation[:, 2])
    assert np.all(pad.offset == 0.0)


def test_rotation_onto_random_normals():
    rng = np.random.default_rng(7)
    for normal in [*rng.normal(size=(20, 3)), [0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [1e-9, 0, -1]]:
        n = np.asarray(normal, dtype=float)
        n /= np.linalg.norm(n)
        R = _rotation_onto(n)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_allclose(R[:, 2], n, atol=1e-12)
        angle = math.acos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))
        assert angle == pytest.approx(math.acos(np.clip(n[2], -1, 1)), abs=1e-6)


def test_fingertip_without_pad_gets_the_identity(tmp_path):
    text = VALID.replace(
        'fingertips = ["tip_1", "tip_2"]', 'fingertips = ["tip_1", "tip_2", "tip_3"]'
    )
    profile = load_profile(write(tmp_path, text))
    pad = profile.pad_frame("tip_3")
    np.testing.assert_array_equal(pad.homogeneous, PadFrame.identity().homogeneous)
    with pytest.raises(UnknownFrame, match="tip_9"):
        profile.pad_frame("tip_9")


# ------------------------------------------------------------------------ schema errors


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("[default_posture]", "[posture]", r"unknown section \[posture\]"),
        ('description = "test"', 'descr = "test"', r"unknown key robot\.descr"),
        ('description = "test"', "free_flyer = 1", r"robot\.free_flyer must be a bool, got 1"),
        ('palms = ["palm_A"]', 'palms = "palm_A"', r"robot\.palms must be a list of names"),
        (f'urdf = "{PLANAR_URDF}"', "urdf = 3", r"robot\.urdf must be a non-empty str"),
        (f'urdf = "{PLANAR_URDF}"', "", r"exactly one of urdf .* got neither"),
        (
            'description = "test"',
            'example_robot_data = "ur5_robot"',
            r"exactly one of urdf .* got urdf, example_robot_data",
        ),
        ('palms = ["palm_A"]', 'palms = ["palm_A", "palm_A"]', r"robot\.palms names palm_A"),
        ("ratio = -0.5", "ratio = nan", r"couplings\[0\]\.ratio must be a finite number, got nan"),
        ("ratio = -0.5", "ratio = true", r"couplings\[0\]\.ratio must be a finite number"),
        ("ratio = -0.5", "", r"missing key couplings\[0\]\.ratio"),
        ("ratio = -0.5", "ratio = 0", r"couplings\[0\]\.ratio = 0: must be non-zero"),
        ("offset = 0.1", "gain = 0.1", r"unknown key couplings\[0\]\.gain"),
        ('driver = "A_finger1_1"', 'driver = "A_finger1_2"', r"cannot drive itself"),
        (
            'driver = "A_finger1_1"',
            'driver = "B_arm_1"',
            r"couplings\[0\]\.driver = 'B_arm_1'.*locked",
        ),
        ("B_arm_1 = 0.25", "B_arm_1 = inf", r"locked_joints\.B_arm_1 must be a finite number"),
        ("B_arm_1 = 0.25", 'B_arm_1 = "zero"', r"locked_joints\.B_arm_1 must be a finite number"),
        ("normal = [1.0, 0.0, 0.0]", "normal = [1.0, 0.0]", r"pads\.tip_1\.normal must have 3"),
        ("normal = [1.0, 0.0, 0.0]", "normal = [1.1, 0.0, 0.0]", r"pads\.tip_1\.normal .* unit"),
        ("normal = [1.0, 0.0, 0.0]", "normal = [1.0, 0.0, nan]", r"pads\.tip_1\.normal\[2\] must"),
        ("normal = [1.0, 0.0, 0.0]", "rpy = [0, 0, 0]\nnormal = [1.0, 0.0, 0.0]", r"exactly one"),
        ("normal = [1.0, 0.0, 0.0]", "", r"\[pads\.tip_1\] needs exactly one of normal or rpy"),
        ("[pads.tip_1]", "[pads.tip_3]", r"'tip_3' is not a fingertip"),
        ("[pads.tip_1]", "[pads.tip_1.x]", r"unknown key pads\.tip_1\.x"),
        ("A_arm_1 = 0.5", "A_arm_1 = [0.5]", r"default_posture\.A_arm_1 must be a finite number"),
        ("A_arm_1 = 0.5", "A_arm_1 = = 0.5", r"not valid TOML"),
    ],
)
def test_schema_errors_name_the_file_and_the_key(tmp_path, old, new, message):
    path = variant(tmp_path, old, new)
    with pytest.raises(ProfileError, match=message) as info:
        load_profile(path)
    assert str(path) in str(info.value)
    assert isinstance(info.value, ScenarioError) and isinstance(info.value, WbqpError)


def test_chained_and_doubled_couplings_are_refused(tmp_path):
    extra = '\n[[couplings]]\njoint = "{}"\ndriver = "{}"\nratio = 1.0\n'
    path = write(tmp_path, VALID + extra.format("A_finger2_1", "A_finger1_2"))
    with pytest.raises(ProfileError, match=r"couplings\[1\]\.driver = 'A_finger1_2' is itself"):
        load_profile(path)
    path = write(tmp_path, VALID + extra.format("A_finger1_2", "A_arm_3"))
    with pytest.raises(ProfileError, match=r"couplings\[1\]\.joint = 'A_finger1_2' is already"):
        load_profile(path)


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        (
            'driver = "A_finger1_1"',
            'driver = "finger1_1"',
            r"couplings\[0\]\.driver = 'finger1_1': no such joint \(known: A_arm_1, ",
        ),
        (
            'joint = "A_finger1_2"',
            'joint = "A_finger9_2"',
            r"couplings\[0\]\.joint = 'A_finger9_2': no such joint",
        ),
        (
            'fingertips = ["tip_1", "tip_2"]',
            'fingertips = ["tip_1", "tip_2", "tip_5"]',
            r"robot\.fingertips\[2\] = 'tip_5': no such frame \(known: .*tip_1",
        ),
        (
            'palms = ["palm_A"]',
            'palms = ["palm_C"]',
            r"robot\.palms\[0\] = 'palm_C': no such frame",
        ),
        ("B_arm_1 = 0.25", "B_arm_9 = 0.25", r"locked_joints\.B_arm_9 = 0\.25: no such joint"),
        ("B_arm_1 = 0.25", "B_arm_1 = 4.0", r"locked_joints\.B_arm_1 = 4\.0: .*outside its limits"),
        ("B_arm_1 = 0.25", "B_arm_1 = [0.1, 0.2]", r"locked_joints\.B_arm_1 = \[0\.1, 0\.2\]"),
        ("A_arm_1 = 0.5", "A_arm_9 = 0.5", r"default_posture\.A_arm_9 = 0\.5: no such joint"),
        ("A_arm_1 = 0.5", "A_finger1_2 = 0.5", r"default_posture\.A_finger1_2 = 0\.5: .*driver"),
        ("A_arm_1 = 0.5", "A_arm_1 = 3.0", r"default_posture\.A_arm_1 = 3\.0: outside"),
        ("A_arm_1 = 0.5", "B_arm_1 = 0.5", r"default_posture\.B_arm_1 = 0\.5: 'B_arm_1' is locked"),
    ],
)
def test_model_errors_name_the_file_and_the_key(tmp_path, old, new, message):
    path = variant(tmp_path, old, new)
    load_profile(path)  # the schema holds: the model finds the error
    with pytest.raises(ProfileError, match=message) as info:
        Robot.load("test_robot", profile=path, load_collision=False)
    assert str(path) in str(info.value)


def test_unknown_profile_lists_the_bundled_ones():
    with pytest.raises(UnknownRobot, match="alex_psyonic_hands, planar_bimanual"):
        load_profile("no_such_profile")


def test_profile_from_dict_without_a_file():
    profile = profile_from_dict({"robot": {"urdf": str(PLANAR_URDF)}}, name="inline")
    assert profile.name == "inline" and profile.path is None and profile.fingertips == ()
    with pytest.raises(ProfileError, match=r"profile 'inline': missing section \[robot\]"):
        profile_from_dict({}, name="inline")


# ------------------------------------------------------------------- bundled profiles


def test_bundled_profiles_are_found():
    profiles = bundled_profiles()
    assert list(profiles) == sorted(profiles)
    assert {"planar_bimanual", "alex_psyonic_hands"} <= set(profiles)
    for name, path in profiles.items():
        assert path.name == f"{name}.toml" and path.is_file()
        assert load_profile(name).name == name


def test_planar_profile_matches_the_case_study():
    from wbqp.model.case_study import case_start_configuration

    profile = load_profile("planar_bimanual")
    assert profile.fingertips == ("tip_1", "tip_2", "tip_3", "tip_4")
    assert profile.palms == ("palm_A", "palm_B")
    assert profile.urdf == PLANAR_URDF.resolve()
    assert not profile.couplings and not profile.locked_joints
    for tip in profile.fingertips:
        np.testing.assert_allclose(profile.pad_frame(tip).normal, [1.0, 0.0, 0.0], atol=1e-15)
        assert profile.pad_frame(tip).normal[2] == pytest.approx(0.0)  # in the robot's plane
    robot = Robot.load("planar_bimanual", load_collision=False)
    np.testing.assert_array_equal(profile.default_configuration(robot), case_start_configuration())


def test_alex_profile_has_the_measured_values():
    profile = load_profile("alex_psyonic_hands")
    assert profile.example_robot_data == "alex_psyonic_hands"
    sides, fingers = ("Left", "Right"), ("thumb", "index", "middle", "ring", "pinky")
    assert set(profile.fingertips) == {f"{s}_{f}_anchor" for s in sides for f in fingers}
    assert profile.palms == ("Left_thumb_base", "Right_thumb_base")
    assert profile.locked_joints == {"NeckYaw": (0.0,), "NeckPitch": (0.0,)}
    expected = {
        JointCoupling(f"{s}_{f}_q2", f"{s}_{f}_q1", 1.05851325, 0.72349796)
        for s in sides
        for f in ("index", "middle", "ring", "pinky")
    }
    assert set(profile.couplings) == expected and len(profile.couplings) == 8
    measured = {"finger": (0.47, 0.88, -0.04), "thumb": (-0.11, 0.97, 0.23)}  # ALEX.md
    for tip in profile.fingertips:
        normal = np.array(measured["thumb" if "thumb" in tip else "finger"])
        np.testing.assert_allclose(
            profile.pad_frame(tip).normal, normal / np.linalg.norm(normal), atol=1e-6
        )
    assert profile.default_posture["Left_thumb_q1"] == -1.522
    assert not any(name.endswith("_q2") and "thumb" not in name for name in profile.default_posture)


@needs_erd
def test_alex_anchor_frames_have_the_distal_link_orientation():
    """The pad normals are measured in the L2 frame: the anchor frame must share its axes."""
    import pinocchio as pin

    model = pin.buildModelFromUrdf(str(erd.urdf_path("alex_psyonic_hands")))
    data = model.createData()
    q = pin.randomConfiguration(model)
    pin.framesForwardKinematics(model, data, q)
    for tip in load_profile("alex_psyonic_hands").fingertips:
        link = tip.replace("_anchor", "_L2")
        anchor_id, link_id = model.getFrameId(tip), model.getFrameId(link)
        assert anchor_id < model.nframes and link_id < model.nframes
        relative = data.oMf[link_id].rotation.T @ data.oMf[anchor_id].rotation
        np.testing.assert_allclose(relative, np.eye(3), atol=1e-12)


@needs_erd
def test_alex_default_posture_is_the_sphere_grasp():
    robot = Robot.load("alex_psyonic_hands", load_collision=False)
    q = robot.profile.default_configuration(robot)
    assert q.shape == (robot.nq,) == (29,)
    assert np.all(q >= robot.lower_limits) and np.all(q <= robot.upper_limits)
    q_model = robot.model_configuration(q)
    names = [str(n) for n in robot.model.names]

    def value(joint: str) -> float:
        return float(q_model[int(robot.model.joints[names.index(joint)].idx_q)])

    assert value("SpinePitch") == -0.289 and value("Right_thumb_q2") == 0.287
    assert value("Left_index_q2") == pytest.approx(1.05851325 * 0.089 + 0.72349796, abs=1e-15)
    assert value("Left_ring_q1") == 0.0
    assert value("Left_ring_q2") == pytest.approx(0.72349796, abs=1e-15)


def test_profiles_found_from_an_installed_package(tmp_path):
    """After `pip install .` the bundled profiles load from any working directory."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    code = (
        "import wbqp, wbqp.model.profile as p; print(wbqp.__file__); "
        "print(sorted(p.bundled_profiles())); print(p.load_profile('planar_bimanual').urdf)"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True
    )
    if result.returncode != 0 and "No module named 'wbqp'" in result.stderr:
        pytest.skip("wbqp is not installed (running from the source tree)")
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    if "site-packages" not in lines[0]:
        pytest.skip(f"wbqp is installed in editable mode ({lines[0]})")
    assert re.search(r"'alex_psyonic_hands', 'planar_bimanual'", lines[1])
    assert "site-packages" in lines[2] and Path(lines[2]).is_file()
