"""The bundled 3-D scenario ``alex_bimanual_hold`` on the ideal plant (issue 14, item 4).

Alex holds a sphere with thumb, index and middle of both hands (ALEX.md section 2) and
carries it; here the first 0.4 s of the 3 s run with the hierarchy, the acceptance
quantities asserted over it (the full run's numbers: docs/scenarios.md).
"""

from __future__ import annotations

import numpy as np
import pytest

from wbqp.constraints import FingerDistance, HandClearance
from wbqp.control import Controller
from wbqp.control.build import HAND_CLEARANCE, build_stack
from wbqp.errors import ScenarioError
from wbqp.model import erd
from wbqp.plants import KinematicPlant
from wbqp.scenario import bundled_scenarios, load_scenario
from wbqp.simulation import simulate
from wbqp.tasks import ManipulabilityTask, PalmDistanceTask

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


@pytest.fixture(scope="module")
def short_run():
    scenario = load_scenario(NAME)
    controller = Controller.from_scenario(scenario, solver="hqp")
    record = simulate(scenario, controller, KinematicPlant(scenario), duration=0.4, progress=False)
    return scenario, controller, record


def test_a_short_run_meets_the_acceptance(short_run):
    scenario, controller, record = short_run
    lim = scenario["limits"]
    assert record["contact_active"].all()
    pose = record["pose_error"]
    late = record["t"] >= 0.3
    assert np.nanmax(pose[late, :, 0]) <= 2e-4 and np.nanmax(pose[late, :, 1]) <= 2e-3
    assert record["joint_band_margin"].min() >= -1e-9  # ring and pinky q1 start on 0
    assert record["finger_distance_min"].min() >= lim["finger_safety_distance"]
    assert record["link_clearance_min"].min() >= lim["link_clearance"]
    assert np.nanmin(record["manipulability"]) >= lim["manipulability_threshold_m2"]
    assert record["palm_sigma"].min() >= 0.0
    assert not record.meta["solver_events"]  # no tick held or fallen back
    # the object reference moved along the trajectory; the residual falls (equilibrium)
    assert record["object_pose_ref"][-1, 2] > record["object_pose_ref"][0, 2]
    assert record["eps_f"][-1] < 0.7 * record["eps_f"][0]
    # the hands' clearance (not in the record): the last state's hand pairs
    grasp, state = controller.grasp, controller.state
    (hc,) = [c for c in controller.stack.constraints if isinstance(c, HandClearance)]
    smallest = hc.smallest(grasp, state)
    assert smallest is None or smallest.distance >= hc.min_distance
