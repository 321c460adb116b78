"""``wbqp run --quiet`` prints the summary and nothing else (no third-party banner)."""

from __future__ import annotations

import subprocess
import sys

import pytest


def test_quiet_bullet_run_prints_only_the_summary() -> None:
    pytest.importorskip("pybullet")
    args = ["run", "object_exchange", "--plant", "bullet", "--duration", "0.05", "--quiet"]
    done = subprocess.run(
        [sys.executable, "-m", "wbqp.cli", *args],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert done.stderr == ""  # no banner, no warning, no progress bar
    assert "pybullet build time" not in done.stdout
    lines = done.stdout.splitlines()
    assert lines[0] == "object_exchange: hqp (proxqp) on bullet"
    assert lines[1] == "-" * len(lines[0])
    assert len(lines) == 17 and lines[-1].startswith("ticks held / retried")
    rows = {line[:44].strip(): line[44:].strip() for line in lines[2:]}
    assert rows["object motion (max)"].endswith(" rad")  # PyBullet measures them: no n/a
    assert rows["normal-force error RMS (worst tip)"].endswith(" N")


def test_pybullet_import_drops_the_banner_and_restores_the_descriptors() -> None:
    """Descriptors 1 and 2 work as before once PyBullet is imported; a second import is a
    lookup."""
    pytest.importorskip("pybullet")
    code = (
        "import os, sys\n"
        "from wbqp.plants.bullet import import_pybullet\n"
        "print('before', flush=True)\n"
        "module = import_pybullet()\n"
        "os.write(1, b'after\\n'); os.write(2, b'stderr kept\\n')\n"
        "assert import_pybullet() is module and module.__name__ == 'pybullet'\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=False
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout == "before\nafter\n" and done.stderr == "stderr kept\n"
