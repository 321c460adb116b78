"""Fixtures of the hierarchy tests: captured benchmark problems, built once per session."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def real_set():  # type: ignore[no-untyped-def]
    """The planar exchange's levels at one tick every 120 (every phase; a few seconds)."""
    from wbqp.bench.sets import capture_real_set

    return capture_real_set("object_exchange", None, 1, 120)
