"""Every script in examples/ runs as a user would run it, and does what it says."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _run(script: str) -> str:
    done = subprocess.run(
        [sys.executable, str(EXAMPLES / script)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_alex_fingertip_ik() -> None:
    out = _run("alex_fingertip_ik.py")
    assert "alex_psyonic_hands: 29 coordinates, 10 fingertips" in out
    error_mm = float(re.search(r"max ([0-9.e+-]+) mm", out).group(1))  # type: ignore[union-attr]
    assert error_mm < 1e-3  # level 1 reached to a micrometre
