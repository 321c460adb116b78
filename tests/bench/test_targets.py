"""The targets table: each ratio read off the results of one run, "-" where not measured."""

from __future__ import annotations

import pytest

from wbqp.bench.targets import SOLVER, TARGETS, evaluate, targets_table


def results() -> dict:
    def solver(median: float, p99: float, **extra: float) -> dict:
        return {"median_us": median, "p99_us": p99, **extra}

    return {
        "sets": {
            "real": {"solvers": {
                "daqp-native": solver(100.0, 120.0),
                SOLVER: solver(80.0, 200.0, ratio=0.8, worst_hard_violation=2e-10,
                               gap_per_level=[0.0, None, 3e-9],
                               unbought_gap_per_level=[0.0, None, 3e-9]),
            }},
            "ik": {"solvers": {
                "daqp-native": solver(1000.0, 1100.0),
                SOLVER: solver(300.0, 600.0, ratio=0.3, worst_hard_violation=5e-9,
                               gap_per_level=[0.0, 2e-3], unbought_gap_per_level=[0.0, 1e-11]),
            }},
        },
        "closed_loop": {SOLVER: {"tick": solver(250.0, 400.0),
                                 "same_tick_reference": solver(125.0, 130.0, solved=40)}},
        "ik_loop": {SOLVER: {"tick": solver(600.0, 700.0),
                             "same_tick_reference": solver(1200.0, 1300.0, solved=30)},
                    "pink": {"tick": solver(1000.0, 1.0)}},
        "cold_start": {"commands": {"run": {"median_s": 1.5}}},
        "bullet": {"wall_per_s": 1.1},
    }  # fmt: skip


def test_every_target_is_read_off_the_results_and_compared_with_its_bound() -> None:
    rows = {row["what"]: row for row in evaluate(results())}
    assert len(rows) == len(TARGETS)
    expected = {
        "hierarchy solve / DAQP native, planar `real` set (median)": (0.8, True),
        "hierarchy solve / DAQP native, Alex `ik` set (median)": (0.3, True),
        "worst level gap, `real` set": (3e-9, True),
        "worst level gap, `ik` set": (2e-3, False),
        "worst level gap the reference did not buy with a higher level, `real` set": (
            3e-9, True),
        "worst level gap the reference did not buy with a higher level, `ik` set": (
            1e-11, True),
        "worst hard-row violation, `real` set": (2e-10, True),
        "worst hard-row violation, `ik` set": (5e-9, False),
        "planar stage-1 tick (closed loop) / DAQP native solve of the same ticks' levels "
        "(medians)": (2.0, True),  # at the bound: met
        "Alex IK tick (closed loop) / DAQP native solve of the same ticks' levels (medians)": (
            0.5, True),
        "Alex IK tick / pink's IK tick, same closed loop (medians)": (0.6, False),
        "worst p99 / median over every set and closed loop": (2.5, True),  # the real set's
        "cold start: a fresh `wbqp run object_exchange` of one tick (s, median)": (1.5, True),
        "PyBullet exchange, stage 1 every 2 ms: wall s per simulated s": (1.1, False),
    }  # fmt: skip
    for what, (value, met) in expected.items():
        assert rows[what]["value"] == pytest.approx(value, rel=1e-12)
        assert rows[what]["met"] is met


def test_a_target_the_run_did_not_measure_reads_as_a_dash() -> None:
    partial = results()
    del partial["cold_start"], partial["ik_loop"]
    rows = {row["what"]: row for row in evaluate(partial)}
    cold = rows["cold start: a fresh `wbqp run object_exchange` of one tick (s, median)"]
    assert cold["value"] is None and cold["met"] is None
    table = "\n".join(targets_table(partial))
    assert "| Alex IK tick / pink's IK tick, same closed loop (medians) | 0.50 | - | - |" in table
    assert "| 2.00 | yes |" in table
    assert "planar 250 us per tick, DAQP native 125 us on its 40 ticks' levels." in table
    assert targets_table({}) == []
