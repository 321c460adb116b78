"""The cold-start unit of ``wbqp bench``: its errors (its numbers: tests/bench/test_bench.py)."""

from __future__ import annotations

import pytest

from wbqp.bench import cold_start
from wbqp.errors import WbqpError


def test_a_failing_process_is_reported_with_its_exit_code_and_last_line(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    failing = ("-c", "import sys; print('no robot here', file=sys.stderr); sys.exit(3)")
    monkeypatch.setattr(cold_start, "run_command", lambda scenario, dt: failing)
    with pytest.raises(cold_start.ColdStartFailed, match="exited with 3: no robot here"):
        cold_start.measure_cold_start("object_exchange", 1)
    assert issubclass(cold_start.ColdStartFailed, WbqpError)


def test_at_least_one_run_is_asked_for() -> None:
    with pytest.raises(ValueError, match="runs must be at least 1, got 0"):
        cold_start.measure_cold_start("object_exchange", 0)


def test_the_run_command_is_one_tick_of_the_cli() -> None:
    assert cold_start.run_command("object_exchange", 0.002) == (
        "-m", "wbqp", "run", "object_exchange", "--duration", "0.002", "--quiet",
    )  # fmt: skip
