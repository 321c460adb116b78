"""The ``ik`` closed loops run interleaved tick by tick, each on its own trajectory."""

from __future__ import annotations

import pytest

from wbqp.bench import ik_set
from wbqp.bench.config import TINY
from wbqp.bench.ik_set import run_ik_loops
from wbqp.model import erd

pytestmark = pytest.mark.skipif(not erd.is_installed(), reason="needs example-robot-data")
pytest.importorskip("daqp")

TICKS = 30


def test_interleaved_loops_follow_the_trajectories_each_solver_has_alone():
    names = ["hqp-proxqp-warm", "weighted-daqp"]
    together = run_ik_loops(names, TINY, TICKS)
    assert list(together) == names
    for name in names:
        (alone,) = run_ik_loops([name], TINY, TICKS).values()
        for key in ("q_sha256", "held", "retried", "fallback", "level1_residual_max"):
            assert together[name][key] == alone[key], (name, key)
        assert together[name]["ticks"] == TICKS
    # the two solvers do differ: a hierarchy and weights end at other configurations
    assert together[names[0]]["q_sha256"] != together[names[1]]["q_sha256"]


def test_a_solver_that_cannot_be_built_is_reported_and_the_others_still_run():
    results = run_ik_loops(["no-such-solver", "hqp-proxqp-warm"], TINY, 3)
    assert list(results) == ["no-such-solver", "hqp-proxqp-warm"]
    assert "no-such-solver" in results["no-such-solver"]["error"]
    assert results["hqp-proxqp-warm"]["ticks"] == 3


def test_the_same_ticks_levels_are_solved_by_the_reference_between_ticks():
    plain = run_ik_loops(["hqp-proxqp-warm"], TINY, 10)["hqp-proxqp-warm"]
    loop = run_ik_loops(["hqp-proxqp-warm"], TINY, 10, same_tick=["hqp-proxqp-warm"])
    result = loop["hqp-proxqp-warm"]
    reference = result["same_tick_reference"]
    assert reference["solved"] == 10 and reference["failed"] == 0
    assert reference["median_us"] > 0.0
    assert result["q_sha256"] == plain["q_sha256"]  # the loop itself is untouched
    assert "same_tick_reference" not in plain


def test_the_loops_take_their_steps_in_turn_the_order_rotating(monkeypatch):
    order = []
    step = ik_set._IkLoop.tick

    def spy(self, tick):
        order.append((tick, id(self)))
        step(self, tick)

    monkeypatch.setattr(ik_set._IkLoop, "tick", spy)
    run_ik_loops(["hqp-proxqp-warm", "weighted-daqp"], TINY, 3)
    first, second = order[0][1], order[1][1]
    assert first != second
    assert order == [(0, first), (0, second), (1, second), (1, first), (2, first), (2, second)]


def test_a_solver_that_raises_ends_its_own_loop_only(monkeypatch):
    calls = []
    step = ik_set._IkLoop.tick

    def failing(self, tick):
        calls.append(tick)
        if len(calls) == 5:  # tick 2, the first solver's turn
            raise RuntimeError("injected")
        step(self, tick)

    monkeypatch.setattr(ik_set._IkLoop, "tick", failing)
    results = run_ik_loops(["hqp-proxqp-warm", "weighted-daqp"], TINY, 6)
    assert results["hqp-proxqp-warm"] == {"error": "RuntimeError at tick 2: injected"}
    assert results["weighted-daqp"]["ticks"] == 6
    with pytest.raises(ValueError, match="once"):
        run_ik_loops(["pink", "pink"], TINY, 1)


def test_every_solve_of_a_tick_counts_and_the_stack_gets_its_method_back():
    """RK4 (four solves per tick) or a retried tick: the reference solves every kept level
    set and counts their sum as the tick's time."""
    from wbqp.bench.ik_problem import build_alex_ik_problem
    from wbqp.bench.same_tick import SameTickReference

    problem = build_alex_ik_problem()
    controller = problem.make_controller()
    reference = SameTickReference(controller)
    stack = controller.stack
    for _ in range(2):  # two solves in one tick
        stack.solver_levels(controller.grasp, controller.state)
    reference.solve_kept()
    assert len(reference.seconds) == 1 and reference.failed == 0
    reference.solve_kept()  # nothing kept: no tick
    assert len(reference.seconds) == 1
    reference.close()
    assert "solver_levels" not in stack.__dict__
    stack.solver_levels(controller.grasp, controller.state)
    reference.solve_kept()
    assert len(reference.seconds) == 1  # no longer kept


def test_the_reference_solves_the_levels_the_tick_solved():
    """What :class:`SameTickReference` keeps is the tick's own levels: DAQP's solution of
    them meets level 1 as the controller's command does (the push conflicts only below)."""
    from wbqp.bench.ik_problem import build_alex_ik_problem
    from wbqp.bench.reference import DaqpNativeHierarchy
    from wbqp.bench.same_tick import SameTickReference

    problem = build_alex_ik_problem()
    controller = problem.make_controller()
    reference = SameTickReference(controller)
    problem.set_targets(5)
    command = controller.step()
    ((levels, hard),) = reference._kept
    x = DaqpNativeHierarchy().solve(levels, hard).x
    assert levels[0].violation_norm(x) <= 1e-8
    assert levels[0].violation_norm(command.qdot) <= 1e-8
