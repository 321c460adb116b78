"""Fixtures of the constraint tests: the case-study grasp and its start state."""

from __future__ import annotations

import pytest

from wbqp.model.case_study import case_grasp, case_start_configuration
from wbqp.model.grasp import Grasp
from wbqp.model.state import SystemState

from .helpers import make_state


@pytest.fixture(scope="module")
def grasp4(planar_robot) -> Grasp:
    """Tips 1, 2 holding (fixed), tips 3, 4 sliding: every contact active."""
    return case_grasp(planar_robot, holding=("tip_1", "tip_2"), sliding=("tip_3", "tip_4"))


@pytest.fixture(scope="module")
def state0(grasp4) -> SystemState:
    """The case-study start configuration."""
    return make_state(grasp4, case_start_configuration())
