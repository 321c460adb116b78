"""The PyBullet loop, timed part by part: where a simulated second goes.

:func:`timed_run` runs a scenario on the PyBullet plant as ``wbqp run --plant bullet`` does,
with every part of the loop wrapped in a clock (:data:`PARTS`), and can then time PyBullet
alone stepping the same world as often with no torque written. ``wbqp bench --set bullet``
(:func:`bullet_loop`) runs the planar exchange with stage 1 at the paper's 2 ms period;
``benchmarks/bullet_speed.py`` runs more configurations and the 3-D scenarios.
"""

from __future__ import annotations

import cProfile
import time
from collections.abc import Callable
from typing import Any

from .. import simulation
from ..control import Controller
from ..control.object_feedback import object_feedback_from_scenario
from ..plants import BulletPlant, make_plant
from ..scenario import load_scenario
from ..simulation import simulate

PARTS = ("stage 1", "stage 2", "physics", "record", "phases", "feedback", "rest")
"""The split of a tick: ``Controller.step``; ``Stage2Controller`` (command, torques,
derivatives, sync); the plant (``step``, ``sense``, its own part of ``sync``, ``measure``);
the record row (``Observer.measured_part``, ``reference_part``, ``Record.append``); the
phase supervisor; the object feedback (both its hooks); the rest of the loop (the run's
time minus all of those)."""


def _timed(
    function: Callable[..., Any], sink: list[float], clock: Callable[[], float]
) -> Callable[..., Any]:
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        start = clock()
        result = function(*args, **kwargs)
        sink.append(clock() - start)
        return result

    return wrapper


def timed_run(
    scenario: Any,
    solver: str = "hqp",
    profile: cProfile.Profile | None = None,
    cpu: bool = False,
    bare: bool = False,
    duration: float | None = None,
) -> tuple[Any, float, dict[str, float], float | None]:
    """Run ``scenario`` on PyBullet as ``wbqp run --plant bullet`` does, every part timed.

    ``duration``: simulated seconds (default: the scenario's). Returns ``(record, time,
    totals, bare)``: the run's time, the seconds of each of
    :data:`PARTS` over the run, and (``bare``) the seconds PyBullet then takes to step the
    same world as many times with no torque applied (``stepSimulation`` alone), else None.
    """
    clock = time.process_time if cpu else time.perf_counter
    scenario = scenario.for_plant("bullet")
    controller = Controller.from_scenario(scenario, solver=solver)
    sinks: dict[str, list[float]] = {part: [] for part in PARTS[:-1]}
    plant = make_plant("bullet", scenario)
    assert isinstance(plant, BulletPlant)
    with plant:
        plant.reset(controller.state.q)
        feedback = object_feedback_from_scenario(scenario, controller)
        timed: list[tuple[object, str, str]] = [(controller, "step", "stage 1")]
        stage2 = plant.stage2
        timed += [(stage2, name, "stage 2") for name in ("command", "torques", "derivatives")]
        timed += [(plant, name, "physics") for name in ("step", "sense", "measure")]
        if controller.phases is not None:
            timed.append((controller.phases, "update", "phases"))
        if feedback is not None:
            timed.append((feedback, "before_tick", "feedback"))
            feedback.__class__ = type("TimedFeedback", (type(feedback),), {
                "__call__": _timed(type(feedback).__call__, sinks["feedback"], clock),
            })  # fmt: skip
        for owner, name, part in timed:
            setattr(owner, name, _timed(getattr(owner, name), sinks[part], clock))
        syncs: tuple[list[float], list[float]] = ([], [])  # the plant's, stage 2's within it
        stage2.sync = _timed(stage2.sync, syncs[1], clock)  # type: ignore[method-assign]
        plant.sync = _timed(plant.sync, syncs[0], clock)  # type: ignore[method-assign]
        patches = [
            (simulation.Observer, "measured_part"),
            (simulation.Observer, "reference_part"),
            (simulation.Record, "append"),
        ]
        originals = [getattr(cls, name) for cls, name in patches]
        for (cls, name), original in zip(patches, originals):
            setattr(cls, name, _timed(original, sinks["record"], clock))
        try:
            if profile is not None:
                profile.enable()
            started = clock()
            record = simulate(scenario, controller, plant, duration=duration, progress=False,
                              on_measurement=feedback)  # fmt: skip
            wall = clock() - started
            if profile is not None:
                profile.disable()
        finally:
            for (cls, name), original in zip(patches, originals):
                setattr(cls, name, original)
        bare_time = None
        if bare:  # the same world, stepped as often with no torque written
            steps = len(record) * plant.substeps
            p, cid = plant._p, plant._cid
            started = clock()
            for _ in range(steps):
                p.stepSimulation(physicsClientId=cid)
            bare_time = clock() - started
    totals = {part: sum(sink) for part, sink in sinks.items()}
    totals["stage 2"] += sum(syncs[1])
    totals["physics"] += sum(syncs[0]) - sum(syncs[1])
    totals["rest"] = wall - sum(totals.values())
    return record, wall, totals, bare_time


def bullet_loop(
    scenario: str, stage1_period: float, substeps: int, duration: float | None = None
) -> dict[str, Any]:
    """A run of ``scenario`` on PyBullet with stage 1 every ``stage1_period`` s.

    ``duration``: simulated seconds (default: the whole scenario).

    Returns ``{"scenario", "stage1_period", "substeps", "simulated_s", "error", "wall_per_s",
    "per_tick_ms": {part: ms}, "bare_per_s"}``: wall seconds per simulated second, the mean
    milliseconds of each of :data:`PARTS` per stage-1 tick, and PyBullet alone stepping the
    same world as often with no torque (seconds per simulated second).
    """
    loaded = load_scenario(scenario)
    bullet = {**loaded["bullet"], "stage1_period": stage1_period, "substeps": substeps}
    loaded = type(loaded)(loaded.name, loaded.path, {**loaded.data, "bullet": bullet})
    record, wall, totals, bare = timed_run(loaded, bare=True, duration=duration)
    simulated = float(record["t"][-1])
    ticks = len(record)
    error = record.meta.get("error")
    return {
        "scenario": scenario,
        "stage1_period": stage1_period,
        "substeps": substeps,
        "simulated_s": simulated,
        "error": None if error is None else f"{error['type']} at {error['time']:.3f} s",
        "wall_per_s": wall / simulated,
        "per_tick_ms": {part: 1e3 * total / ticks for part, total in totals.items()},
        "bare_per_s": None if bare is None else bare / simulated,
    }
