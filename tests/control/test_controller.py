import numpy as np
import pytest

from tests.helpers import make_state
from wbqp.control import Controller, TaskStack
from wbqp.errors import InvalidInput, SolverFailure, UnknownSolver
from wbqp.model.case_study import case_grasp, case_start_configuration
from wbqp.model.contact import ContactType
from wbqp.plants import KinematicPlant
from wbqp.simulation import simulate
from wbqp.tasks import (
    FingertipPositionTask,
    ForceResidualTask,
    MomentResidualTask,
    ObjectPoseTask,
    PostureTask,
)

FORCES = [2.0, 2.0, 0.05, 0.05]


def settled(controller, q0, ticks=300):
    """Converge the main task alone from the approximate start (the start-up solve)."""
    controller.reset(q0, forces=FORCES)
    names = [t.name for t in controller.stack.tasks[1:]]
    for name in names:
        controller.stack.disable(name)
    for _ in range(ticks):
        controller.step()
    for name in names:
        controller.stack.enable(name)
    return controller


def max_pose_error(controller):
    return np.abs(controller.grasp.object_pose_errors(controller.state)).max()


@pytest.mark.parametrize("solver", ["hqp", "projection"])
@pytest.mark.parametrize(("integrator", "bound"), [("euler", 1e-5), ("rk4", 1e-7)])
def test_main_task_holds_the_object_still(planar_robot, solver, integrator, bound):
    """Random secondary tasks never disturb the object pose through any chain."""
    grasp = case_grasp(planar_robot, holding=("tip_1", "tip_2"), sliding=("tip_3", "tip_4"))
    rng = np.random.default_rng(1)
    q0 = case_start_configuration()
    secondary = [
        FingertipPositionTask(
            "tip_3", [0.07 + rng.uniform(-0.01, 0.01), 0.05, 0], 2.0, rows=(0, 1)
        ),
        PostureTask(q0 + rng.normal(scale=0.1, size=14), gain=1.0),
    ]
    stack = TaskStack([ObjectPoseTask(50.0), *secondary])
    ctrl = settled(Controller(grasp, stack, solver=solver, integrator=integrator), q0)
    assert max_pose_error(ctrl) < bound / 10
    moved = 0.0
    start = ctrl.state.q.copy()
    for _ in range(500):  # 1 s
        ctrl.step()
        assert max_pose_error(ctrl) < bound
    moved = np.abs(ctrl.state.q - start).max()
    assert moved > 0.01  # the secondary tasks did move the robot


def two_contact_start(robot):
    """Tip 3 fixed at the upper-right flat/arc junction; tip 4 sliding on the lower-right arc.

    The equilibrium of this pair is tip 4 at the lower junction (both normals on x = 0.05),
    which the residual tasks reach along the arc.
    """
    target = np.array([0.05, 0.04 + 0.005, 0.0])
    q = case_start_configuration()
    chain = robot.chain_indices("tip_3")[3:]  # B's finger-one joints only
    for _ in range(100):  # damped least squares on the fingertip position
        robot.update(q)
        error = (target - robot.frame_position("tip_3"))[:2]
        J = robot.frame_jacobian("tip_3")[:2][:, chain]
        q[chain] += J.T @ np.linalg.solve(J @ J.T + 1e-8 * np.eye(2), error)
    grasp = case_grasp(robot, holding=("tip_3",), sliding=("tip_4",))
    return grasp, q


def residual_history(robot, solver, form, seconds=1.0):
    grasp, q0 = two_contact_start(robot)
    stack = TaskStack(
        [
            ObjectPoseTask(50.0),
            ForceResidualTask(10.0, form=form),
            MomentResidualTask(20.0, form=form, moment_scale=0.05),
        ]
    )
    ctrl = Controller(grasp, stack, solver=solver)
    ctrl.reset(q0, forces=[0.0, 0.0, 2.0, 0.05])
    history = []
    for _ in range(int(seconds / ctrl.dt)):
        ctrl.step()
        history.append(grasp.residuals(ctrl.state, 0.05))
    return np.array(history)


@pytest.mark.parametrize("solver", ["hqp", "projection"])
def test_residual_tasks_reach_frictionless_equilibrium(planar_robot, solver):
    vector = residual_history(planar_robot, solver, "vector")
    scalar = residual_history(planar_robot, solver, "scalar")
    start = vector[0]
    assert start[0] > 1e-2 and start[1] > 1e-4
    assert vector[-1, 0] <= 1e-6 * start[0]  # six orders of magnitude
    assert vector[-1, 1] <= 1e-6 * start[1]
    # the vector form converges faster: after 1 s it is 1e-3 of the scalar form's residual
    assert vector[-1].sum() < 1e-3 * scalar[-1].sum()


def test_simulate_records_every_tick(planar_robot):
    grasp = case_grasp(planar_robot)
    stack = TaskStack([ObjectPoseTask(50.0), PostureTask(case_start_configuration())])
    ctrl = Controller(grasp, stack)
    ctrl.reset(case_start_configuration(), forces=FORCES)
    plant = KinematicPlant(case_start_configuration(), 4)
    record = simulate(None, ctrl, plant, duration=0.1, progress=False)
    assert len(record) == 50
    np.testing.assert_allclose(record["q"], record["q_ref"])
    assert record["t"][-1] == pytest.approx(0.1)
    assert record["pose_error"].shape == (50, 4, 2)
    assert np.all(np.isnan(record["pose_error"][:, 2:]))  # inactive contacts


def test_simulate_runs_whole_ticks_at_least_the_duration(planar_robot):
    grasp = case_grasp(planar_robot)
    ctrl = Controller(grasp, TaskStack([ObjectPoseTask(50.0)]))
    ctrl.reset(case_start_configuration(), forces=FORCES)
    plant = KinematicPlant(case_start_configuration(), 4)
    record = simulate(None, ctrl, plant, duration=0.005, progress=False)  # 2.5 ticks
    assert len(record) == 3 and record["t"][-1] == pytest.approx(0.006)
    assert record.meta["duration"] == pytest.approx(0.006)


def test_contact_change_keeps_pose_error_continuous(planar_robot):
    grasp = case_grasp(planar_robot, holding=("tip_1", "tip_2"), sliding=("tip_3", "tip_4"))
    stack = TaskStack([ObjectPoseTask(50.0), ForceResidualTask(), MomentResidualTask()])
    ctrl = settled(Controller(grasp, stack), case_start_configuration())
    for _ in range(50):
        ctrl.step()
    before = grasp.object_pose_errors(ctrl.state).reshape(4, 6)
    fixed = grasp.with_type("tip_3", ContactType.PLANAR_FIXED)
    ctrl.set_grasp(fixed)
    after = fixed.object_pose_errors(ctrl.state).reshape(4, 6)
    np.testing.assert_allclose(after, before, atol=1e-12)
    released = fixed.with_active("tip_1", False)
    ctrl.set_grasp(released)
    remaining = released.object_pose_errors(ctrl.state).reshape(3, 6)
    np.testing.assert_allclose(remaining, before[1:], atol=1e-12)
    ctrl.step()  # the smaller q~ solves


class FailingSolver:
    def solve(self, levels, constraints=None):
        raise SolverFailure("scripted failure")

    def reset(self):
        pass


def test_solver_failure_raises_or_holds(planar_robot):
    grasp = case_grasp(planar_robot)
    for policy in ("raise", "hold"):
        ctrl = Controller(grasp, TaskStack([ObjectPoseTask()]), on_failure=policy)
        state = ctrl.reset(case_start_configuration(), forces=FORCES)
        ctrl.use_hierarchy_solver(FailingSolver(), "failing")
        if policy == "raise":
            with pytest.raises(SolverFailure, match="scripted"):
                ctrl.step()
            continue
        command = ctrl.step()
        assert command.diagnostics.status.startswith("held: scripted failure")
        assert np.all(np.isfinite(command.q)) and np.all(command.qdot == 0)
        np.testing.assert_array_equal(command.q, state.q)


def test_bad_controller_input(planar_robot):
    grasp = case_grasp(planar_robot)
    stack = TaskStack([ObjectPoseTask()])
    with pytest.raises(UnknownSolver, match=r"'qp'.*known: hqp, projection"):
        Controller(grasp, stack, solver="qp")
    with pytest.raises(InvalidInput, match="integrator"):
        Controller(grasp, stack, integrator="rk45")
    ctrl = Controller(grasp, stack)
    with pytest.raises(InvalidInput, match="reset"):
        ctrl.step()
    with pytest.raises(InvalidInput, match="q must have length 14"):
        ctrl.reset(np.zeros(3))
    with pytest.raises(InvalidInput, match="unique"):
        TaskStack([ObjectPoseTask(), ObjectPoseTask()])


def test_stack_builds_levels_and_projection_inputs(planar_robot):
    grasp = case_grasp(planar_robot, holding=("tip_1", "tip_2"), sliding=("tip_3", "tip_4"))
    state = make_state(grasp, case_start_configuration())
    stack = TaskStack(
        [
            ObjectPoseTask(),
            [ForceResidualTask(), MomentResidualTask()],
            PostureTask(case_start_configuration()),
        ]
    )
    levels, hard = stack.build_levels(grasp, state)
    assert [lv.name for lv in levels] == [
        "object_pose",
        "force_residual+moment_residual",
        "posture",
    ]
    assert [lv.m for lv in levels] == [12, 3, 14]
    assert hard == []
    stack.disable("posture")
    assert len(stack.build_levels(grasp, state)[0]) == 2
    inputs = stack.projection_inputs(grasp, state)
    assert [t.name for t in inputs.tasks] == ["force_residual+moment_residual"]
    assert inputs.J.shape == (12, grasp.n)


def test_hard_constraints_hold_on_every_tick(planar_robot):
    """Tasks push joints past a +-100 deg band and tip 3 onto tip 1: the QP never lets them."""
    from itertools import combinations

    from wbqp.constraints import FingerDistance, JointLimits

    grasp = case_grasp(planar_robot, holding=("tip_1", "tip_2"))
    q0 = case_start_configuration()
    band = np.radians(100.0)
    push = np.where(q0 > 0, band + 0.5, -band - 0.5)  # every joint beyond the band
    planar_robot.update(q0)
    stack = TaskStack(
        [
            ObjectPoseTask(50.0),
            FingertipPositionTask("tip_3", planar_robot.frame_position("tip_1"), 5.0, rows=(0, 1)),
            PostureTask(push, gain=2.0),
        ],
        [JointLimits.band(planar_robot, degrees=100.0), FingerDistance(safety_distance=0.05)],
    )
    ctrl = Controller(grasp, stack)
    ctrl.reset(q0, forces=FORCES)
    closest, margin = np.inf, np.inf
    for _ in range(2000):
        command = ctrl.step()
        q = command.q
        assert np.all(np.abs(q) <= band + 1e-9), np.abs(q).max() - band
        planar_robot.update(q)
        tips = [planar_robot.frame_position(t) for t in planar_robot.fingertips]
        d = min(np.linalg.norm(a - b) for a, b in combinations(tips, 2))
        assert d >= 0.05 - 1e-6
        assert command.diagnostics.constraint_violation <= 1e-7
        closest, margin = min(closest, d), min(margin, band - np.abs(q).max())
    assert closest < 0.05 + 1e-3  # the fingertip task did push tip 3 to the safety distance
    assert margin < 1e-3  # and the posture task pushed joints to the band
