"""Test sets captured from running a scenario, and the stage-1 tick of both solvers on it.

One loop (:func:`run_scenario`) runs a scenario's controller tick by tick, as
:func:`wbqp.simulate` does on the ideal plant (the phase supervisor before each tick, then
``Controller.step``; the ideal plant feeds nothing back). It can

* **capture** the stack's levels (``stack.solver_levels``: the levels and every hard row)
  and the projection law's inputs at sampled ticks: windows of consecutive ticks every
  ``period`` ticks over the whole run and, with ``at_phase_changes``, a window after every
  event of the phase script (a phase starts, a tip touches, a reconfiguration converges);
* **time** every tick (``time.perf_counter`` around ``Controller.step``: kinematics, rows,
  solve, integration) with its split (:class:`~.closed_loop.TickSplit`); a captured tick
  is not timed (the capture fills the caches its step would fill).

A tick the controller cannot solve is held (the scenario's ``[controller] on_failure``) and
counted; a failure that ends the run (held longer than ``max_hold_time``, or
``on_failure = "raise"``) stops the loop cleanly and is reported with the ticks run.

:func:`capture_scenario_set` is the set of a scenario: the HQP run captured and timed, then
the projection law's run timed, in the same process. ``capture_real_set``
(:mod:`.sets`) is the planar ``real`` set: the same capture, without timing.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import WbqpError
from .closed_loop import TickSplit
from .config import BenchConfig
from .metrics import time_stats
from .sets import BenchProblem, TestSet, group_label, level_sizes, phase_sizes

SOLVERS = ("hqp", "projection")
"""The stage-1 solvers timed on a scenario (the controller's own, ProxSuite for HQP)."""


@dataclass
class ScenarioRun:
    """What one run of :func:`run_scenario` produced.

    Attributes:
        solver: ``"hqp"`` or ``"projection"``.
        ticks: Ticks run (stepped, the failed one included).
        problems: The captured problems, in tick order.
        tick_s: Time of each timed tick (s).
        tick_phase: The phase of each timed tick.
        split: The tick split of the timed ticks (None when not timed).
        statuses: Ticks per controller status (``"held"`` for every held tick).
        phases: Ticks per phase of the script.
        first_held_s: Time of the first held tick (s), None when none was held.
        stopped: ``{"type", "message", "time"}`` of the failure that ended the run early.
        capture_failed: Sampled ticks whose levels could not be built (not captured).
        labels: Column label of each priority group of the stack.
    """

    solver: str
    ticks: int = 0
    problems: list[BenchProblem] = field(default_factory=list)
    tick_s: list[float] = field(default_factory=list)
    tick_phase: list[str] = field(default_factory=list)
    split: TickSplit | None = None
    statuses: Counter[str] = field(default_factory=Counter)
    phases: Counter[str] = field(default_factory=Counter)
    first_held_s: float | None = None
    stopped: dict[str, Any] | None = None
    capture_failed: int = 0
    labels: tuple[str, ...] = ()

    def timing(self) -> dict[str, Any]:
        """Ticks run and timed, tick time statistics (us), the split, held ticks, the stop.

        ``"by_phase"``: the timed ticks and their median and p95 (us) in each phase.
        """
        out: dict[str, Any] = {
            "ticks": self.ticks,
            "timed": len(self.tick_s),
            "held": self.statuses.get("held", 0),
            "first_held_s": self.first_held_s,
            "stopped": self.stopped,
            "capture_failed": self.capture_failed,
            "statuses": dict(self.statuses),
            "tick": time_stats(self.tick_s),
            "by_phase": {},
        }
        times, phases = np.asarray(self.tick_s), np.asarray(self.tick_phase)
        for phase in dict.fromkeys(self.tick_phase):
            stats = time_stats(times[phases == phase])
            out["by_phase"][phase] = {
                "timed": int((phases == phase).sum()),
                "median_us": stats["median_us"],
                "p95_us": stats["p95_us"],
            }
        if self.split is not None and self.tick_s:
            out["split"] = self.split.summary(np.asarray(self.tick_s))
        return out


def run_scenario(
    scenario: Any,
    solver: str,
    duration_s: float | None = None,
    window: int = 0,
    period: int = 1,
    at_phase_changes: bool = False,
    timed: bool = True,
    progress: Callable[[int], None] | None = None,
) -> ScenarioRun:
    """Run a scenario's controller; capture levels at sampled ticks, time the others.

    At every tick ``k`` with ``k % period < window``, and (``at_phase_changes``) at the
    ``window`` ticks from each tick at which the phase script logged an event, the stack's
    levels are captured after the phase supervisor has run, as the controller sees them.

    Args:
        scenario: A loaded :class:`~wbqp.scenario.Scenario`.
        solver: ``"hqp"`` (ProxSuite) or ``"projection"``.
        duration_s: Simulated time (s); ``None``: the scenario's.
        window: Consecutive ticks captured per window (0: none).
        period: A window starts every ``period`` ticks (from tick 0).
        at_phase_changes: Also open a window at every event of the phase script.
        timed: Time the ticks that are not captured, with their split.
        progress: Called with 1 after each tick.
    """
    from ..control import Controller

    controller = Controller.from_scenario(scenario, solver=solver, backend="proxqp")
    stack, phases = controller.stack, controller.phases
    labels = tuple(group_label(tuple(t.name for t in g)) for g in stack.groups)
    run = ScenarioRun(solver, labels=labels)
    column_of = {t.name: i for i, g in enumerate(stack.groups) for t in g}
    k_grad = float(scenario["projection"]["k_grad"])
    duration = scenario.duration if duration_s is None else duration_s
    ticks = max(1, round(duration / controller.dt))
    splitter = TickSplit(controller) if timed else None
    run.split = splitter
    events, open_until = 0, 0
    for k in range(ticks):
        t = controller.state.time
        if phases is not None:
            phases.update(t, controller)
            if at_phase_changes and len(phases.events) > events:
                open_until = k + window
            events = len(phases.events)
        phase = str(phases.phase) if phases is not None else ""
        run.phases[phase] += 1
        captured = None
        if window > 0 and (k % period < window or k < open_until):
            grasp, state = controller.grasp, controller.state
            try:
                levels, hard = stack.solver_levels(grasp, state)
                inputs = stack.projection_inputs(grasp, state)
            except WbqpError:  # the tick's own step meets it too (and holds, or stops)
                run.capture_failed += 1
            else:
                columns = tuple(column_of[lv.name.split("+")[0]] for lv in levels)
                captured = (levels, hard, columns, inputs)
        if splitter is not None:
            splitter.clear()
        run.ticks += 1
        start = time.perf_counter()
        try:
            command = controller.step()
        except WbqpError as exc:
            end = t + controller.dt  # the end of the tick that could not be computed
            run.stopped = {"type": type(exc).__name__, "message": str(exc), "time": end}
            status = f"stopped: {type(exc).__name__}"
        else:
            seconds = time.perf_counter() - start
            status = command.diagnostics.status
            if captured is None and splitter is not None:
                run.tick_s.append(seconds)
                run.tick_phase.append(phase)
                splitter.mark()
        if status.startswith("held"):
            status = "held"
            if run.first_held_s is None:
                run.first_held_s = t
        run.statuses[status] += 1
        if captured is not None:
            levels, hard, columns, inputs = captured
            run.problems.append(
                BenchProblem(
                    tuple(levels), tuple(hard), columns, inputs, k_grad, phase, status=status
                )
            )
        if progress is not None:
            progress(1)
        if run.stopped is not None:
            break
    return run


def scenario_available(name: str) -> str | None:
    """Why the scenario ``name`` cannot be benchmarked (None when it can).

    A bundled name (``scenarios/<name>.toml``) or an existing file.
    """
    from ..scenario import bundled_scenarios

    if name in bundled_scenarios() or Path(name).is_file():
        return None
    return (
        f"no scenario {name!r} (neither a bundled name, scenarios/{name}.toml, nor a file); "
        "the set is skipped"
    )


def scenario_duration(config: BenchConfig, name: str, scenario_duration: float) -> float:
    """Simulated time of a scenario set's runs (s).

    The scenario's own duration, or its entry in ``config.scenario_durations``, capped at
    ``config.scenario_duration_s`` when that is set.
    """
    duration = dict(config.scenario_durations).get(name, scenario_duration)
    if config.scenario_duration_s is not None:
        duration = min(duration, config.scenario_duration_s)
    return float(duration)


def capture_scenario_set(
    name: str,
    duration_s: float | None,
    window: int,
    period: int,
    progress: Callable[[int], None] | None = None,
) -> TestSet:
    """The test set of a scenario, with the stage-1 tick of both solvers on it.

    The HQP controller runs the scenario (:func:`run_scenario`: levels captured every
    ``period`` ticks and after every phase event, the other ticks timed), then the
    projection law runs it for the same time (every tick timed). The set's ``extra``
    holds ``"level_sizes"`` (:func:`~.sets.level_sizes`) and ``"timing"`` (per solver
    :meth:`ScenarioRun.timing`).

    Args:
        name: Bundled scenario name or path.
        duration_s: Simulated time of both runs (s); ``None``: the scenario's.
        window: Consecutive ticks captured per window.
        period: A window starts every ``period`` ticks.
        progress: Called with 1 after each tick of either run.
    """
    from ..scenario import load_scenario

    scenario = load_scenario(name)
    duration = scenario.duration if duration_s is None else float(duration_s)
    hqp = run_scenario(scenario, "hqp", duration, window, period, True, True, progress)
    projection = run_scenario(scenario, "projection", duration, progress=progress)
    problems = tuple(hqp.problems)
    captured = Counter(p.phase for p in problems)
    return TestSet(
        key=f"scenario/{scenario.name}",
        title=(
            f"Scenario {scenario.name}: levels at {len(problems)} ticks of an HQP run of "
            f"{duration:g} s (windows of {window} every {period} ticks and after every phase "
            "event)"
        ),
        level_labels=hqp.labels,
        problems=problems,
        info={
            "scenario": scenario.name,
            "duration_s": duration,
            "ticks": len(problems),
            "window": window,
            "period": period,
            "phases": dict(captured),
            "run_phases": dict(hqp.phases),
            "n": sorted({p.n for p in problems}),
            "held": hqp.statuses.get("held", 0),
            "stopped": None if hqp.stopped is None else hqp.stopped["message"],
        },
        extra={
            "level_sizes": level_sizes(problems, hqp.labels),
            "phase_sizes": phase_sizes(problems, hqp.labels),
            "timing": {"hqp": hqp.timing(), "projection": projection.timing()},
        },
    )
