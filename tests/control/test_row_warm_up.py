"""The row kernels are compiled (or loaded) when a controller is reset, never in a tick."""

from __future__ import annotations

import pytest

from wbqp.control import Controller
from wbqp.model import kernels

KERNELS = ("contact_rows", "pose_rows", "residual_sums", "manipulability_batch", "rows_are_valid")

pytestmark = pytest.mark.skipif(not kernels.ENABLED, reason="the compiled row path is off")


def signatures() -> dict[str, int]:
    return {name: len(getattr(kernels, name).signatures) for name in KERNELS}


@pytest.mark.parametrize(
    ("scenario", "solver"),
    [("object_exchange", "hqp"), ("object_exchange", "projection"), ("alex_hand_over", "hqp")],
)
def test_no_tick_compiles_a_row_kernel(scenario: str, solver: str) -> None:
    controller = Controller.from_scenario(scenario, solver=solver)
    assert kernels.compiled_here()
    before = signatures()
    assert all(count >= 1 for count in before.values()), before  # every kernel ran once
    for _ in range(3):
        controller.step()
    assert signatures() == before  # the ticks' argument types were the reset's
