"""Stage 2 as a controller (wbqp.control.stage2): derivatives, missing readings, the loop."""

from __future__ import annotations

import numpy as np
import pytest

from wbqp.control import Controller
from wbqp.control.force import ForceGains
from wbqp.control.stage2 import Stage2Controller, run_tick
from wbqp.errors import InvalidInput
from wbqp.plants.bullet import bullet_options, make_plant
from wbqp.simulation import simulate

from .conftest import F_D, Refs

H = 2e-3


def _normals(angles: np.ndarray) -> list[list[float]]:
    return np.column_stack([np.cos(angles), np.sin(angles), np.zeros(angles.size)]).tolist()


def _tau(stage2: Stage2Controller, refs: Refs, q, qdot, sensed, normals) -> np.ndarray:
    """One step's torques at a state, the integrals left as they were."""
    stage2.command(refs)
    kept = list(stage2.force._integral)
    tau = stage2.torques(0.0, q, qdot, list(sensed), normals)
    stage2.force._integral = kept
    return tau


@pytest.mark.parametrize("feedforward", [True, False])
def test_derivatives_match_finite_differences(robot, scenario, feedforward):
    """At the references (no position error, the arm on its reference) the law's own
    ``dtau/dq``, ``dtau/dv`` and its ``dtau/df_m`` are exact: the terms they leave out
    (turning Jacobians and normals times a zero force error) vanish there; no integral gain,
    so the integral's step (``k_I h``) is out too."""
    gains = ForceGains(integral=0.0, arm_force_feedforward=feedforward)
    stage2 = Stage2Controller(robot, gains, period=H)
    rng = np.random.default_rng(5)
    q = scenario.start_q + rng.normal(scale=0.02, size=robot.nq)
    qdot = rng.normal(scale=0.1, size=robot.nv)
    normals = _normals(rng.uniform(0.0, 2 * np.pi, 4))
    # position control only: tau(q, v) at f_d = 0, exact derivatives in q and v
    still = Refs(q, qdot, np.zeros(4))
    _tau(stage2, still, q, qdot, np.zeros(4), normals)
    dq, dv, df = stage2.derivatives()
    assert not df.any()  # no tip under force control
    eps = 1e-7
    dq_fd, dv_fd = np.zeros_like(dq), np.zeros_like(dv)

    def at(x, v):
        return _tau(stage2, still, x, v, np.zeros(4), normals)

    for j in range(robot.nv):
        e = np.zeros(robot.nv)
        e[j] = eps
        dq_fd[:, j] = (at(q + e, qdot) - at(q - e, qdot)) / (2 * eps)
        dv_fd[:, j] = (at(q, qdot + e) - at(q, qdot - e)) / (2 * eps)
    assert np.abs(dq - dq_fd).max() < 1e-5 * np.abs(dq_fd).max()
    assert np.abs(dv - dv_fd).max() < 1e-5 * np.abs(dv_fd).max()
    assert np.abs(dq_fd).max() > 1.0 and np.abs(dv_fd).max() > 0.01  # k_P and the damping
    # the force feedback: tau is affine in the sensed forces of the force-controlled tips
    demand = Refs(q, qdot, np.array([F_D, F_D, 0.0, 1.0]))
    sensed = np.array([1.5, 2.5, 0.7, 0.9])
    _tau(stage2, demand, q, qdot, sensed, normals)
    df = stage2.derivatives()[2]
    df_fd = np.zeros_like(df)
    for k in range(4):
        e = np.zeros(4)
        e[k] = 1e-3
        df_fd[:, k] = (_tau(stage2, demand, q, qdot, sensed + e, normals)
                       - _tau(stage2, demand, q, qdot, sensed - e, normals)) / 2e-3  # fmt: skip
    assert np.abs(df - df_fd).max() < 1e-9 * np.abs(df_fd).max()
    assert not df[:, 2].any() and np.abs(df[:, 0]).max() > 1e-3  # tip 3 has no demand
    assert bool(np.abs(df[stage2.force.arm_joints]).max() > 0.0) == feedforward


def test_a_missing_reading_switches_that_tips_feedback_off(robot, scenario):
    stage2 = Stage2Controller(robot, period=H)
    q, qdot = scenario.start_q, np.zeros(robot.nv)
    refs = Refs(q, qdot, np.array([F_D, F_D, 0.5, 0.0]))
    normals = _normals(np.array([0.0, np.pi, 0.5, 1.0]))
    missing = _tau(stage2, refs, q, qdot, [1.0, np.nan, 0.2, np.nan], normals)
    stand_in = _tau(stage2, refs, q, qdot, [1.0, F_D, 0.2, 0.0], normals)
    assert np.array_equal(missing, stand_in)
    assert not np.array_equal(missing, _tau(stage2, refs, q, qdot, [1.0, 1.0, 0.2, 0.0], normals))


def test_stage_2_needs_references_and_the_plants_step(robot, scenario):
    stage2 = Stage2Controller(robot, period=H)
    with pytest.raises(InvalidInput, match="command"):
        stage2.torques(0.0, scenario.start_q, np.zeros(robot.nv), [0.0] * 4, _normals(np.zeros(4)))
    with pytest.raises(InvalidInput, match="no derivatives"):
        stage2.derivatives()
    with pytest.raises(InvalidInput, match="period"):
        Stage2Controller(robot, period=0.0)
    bullet = scenario.for_plant("bullet")
    with make_plant("bullet", bullet) as plant:
        wrong = Stage2Controller(plant.robot, period=2 * plant.time_step)
        with pytest.raises(InvalidInput, match=r"period is 4 ms.*physics step 2 ms"):
            run_tick(wrong, plant, Refs(bullet.start_q, np.zeros(robot.nv), np.zeros(4)))


def test_simulate_runs_a_stage_2_of_its_own_as_the_plants(scenario):
    """The stage 2 the loop is given drives the plant; built like the plant's own, the
    record is the same bit for bit, and the plant's own stage 2 stays idle."""
    scenario = scenario.for_plant("bullet")
    records = []
    for own in (False, True):
        controller = Controller.from_scenario(scenario)
        with make_plant("bullet", scenario) as plant:
            plant.reset(controller.state.q)
            stage2 = None
            if own:
                options = bullet_options(scenario)
                stage2 = Stage2Controller(
                    plant.robot, options["gains"], period=plant.time_step,
                    grasp_force_planner=options["grasp_force_planner"],
                )  # fmt: skip
                stage2.reset(controller.state.q)
            records.append(simulate(scenario, controller, plant, 0.1, progress=False,
                                    stage2=stage2))  # fmt: skip
            if own:
                assert plant.stage2.time != plant.stage2.time  # NaN: never stepped
                assert stage2 is not None and stage2.time == pytest.approx(0.1 - plant.time_step)
    for name in ("q", "force", "object_pose"):
        assert np.array_equal(records[0][name], records[1][name]), name
    assert np.abs(records[0]["force"][-1]).max() > 0.1  # the tips press
