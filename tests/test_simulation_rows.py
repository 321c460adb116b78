"""simulate's record rows: finished after the next stage-1 step, they are the rows at once.

Without ``on_record`` and ``stop_when`` the loop finishes each row after the next tick's
stage-1 step, from the kinematics that step computed (``Observer.reference_part``); with a
hook it computes each row at once. Both must give the same record, bit for bit, through
grasp changes, the object feedback and every way a run ends early.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from wbqp.control import Controller
from wbqp.errors import ObjectLost, SolverFailure
from wbqp.plants import KinematicPlant
from wbqp.record import REQUIRED_FIELDS, Record
from wbqp.scenario import load_scenario
from wbqp.simulation import prepare_run, simulate

COMPARED = [f for f in REQUIRED_FIELDS if f != "tick_time"]  # timing aside


def _kinematic(duration: float, at_once: bool, fail_after: float = np.inf, **hooks: Any) -> Record:
    scenario = load_scenario("object_exchange")
    controller = Controller.from_scenario(scenario)
    step = controller.step

    def failing(t: float | None = None) -> Any:  # stage 1 fails from fail_after on
        if controller.state.time > fail_after:
            raise SolverFailure("no solution (test)")
        return step(t)

    controller.step = failing  # type: ignore[method-assign]
    rows: list[dict[str, Any]] = []
    on_record = rows.append if at_once else None
    record = simulate(scenario, controller, KinematicPlant(scenario), duration=duration,
                      progress=False, on_record=on_record, **hooks)  # fmt: skip
    if at_once:  # the hook saw each recorded row
        assert [row["t"] for row in rows] == record["t"].tolist()
    return record


def _assert_same(a: Record, b: Record) -> None:
    assert len(a) == len(b)
    for field in COMPARED:
        assert np.array_equal(a[field], b[field], equal_nan=a[field].dtype.kind == "f"), field
    for key in ("error", "events", "duration"):
        assert a.meta.get(key) == b.meta.get(key), key


def test_rows_through_the_approach_are_those_computed_at_once():
    # 0.25 s: the approach, every tip touching (grasp changes) and the start of the reconfiguration
    deferred, at_once = _kinematic(0.25, False), _kinematic(0.25, True)
    assert not deferred["contact_active"][0].all() and deferred["contact_active"][-1].all()
    _assert_same(deferred, at_once)


def test_a_measurement_rejected_mid_run_keeps_its_row():
    def reject(measured: Any, controller: Any) -> None:
        if measured.time > 0.05:
            raise ObjectLost("object lost (test)")

    deferred = _kinematic(0.2, False, on_measurement=reject)
    at_once = _kinematic(0.2, True, on_measurement=reject)
    assert deferred.meta["error"]["type"] == "ObjectLost"
    assert deferred["t"][-1] > 0.05  # the rejected tick's row is kept
    _assert_same(deferred, at_once)


def test_a_controller_failure_keeps_every_earlier_row():
    deferred, at_once = (
        _kinematic(0.1, at_once, fail_after=0.03, on_controller_error="stop")
        for at_once in (False, True)
    )
    assert deferred.meta["error"]["type"] == "SolverFailure"
    assert 0.03 < deferred["t"][-1] < 0.04  # the last tick computed
    _assert_same(deferred, at_once)


def test_rows_under_pybullet_with_the_object_feedback():
    pytest.importorskip("pybullet")
    scenario = load_scenario("object_exchange").for_plant("bullet")
    records = []
    for at_once in (False, True):
        controller, plant, feedback = prepare_run(scenario, plant="bullet")
        assert feedback is not None  # the object reference moves every tick
        with plant:
            records.append(simulate(scenario, controller, plant, duration=0.15, progress=False,
                                    on_measurement=feedback,
                                    on_record=(lambda row: None) if at_once else None))  # fmt: skip
    _assert_same(*records)


def test_float_fields_stack_as_their_zero_dimensional_arrays():
    record = Record()
    for k in range(3):  # a float, a numpy float, a NaN: one float64 column either way
        record.append(x=[0.5, np.float64(1.5), float("nan")][k], y=float(k), z=k == 1)
    assert record["x"].dtype == np.float64 and record["x"].shape == (3,)
    assert np.array_equal(record["x"], [0.5, 1.5, np.nan], equal_nan=True)
    assert record["y"].tolist() == [0.0, 1.0, 2.0] and record["z"].tolist() == [0, 1, 0]
    assert record["z"].dtype == bool
