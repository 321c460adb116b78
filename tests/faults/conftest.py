"""Shared fixtures: the exchange scenario with a ``[faults]`` section of the test's choice."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import pytest

from wbqp.scenario import load_scenario


def with_faults(name: str = "object_exchange", plant: str = "kinematic", **faults: Any) -> Any:
    """The bundled scenario ``name`` as ``plant`` runs it, with these ``[faults]`` keys."""
    base = load_scenario(name)
    data = base.copied_data()
    data["faults"].update(faults)
    return replace(base, data=data).for_plant(plant)


@pytest.fixture(scope="module")
def exchange():
    return load_scenario("object_exchange")
