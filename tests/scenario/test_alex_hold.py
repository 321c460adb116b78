"""The bundled 3-D scenario ``alex_bimanual_hold`` on the ideal plant (issue 14, item 4).

Alex holds a sphere with thumb, index and middle of both hands (ALEX.md section 2) and
carries it 5 cm up while turning it 30 degrees: the whole 3 s run with the hierarchy, every
acceptance quantity of issue 14 asserted at every tick (:mod:`tests.scenario.alex_runs`).
"""

from __future__ import annotations

import numpy as np
import pytest

from wbqp.constraints import FingerDistance, HandClearance, JointLimits
from wbqp.control.build import HAND_CLEARANCE, build_stack
from wbqp.errors import ScenarioError
from wbqp.model import erd
from wbqp.scenario import bundled_scenarios, load_scenario
from wbqp.tasks import ManipulabilityTask, PalmDistanceTask

from . import alex_runs

pytestmark = pytest.mark.skipif(not erd.is_installed(), reason="needs example-robot-data")

NAME = "alex_bimanual_hold"


def test_the_scenario_is_bundled_and_starts_from_alex_md():
    assert NAME in bundled_scenarios()
    scenario = load_scenario(NAME)
    assert not scenario.planar and scenario.duration == 3.0
    robot = scenario.load_robot(load_collision=False)
    # ALEX.md section 2's grasp, the profile's default posture, in the 29 actuated coordinates
    np.testing.assert_array_equal(scenario.start_q, robot.default_posture())
    _, p = scenario.object_pose()
    assert p.tolist() == [0.45, 0.0, 0.30] and scenario.object_surface().radius == 0.10
    fingers = [c["tip"].split("_")[1] for c in scenario["contacts"]]
    assert fingers == ["thumb", "index", "middle"] * 2


def test_palm_semi_axes_take_three_entries_only_in_3d(tmp_path):
    text = bundled_scenarios()["object_exchange"].read_text(encoding="utf-8")
    bad = text.replace("palm_semi_axes = [0.10, 0.07]", "palm_semi_axes = [0.10, 0.07, 0.05]")
    path = tmp_path / "bad.toml"
    path.write_text(bad, encoding="utf-8")
    with pytest.raises(ScenarioError, match=r"palm_semi_axes has 2 entries, or 3 with 3-D"):
        load_scenario(path)


def test_the_3d_stack():
    scenario = load_scenario(NAME)
    robot = scenario.load_robot()
    stack = build_stack(scenario, robot)
    w = [t for t in stack.tasks if isinstance(t, ManipulabilityTask)]
    assert len(w) == 10 and all(t.rows == (0, 1, 2) for t in w)
    palms = [t for t in stack.tasks if isinstance(t, PalmDistanceTask)]
    assert all(np.allclose(t.inverse_squares, 0.12**-2) for t in palms) and len(palms) == 2
    (fd,) = [c for c in stack.constraints if isinstance(c, FingerDistance)]
    assert fd.safety_distance < 0.0156  # ALEX.md: neighbouring pads stay 15.6 mm apart
    (hc,) = [c for c in stack.constraints if isinstance(c, HandClearance)]
    assert (hc.min_distance, hc.influence) == HAND_CLEARANCE
    # the planar stack keeps its 2-row manipulability and has no hand clearance
    planar = load_scenario("object_exchange")
    planar_stack = build_stack(planar, planar.load_robot())
    assert not any(isinstance(c, HandClearance) for c in planar_stack.constraints)
    assert all(t.rows == (0, 1) for t in planar_stack.tasks if isinstance(t, ManipulabilityTask))


def test_joint_margin_shrinks_the_band_and_defaults_to_none():
    from wbqp.scenario import Scenario

    planar = load_scenario("object_exchange")
    robot = planar.load_robot()
    assert planar["limits"]["joint_margin"] == 0.0

    def band(scenario):
        stack = build_stack(scenario, robot)
        (limits,) = [c for c in stack.constraints if isinstance(c, JointLimits)]
        return limits.limits(robot)[:2]

    plain = JointLimits.band(robot, degrees=planar["limits"]["joint_band_deg"]).limits(robot)
    lower, upper = band(planar)  # no margin: JointLimits.band's, bit for bit
    assert lower.tobytes() == plain[0].tobytes() and upper.tobytes() == plain[1].tobytes()
    half_width = 0.5 * (upper - lower)
    for margin in (0.1, float(half_width.max()) + 1.0):
        data = planar.copied_data()
        data["limits"]["joint_margin"] = margin
        shrunk = band(Scenario(planar.name, planar.path, data))
        inside = margin < half_width  # narrower than twice the margin: the centre alone
        np.testing.assert_allclose(shrunk[0][inside], lower[inside] + margin, atol=1e-15)
        np.testing.assert_allclose(shrunk[1][inside], upper[inside] - margin, atol=1e-15)
        centre = 0.5 * (lower + upper)
        np.testing.assert_allclose(shrunk[0][~inside], centre[~inside], atol=1e-15)
        np.testing.assert_allclose(shrunk[1][~inside], centre[~inside], atol=1e-15)
    assert inside.sum() == 0  # the last margin collapsed every joint


@pytest.fixture(scope="module")
def whole_run():
    return alex_runs.run(NAME)


def test_the_whole_run_meets_the_acceptance(whole_run):
    alex_runs.assert_acceptance(whole_run)
    record = whole_run.record
    assert record["contact_active"].all()  # all six tips hold throughout
    # the object reference moved 5 cm up and turned 30 degrees about y
    ref = record["object_pose_ref"]
    np.testing.assert_allclose(ref[-1, :3] - ref[0, :3], [0.0, 0.0, 0.05], atol=1e-6)
    # the residual tasks slide the six contacts to their frictionless equilibrium
    assert {c["type"] for c in whole_run.scenario["contacts"]} == {"sliding"}
    assert record["eps_f"][-1] <= 5e-9 and record["eps_m"][-1] <= 5e-11
    # the joint band keeps 0.015 rad from every URDF limit (PyBullet's stops)
    controller = whole_run.controller
    robot = controller.grasp.robot
    (limits,) = [c for c in controller.stack.constraints if isinstance(c, JointLimits)]
    lower, upper, _ = limits.limits(robot)
    q_indices = robot.scalar_joints[0]
    assert whole_run.scenario["limits"]["joint_margin"] == 0.015
    np.testing.assert_allclose(lower, robot.lower_limits[q_indices] + 0.015, atol=1e-12)
    np.testing.assert_allclose(upper, robot.upper_limits[q_indices] - 0.015, atol=1e-12)


def test_on_pybullet_the_contacts_are_fixed():
    """``[bullet] fix_start_contacts``: the run on PyBullet holds the sphere in friction."""
    scenario = load_scenario(NAME)
    bullet = scenario.for_plant("bullet")
    assert {c["type"] for c in bullet["contacts"]} == {"fixed"}
    assert {c["type"] for c in scenario["contacts"]} == {"sliding"}  # the file's, untouched
    assert bullet.dt == scenario["bullet"]["stage1_period"]
    planar = load_scenario("object_exchange")  # its flag is off: only the period changes
    assert planar.for_plant("bullet")["contacts"] == planar["contacts"]
