"""simulate's stopping rule: ``stop_when`` ends a run after the tick it accepts."""

from __future__ import annotations

import numpy as np
import pytest

from wbqp.control import Controller
from wbqp.plants import KinematicPlant
from wbqp.scenario import load_scenario
from wbqp.simulation import simulate


def test_stop_when_ends_the_run_after_the_first_tick_it_accepts():
    scenario = load_scenario("object_exchange")
    seen: list[float] = []

    def all_touching(row: dict) -> bool:
        seen.append(float(row["t"]))
        return bool(np.all(row["contact_active"]))

    controller = Controller.from_scenario(scenario)
    record = simulate(
        scenario,
        controller,
        KinematicPlant(scenario),
        duration=0.2,
        progress=False,
        stop_when=all_touching,
    )
    active = record["contact_active"].all(axis=1)
    assert active[-1] and not active[:-1].any()  # stopped at the first tick with all four
    assert len(record) < 0.2 / controller.dt  # before the duration
    assert record.meta["stopped_at"] == pytest.approx(record["t"][-1])
    assert record.meta["duration"] == pytest.approx(len(record) * controller.dt)
    assert seen == pytest.approx(record["t"].tolist())  # called once per recorded tick
    assert "error" not in record.meta


def test_without_a_stop_the_run_covers_the_duration():
    scenario = load_scenario("object_exchange")
    controller = Controller.from_scenario(scenario)
    plant = KinematicPlant(scenario)
    record = simulate(scenario, controller, plant, duration=0.01, progress=False, stop_when=None)
    assert len(record) == 5 and "stopped_at" not in record.meta
