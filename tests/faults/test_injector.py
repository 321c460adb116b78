"""Faults in closed loop: each is injected, detected or absorbed, and shows up as an event."""

from __future__ import annotations

import numpy as np
import pytest

from wbqp.errors import InvalidInput, SolverFailure, UnknownFrame, UnknownTask
from wbqp.faults import FaultInjector, FaultPlan
from wbqp.record import Record
from wbqp.simulation import prepare_run, simulate

from .conftest import with_faults


def run(length=0.3, plant="kinematic", **faults):
    """A faulty exchange run of ``length`` s; its commands are kept (``record.commands``)."""
    scenario = with_faults(plant=plant, **faults)
    controller, built, feedback = prepare_run(scenario, plant=plant)
    commands = []
    try:
        record = simulate(
            scenario, controller, built, length, progress=False, on_measurement=feedback,
            on_controller_error="stop", on_command=commands.append,
        )  # fmt: skip
    finally:
        getattr(built, "close", lambda: None)()
    record.commands = commands
    return record, controller


def statuses(record):
    return [c.diagnostics.status for c in record.commands]


def assert_commands_finite(record):
    for c in record.commands:
        assert np.isfinite(c.q).all() and np.isfinite(c.qdot).all() and np.isfinite(c.forces).all()


def test_a_nan_jacobian_row_holds_the_references_then_resumes():
    record, _ = run(start=0.1, duration=0.02, jacobian_nan="object_pose")
    held = [i for i, s in enumerate(statuses(record)) if s.startswith("held")]
    assert held == list(range(50, 60))  # the ticks of [0.1, 0.12) at 2 ms
    assert "not finite" in statuses(record)[50]
    assert_commands_finite(record)
    q_ref = record["q_ref"]
    assert np.array_equal(q_ref[50], q_ref[49]) and np.array_equal(q_ref[59], q_ref[49])
    assert "error" not in record.meta
    whats = [e[2] for e in record.meta["fault_events"]]
    assert whats[0] == "transient faults on" and "resumed after" in whats[-1]
    assert record.meta["fault_counts"]["held_ticks"] == 10


def test_infeasible_hard_constraints_hold_then_stop_cleanly_past_the_hold_limit():
    record, _ = run(start=0.1, duration=0.0, infeasible_constraints=True)
    assert record.meta["error"]["type"] == "SolverFailure"
    assert "max_hold_time = 0.1 s" in record.meta["error"]["message"]
    assert "admit no solution" in record.meta["error"]["message"]
    assert len(record) == 50 + 50  # 0.1 s solved, 0.1 s held, then stopped
    assert_commands_finite(record)


def test_a_failing_backend_is_retried_cold_with_the_same_answer():
    clean, _ = run(length=0.1)
    record, _ = run(length=0.1, backend_failure=1.0)
    assert set(statuses(record)) == {"solved_after_retry"}
    assert record.meta["fault_counts"]["backend_failures"] == 50
    # the retry is cold; the closed forms it takes give the clean run's commands
    assert np.allclose(record["q_ref"], clean["q_ref"], atol=1e-12, rtol=0)
    assert any("retried cold after: forced" in e for _, e in record.meta["solver_events"])


def test_sensor_faults_on_the_ideal_plant_reach_the_record_not_the_command():
    clean, _ = run(length=0.1)
    record, _ = run(length=0.1, sensor_noise=0.05, sensor_dropout=0.2, seed=4)
    assert np.array_equal(record["q_ref"], clean["q_ref"])
    error = record["force"] - clean["force"]
    assert np.isfinite(record["force"]).all()  # a missing reading keeps the last one
    assert 0.02 < error.std() < 0.08
    assert record.meta["fault_counts"]["sensor_dropout"] > 0


def test_a_lost_contact_is_detected_after_20_ms_and_restored():
    record, _ = run(length=0.2, start=0.05, duration=0.1, contact_loss="tip_1")
    events = [(round(t, 6), what) for t, kind, what in record.meta["fault_events"]
              if kind == "contact_loss"]  # fmt: skip
    assert events[0][1].startswith("contact lost: tip_1 reads 0 N of 2 N")
    assert 0.05 + 0.02 - 1e-9 <= events[0][0] <= 0.05 + 0.024
    assert events[1][1] == "contact restored: tip_1" and events[1][0] >= 0.15


def test_names_are_checked_where_the_faults_enter():
    scenario = with_faults()
    controller, plant, _ = prepare_run(scenario)
    with pytest.raises(UnknownFrame, match="tip_9"):
        FaultInjector(FaultPlan(contact_loss="tip_9"), controller, plant)
    with pytest.raises(UnknownTask, match="no_such_task"):
        FaultInjector(FaultPlan(jacobian_nan="no_such_task"), controller, plant)
    projection, plant2, _ = prepare_run(scenario, solver="projection")
    with pytest.raises(InvalidInput, match="backend_failure needs solver='hqp'"):
        FaultInjector(FaultPlan(backend_failure=0.5), projection, plant2)


def test_the_controller_is_given_back_its_own_objects_after_the_run():
    _, controller = run(length=0.02, jacobian_nan="object_pose", backend_failure=0.5,
                             infeasible_constraints=True, start=0.01)  # fmt: skip
    task = controller.stack.task("object_pose")
    assert "compute_rows" not in vars(task) and "compute_jacobian" not in vars(task)
    assert type(controller.hierarchy_solver).__name__ == "HierarchySolver"
    assert all("compute_rows" not in vars(c) for c in controller.stack.constraints)


def test_a_stopped_faulty_run_keeps_a_record_that_reads_back(tmp_path):
    record, _ = run(start=0.05, infeasible_constraints=True)
    path = record.save(tmp_path / "stopped.npz")
    back = Record.load(path)
    assert len(back) == len(record) and back.meta["faults"]["infeasible_constraints"] is True
    assert back.meta["fault_events"] and back.meta["error"]["type"] == "SolverFailure"


def test_hold_time_limit_raises_without_a_stop_policy():
    scenario = with_faults(start=0.0, infeasible_constraints=True)
    controller, plant, _ = prepare_run(scenario)
    with pytest.raises(SolverFailure, match="max_hold_time"):
        simulate(scenario, controller, plant, 0.3, progress=False)
