"""Loading robots: example-robot-data discovery, meshes, mimic tags, locks, free flyers."""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from wbqp.errors import InvalidInput, ModelFileError, UnknownJoint, UnknownRobot, WbqpError
from wbqp.model import erd
from wbqp.model.coupling import JointCoupling
from wbqp.model.loading import (
    default_package_dirs,
    load_robot,
    load_urdf_model,
    read_mimic_tags,
)
from wbqp.model.robot import Robot

INSTALLED = erd.installed_urdfs()
needs_erd = pytest.mark.skipif(
    "alex_psyonic_hands" not in INSTALLED, reason="example-robot-data not installed"
)

TETRAHEDRON_STL = """solid tetra
facet normal 0 0 -1
 outer loop
  vertex 0 0 0
  vertex 0.01 0 0
  vertex 0 0.01 0
 endloop
endfacet
facet normal 0 -1 0
 outer loop
  vertex 0 0 0
  vertex 0 0 0.01
  vertex 0.01 0 0
 endloop
endfacet
facet normal -1 0 0
 outer loop
  vertex 0 0 0
  vertex 0 0.01 0
  vertex 0 0 0.01
 endloop
endfacet
facet normal 1 1 1
 outer loop
  vertex 0.01 0 0
  vertex 0 0 0.01
  vertex 0 0.01 0
 endloop
endfacet
endsolid tetra
"""


def chain_urdf(
    joints: list[tuple[str, str, str]], mesh: str | None = None, name: str = "chain"
) -> str:
    """A serial chain: one (name, type, extra XML) per joint, links l0..ln, tip frame 'tip'."""
    geometry = (
        f'<collision><geometry><mesh filename="{mesh}"/></geometry></collision>' if mesh else ""
    )
    parts = [f'<robot name="{name}">', f'<link name="l0">{geometry}</link>']
    for index, (joint, kind, extra) in enumerate(joints, start=1):
        limit = '<limit lower="-1.5" upper="1.5" effort="1" velocity="2"/>'
        parts.append(f'<link name="l{index}">{geometry}</link>')
        parts.append(
            f'<joint name="{joint}" type="{kind}"><parent link="l{index - 1}"/>'
            f'<child link="l{index}"/><origin xyz="0.1 0 0"/><axis xyz="0 0 1"/>'
            f"{limit if kind in ('revolute', 'prismatic') else ''}{extra}</joint>"
        )
    n = len(joints)
    parts.append('<link name="tip"/>')
    parts.append(
        f'<joint name="tip_joint" type="fixed"><parent link="l{n}"/><child link="tip"/>'
        '<origin xyz="0.05 0 0"/></joint>'
    )
    parts.append("</robot>")
    return "\n".join(parts)


def write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return path


MIMIC_JOINTS = [
    ("a", "revolute", ""),
    ("b", "revolute", '<mimic joint="a" multiplier="2.0" offset="0.1"/>'),
    ("c", "revolute", '<mimic joint="index_q1" multiplier="1.5"/>'),
    ("d", "revolute", '<mimic joint="b" multiplier="-1.0" offset="0.05"/>'),
    ("e", "fixed", '<mimic joint="a"/>'),
    ("f", "revolute", '<mimic joint="a"/>'),
]


@pytest.fixture
def mimic_urdf(tmp_path: Path) -> Path:
    return write(tmp_path / "mimic.urdf", chain_urdf(MIMIC_JOINTS))


# --------------------------------------------------------------- example-robot-data


@needs_erd
def test_installed_urdfs_come_from_the_distribution_files():
    import importlib.metadata

    listed = {
        str(f) for f in importlib.metadata.files(erd.DISTRIBUTION) or () if str(f).endswith(".urdf")
    }
    assert len(INSTALLED) == len(listed) > 50
    assert erd.installed_urdfs() == INSTALLED  # cached, and a fresh copy each call
    assert erd.installed_urdfs() is not erd.installed_urdfs()
    (share,) = erd.package_dirs()
    assert (share / "example-robot-data" / "robots").is_dir()
    for name, path in INSTALLED.items():
        assert path.is_file() and path.suffix == ".urdf"
        assert path.is_relative_to(share / "example-robot-data" / "robots")
        assert name == path.stem or name.endswith(f"/{path.stem}")


@needs_erd
def test_duplicate_stems_are_named_by_folder_deterministically():
    stems: dict[str, list[str]] = {}
    for name, path in INSTALLED.items():
        stems.setdefault(path.stem, []).append(name)
    duplicated = {stem: names for stem, names in stems.items() if len(names) > 1}
    for stem, names in duplicated.items():
        paths = [INSTALLED[n] for n in names]
        assert paths == sorted(paths, key=str)
        assert names[0] == stem
        for name, path in zip(names[1:], paths[1:]):
            folder = path.relative_to(erd.package_dirs()[0] / "example-robot-data/robots").parts[0]
            assert name == f"{folder}/{stem}"
    if "anymal" in stems:
        assert INSTALLED["anymal"].parts[-3] == "anymal_b_simple_description"
        assert "anymal_c_simple_description/anymal" in INSTALLED


@needs_erd
def test_names_resolve_with_the_robot_suffix_and_unknown_names_list_the_robots():
    assert erd.urdf_path("ur5") == INSTALLED["ur5_robot"]
    assert erd.urdf_path("alex_psyonic_hands").name == "alex_psyonic_hands.urdf"
    with pytest.raises(UnknownRobot, match=r"unknown robot 'ur55' \(known: .*ur5_robot") as info:
        Robot.load("ur55")
    assert "planar_bimanual" in str(info.value) and "alex_psyonic_hands" in str(info.value)


def test_without_example_robot_data_the_message_says_so(monkeypatch):
    monkeypatch.setattr(erd, "_scan", lambda: None)
    assert erd.installed_urdfs() == {} and erd.package_dirs() == [] and not erd.is_installed()
    with pytest.raises(UnknownRobot, match="example-robot-data is not installed"):
        erd.urdf_path("ur5_robot")
    with pytest.raises(UnknownRobot, match=r"'ur5_robot' \(known: alex_psyonic_hands, planar"):
        Robot.load("ur5_robot")
    assert Robot.load("planar_bimanual", load_collision=False).nq == 14  # bundled: still fine


@pytest.mark.parametrize("name", sorted(INSTALLED))
def test_every_installed_urdf_loads_or_names_the_file_and_reason(name):
    path = INSTALLED[name]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            robot, loaded = load_robot(Robot, name, profile=None, load_collision=False)
        except WbqpError as exc:
            message = str(exc)
            assert str(path) in message
            assert len(message) > len(str(path)) + 10  # and a reason
            return
    assert loaded.urdf_path == path == robot.urdf_path
    reference = pin.buildModelFromUrdf(str(path))
    assert robot.model.nq == reference.nq and robot.model.nv == reference.nv
    assert robot.nv == reference.nv - len(robot.couplings)
    valid_tags = [t for t in read_mimic_tags(path) if t.joint in loaded.full_joint_names]
    assert len(robot.couplings) + len(loaded.ignored_mimic) == len(valid_tags)
    for warning in caught:
        assert str(path) in str(warning.message)
    assert len(caught) == (1 if loaded.ignored_mimic else 0)


def test_a_broken_file_fails_with_the_file_and_the_reason(tmp_path):
    bad = write(tmp_path / "noname.urdf", "<robot><link name='a'/></robot>")
    with pytest.raises(ModelFileError, match=re.escape(str(bad)) + ".*No name given for the robot"):
        Robot.from_urdf(bad)


def test_a_model_without_joints_is_refused_unless_free_flying(tmp_path):
    path = write(tmp_path / "body.urdf", '<robot name="b"><link name="base"/></robot>')
    with pytest.raises(
        ModelFileError, match=re.escape(str(path)) + ".*no moving joint.*free_flyer"
    ):
        Robot.from_urdf(path)
    robot = Robot.from_urdf(path, free_flyer=True)
    assert (robot.model.nq, robot.model.nv) == (7, 6)


# ----------------------------------------------------------------------------- meshes


@needs_erd
def test_package_uris_resolve_without_package_dirs():
    robot = Robot.from_urdf(INSTALLED["ur5_robot"], ["tool0"])
    assert robot.collision_model is not None and robot.collision_model.ngeoms == 8
    share = erd.package_dirs()[0]
    meshes = [Path(g.meshPath) for g in robot.collision_model.geometryObjects]
    meshes = [m for m in meshes if m.suffix]  # primitives have meshPath "BOX", "SPHERE", ...
    assert len(meshes) >= 6
    assert all(m.is_relative_to(share) and m.is_file() for m in meshes)


def test_meshes_resolve_relative_to_the_urdf_from_any_folder(tmp_path, monkeypatch):
    mesh = write(tmp_path / "my_description" / "meshes" / "tetra.stl", TETRAHEDRON_STL)
    relative = write(
        tmp_path / "my_description" / "urdf" / "relative.urdf",
        chain_urdf([("a", "revolute", "")], mesh="../meshes/tetra.stl"),
    )
    package = write(
        tmp_path / "my_description" / "urdf" / "package.urdf",
        chain_urdf([("a", "revolute", "")], mesh="package://my_description/meshes/tetra.stl"),
    )
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    for urdf in (relative, package):
        robot = Robot.from_urdf(urdf, ["tip"])
        assert robot.collision_model is not None and robot.collision_model.ngeoms == 2
        for geometry in robot.collision_model.geometryObjects:
            assert Path(geometry.meshPath).resolve() == mesh.resolve()
    assert default_package_dirs(relative)[:2] == [relative.parent, relative.parent.parent]


def test_a_missing_mesh_names_the_file_and_the_mesh(tmp_path):
    urdf = write(tmp_path / "r.urdf", chain_urdf([("a", "revolute", "")], mesh="nowhere.stl"))
    with pytest.raises(ModelFileError, match=re.escape(str(urdf)) + ".*nowhere.stl") as info:
        Robot.from_urdf(urdf, ["tip"])
    assert "load_collision=False" in str(info.value)
    assert Robot.from_urdf(urdf, ["tip"], load_collision=False).nq == 1


# --------------------------------------------------------------------------- mimic tags


def test_mimic_tags_are_read_with_their_defaults(mimic_urdf):
    tags = {t.joint: t for t in read_mimic_tags(mimic_urdf)}
    assert list(tags) == ["b", "c", "d", "e", "f"]
    assert (tags["b"].driver, tags["b"].multiplier, tags["b"].offset) == ("a", 2.0, 0.1)
    assert (tags["c"].multiplier, tags["c"].offset) == (1.5, 0.0)
    assert (tags["f"].multiplier, tags["f"].offset) == (1.0, 0.0)


def test_mimic_tags_become_couplings_and_broken_ones_are_warned_about(mimic_urdf):
    with pytest.warns(UserWarning, match=r"c <- 'index_q1'") as caught:
        robot = Robot.from_urdf(mimic_urdf, ["tip"])
    assert len(caught) == 1 and str(mimic_urdf) in str(caught[0].message)
    assert "'e'" not in str(caught[0].message)  # a mimic tag on a fixed joint: nothing moves
    couplings = {c.joint: c for c in robot.couplings}
    assert couplings["b"] == JointCoupling("b", "a", 2.0, 0.1)
    assert couplings["d"] == JointCoupling("d", "a", -2.0, -0.1 + 0.05)  # chain resolved
    assert couplings["f"] == JointCoupling("f", "a", 1.0, 0.0)
    assert "c" not in couplings
    assert robot.model.nq == 5 and robot.nq == 2  # a and c drive the model
    q_model = robot.model_configuration(np.array([0.3, -0.7]))
    np.testing.assert_allclose(q_model, [0.3, 2 * 0.3 + 0.1, -0.7, -(2 * 0.3 + 0.1) + 0.05, 0.3])


def test_explicit_couplings_replace_mimic_tags_silently(mimic_urdf):
    explicit = [JointCoupling("c", "a", 0.5, 0.0), JointCoupling("b", "a", 3.0)]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        loaded = load_urdf_model(mimic_urdf, couplings=explicit)
    couplings = {c.joint: c for c in loaded.couplings}
    assert couplings["c"] == explicit[0] and couplings["b"] == explicit[1]
    assert couplings["d"] == JointCoupling("d", "a", -3.0, 0.05)
    assert [t.joint for t in loaded.replaced_mimic] == ["b", "c"]
    assert loaded.ignored_mimic == ()


def test_use_mimic_false_keeps_every_joint(mimic_urdf):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        robot = Robot.from_urdf(mimic_urdf, ["tip"], use_mimic=False)
    assert robot.couplings == () and robot.nq == robot.model.nq == 5


@pytest.mark.parametrize(
    ("extra", "urdfdom", "ours"),
    [
        ('<mimic joint="a" multiplier="two"/>', r"multiplier value \(two\)", r"multiplier = 'two'"),
        ('<mimic joint="a" offset="nan"/>', r"offset value \(nan\)", r"offset = 'nan' is not a"),
        ('<mimic multiplier="2"/>', r"no mimic joint specified", r"has no joint attribute"),
    ],
)
def test_malformed_mimic_tags_name_the_file_and_the_reason(tmp_path, extra, urdfdom, ours):
    path = write(
        tmp_path / "bad.urdf", chain_urdf([("a", "revolute", ""), ("b", "revolute", extra)])
    )
    with pytest.raises(ModelFileError, match=r"\(urdfdom: .*" + urdfdom) as info:
        Robot.from_urdf(path)  # urdfdom refuses them first: its reasons are in the message
    assert str(path) in str(info.value)
    with pytest.raises(ModelFileError, match=ours) as info:
        read_mimic_tags(path)
    assert str(path) in str(info.value)


def test_coupling_cycles_and_unknown_joints_are_refused(mimic_urdf):
    cycle = [JointCoupling("a", "f", 1.0)]  # f mimics a in the file
    with pytest.raises(InvalidInput, match="cycle"), pytest.warns(UserWarning):
        Robot.from_urdf(mimic_urdf, couplings=cycle)
    with pytest.raises(UnknownJoint, match=r"'zz' \(known: a, b, c, d, f\)"):
        Robot.from_urdf(mimic_urdf, couplings=[JointCoupling("zz", "a", 1.0)], use_mimic=False)


# ------------------------------------------------------------------ locks, free flyers


def test_locked_joints_leave_the_model_with_their_frames_in_place(tmp_path):
    path = write(tmp_path / "c.urdf", chain_urdf([(n, "revolute", "") for n in "abc"]))
    full = Robot.from_urdf(path, ["tip"], load_collision=False)
    locked = Robot.from_urdf(path, ["tip"], locked_joints={"b": 0.4}, load_collision=False)
    assert [str(n) for n in locked.model.names] == ["universe", "a", "c"]
    assert locked.nq == 2 and full.nq == 3
    q = np.array([0.2, -0.3])
    np.testing.assert_allclose(
        _tip_position(locked, q), _tip_position(full, np.array([0.2, 0.4, -0.3])), atol=1e-14
    )
    with pytest.raises(InvalidInput, match=r"lock value 2 of 'b' is outside its limits"):
        Robot.from_urdf(path, locked_joints={"b": 2.0})
    with pytest.raises(UnknownJoint, match=r"'q' \(known: a, b, c\)"):
        Robot.from_urdf(path, locked_joints={"q": 0.0})


def _tip_position(robot: Robot, q: np.ndarray) -> np.ndarray:
    robot.update(q)
    return np.array(robot.data.oMf[robot.frame_id("tip")].translation)


def test_a_locked_driver_locks_what_it_drives(mimic_urdf):
    with pytest.warns(UserWarning):
        loaded = load_urdf_model(mimic_urdf, locked_joints={"a": 0.2}, load_collision=False)
    assert loaded.locked_joints == {
        "a": (0.2,),
        "b": (pytest.approx(0.5),),
        "d": (pytest.approx(-0.45),),
        "f": (0.2,),
    }
    assert [str(n) for n in loaded.model.names] == ["universe", "c"]
    assert loaded.couplings == ()
    assert (loaded.unlocked_nq, loaded.unlocked_nv) == (2, 2)


def test_locking_keeps_the_collision_model_consistent(tmp_path):
    write(tmp_path / "meshes" / "tetra.stl", TETRAHEDRON_STL)
    path = write(
        tmp_path / "c.urdf",
        chain_urdf([(n, "revolute", "") for n in "abc"], mesh="meshes/tetra.stl"),
    )
    robot = Robot.from_urdf(path, ["tip"], locked_joints={"b": 0.4, "c": -0.1})
    assert robot.collision_model is not None and robot.collision_model.ngeoms == 4
    assert all(g.parentJoint < robot.model.njoints for g in robot.collision_model.geometryObjects)


@needs_erd
def test_free_flyer_humanoid_and_its_locked_root():
    humanoid = "talos_reduced" if "talos_reduced" in INSTALLED else "simple_humanoid"
    fixed = Robot.load(humanoid, load_collision=False)
    floating = Robot.load(humanoid, free_flyer=True, load_collision=False)
    assert floating.model.joints[1].shortname() == "JointModelFreeFlyer"
    assert str(floating.model.names[1]) == "root_joint"
    assert (floating.model.nq, floating.model.nv) == (fixed.model.nq + 7, fixed.model.nv + 6)
    assert (floating.nq, floating.nv) == (floating.model.nq, floating.model.nv)
    pose = [0.1, -0.2, 1.0, 0.0, 0.0, np.sin(0.25), np.cos(0.25)]
    pinned = Robot.load(
        humanoid, free_flyer=True, locked_joints={"root_joint": pose}, load_collision=False
    )
    assert (pinned.model.nq, pinned.model.nv) == (fixed.model.nq, fixed.model.nv)
    root = str(fixed.model.frames[1].name)
    pinned.update(pinned.neutral())
    placement = pinned.data.oMf[pinned.frame_id(root)]
    np.testing.assert_allclose(placement.translation, pose[:3], atol=1e-14)
    np.testing.assert_allclose(placement.rotation, pin.utils.rotate("z", 0.5), atol=1e-14)
    with pytest.raises(InvalidInput, match="unit quaternion"):
        Robot.load(
            humanoid,
            free_flyer=True,
            locked_joints={"root_joint": [0, 0, 0, 0, 0, 0, 2]},
            load_collision=False,
        )


def test_continuous_joints_lock_at_an_angle(tmp_path):
    path = write(tmp_path / "c.urdf", chain_urdf([("a", "continuous", ""), ("b", "revolute", "")]))
    loaded = load_urdf_model(path, locked_joints={"a": 0.5}, load_collision=False)
    np.testing.assert_allclose(loaded.locked_joints["a"], [np.cos(0.5), np.sin(0.5)])
    assert loaded.model.nq == 1


# ------------------------------------------------------------------- by name, profiles


def test_planar_robot_loads_as_before():
    robot = Robot.load("planar_bimanual")
    assert robot.fingertips == ("tip_1", "tip_2", "tip_3", "tip_4")
    assert robot.palms == ("palm_A", "palm_B")
    assert robot.nq == 14 and robot.couplings == ()
    assert robot.profile is not None and robot.profile.name == "planar_bimanual"
    assert robot.collision_model is not None and robot.collision_model.ngeoms > 0
    raw = Robot.load("planar_bimanual", profile=None, load_collision=False)
    assert raw.fingertips == () and raw.profile is None and raw.nq == 14
    overridden = Robot.load("planar_bimanual", fingertips=["tip_1"], palms=[], load_collision=False)
    assert overridden.fingertips == ("tip_1",) and overridden.palms == ()


@pytest.fixture(scope="module")
def alex() -> Robot:
    if "alex_psyonic_hands" not in INSTALLED:
        pytest.skip("example-robot-data not installed")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the profile's couplings replace the broken tags
        return Robot.load("alex_psyonic_hands")  # with its collision meshes


def test_alex_profile_applies(alex):
    assert alex.model.nq == 37 and alex.nq == alex.nv == 29 and len(alex.couplings) == 8
    assert alex.collision_model is not None and alex.collision_model.ngeoms == 44
    assert "NeckYaw" not in [str(n) for n in alex.model.names]
    assert len(alex.fingertips) == 10 and alex.palms == ("Left_thumb_base", "Right_thumb_base")
    assert alex.profile.name == "alex_psyonic_hands"
    assert alex.palm_of("Left_index_anchor") == "Left_thumb_base"
    assert {c.driver for c in alex.couplings} == {
        f"{s}_{f}_q1" for s in ("Left", "Right") for f in ("index", "middle", "ring", "pinky")
    }


@needs_erd
def test_alex_raw_is_the_plain_39_joint_model_and_warns_about_its_mimic_tags():
    with pytest.warns(UserWarning, match=r"8 <mimic> tag\(s\) ignored.*'index_q1'"):
        raw = Robot.load("alex_psyonic_hands", profile=None, load_collision=False)
    assert raw.nq == raw.model.nq == 39 and raw.couplings == () and raw.fingertips == ()
    assert raw.model.nframes == 126 and raw.profile is None


@needs_erd
def test_alex_without_the_locks_has_31_coordinates():
    robot, loaded = load_robot(Robot, "alex_psyonic_hands", locked_joints={}, load_collision=False)
    assert robot.nq == 31 and robot.model.nq == 39 and loaded.locked_joints == {}
    locked, loaded = load_robot(Robot, "alex_psyonic_hands", load_collision=False)
    assert (loaded.unlocked_nq, loaded.unlocked_nv) == (31, 31)
    assert len(loaded.full_joint_names) == 39 and locked.model.njoints - 1 == 37
