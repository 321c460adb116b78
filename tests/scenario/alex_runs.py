"""Issue 14's acceptance of the two 3-D scenarios on the ideal plant, shared by their tests.

:func:`run` plays a whole scenario and, at every tick, measures what the record does not
keep: the hands' smallest clearance and the contact domains' cost (zero inside the safe
bands of every chart coordinate and of ``theta2``). :func:`assert_acceptance` checks the
record and those per-tick values against issue 14.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from wbqp.constraints import ContactDomain, HandClearance
from wbqp.control import Controller
from wbqp.control.build import HAND_CLEARANCE
from wbqp.plants import KinematicPlant
from wbqp.record import Record
from wbqp.scenario import Scenario, load_scenario
from wbqp.simulation import simulate

POSE_TOLERANCE = (2e-4, 2e-3)
"""m, rad: the largest pose error through any chain after :data:`SETTLING` (issue 14)."""
SETTLING = 0.3
"""s: the pose tolerance holds from then on."""
LIMIT_SLACK = 1e-9
"""rad: the joint-limit rows are held to the solver's tolerance (they end ~1e-11 outside)."""
DISTANCE_SLACK = 5e-6
"""m: a distance row (velocity damper) is exact to first order; where two curved shapes
slide past each other at its bound the distance drifts below it by about
``kappa v^2 dt^2 / (2 gain)`` per tick (1.5 um at the hands' 5 mm in ``alex_hand_over``)."""


@dataclass
class AlexRun:
    """A whole run of a 3-D scenario with what :func:`run` measured at every tick."""

    scenario: Scenario
    controller: Controller
    record: Record
    hand_clearance: list[float] = field(default_factory=list)
    domain_cost: list[float] = field(default_factory=list)


def run(name: str, solver: str = "hqp") -> AlexRun:
    """Play the bundled scenario ``name`` to its end on the ideal plant."""
    scenario = load_scenario(name)
    controller = Controller.from_scenario(scenario, solver=solver)
    out = AlexRun(scenario, controller, Record())
    (hands,) = [c for c in controller.stack.constraints if isinstance(c, HandClearance)]
    (domain,) = [c for c in controller.stack.constraints if isinstance(c, ContactDomain)]

    def measure(t: float, c: Any) -> None:
        smallest = hands.smallest(c.grasp, c.state)
        out.hand_clearance.append(np.inf if smallest is None else smallest.distance)
        out.domain_cost.append(domain.cost(c.grasp, c.state))

    out.record = simulate(scenario, controller, KinematicPlant(scenario), on_tick=measure)
    return out


def assert_acceptance(result: AlexRun) -> None:
    """Every tick meets issue 14: pose error, hard constraints, no tick held."""
    scenario, record = result.scenario, result.record
    lim = scenario["limits"]
    assert record["t"][-1] >= scenario.duration - 1.5 * scenario.dt  # ran to the end
    late = record["t"] >= SETTLING
    pose = record["pose_error"]
    assert np.nanmax(pose[late, :, 0]) <= POSE_TOLERANCE[0]
    assert np.nanmax(pose[late, :, 1]) <= POSE_TOLERANCE[1]
    assert record["joint_band_margin"].min() >= -LIMIT_SLACK  # rad
    fingers = record["finger_distance_min"].min()
    assert fingers >= lim["finger_safety_distance"] - DISTANCE_SLACK
    assert record["link_clearance_min"].min() >= lim["link_clearance"] - DISTANCE_SLACK
    assert record["link_clearance_min"].min() > 0.0  # no finger link inside the object
    assert min(result.hand_clearance) >= HAND_CLEARANCE[0] - DISTANCE_SLACK
    assert max(result.domain_cost) <= 1e-9
    assert np.nanmin(record["manipulability"]) >= lim["manipulability_threshold_m2"]
    assert record["palm_sigma"].min() >= 0.0
    assert not record.meta["solver_events"]  # no tick held, retried or fallen back
