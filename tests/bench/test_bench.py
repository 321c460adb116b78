"""A tiny configuration of ``wbqp bench``: both files, their structure, the key claims."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from wbqp.bench import run as bench_run
from wbqp.bench.config import TINY
from wbqp.bench.metrics import gaps, shifted_geometric_mean
from wbqp.bench.reference import PRIMAL_TOLERANCE, build_daqp_hierarchy
from wbqp.cli import main
from wbqp.hierarchy import HierarchySolver, Level

pytest.importorskip("daqp")

SOLVERS = ["hqp-proxqp-warm", "hqp-proxqp-cold", "projection", "weighted-daqp", "pink"]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("bench")
    bench_run.run_benchmark(TINY, out, solvers=SOLVERS, progress=False)
    return out, json.loads((out / "results.json").read_text())


def test_files_and_structure(tiny: tuple[Path, dict]) -> None:
    out, results = tiny
    text = (out / "REPORT.md").read_text()
    for needle in ("# wbqp benchmark report", "Date:", "CPU:", "Versions:", "proxsuite"):
        assert needle in text
    assert set(results) >= {"environment", "config", "sets", "closed_loop", "wall_time_s"}
    assert set(results["sets"]) == {"random-n10", "real", "ik"}
    for entry in results["sets"].values():
        assert f"### {entry['title']}" in text
        assert next(iter(entry["solvers"])) == "daqp-native"
        for row in entry["solvers"].values():
            for key in ("success_rate", "median_us", "p95_us", "p99_us", "sgm_us", "ratio"):
                assert key in row
            assert len(row["gap_per_level"]) == len(entry["level_labels"])
    assert set(results["closed_loop"]) == {"hqp-proxqp-warm", "projection", "weighted-daqp"}
    for name in ("hqp-proxqp-warm", "projection"):  # both controllers' own solvers: split
        split = results["closed_loop"][name]["split"]
        assert set(split) == {"kinematics+rows", "solve", "rest", "tick"}
        assert split["solve"]["median_us"] > 0.0
    assert "Where a stage-1 tick goes (projection, closed loop)" in text
    assert "level_sizes" in results["sets"]["real"]  # the captured set's sizes per level
    assert set(results["ik_loop"]) == {"hqp-proxqp-warm", "pink"}
    for loop in (results["closed_loop"], results["ik_loop"]):  # the same ticks' levels, DAQP
        same = loop["hqp-proxqp-warm"]["same_tick_reference"]
        assert same["solved"] == loop["hqp-proxqp-warm"]["ticks"] and same["failed"] == 0
    assert "same_tick_reference" not in results["closed_loop"]["projection"]
    assert "Closed loop: Alex fingertip IK" in text
    cold = results["cold_start"]  # fresh processes: the interpreter, the imports, one tick
    assert set(cold["commands"]) == {"interpreter", "imports", "run"}
    assert all(len(c["seconds"]) == TINY.cold_start_runs for c in cold["commands"].values())
    assert "### Cold start: a fresh `wbqp run object_exchange` process" in text
    assert "`python -m wbqp run object_exchange --duration 0.002 --quiet`" in text
    bullet = results["bullet"]  # the exchange on PyBullet, stage 1 at 2 ms, every part timed
    assert bullet["error"] is None and bullet["stage1_period"] == 0.002
    assert set(bullet["per_tick_ms"]) == {
        "stage 1", "stage 2", "physics", "record", "phases", "feedback", "rest",
    }  # fmt: skip
    assert bullet["per_tick_ms"]["stage 1"] > 0.0 and bullet["bare_per_s"] > 0.0
    assert "### PyBullet: object_exchange with stage 1 every 2 ms" in text
    assert (out / "results.json").stat().st_size < 50_000


def test_ik_set_claims(tiny: tuple[Path, dict]) -> None:
    _, results = tiny
    ik = results["sets"]["ik"]["solvers"]
    assert ik["daqp-native"]["success_rate"] == 1.0
    assert ik["pink"]["success_rate"] == 1.0
    hqp = ik["hqp-proxqp-warm"]
    assert hqp["success_rate"] == 1.0
    # DAQP native is exact only to its own tolerance on the near-singular level 2 (~1e-7)
    assert max(g for g in hqp["gap_per_level"] if g is not None) <= 1e-6
    assert hqp["gap_per_level"][0] <= 1e-9
    # velocity rows of up to 29 rad/s are held to the cascade's relative 1e-9 tolerance
    assert hqp["worst_hard_violation"] <= 1e-7
    loop = results["ik_loop"]["hqp-proxqp-warm"]
    assert loop["held"] == 0 and loop["fallback"] == 0
    assert loop["joint_limit_violation_max"] <= 1e-9


def test_real_set_claims(tiny: tuple[Path, dict]) -> None:
    _, results = tiny
    real = results["sets"]["real"]["solvers"]
    assert real["daqp-native"]["success_rate"] == 1.0
    for name in ("hqp-proxqp-warm", "hqp-proxqp-cold"):
        assert real[name]["success_rate"] == 1.0
        assert max(g for g in real[name]["gap_per_level"] if g is not None) <= 1e-6
        assert real[name]["worst_hard_violation"] <= 1e-6
    weighted = [g for g in real["weighted-daqp"]["gap_per_level"] if g is not None]
    assert max(weighted) > 1e-6  # the levels conflict: weights trade them
    assert real["projection"]["worst_hard_violation"] > 1e-6  # constraints only as costs


def test_cli_bench(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(bench_run, "QUICK", TINY)
    code = main(["bench", "--quick", "--set", "random", "--solver", "hqp-proxqp-warm",
                 "--out", str(tmp_path), "--quiet"])  # fmt: skip
    assert code == 0
    results = json.loads((tmp_path / "results.json").read_text())
    assert list(results["sets"]["random-n10"]["solvers"]) == ["daqp-native", "hqp-proxqp-warm"]
    assert (tmp_path / "REPORT.md").exists()
    assert main(["bench", "--quick", "--solver", "nope", "--out", str(tmp_path)]) == 2


def test_reference_matches_cascade() -> None:
    rng = np.random.default_rng(3)
    n = 6
    levels = [Level.equality(rng.standard_normal((2, n)), rng.standard_normal(2)),
              Level.inequality(rng.standard_normal((3, n)), lower=np.ones(3)),
              Level.equality(np.eye(n), rng.standard_normal(n))]  # fmt: skip
    box = Level.box(n, -0.5, 0.5)
    import daqp

    A, bu, bl, sense, breaks = build_daqp_hierarchy(levels, [box])
    x, _, flag, _ = daqp.solve(
        None, None, A, bu, bl, sense, break_points=breaks, primal_tol=PRIMAL_TOLERANCE
    )
    ref = [lv.violation_norm(np.asarray(x[:n])) for lv in levels]
    sol = HierarchySolver("proxqp").solve(levels, box)
    assert flag > 0
    assert np.allclose(sol.violations, ref, atol=1e-7)


def test_metric_definitions() -> None:
    assert shifted_geometric_mean(np.array([10.0, 10.0])) == pytest.approx(10.0)
    v = np.array([[0.5, 3.0], [np.nan, 2.0]])
    ref = np.array([[0.5, 1.0], [np.nan, 2.0]])
    out = gaps(v, ref)
    assert out["gap_per_level"] == [0.0, pytest.approx(2.0)]  # relative above 1
    assert out["exact_rate"] == 0.5
    assert out["better_rate"] == 0.0


def test_gaps_are_lexicographic() -> None:
    """A solver better than the reference at level 1 is not charged for what level 2 pays."""
    v = np.array([[0.1, 5.0], [0.2, 0.2], [0.3, 0.4]])
    ref = np.array([[0.2, 1.0], [0.2, 0.2], [0.3, 0.2]])
    out = gaps(v, ref)
    assert out["gap_per_level"] == [0.0, pytest.approx(0.2)]  # row 1 decided at level 1
    assert out["better_rate"] == pytest.approx(1 / 3)
    assert out["exact_rate"] == pytest.approx(2 / 3)


def test_a_gap_the_reference_bought_with_a_higher_level_is_told_apart() -> None:
    """The reference worse at level 1 by 5e-11 (not deciding) and better at level 2 by 0.02."""
    v = np.array([[1e-15, 15.17, 2.0], [0.0, 1.0, 3.0], [0.0, 1.0, 1.0]])
    ref = np.array([[5e-11, 15.15, 1.0], [0.0, 1.0, 2.0], [1e-14, 1.0, 1.0]])
    out = gaps(v, ref)
    assert out["gap_per_level"] == [0.0, pytest.approx(0.02 / 15.15), pytest.approx(0.5)]
    # problem 1 is bought (level 1 paid 5e-11 > ROUND_OFF); problem 2 is not; the
    # reference's 1e-14 on problem 3 is round-off: it buys nothing
    assert out["unbought_gap_per_level"] == [0.0, 0.0, pytest.approx(0.5)]
    assert out["better_rate"] == 0.0  # nothing decided: 5e-11 is below the deciding tolerance
