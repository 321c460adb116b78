"""Helpers shared by the tests: states of the case-study grasp and finite differences."""

import numpy as np

from wbqp.model.case_study import case_grasp, case_start_configuration
from wbqp.model.state import SystemState
from wbqp.tasks.base import Task, TaskRows


def make_state(grasp, q, R_o=None, p_o=None, dl=2e-5):
    R_o = np.eye(3) if R_o is None else R_o
    p_o = np.zeros(3) if p_o is None else p_o
    eta = grasp.initial_eta(q, R_o, p_o)
    return SystemState.create(q, eta, np.full(len(grasp.contacts), dl), R_o, p_o)


def exchange_start(robot):
    """Four planar contacts: tips 1, 2 fixed, tips 3, 4 sliding, at the case-study start."""
    grasp = case_grasp(robot, holding=("tip_1", "tip_2"), sliding=("tip_3", "tip_4"))
    return grasp, make_state(grasp, case_start_configuration())


def random_states(grasp, state, count=3, seed=0, scale=0.05):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        yield grasp.unpack(state, grasp.pack(state) + rng.normal(scale=scale, size=grasp.n))


def finite_difference(fun, grasp, state, h=1e-6):
    """Central differences of fun(state) over q~ (columns)."""
    x0 = grasp.pack(state)
    columns = []
    for j in range(grasp.n):
        step = np.zeros(grasp.n)
        step[j] = h
        columns.append(
            (
                np.atleast_1d(fun(grasp.unpack(state, x0 + step)))
                - np.atleast_1d(fun(grasp.unpack(state, x0 - step)))
            )
            / (2 * h)
        )
    return np.column_stack(columns)


class FixedRows(Task):
    """A task whose rows are the ones it is given (tests change ``rows`` between calls)."""

    def __init__(self, name, A, lower, upper):
        super().__init__(name)
        self.rows = TaskRows(np.asarray(A), np.asarray(lower), np.asarray(upper))

    def compute_error(self, grasp, state):
        raise NotImplementedError

    def compute_jacobian(self, grasp, state):
        raise NotImplementedError

    def compute_rows(self, grasp, state):
        return self.rows
