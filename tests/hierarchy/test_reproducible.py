"""Bitwise reproducibility of the HQP controller across fresh processes (Alex IK probe).

Two fresh interpreters run the first ticks of ``benchmarks/ik_alex_probe.py`` (39 joints,
levels in conflict with each other and with the joint limits from tick 180 on) with
different hash seeds and OpenBLAS thread counts, and must produce the same ``q`` bytes.
Before the fix they differed from tick 1 on: ProxSuite's iterates depend on the heap
addresses of its buffers, and the cascade passed them on whenever its closed-form
refinement failed; now every level's solution comes from a closed form on an active set
found by deterministic linear algebra.
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

PROBE = Path(__file__).resolve().parents[2] / "benchmarks" / "ik_alex_probe.py"
TICKS = 600


def _example_robot_data_installed() -> bool:
    from wbqp.model.erd import installed_urdfs

    return "alex_psyonic_hands" in installed_urdfs()


pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("proxsuite") is None or not _example_robot_data_installed(),
    reason="needs proxsuite and example-robot-data's alex_psyonic_hands",
)


def _start(hash_seed: str, threads: str) -> subprocess.Popen[str]:
    env = dict(os.environ, PYTHONHASHSEED=hash_seed, OPENBLAS_NUM_THREADS=threads)
    env.pop("OMP_NUM_THREADS", None)
    return subprocess.Popen(
        [sys.executable, str(PROBE), "--ticks", str(TICKS), "--quiet"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )


def test_two_fresh_processes_give_bitwise_identical_q():
    runs = [_start("1", "1"), _start("2", "2")]
    summaries = []
    for run in runs:
        out, _ = run.communicate(timeout=300)
        assert run.returncode == 0
        summaries.append(json.loads(out.strip().splitlines()[-1]))
    first, second = summaries
    assert first["ticks"] == TICKS
    assert first["held"] == 0 and first["fallback"] == 0
    assert first["q_sha256"] == second["q_sha256"]
    assert first["statuses"] == second["statuses"]
