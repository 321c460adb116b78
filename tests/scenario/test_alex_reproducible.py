"""Two fresh processes give the same record of a 3-D scenario (issue 14), timing fields aside.

On PyBullet too: the hand-over's grasp force planner polishes ProxQP's answer, whose last
bits differ from process to process (two such runs used to differ by ~1e-11 N, from their
fourth tick in one pair).

Each runs ``wbqp run NAME --duration ...`` with a different hash seed and OpenBLAS thread
count. The hand-over's first 0.5 s take the left tips through their approach to touching
(the contacts switch, the grasp changes); the hold's first 0.3 s slide all six contacts.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from wbqp.model import erd

pytestmark = pytest.mark.skipif(not erd.is_installed(), reason="needs example-robot-data")

TIMING_FIELDS = {"tick_time"}
TIMING_META = {"wall_time"}


def _start(
    name: str, duration: float, plant: str, out: str, seed: str, threads: str
) -> subprocess.Popen:
    env = dict(os.environ, PYTHONHASHSEED=seed, OPENBLAS_NUM_THREADS=threads)
    command = [sys.executable, "-m", "wbqp.cli", "run", name, "--duration", str(duration)]
    command += ["--plant", plant]
    return subprocess.Popen(
        [*command, "--out", out, "--quiet"],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )


@pytest.mark.parametrize(
    ("name", "duration", "plant"),
    [
        ("alex_hand_over", 0.5, "kinematic"),
        ("alex_bimanual_hold", 0.3, "kinematic"),
        ("alex_hand_over", 1.0, "bullet"),  # with the 3-D grasp force planner, polished
    ],
)
def test_two_fresh_processes_write_identical_records(tmp_path, name, duration, plant):
    files = [str(tmp_path / f"{i}.npz") for i in range(2)]
    runs = [
        _start(name, duration, plant, files[0], "1", "1"),
        _start(name, duration, plant, files[1], "2", "2"),
    ]
    for run in runs:
        _, err = run.communicate(timeout=300)
        assert run.returncode == 0, err
    first, second = (np.load(f) for f in files)
    assert set(first.files) == set(second.files)
    for key in sorted(set(first.files) - TIMING_FIELDS - {"meta"}):
        a, b = first[key], second[key]
        assert a.dtype == b.dtype and a.shape == b.shape, key
        assert a.tobytes() == b.tobytes(), f"field {key!r} differs"
    meta = [json.loads(str(f["meta"])) for f in (first, second)]
    for m in meta:
        for key in TIMING_META:
            m.pop(key, None)
    assert meta[0] == meta[1]
    if name == "alex_hand_over" and plant == "kinematic":  # the left tips touched within the run
        assert first["contact_active"][-1].all()
