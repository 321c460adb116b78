"""Fixtures of the model tests."""

from __future__ import annotations

import warnings

import pytest

from wbqp.errors import UnknownRobot
from wbqp.model.robot import Robot


@pytest.fixture(scope="module")
def alex() -> Robot:
    """Alex with its bundled profile (pads, couplings, locked neck), one per module.

    (``test_loading`` and ``test_urdf_layout`` load it their own way.)
    """
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # its URDF's broken mimic tags
            return Robot.load("alex_psyonic_hands")
    except UnknownRobot:
        pytest.skip("example-robot-data (alex_psyonic_hands) is not installed")
