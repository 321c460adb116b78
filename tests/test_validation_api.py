"""Public arguments refused where they enter, naming the argument (issue 17).

Each test asserts the error type and that the message names the offending argument (and,
where there is one, the value and what is allowed).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from wbqp._validate import Field, Relation, as_matrix, as_rotation, as_vector, check_options
from wbqp.control import Controller
from wbqp.errors import InvalidInput, UnknownFrame
from wbqp.hierarchy import HierarchySolver, Level, available_backends, solve
from wbqp.model.case_study import case_grasp, case_start_configuration
from wbqp.model.state import SystemState
from wbqp.plants import KinematicPlant
from wbqp.scenario import load_scenario
from wbqp.simulation import MAX_TICKS, simulate, tick_count
from wbqp.tasks import ForceResidualTask, MomentResidualTask


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("object_exchange")


@pytest.fixture
def controller(scenario):
    return Controller.from_scenario(scenario)


# -- the mechanism ---------------------------------------------------------------------------


def test_field_says_what_is_wrong_and_what_is_allowed():
    dt = Field("number", minimum=1e-5, maximum=0.1, unit="s")
    assert dt.problem("dt", 0.002) is None
    assert dt.problem("dt", 1e-300) == "dt must be in [1e-05, 0.1] s, got 1e-300"
    assert dt.problem("dt", True) == "dt must be a finite number, got True"
    assert dt.allowed() == "a finite number in [1e-05, 0.1] s"
    assert Field("number", exclusive_minimum=0).problem("ramp", 0) == "ramp must be > 0, got 0"
    assert Field("integer", minimum=1).problem("n", 2.0) == "n must be an int, got 2.0"
    assert Field("choice", choices=("a", "b")).problem("k", "c") == "k = 'c' (allowed: a, b)"
    vector = Field("vector", size=2, exclusive_minimum=0.0, unit="m")
    assert vector.problem("axes", [1.0, -1.0]) == "axes entries must be > 0 m, got [1.0, -1.0]"
    assert vector.problem("axes", [1.0]) == "axes must have 2 numbers, got 1"
    with pytest.raises(InvalidInput, match=r"^x must be >= 0 N, got -1$"):
        Field("number", minimum=0.0, unit="N").check("x", -1)
    with pytest.raises(ValueError, match="kind"):
        Field("float")


def test_relation_names_its_keys_and_values():
    ramp = Relation("a + b <= c", ("a", "b", "c"), lambda a, b, c: a + b <= c, "finish in time")
    assert ramp.problem({"a": 1, "b": 1, "c": 2}) is None
    assert ramp.problem({"a": 2, "b": 1, "c": 2}) == (
        "a + b <= c must hold (finish in time), got a = 2, b = 1, c = 2"
    )


def test_check_options_lists_the_known_ones():
    with pytest.raises(InvalidInput, match=r"f\(\): unknown option 'fo' \(known: bar, foo\)"):
        check_options("f()", ["foo", "fo"], ["foo", "bar"])


def test_finite_checks_name_the_first_bad_entry_and_pass_sums_that_overflow():
    """Large finite entries whose sum overflows pass; NaN and infinities are refused."""
    huge = np.array([1e308, 1e308, -1e308, 1e308])
    assert np.all(as_vector("v", huge) == huge)
    assert as_matrix("M", huge.reshape(2, 2), (2, 2)).shape == (2, 2)
    assert as_vector("v", []).size == 0
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(InvalidInput, match=r"v has a non-finite entry at index 2"):
            as_vector("v", [1.0, 2.0, bad, 4.0])
        with pytest.raises(InvalidInput, match=r"M has a non-finite entry at index \(1, 0\)"):
            as_matrix("M", [[1.0, 2.0], [bad, 4.0]], (2, 2))
    with pytest.raises(InvalidInput, match="index 1"):  # inf - inf: the sum is NaN
        as_vector("v", [1.0, math.inf, -math.inf])


def test_as_rotation_refuses_a_matrix_that_is_not_a_rotation():
    assert np.array_equal(as_rotation("R", np.eye(3)), np.eye(3))
    with pytest.raises(InvalidInput, match=r"^R must be a rotation matrix"):
        as_rotation("R", 2.0 * np.eye(3))
    with pytest.raises(InvalidInput, match=r"det R = -1"):
        as_rotation("R", np.diag([1.0, 1.0, -1.0]))


# -- Controller.reset / step ------------------------------------------------------------------


def test_start_outside_a_joint_limit_is_refused_naming_joint_value_and_limits(controller):
    robot = controller.grasp.robot
    q = case_start_configuration()
    q[3] = robot.upper_limits[3] + 100.0  # the "100 rad outside a joint limit"
    with pytest.raises(InvalidInput) as info:
        controller.reset(q)
    message = str(info.value)
    name = robot.joint_names[3]
    assert f"joint {name!r} (q[3])" in message
    assert f"{q[3]:.6g}" in message and f"[{robot.lower_limits[3]:.6g}" in message
    assert "allow_outside_limits=True" in message
    state = controller.reset(q, allow_outside_limits=True)
    assert state.q[3] == q[3]


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"q": np.zeros(3)}, "q must have length 14"),
        ({"q": np.full(14, np.nan)}, "q has a non-finite entry at index 0"),
        ({"object_rotation": 2.0 * np.eye(3)}, "object_rotation must be a rotation matrix"),
        ({"object_position": [0.0, 0.0]}, "object_position must have length 3"),
        ({"forces": [2.0, -2.0, 0.0, 0.0]}, "forces must be >= 0 N, got forces[1] = -2.0"),
        ({"time": math.nan}, "time must be finite"),
        ({"eta": np.zeros((4, 3))}, "eta must have shape (4, 5)"),
    ],
)
def test_reset_refuses_a_bad_argument_naming_it(controller, kwargs, fragment):
    arguments = {"q": case_start_configuration(), **kwargs}
    with pytest.raises(InvalidInput) as info:
        controller.reset(**arguments)
    assert fragment in str(info.value)


def test_step_at_a_nan_time_is_refused_and_the_time_stays_finite(controller):
    before = controller.state.time
    with pytest.raises(InvalidInput, match=r"^t must be finite, got nan$"):
        controller.step(t=math.nan)
    assert controller.state.time == before
    with pytest.raises(InvalidInput, match=r"^t must be a number, got 'soon'$"):
        controller.step(t="soon")  # type: ignore[arg-type]
    assert math.isfinite(controller.step().time)


def test_negative_desired_forces_are_refused(controller):
    with pytest.raises(InvalidInput, match=r"forces must be >= 0 N, got forces\[0\] = -1\.0"):
        controller.set_desired_forces([-1.0, 0.0, 0.0, 0.0])


def test_unknown_controller_options_are_refused_listing_the_known_ones(controller):
    with pytest.raises(InvalidInput, match=r"sequencer_options: unknown option 'mu_bar' \(known:"):
        Controller(controller.grasp, controller.stack, sequencer_options={"mu_bar": 1.0})
    with pytest.raises(InvalidInput, match=r"unknown option 'eps_abz'.*eps_abs"):
        Controller(controller.grasp, controller.stack, solver_options={"eps_abz": 1e-9})


# -- case_grasp ---------------------------------------------------------------------------------


def test_case_grasp_refuses_an_unknown_tip_listing_the_tips(planar_robot):
    with pytest.raises(UnknownFrame, match=r"'tip_9' \(known: tip_1, tip_2, tip_3, tip_4\)"):
        case_grasp(planar_robot, holding=("tip_9",))
    with pytest.raises(UnknownFrame, match=r"'tip_0'"):
        case_grasp(planar_robot, sliding=("tip_0",))


def test_case_grasp_refuses_a_string_and_a_tip_named_twice(planar_robot):
    with pytest.raises(InvalidInput, match=r"holding must be a tuple of tip names"):
        case_grasp(planar_robot, holding="tip_1")  # type: ignore[arg-type]
    with pytest.raises(InvalidInput, match=r"tip_2 named in both holding and sliding"):
        case_grasp(planar_robot, holding=("tip_1", "tip_2"), sliding=("tip_2",))


# -- the hierarchy's options ---------------------------------------------------------------------

LEVEL = Level(np.eye(2), np.ones(2), np.ones(2))


def test_solve_refuses_a_misspelt_setting_listing_the_known_ones():
    with pytest.raises(InvalidInput) as info:
        solve([LEVEL], foo=1)
    message = str(info.value)
    assert "unknown option 'foo'" in message
    assert "regularization" in message and "eps_abs" in message
    assert np.allclose(solve([LEVEL], eps_abs=1e-9).x, 1.0)  # a real setting still passes


@pytest.mark.parametrize("backend", [b for b in available_backends() if b != "proxqp"][:2])
def test_a_setting_of_another_backend_is_refused(backend):
    with pytest.raises(InvalidInput, match=rf"backend='{backend}'.*'warm_max_iter'"):
        HierarchySolver(backend, warm_max_iter=5)


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"met_tolerance": -1.0}, "met_tolerance must be >= 0, got -1.0"),
        ({"sv_tolerance": math.nan}, "sv_tolerance must be a finite number, got nan"),
        ({"warm_start": "yes"}, "warm_start must be a bool, got 'yes'"),
        ({"active_set_steps": 1.5}, "active_set_steps must be an int, got 1.5"),
    ],
)
def test_hierarchy_solver_refuses_option_values_out_of_range(kwargs, fragment):
    with pytest.raises(InvalidInput) as info:
        HierarchySolver(**kwargs)
    assert fragment in str(info.value)


# -- residuals without contacts -------------------------------------------------------------------


def test_residuals_of_no_active_contact_are_refused_not_zero(planar_robot):
    grasp = case_grasp(planar_robot, holding=())
    q = case_start_configuration()
    eta = grasp.initial_eta(q, np.eye(3), np.zeros(3))
    state = SystemState.create(q, eta, np.zeros(4))
    with pytest.raises(InvalidInput, match=r"residuals need at least one active contact"):
        grasp.residuals(state)
    for task in (ForceResidualTask(), MomentResidualTask()):
        with pytest.raises(InvalidInput, match=rf"^{task.name}: no active contact"):
            task.value(grasp, state)
        rows = task.compute_rows(grasp, state)  # a stack keeps the task: zero rows, met
        assert not rows.A.any() and not rows.lower.any()
    holding = case_grasp(planar_robot, holding=("tip_1", "tip_2"))
    eps_f, eps_m = holding.residuals(state)
    assert math.isfinite(eps_f) and math.isfinite(eps_m)


# -- simulate: duration and the tick cap ---------------------------------------------------------


def test_tick_cap_refuses_huge_durations_and_tiny_periods_before_the_run():
    assert tick_count(4.5, 0.002) == 2250
    assert MAX_TICKS == 1_000_000
    with pytest.raises(InvalidInput, match=r"duration = 1e\+300 s .* more than max_ticks"):
        tick_count(1e300, 0.002)
    with pytest.raises(InvalidInput, match=r"dt = 1e-300 s is 4\.5e\+300 ticks"):
        tick_count(4.5, 1e-300)
    assert tick_count(4.5, 1e-6, max_ticks=5_000_000) == 4_500_000  # raised explicitly
    with pytest.raises(InvalidInput, match=r"^max_ticks must be >= 1, got 0$"):
        tick_count(1.0, 0.002, 0)
    with pytest.raises(InvalidInput, match=r"^duration must be a finite number, got inf$"):
        tick_count(math.inf, 0.002)


def test_simulate_refuses_a_run_over_the_cap_before_its_first_tick(scenario, controller):
    plant = KinematicPlant(scenario)
    start = controller.state.time
    with pytest.raises(InvalidInput, match=r"max_ticks = 10"):
        simulate(scenario, controller, plant, duration=1.0, max_ticks=10, progress=False)
    assert controller.state.time == start  # not one tick ran
    with pytest.raises(InvalidInput, match=r"^duration must be > 0 s, got -1.0$"):
        simulate(scenario, controller, plant, duration=-1.0, progress=False)
    record = simulate(scenario, controller, plant, duration=0.004, max_ticks=2, progress=False)
    assert len(record) == 2


def test_a_run_without_contacts_records_nan_residuals_and_is_summarized_and_plotted(
    planar_robot, tmp_path
):
    """Every caller of the residuals copes with "no active contact": the record, the
    summary, the figures (and the residual tasks in the stack, above)."""
    from wbqp.control import TaskStack
    from wbqp.plots import plot_paper_figures
    from wbqp.summary import format_summary, summarize
    from wbqp.tasks import PostureTask

    q = case_start_configuration()
    grasp = case_grasp(planar_robot, holding=())
    stack = TaskStack([PostureTask(q, 1.0), [ForceResidualTask(), MomentResidualTask()]])
    controller = Controller(grasp, stack)
    controller.reset(q)
    record = simulate(None, controller, KinematicPlant(q), duration=0.01, progress=False)
    assert len(record) == 5 and np.isnan(record["eps_f"]).all() and np.isnan(record["eps_m"]).all()
    text = format_summary(summarize(record), "no contacts")
    assert "force closure eps_f (4 contacts, min)       n/a" in text
    pytest.importorskip("matplotlib")
    assert len(plot_paper_figures(record, tmp_path)) == 5
