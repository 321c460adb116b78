"""Fixtures of the task tests: Alex (alex_psyonic_hands) from the installed example-robot-data."""

from __future__ import annotations

import importlib.metadata
import warnings
from pathlib import Path

import pytest

from wbqp.model.robot import Robot

ALEX_FINGERTIPS = tuple(
    f"{side}_{finger}_anchor"
    for side in ("Left", "Right")
    for finger in ("thumb", "index", "middle", "ring", "pinky")
)


def alex_urdf() -> Path | None:
    """The installed ``alex_psyonic_hands.urdf`` (None without example-robot-data)."""
    try:
        files = importlib.metadata.files("example-robot-data") or []
    except importlib.metadata.PackageNotFoundError:
        return None
    for file in files:
        if str(file).endswith("alex_description/urdf/alex_psyonic_hands.urdf"):
            return Path(str(file.locate()))
    return None


@pytest.fixture(scope="module")
def alex() -> Robot:
    """Alex with its 10 ``*_anchor`` fingertips, no collision geometry (one per module)."""
    path = alex_urdf()
    if path is None or not path.is_file():
        pytest.skip("example-robot-data (alex_psyonic_hands) is not installed")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # its URDF's broken mimic tags
        return Robot.from_urdf(path, fingertips=ALEX_FINGERTIPS, load_collision=False)
