"""`wbqp robots` and `wbqp model NAME`, run in-process."""

from __future__ import annotations

import re

import pytest

from wbqp.cli import main
from wbqp.model import erd

INSTALLED = erd.installed_urdfs()
needs_erd = pytest.mark.skipif(
    "alex_psyonic_hands" not in INSTALLED, reason="example-robot-data not installed"
)


def test_robots_lists_profiles_and_every_example_robot_data_urdf(capsys):
    assert main(["robots"]) == 0
    out = capsys.readouterr().out
    profiles, _, urdfs = out.partition("\nexample-robot-data ")
    assert re.search(
        r"^  alex_psyonic_hands +example-robot-data alex_psyonic_hands$", profiles, re.M
    )
    assert re.search(r"^  planar_bimanual +\S*planar_bimanual\.urdf$", profiles, re.M)
    if not INSTALLED:
        assert "not installed" in urdfs
        return
    assert f"{erd.version()} URDFs ({len(INSTALLED)};" in urdfs
    for name, path in INSTALLED.items():
        shown = path.relative_to(erd.package_dirs()[0])
        mark = r" \*" if name == "alex_psyonic_hands" else ""
        assert re.search(rf"^  {re.escape(name)}{mark} +{re.escape(str(shown))}$", urdfs, re.M)


@needs_erd
def test_model_alex_summarises_joints_coordinates_and_fingertips(capsys):
    assert main(["model", "alex_psyonic_hands"]) == 0
    captured = capsys.readouterr()
    out = captured.out
    assert captured.err == ""  # the broken mimic tags are replaced by the profile
    assert "model joints: 39 (after locking 37); model nq = 39, nv = 39" in out
    assert "locked joints (2): NeckYaw = 0, NeckPitch = 0" in out
    assert "controller coordinates: nq = 29, nv = 29 (model 37, 37 less 8 coupled; " in out
    assert "without the locks 31, 31)" in out
    assert "frames: 126" in out and "collision geometries: 44" in out
    assert "fingertips (10): Left_thumb_anchor, Left_index_anchor" in out
    assert "palms (2): Left_thumb_base, Right_thumb_base" in out
    assert "pad of Left_index_anchor: normal (0.47073, 0.881367, -0.040062)" in out
    assert "coupled: Left_index_q2 = 1.05851 Left_index_q1 +0.723498" in out
    assert re.search(r"^ +\d+ LeftShoulderPitch +\[-3\.142, \+1\.222\]", out, re.M)  # limits
    assert "NeckYaw " not in out.split("Robot 'alex_psyonic_hands'")[1]  # locked: not a joint


@needs_erd
def test_model_raw_alex_is_the_bare_urdf_and_warns(capsys):
    assert main(["model", "alex_psyonic_hands", "--raw", "--no-collision"]) == 0
    captured = capsys.readouterr()
    assert "model joints: 39; model nq = 39, nv = 39" in captured.out
    assert "controller coordinates: nq = 39, nv = 39" in captured.out
    assert "collision geometries: not loaded" in captured.out
    assert "fingertips (0): none" in captured.out
    assert "ignored URDF mimic tag: Left_index_q2 <- 'index_q1'" in captured.out
    assert captured.err.startswith("wbqp: warning: ") and "'index_q1'" in captured.err


@needs_erd
def test_model_of_an_example_robot_data_robot_by_short_name(capsys):
    assert main(["model", "ur5", "--no-collision", "--free-flyer"]) == 0
    out = capsys.readouterr().out
    assert "ur5_robot.urdf" in out and "base: free flyer (root_joint" in out
    assert "model joints: 7; model nq = 13, nv = 12" in out


def test_model_planar_keeps_the_case_study_output(capsys):
    assert main(["model", "planar_bimanual"]) == 0
    out = capsys.readouterr().out
    assert "controller coordinates: nq = 14, nv = 14" in out
    assert "fingertips (4): tip_1, tip_2, tip_3, tip_4" in out
    assert "classification: redundant, determinate" in out


def test_model_unknown_robot_lists_the_known_ones(capsys):
    assert main(["model", "no_such_robot"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("wbqp: error: UnknownRobot: unknown robot 'no_such_robot' (known: ")
    assert "planar_bimanual" in err
