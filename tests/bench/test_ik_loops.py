"""The ``ik`` closed loops run interleaved tick by tick, each on its own trajectory."""

from __future__ import annotations

import pytest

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
