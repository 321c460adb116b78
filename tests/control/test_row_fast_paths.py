"""Fast paths of the tick's rows against the array formulas they replace (exact equality)."""

import math

import numpy as np
import pytest

from wbqp.constraints import ContactSpeed
from wbqp.control import Controller
from wbqp.control.build import build_stack
from wbqp.model.case_study import case_grasp, case_start_configuration
from wbqp.model.rotations import _log3_list, log3
from wbqp.scenario import load_scenario
from wbqp.tasks.base import Task
from wbqp.tasks.fingertip_position import FingertipPositionTask


def reference_log3(R):
    """The original ``log3`` on arrays."""
    cos_angle = min(max((np.trace(R) - 1.0) / 2.0, -1.0), 1.0)
    angle = math.acos(cos_angle)
    vee = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if angle < 1e-6:
        return 0.5 * vee
    if math.pi - angle < 1e-6:
        B = (R + np.eye(3)) / 2.0
        k = int(np.argmax(np.diag(B)))
        return angle * B[:, k] / math.sqrt(max(B[k, k], 1e-300))
    return angle / (2.0 * math.sin(angle)) * vee


@pytest.fixture(scope="module")
def states(planar_robot):
    """States along the exchange's first ticks (sliding and fixed contacts)."""
    grasp = case_grasp(planar_robot, holding=("tip_1", "tip_2"), sliding=("tip_3", "tip_4"))
    stack = build_stack(load_scenario("object_exchange"), planar_robot)
    ctrl = Controller(grasp, stack, solver="hqp", integrator="euler")
    ctrl.reset(case_start_configuration(), forces=[2.0, 2.0, 0.05, 0.05])
    out = []
    for k in range(30):
        ctrl.step()
        if k % 6 == 0:
            out.append((ctrl.grasp, ctrl.stack, ctrl.state.replace()))
    return out


def test_log3_matches_the_array_formula():
    rng = np.random.default_rng(0)
    from wbqp.model.rotations import rot_x, rot_y, rot_z

    for _ in range(200):
        a, b, c = rng.uniform(-math.pi, math.pi, 3)
        R = rot_x(a) @ rot_y(b) @ rot_z(c)
        np.testing.assert_array_equal(log3(R), reference_log3(R))
        assert _log3_list(R) == reference_log3(R).tolist()
    for R in (np.eye(3), rot_z(1e-8), rot_x(math.pi), rot_y(math.pi - 1e-8)):
        np.testing.assert_array_equal(log3(R), reference_log3(R))


def test_grasp_jacobian_and_errors_match_the_contact_arrays(states):
    for grasp, _, state in states:
        gk = grasp.evaluate(state)
        nv = grasp.robot.nv
        J = np.zeros((6 * len(grasp.active_indices), grasp.n))
        G_T = np.zeros((6 * len(grasp.active_indices), 6))
        errors = []
        for row, i in enumerate(grasp.active_indices):
            ck = gk.contacts[row]
            block = slice(6 * row, 6 * row + 6)
            J[block, :nv] = gk.fingertip_jacobians[row]
            start = grasp.eta_offsets[i]
            free = list(grasp.contacts[i].free)
            J[block, start : start + len(free)] = ck.eta_jacobian[:, free]
            G_T[block] = ck.grasp_transpose
            errors.append(state.object_position - ck.position_object)
            errors.append(reference_log3(state.object_rotation @ ck.rotation_object.T))
        np.testing.assert_array_equal(gk.jacobian, J)
        np.testing.assert_array_equal(gk.grasp_transpose, G_T)
        np.testing.assert_array_equal(grasp.object_pose_errors(state), np.concatenate(errors))


def reference_contact_speed(constraint, grasp, state):
    """The original ``ContactSpeed.compute_rows`` (SurfacePoint arrays)."""
    columns = list(constraint._layout(grasp)[0])
    A = np.zeros((len(columns), grasp.n))
    A[np.arange(len(columns)), columns] = 1.0
    bounds = [np.full(len(columns), constraint.max_speed)]
    blocks = [A]
    for i in grasp.active_indices:
        contact = grasp.contacts[i]
        free_xi = [(j, k) for j, k in enumerate(contact.free) if k < 2]
        if not free_xi:
            continue
        omega = contact.surface.evaluate(state.eta[i, :2]).frame_angular_jacobian
        rows = np.zeros((3, grasp.n))
        for j, k in free_xi:
            rows[:, grasp.eta_offsets[i] + j] = omega[:, k]
        keep = np.abs(rows).max(axis=1) > 1e-12
        blocks.append(rows[keep])
        bounds.append(np.full(int(keep.sum()), constraint.max_turn_rate))
    bound = np.concatenate(bounds)
    return np.vstack(blocks), -bound, bound


def test_contact_speed_rows_match_the_array_formulas(states):
    for grasp, _, state in states:
        for constraint in (ContactSpeed(), ContactSpeed(0.02, 0.3)):
            rows = constraint.compute_rows(grasp, state, 0.002)
            A, lo, up = reference_contact_speed(constraint, grasp, state)
            np.testing.assert_array_equal(rows.A, A)
            np.testing.assert_array_equal(rows.lower, lo)
            np.testing.assert_array_equal(rows.upper, up)
        plain = ContactSpeed(max_turn_rate=None).compute_rows(grasp, state, 0.002)
        assert plain.A.shape[0] == len(ContactSpeed()._layout(grasp)[0])


def test_fingertip_rows_match_the_base_formula(states):
    for grasp, _, state in states:
        for rows in ((0, 1), (0, 1, 2), (2,)):
            task = FingertipPositionTask("tip_3", [0.01, -0.02, 0.03], gain=7.0, rows=rows)
            fast = task.compute_rows(grasp, state)
            reference = Task.compute_rows(task, grasp, state)
            np.testing.assert_array_equal(fast.A, reference.A)
            np.testing.assert_array_equal(fast.lower, reference.lower)
            np.testing.assert_array_equal(fast.upper, reference.upper)


def test_fingertip_batch_rows_are_each_tasks_rows_stacked(states):
    """``FingertipPositionTask.batch_rows``: the same floats as every task's own rows, on the
    grasp's extended columns (contact variables: zero columns) and for any kept rows."""
    for grasp, _, state in states:
        assert grasp.n > grasp.robot.nv  # the contact variables' columns are there
        for rows in ((0, 1), (0, 1, 2), (2, 0)):
            tasks = [
                FingertipPositionTask(tip, [0.01 * i, -0.02, 0.03], gain=5.0 + i, rows=rows)
                for i, tip in enumerate(("tip_1", "tip_3", "tip_4"))
            ]
            batch = FingertipPositionTask.batch_rows(tasks, grasp, state)
            one_by_one = [Task.compute_rows(t, grasp, state) for t in tasks]
            np.testing.assert_array_equal(batch.A, np.vstack([r.A for r in one_by_one]))
            np.testing.assert_array_equal(
                batch.lower, np.concatenate([r.lower for r in one_by_one])
            )
            np.testing.assert_array_equal(batch.upper, batch.lower)


class _ShiftedTarget(FingertipPositionTask):
    """A subclass with a formula of its own: it must not be batched as the base class."""

    def compute_error(self, grasp, state):
        return super().compute_error(grasp, state) + 1.0


class _OwnRows(FingertipPositionTask):
    """A subclass with rows of its own (the formulas are the base class's)."""

    def compute_rows(self, grasp, state):
        rows = super().compute_rows(grasp, state)
        return type(rows)(rows.A, rows.lower - 1.0, rows.upper + 1.0)


def test_the_stack_batches_runs_of_one_class_and_asks_a_changed_formula_one_by_one(states):
    from wbqp.control import TaskStack
    from wbqp.control.stack import _runs
    from wbqp.tasks import PostureTask

    grasp, _, state = states[1]
    base = [FingertipPositionTask(t, [0.0, 0.1, 0.0], name=f"a_{t}") for t in ("tip_1", "tip_2")]
    shifted = [_ShiftedTarget(t, [0.0, 0.1, 0.0], name=f"b_{t}") for t in ("tip_3", "tip_4")]
    posture = PostureTask(state.q)
    level = [*base, posture, *shifted]
    runs = _runs(level)
    assert [len(r) for r in runs] == [2, 1, 2]  # same class, consecutive
    assert _ShiftedTarget.batch_rows(shifted, grasp, state) is None  # its own formula
    assert _OwnRows.batch_rows([_OwnRows("tip_1", [0, 0, 0])] * 2, grasp, state) is None
    stack = TaskStack([level], dt=0.01)
    (batched,), _ = stack.solver_levels(grasp, state)
    (reference,), _ = stack.build_levels(grasp, state)  # each task's compute_rows
    np.testing.assert_array_equal(batched.A, reference.A)
    np.testing.assert_array_equal(batched.lower, reference.lower)
    plain = [FingertipPositionTask(t.tip, t.target, gain=t.gain) for t in shifted]
    base_values = np.concatenate([t.compute_rows(grasp, state).lower for t in plain])
    np.testing.assert_allclose(batched.lower[-6:] - base_values, shifted[0].gain, rtol=1e-12)


def test_fingertip_batch_rows_without_contacts_and_with_mixed_rows(planar_robot, states):
    """The ``n == nv`` branch (no contact variables: the IK path) and tasks keeping other
    rows in one batch: each task's own fast ``compute_rows``, stacked, bit for bit."""
    from wbqp.model.grasp import Grasp

    _, _, state = states[2]
    bare = Grasp(planar_robot, [])
    assert bare.n == planar_robot.nv
    bare_state = state.replace(eta=np.zeros((0, 5)), compression=np.zeros(0))
    for grasp, at in ((bare, bare_state), (states[2][0], state)):
        tasks = [
            FingertipPositionTask("tip_1", [0.1, 0.2, 0.0], gain=3.0, rows=(0, 1, 2)),
            FingertipPositionTask("tip_2", [0.0, 0.1, 0.0], gain=4.0, rows=(1,)),
            FingertipPositionTask("tip_3", [0.2, 0.0, 0.0], gain=5.0, rows=(2, 0)),
        ]
        batch = FingertipPositionTask.batch_rows(tasks, grasp, at)
        own = [t.compute_rows(grasp, at) for t in tasks]
        np.testing.assert_array_equal(batch.A, np.vstack([r.A for r in own]))
        np.testing.assert_array_equal(batch.lower, np.concatenate([r.lower for r in own]))
    assert FingertipPositionTask.batch_rows([], bare, bare_state) is None


def test_fingertip_rows_are_checked():
    from wbqp.errors import InvalidInput

    for bad in ((-1,), (3,), (0.5,), ("x",)):
        with pytest.raises(InvalidInput, match="rows"):
            FingertipPositionTask("tip_1", [0.0, 0.0, 0.0], rows=bad)
    assert FingertipPositionTask("tip_1", [0, 0, 0], rows=np.array([2, 0])).rows == [2, 0]


def test_runs_take_exactly_one_class():
    """A subclass next to its base class starts a run of its own (its rows may differ)."""
    from wbqp.control.stack import _runs

    base = [FingertipPositionTask(t, [0, 0, 0], name=f"a_{t}") for t in ("tip_1", "tip_2")]
    shifted = [_ShiftedTarget(t, [0, 0, 0], name=f"b_{t}") for t in ("tip_3", "tip_4")]
    assert [[type(t) for t in run] for run in _runs([*base, *shifted])] == [
        [FingertipPositionTask] * 2,
        [_ShiftedTarget] * 2,
    ]
