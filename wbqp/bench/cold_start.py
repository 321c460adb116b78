"""Cold start: how long a fresh ``wbqp run`` process takes to reach and finish its first tick.

Each measurement spawns a new Python process and times it from the parent, spawn to exit
(``time.perf_counter`` around ``subprocess.run``), so that everything a user waits for is
in it: the interpreter, the imports (Pinocchio, ProxSuite, numba, scipy), loading the
compiled kernels from their on-disk cache, building the robot model, the task stack and the
hierarchy solver, one control tick, the summary and the interpreter's exit. Three commands
are timed, interleaved run by run:

- ``python -c pass``: the interpreter alone;
- ``python -c "import wbqp.control, wbqp.simulation"``: the interpreter and the imports;
- ``python -m wbqp run SCENARIO --duration DT --quiet``: a whole run of one tick.

One untimed run goes first: it compiles the kernels if their cache is cold (then said in
the result), so that the timed runs measure the cached start every later process sees.
"""

from __future__ import annotations

import subprocess
import sys
import time
from typing import Any

import numpy as np

from ..errors import WbqpError

COMMANDS = (
    ("interpreter", ("-c", "pass")),
    ("imports", ("-c", "import wbqp.control, wbqp.simulation")),
)
"""The baselines: ``(label, python arguments)``; the run of one tick is added per scenario."""


class ColdStartFailed(WbqpError):
    """A timed process exited with an error (its stderr's last line is in the message)."""


def run_command(scenario: str, dt: float) -> tuple[str, ...]:
    """The python arguments of a ``wbqp run`` of one tick of ``scenario``."""
    return ("-m", "wbqp", "run", scenario, "--duration", repr(dt), "--quiet")


def _timed(arguments: tuple[str, ...]) -> float:
    """Wall seconds of ``python ARGUMENTS`` in a fresh process, spawn to exit."""
    start = time.perf_counter()
    done = subprocess.run((sys.executable, *arguments), capture_output=True, text=True, check=False)
    seconds = time.perf_counter() - start
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["(no output)"])[-1]
        raise ColdStartFailed(f"python {' '.join(arguments)} exited with {done.returncode}: {last}")
    return seconds


def measure_cold_start(scenario: str, runs: int) -> dict[str, Any]:
    """Time the cold start of ``wbqp run SCENARIO`` in ``runs`` fresh processes.

    Args:
        scenario: Bundled scenario name or path.
        runs: Timed processes per command (at least 1).

    Returns:
        ``{"scenario", "dt", "runs", "cache_was_warm", "first_run_s", "commands": {label:
        {"median_s", "min_s", "max_s", "seconds"}}}``; the labels are those of
        :data:`COMMANDS` and ``"run"``.

    Raises:
        ValueError: if ``runs < 1``.
        ColdStartFailed: if a process fails.
    """
    from ..hierarchy import compiled
    from ..model import kernels
    from ..scenario import load_scenario

    if runs < 1:
        raise ValueError(f"runs must be at least 1, got {runs}")
    dt = load_scenario(scenario).dt
    commands = (*COMMANDS, ("run", run_command(scenario, dt)))
    warm = compiled.cache_is_warm() and kernels.cache_is_warm()  # both kernel modules
    first = _timed(commands[-1][1])
    seconds: dict[str, list[float]] = {label: [] for label, _ in commands}
    for _ in range(runs):
        for label, arguments in commands:
            seconds[label].append(_timed(arguments))
    return {
        "scenario": scenario,
        "dt": dt,
        "runs": runs,
        "cache_was_warm": warm,
        "first_run_s": first,
        "commands": {
            label: {
                "median_s": float(np.median(values)),
                "min_s": min(values),
                "max_s": max(values),
                "seconds": values,
            }
            for label, values in seconds.items()
        },
    }
