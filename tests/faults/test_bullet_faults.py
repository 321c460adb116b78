"""Faults of the physics on PyBullet: dropped readings, a lost pad, saturated torques."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pybullet")

from .test_injector import assert_commands_finite, run


def test_a_lost_pad_pushes_no_more_and_the_loss_is_detected():
    record, _ = run(length=0.2, plant="bullet", start=0.05, contact_loss="tip_3")
    tip = 2
    during = record["t"] > 0.06
    assert (record["force"][during, tip] == 0.0).all()
    assert (record["force"][during, 0] > 0.5).all()  # the holding tips still hold
    assert_commands_finite(record)


def test_dropped_readings_turn_the_feedback_off_and_are_counted():
    record, _ = run(length=0.2, plant="bullet", sensor_dropout=0.5, seed=2)
    counts = record.meta["fault_counts"]
    assert counts["sensor_dropout"] > 0 and counts["readings_dropped"] > 0
    assert np.isfinite(record["force"]).all()
    assert "error" not in record.meta  # the object is held


def test_saturated_torques_stay_at_the_limit_and_are_counted():
    from wbqp.simulation import prepare_run

    from .conftest import with_faults

    scenario = with_faults(plant="bullet", torque_limit=0.05)
    controller, plant, _ = prepare_run(scenario, plant="bullet")
    try:
        from wbqp.faults import FaultInjector, FaultPlan

        FaultInjector(FaultPlan(torque_limit=0.05), controller, plant)
        assert plant.torque_limit == 0.05
        command = controller.step()
        plant.apply(command)
        assert np.abs(plant.torques).max() <= 0.05
        assert plant.fault_counts["torque_saturated"] == plant.substeps
    finally:
        plant.close()
