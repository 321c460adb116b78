"""A short record of the 3-D hold on Alex (``alex_bimanual_hold``), built once per session.

The record tests, the figures and the viewer read the same run: 0.02 s (10 ticks of 2 ms)
on the ideal plant, enough for every field to have its 3-D shape (6 contacts of 10
fingertips, 39 URDF joints).
"""

from __future__ import annotations

import functools

from wbqp.control import Controller
from wbqp.plants import KinematicPlant
from wbqp.record import Record
from wbqp.scenario import load_scenario
from wbqp.simulation import simulate

DURATION = 0.02
"""Simulated time of the short run (s)."""


@functools.cache
def short_alex_run() -> tuple[Controller, Record]:
    """The controller (after the run) and the record of a short ``alex_bimanual_hold`` run."""
    scenario = load_scenario("alex_bimanual_hold")
    controller = Controller.from_scenario(scenario)
    record = simulate(
        scenario, controller, KinematicPlant(scenario), duration=DURATION, progress=False
    )
    return controller, record
