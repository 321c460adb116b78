"""alex_hand_over on PyBullet with the hierarchy (issue 15's acceptance for the hand-over).

The whole scenario (3.5 s) and one second more, in which the left hand alone holds the
spheroid under gravity. About 6-8 s of simulation on one core: the longest test of the plant.
"""

from __future__ import annotations

import numpy as np
import pytest

from wbqp.model import erd
from wbqp.scenario import load_scenario

from .observers import DesiredPoseError

pytest.importorskip("pybullet")
pytestmark = pytest.mark.skipif(not erd.is_installed(), reason="needs example-robot-data")

RIGHT, LEFT = slice(0, 3), slice(3, 6)  # the scenario's contacts: right tips, then left
HOLD = 1.0  # s: the left hand alone after the scenario's end


class _Observer(DesiredPoseError):
    """The object feedback (``on_measurement``), keeping what issue 15 measures per tick:
    the object's error from its reference, which tips hold (fixed active contacts, as stage 2
    was synced for the tick), the deepest pad compression."""

    def __init__(self, feedback, plant):
        super().__init__(feedback)
        self.plant = plant
        self.holding: list[np.ndarray] = []
        self.compression: list[float] = []
        self.planned: list[np.ndarray] = []  # stage 2's desired forces (the grasp force planner's)
        self.stage1: list[np.ndarray] = []  # stage 1's desired forces (zero where inactive)

    def __call__(self, measurement, controller):
        super().__call__(measurement, controller)
        self.holding.append(self.plant.stage2.holding)
        self.compression.append(max(p.compression for p in self.plant.contacts))
        self.planned.append(self.plant.planned_forces.copy())
        self.stage1.append(np.where(controller.grasp.active, controller.desired_forces, 0.0))


@pytest.fixture(scope="module")
def hand_over():
    from wbqp.simulation import prepare_run, simulate

    scenario = load_scenario("alex_hand_over").for_plant("bullet")
    controller, plant, feedback = prepare_run(scenario, "hqp", "proxqp", "bullet")
    observer = _Observer(feedback, plant)
    with plant:
        record = simulate(
            scenario,
            controller,
            plant,
            duration=scenario.duration + HOLD,
            progress=False,
            on_measurement=observer,
        )
    return scenario, record, observer


def test_the_left_hand_takes_the_spheroid_and_holds_it_a_second_more(hand_over):
    scenario, record, observer = hand_over
    assert "error" not in record.meta  # no ObjectLost: the run reached its end
    t = record["t"]
    assert t[-1] >= scenario.duration + HOLD - 1.5 * scenario.dt
    events = [what for _, what in record.meta["events"]]
    assert "release" in events and any(e.startswith("reconfigure converged") for e in events)
    last = t > scenario.duration  # the extra second: the left tips alone, under gravity
    active = record["contact_active"]
    assert active[last][:, LEFT].all() and not active[last][:, RIGHT].any()
    assert (record["force"][last][:, LEFT] > 0.2).all()  # every left pad presses
    # the object moves <= 3 mm and 0.03 rad from its reference over the run
    distance, angle = np.array(observer.errors).max(axis=0)
    assert distance <= 3e-3 and angle <= 0.03  # measured 1.5 mm, 0.015 rad
    assert 0.0 < max(observer.compression) < scenario["pads"]["rest_length"]  # 0.15 mm


def test_the_holding_tips_track_their_normal_forces(hand_over):
    """RMS normal-force error of each tip over the ticks it holds (a fixed active contact:
    the right tips until the release, the left ones from the transfer on), against stage 2's
    desired forces: the 3-D grasp force planner's ([bullet] grasp_force_planner), which the
    record's ``force_ref`` holds and which stay within its 0.5 N trust region of stage 1's.
    Measured 0.058, 0.040, 0.070 N (right thumb, index, middle), 0.034, 0.025, 0.086 N
    (left). Without the planner (stage 1's forces, which the reconfigured contacts balance
    only at a friction ratio of 0.89): the left index slides at its cone and the middle sits
    about 0.18 N above its target, 0.114 N."""
    scenario, record, observer = hand_over
    assert scenario["bullet"]["grasp_force_planner"]
    holding = np.array(observer.holding)
    assert holding[:, RIGHT].any(axis=0).all() and holding[:, LEFT].any(axis=0).all()
    planned = record["force_ref"]  # the planner's forces, which stage 2 was given
    np.testing.assert_array_equal(planned, np.array(observer.planned))
    change = np.where(holding, np.abs(planned - np.array(observer.stage1)), 0.0)
    assert change.max() <= scenario["bullet"]["planner_max_change"] + 1e-9
    error = np.where(holding, record["force"] - planned, 0.0)
    rms = np.sqrt((error**2).sum(axis=0) / holding.sum(axis=0))
    assert rms.max() <= 0.1  # issue 15


def test_the_projection_law_loses_the_spheroid_and_the_record_shows_why():
    """Issue 15: the projection law's failure, from its record. It has no rate bound (the
    hierarchy's ``[limits] joint_speed`` is a hard row): in its first ticks it drives the
    left thumb at about 24 rad/s towards the object, the right hand's support gives way
    (index and middle lose contact, then the thumb) and the object is lost."""
    from wbqp.simulation import prepare_run, simulate

    scenario = load_scenario("alex_hand_over").for_plant("bullet")
    controller, plant, feedback = prepare_run(scenario, "projection", "proxqp", "bullet")
    with plant:
        record = simulate(scenario, controller, plant, duration=0.3, progress=False,
                          on_measurement=feedback)  # fmt: skip
    error = record.meta["error"]
    assert error["type"] == "ObjectLost" and error["time"] <= 0.1  # measured 0.08 s
    t, names = record["t"], record.meta["joint_names"]
    rate = np.abs(np.diff(record["q_ref"], axis=0)) / np.diff(t)[:, None]
    thumb = names.index("Left_thumb_q2")
    early = t[1:] <= 0.02
    assert rate[early, thumb].max() > 10.0 * scenario["limits"]["joint_speed"]  # 23.9 rad/s
    assert record.meta["contacts"][RIGHT] == [
        "Right_thumb_anchor", "Right_index_anchor", "Right_middle_anchor",
    ]  # fmt: skip
    released = record["force"][:, RIGHT] <= 0.0
    assert released.any(axis=0).all()  # every right tip lets go (index, middle at 0.04 s)
    first = t[released.argmax(axis=0)]
    assert first.max() < error["time"]  # ... before the loss (the thumb at 0.07 s)
