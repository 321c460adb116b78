"""``wbqp bench`` units through wbqp.campaign: same non-timing results with 0, 1 or 2 workers."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from wbqp.bench import run as bench_run
from wbqp.bench.config import TINY
from wbqp.cli import main

pytest.importorskip("daqp")

TIMING = {"median_us", "p95_us", "p99_us", "mean_us", "sgm_us", "ratio", "tick", "split"}
TWO_SETS = replace(TINY, random_cases=((10, 6, 1), (12, 6, 1)))


def untimed(value: Any) -> Any:
    """``value`` without its time statistics."""
    if isinstance(value, dict):
        return {k: untimed(v) for k, v in value.items() if k not in TIMING}
    if isinstance(value, list):
        return [untimed(v) for v in value]
    return value


def test_the_units_give_the_same_results_on_two_workers(tmp_path: Path) -> None:
    solvers = ["hqp-proxqp-warm", "weighted-daqp"]
    runs = {}
    for workers in (0, 2):
        out = tmp_path / str(workers)
        bench_run.run_benchmark(
            TWO_SETS, out, sets=("random",), solvers=solvers, progress=False, workers=workers
        )
        runs[workers] = json.loads((out / "results.json").read_text()), (out / "REPORT.md")
    (serial, serial_md), (parallel, parallel_md) = runs[0], runs[2]
    assert list(serial["sets"]) == ["random-n10", "random-n12"]
    assert untimed(serial["sets"]) == untimed(parallel["sets"])
    assert serial["campaign"]["engine"] == "in-process" and not serial["campaign"]["concurrent"]
    assert parallel["campaign"]["slots"] == 2 and parallel["campaign"]["concurrent"]
    assert set(parallel["campaign"]["unit_seconds"]) == {"random/n10", "random/n12"}
    assert "- Timings taken concurrently: units ran on 2 local worker processes" in (
        parallel_md.read_text()
    )
    assert "Timings taken concurrently" not in serial_md.read_text()


def test_a_failed_unit_is_reported_and_the_others_kept(tmp_path: Path) -> None:
    config = replace(TINY, scenario="no_such_scenario")
    results = bench_run.run_benchmark(
        config, tmp_path, sets=("random", "real"), solvers=["hqp-proxqp-warm"], progress=False
    )
    assert results["failed"]["real"].startswith("UnknownScenario: ")
    assert list(results["sets"]) == ["random-n10"]
    assert results["campaign"]["description"].startswith("on 1 local worker process")
    text = (tmp_path / "REPORT.md").read_text()
    assert "- **Failed unit** `real`: UnknownScenario" in text
    assert "- Timings: units (a test set, a closed-loop run) ran on 1 local worker" in text


def test_cli_workers_and_scheduler(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    args = ["bench", "--quick", "--set", "random", "--out", str(tmp_path), "--quiet"]
    assert main([*args, "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"]) == 2
    assert "--workers and --scheduler exclude each other" in capsys.readouterr().err
    assert main([*args, "--workers", "-1"]) == 2
    assert "workers must be None or an integer >= 0, got -1" in capsys.readouterr().err
    assert not (tmp_path / "results.json").exists()
