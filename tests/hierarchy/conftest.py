"""Fixtures of the hierarchy tests: captured benchmark problems, built once per session."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def real_set():  # type: ignore[no-untyped-def]
    """The planar exchange's levels at one tick every 120 (every phase; a few seconds)."""
    from wbqp.bench.sets import capture_real_set

    return capture_real_set("object_exchange", None, 1, 120)


@pytest.fixture(scope="session")
def ik_set():  # type: ignore[no-untyped-def]
    """The Alex fingertip IK levels at 240 ticks (level 2 out of reach from tick 180; ~2 s)."""
    from wbqp.bench.ik_set import capture_ik_set
    from wbqp.model.erd import installed_urdfs

    if "alex_psyonic_hands" not in installed_urdfs():
        pytest.skip("needs example-robot-data's alex_psyonic_hands")
    return capture_ik_set(240, 0)
