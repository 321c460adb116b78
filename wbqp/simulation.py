"""Closed-loop simulation: controller and plant, tick by tick, into a :class:`Record`."""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from ._validate import as_scalar
from .control.clik import Command, Controller
from .plants.kinematic import Measurement
from .record import Record


class Plant(Protocol):
    """What :func:`simulate` needs of a plant."""

    name: str

    def apply(self, command: Command) -> None:
        """Apply stage 1's command for one period (and step the plant)."""

    def measure(self) -> Measurement:
        """The plant's measurement after the last step."""


Hook = Callable[[float, Controller], None]


def simulate(
    scenario: Any,
    controller: Controller,
    plant: Plant,
    duration: float,
    on_tick: Hook | None = None,
    progress: bool | None = None,
) -> Record:
    """Run the closed loop for ``duration`` seconds and record every tick.

    Args:
        scenario: The scenario driving phase changes (None: no phases, the stack as it is).
            A scenario object provides ``on_tick(t, controller)``.
        controller: A reset :class:`Controller`.
        plant: The plant (e.g. :class:`~wbqp.plants.KinematicPlant`).
        duration: Simulated time (s).
        on_tick: Extra callback ``(t, controller)`` before each tick.
        progress: Show a progress bar (default: when stderr is a terminal).

    Returns:
        The :class:`Record` of the run.
    """
    duration = as_scalar("duration", duration, positive=True)
    ticks = round(duration / controller.dt)
    record = Record(
        {
            "solver": controller.solver,
            "backend": controller.backend,
            "plant": plant.name,
            "dt": controller.dt,
        }
    )
    show = sys.stderr.isatty() if progress is None else progress
    iterator: Any = range(ticks)
    if show:
        from tqdm import tqdm

        iterator = tqdm(iterator, desc="simulating", unit="tick", leave=False)
    hooks = [h for h in (getattr(scenario, "on_tick", None), on_tick) if h is not None]
    for _ in iterator:
        t = controller.state.time
        for hook in hooks:
            hook(t, controller)
        command = controller.step()
        plant.apply(command)
        measured = plant.measure()
        grasp = controller.grasp
        errors = grasp.object_pose_errors(command.state).reshape(-1, 6)
        pose_error = np.full((len(grasp.contacts), 2), np.nan)
        for r, i in enumerate(grasp.active_indices):
            pose_error[i] = (np.linalg.norm(errors[r, :3]), np.linalg.norm(errors[r, 3:]))
        record.append(
            t=command.time,
            q=measured.q,
            q_ref=command.q,
            qdot_ref=command.qdot,
            eta=command.eta,
            force=measured.forces,
            force_ref=command.forces,
            contact_active=np.array(grasp.active),
            pose_error=pose_error,
            tick_time=command.diagnostics.solve_time,
            level_met=np.array(command.diagnostics.level_met, dtype=float),
        )
    return record
