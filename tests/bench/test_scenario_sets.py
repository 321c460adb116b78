"""The scenario sets of ``wbqp bench``: sizes per level, both solvers' tick, reproducibility."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from wbqp.bench import run as bench_run
from wbqp.bench import scenario_set
from wbqp.bench.config import TINY
from wbqp.bench.report import _set_table
from wbqp.bench.sets import BenchProblem, TestSet, level_sizes, phase_sizes
from wbqp.errors import SolverFailure
from wbqp.hierarchy import HierarchySolver, Level
from wbqp.scenario import load_scenario

pytest.importorskip("daqp")

SCENARIO = "alex_bimanual_hold"
TICKS = 5  # 0.01 s at 2 ms: ticks 0, 1, 3, 4 captured (windows of 2 every 3), tick 2 timed
PARTS = {"kinematics+rows", "solve", "rest", "tick"}


@pytest.fixture(scope="module")
def builds() -> tuple[TestSet, TestSet]:
    from wbqp.model.erd import installed_urdfs

    if "alex_psyonic_hands" not in installed_urdfs():
        pytest.skip("needs example-robot-data's alex_psyonic_hands")
    return tuple(scenario_set.capture_scenario_set(SCENARIO, 0.01, 2, 3) for _ in range(2))  # type: ignore[return-value]


def test_level_sizes_are_those_of_the_captured_problems(builds: tuple[TestSet, TestSet]) -> None:
    test_set = builds[0]
    assert test_set.key == f"scenario/{SCENARIO}"
    assert len(test_set.problems) == 4
    sizes = test_set.extra["level_sizes"]
    assert [s["level"] for s in sizes] == [*test_set.level_labels, "hard rows"]
    for column, entry in enumerate(sizes):
        found = []
        for p in test_set.problems:
            levels = (
                [lv for lv, c in zip(p.levels, p.columns) if c == column]
                if column < len(test_set.level_labels)
                else list(p.constraints)
            )
            if levels:
                m = sum(lv.m for lv in levels)
                eq = sum(int((lv.lower == lv.upper).sum()) for lv in levels)
                found.append((levels[0].A.shape[1], m, eq, m - eq))
        assert entry["problems"] == len(found)
        for i, key in enumerate(("columns", "rows", "equalities", "inequalities")):
            if found:
                values = [f[i] for f in found]
                assert entry[key] == [min(values), max(values)]
            else:
                assert key not in entry
    assert test_set.extra["phase_sizes"] == {"carry": sizes}  # the hold has one phase
    by_name = {s["level"]: s for s in sizes}
    # the hold: 6 sliding contacts (2 free chart coordinates each) on 29 actuated joints
    assert by_name["object_pose"]["columns"] == [59, 59]
    assert by_name["object_pose"]["rows"] == [36, 36] == by_name["object_pose"]["equalities"]
    assert by_name["fingertip"]["problems"] == 0  # every tip holds: no approach task
    assert by_name["hard rows"]["inequalities"][0] > 0


def test_both_solvers_are_timed_with_the_split(builds: tuple[TestSet, TestSet]) -> None:
    timing = builds[0].extra["timing"]
    assert set(timing) == {"hqp", "projection"}
    for solver, r in timing.items():
        assert r["ticks"] == TICKS
        assert r["timed"] == (1 if solver == "hqp" else TICKS)  # captured ticks are not timed
        assert r["held"] == r["capture_failed"] == 0 and r["stopped"] is None
        assert sum(r["statuses"].values()) == TICKS
        assert set(r["tick"]) >= {"median_us", "p95_us", "p99_us"}
        assert set(r["split"]) == PARTS
        shares = sum(r["split"][k]["share"] for k in ("kinematics+rows", "solve", "rest"))
        assert shares == pytest.approx(1.0)
        assert r["split"]["kinematics+rows"]["median_us"] > 0.0  # the wrapped calls ran
        assert r["split"]["solve"]["median_us"] > 0.0
        assert list(r["by_phase"]) == ["carry"] and r["by_phase"]["carry"]["timed"] == r["timed"]
    assert timing["projection"]["statuses"] == {"projection": TICKS}


def test_two_builds_are_identical(builds: tuple[TestSet, TestSet]) -> None:
    a, b = builds
    assert a.info == b.info and a.level_labels == b.level_labels
    assert a.extra["level_sizes"] == b.extra["level_sizes"]
    for pa, pb in zip(a.problems, b.problems, strict=True):
        assert (pa.columns, pa.phase, pa.status) == (pb.columns, pb.phase, pb.status)
        for la, lb in zip(
            (*pa.levels, *pa.constraints), (*pb.levels, *pb.constraints), strict=True
        ):
            assert la.name == lb.name
            for field in ("A", "lower", "upper"):
                assert getattr(la, field).tobytes() == getattr(lb, field).tobytes()
        assert pa.projection.J.tobytes() == pb.projection.J.tobytes()
        assert pa.projection.gradient.tobytes() == pb.projection.gradient.tobytes()
    untimed = ("ticks", "timed", "held", "statuses", "stopped")
    for solver in ("hqp", "projection"):
        ta, tb = a.extra["timing"][solver], b.extra["timing"][solver]
        assert {k: ta[k] for k in untimed} == {k: tb[k] for k in untimed}


def test_the_bench_reports_the_set_and_skips_a_missing_scenario(
    builds: tuple[TestSet, TestSet], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls: list[tuple[Any, ...]] = []

    def captured(*args: Any) -> TestSet:
        calls.append(args[:4])
        return builds[0]

    monkeypatch.setattr(scenario_set, "capture_scenario_set", captured)
    config = replace(TINY, scenario_sets=(SCENARIO, "no_such_scenario"))
    results = bench_run.run_benchmark(
        config,
        tmp_path,
        sets=("scenarios",),
        solvers=["hqp-proxqp-warm", "projection"],
        progress=False,
        workers=0,
    )
    # TINY caps every scenario at 0.01 s
    assert calls == [(SCENARIO, 0.01, TINY.scenario_window, TINY.scenario_period)]
    assert "failed" not in results
    assert list(results["skipped"]) == ["scenario/no_such_scenario"]
    entry = results["sets"][f"scenario/{SCENARIO}"]
    assert list(entry["solvers"]) == ["daqp-native", "hqp-proxqp-warm", "projection"]
    assert entry["level_sizes"] == builds[0].extra["level_sizes"]
    assert set(entry["timing"]) == {"hqp", "projection"}
    hqp = entry["solvers"]["hqp-proxqp-warm"]
    assert hqp["success_rate"] == 1.0 and hqp["worst_hard_violation"] <= 1e-6
    assert max(g for g in hqp["gap_per_level"] if g is not None and np.isfinite(g)) <= 1e-6
    assert entry["solvers"]["projection"]["problems"] == 4  # its inputs were captured
    text = (tmp_path / "REPORT.md").read_text()
    assert "- Skipped set `scenario/no_such_scenario`: no scenario 'no_such_scenario'" in text
    assert "### Stage-1 tick on the 3-D scenarios (ideal plant)" in text
    assert f"### {entry['title']}" in text
    assert "| object_pose | 4 | 59 | 36 | 36 | 0 |" in text
    assert "| hqp | 5 | 1 | 0 |" in text and "| projection | 5 | 5 | 0 |" in text
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["sets"][f"scenario/{SCENARIO}"]["level_sizes"] == entry["level_sizes"]


def test_held_ticks_are_counted_and_a_stop_ends_the_run(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every solve fails from the 4th tick on: 50 held ticks (max_hold_time 0.1 s), a stop."""
    solve = HierarchySolver.solve
    ticks_done = [0]

    def failing(self: HierarchySolver, *args: Any, **kwargs: Any) -> Any:
        if ticks_done[0] >= 3:
            raise SolverFailure("injected")
        return solve(self, *args, **kwargs)

    def progress(count: int) -> None:
        ticks_done[0] += count

    monkeypatch.setattr(HierarchySolver, "solve", failing)
    scenario = load_scenario("object_exchange")
    run = scenario_set.run_scenario(scenario, "hqp", 0.2, 1, 20, progress=progress)
    assert run.statuses == {"solved": 3, "held": 50, "stopped: SolverFailure": 1}
    assert run.ticks == ticks_done[0] == 54  # of 100
    assert run.stopped is not None and run.stopped["type"] == "SolverFailure"
    assert run.first_held_s == pytest.approx(run.stopped["time"] - 51 * 0.002)
    assert [p.status for p in run.problems] == ["solved", "held", "held"]  # ticks 0, 20, 40
    timing = run.timing()
    assert timing["held"] == 50 and timing["timed"] == 54 - 3 - 1  # captured, stopped: untimed


def test_sizes_per_level_and_phase_of_plain_problems() -> None:
    n = 4
    eq = Level.equality(np.ones((2, n)), np.zeros(2), name="a")
    mixed = Level(np.ones((3, n)), [0.0, -np.inf, 1.0], [0.0, 1.0, np.inf], name="b")
    hard = Level.box(n, -1.0, 1.0)
    problems = [
        BenchProblem((eq, mixed), (hard,), (0, 1), phase="one"),
        BenchProblem((eq,), (hard, hard), (0,), phase="two"),
        BenchProblem((mixed,), (), (1,), phase="two"),
    ]
    sizes = level_sizes(problems, ("a", "b", "c"))
    assert sizes == [
        {"level": "a", "problems": 2, "columns": [4, 4], "rows": [2, 2], "equalities": [2, 2],
         "inequalities": [0, 0]},
        {"level": "b", "problems": 2, "columns": [4, 4], "rows": [3, 3], "equalities": [1, 1],
         "inequalities": [2, 2]},
        {"level": "c", "problems": 0},
        {"level": "hard rows", "problems": 3, "columns": [4, 4], "rows": [0, 8],
         "equalities": [0, 0], "inequalities": [0, 8]},
    ]  # fmt: skip
    by_phase = phase_sizes(problems, ("a", "b", "c"))
    assert list(by_phase) == ["one", "two"]
    assert by_phase["two"][1]["problems"] == 1 and by_phase["two"][3]["rows"] == [0, 8]
    entry = {"title": "t", "info": {}, "level_labels": ["a", "b", "c"], "solvers": {},
             "level_sizes": sizes, "phase_sizes": by_phase}  # fmt: skip
    text = "\n".join(_set_table(entry))
    assert "| b | 2 | 4 | 3 | 1 | 2 |" in text
    assert "| hard rows | 3 | 4 | 0-8 | 0 | 0-8 |" in text
    assert "| phase | problems | columns | a rows | b rows | c rows | hard rows rows |" in text
    assert "| one | 1 | 4 | 2 | 3 | - | 4 |" in text and "| two | 2 | 4 | 2 | 3 | - | 0-8 |" in text
