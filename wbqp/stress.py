"""``wbqp stress``: randomised fault-injection campaigns of the bundled scenarios.

A campaign runs every scenario with every fault of :data:`wbqp.faults.KINDS` switched on in
turn, ``runs`` times each with parameters drawn from the campaign's seed (window, size,
which tip or task), as independent jobs of :func:`wbqp.campaign.run_campaign` (local worker
processes, or a Dask cluster). Each run is a whole scenario in closed loop with the
controller's own failure policy (``[controller]``: hold, then stop cleanly); its row says
how it ended and what the controller did:

* ``completed``: the run reached its end; ``stopped``: it ended early on a
  :class:`~wbqp.errors.WbqpError` (held too long, object lost, diverged) and kept its
  record (written under ``records/`` and read back); ``unhandled``: anything else escaped;
* ``nonfinite_commands``: ticks whose command (``q``, ``qdot``, forces) had a non-finite
  entry;
* ``worst_violation``: the largest violation of a hard constraint row by a command, over
  the ticks that were solved (not held) and not deliberately made infeasible;
  ``worst_limit_excursion`` (rad): the farthest the measured joints went past their limits;
* ``events``: the fault's events in the record (``meta["fault_events"]``), ``held_ticks``,
  ``retried_ticks`` and the plant's counts (dropped readings, saturated torque steps).

Faults of the physics (:data:`wbqp.faults.PLANT_ONLY`) run on PyBullet only; with
``plant="both"`` the others run on both plants. A scenario whose object PyBullet does not
simulate yet (:data:`wbqp.plants.bullet.BULLET_SHAPES`) runs on the ideal plant only.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from .campaign import Column, Job, run_campaign, write_report
from .errors import InvalidInput, WbqpError
from .faults import KINDS, PLANT_ONLY, FaultPlan
from .plants.bullet import BULLET_SHAPES

PLANT_CHOICES = ("kinematic", "bullet", "both")
"""What ``--plant`` may be."""

HOLD_TIME_S = 0.1
"""The scenarios' default ``max_hold_time``: input faults last up to 1.5 times it, so that
some runs recover and some stop cleanly."""

SIZES: dict[str, tuple[float, float]] = {
    "sensor_noise": (0.01, 0.1),  # N
    "sensor_bias": (-0.2, 0.2),  # N
    "sensor_dropout": (0.05, 0.5),
    "backend_failure": (0.05, 0.5),
    "torque_limit": (0.05, 0.5),  # N m
    "link_length_error": (0.0, 0.002),  # m
    "pad_stiffness_error": (-0.3, 0.3),
}
"""Ranges of the faults' sizes (uniform draws)."""

OBJECT_POSE_ERROR = (0.5e-3, 0.5e-3, 5e-3)
"""Largest object pose error drawn: ``dx``, ``dy`` (m), ``dyaw`` (rad)."""


def fault_parameters(
    kind: str, rng: np.random.Generator, duration: float, tips: Sequence[str], tasks: Sequence[str]
) -> dict[str, Any]:
    """The ``[faults]`` section of one run with fault ``kind`` on, drawn from ``rng``.

    A transient fault's window starts in the first three quarters of the run; it lasts up
    to 1.5 :data:`HOLD_TIME_S` for the faults that make the controller hold, up to a
    quarter of the run for the others.
    """
    if kind not in KINDS:
        raise InvalidInput(f"unknown fault {kind!r} (known: {', '.join(KINDS)})")
    start = float(rng.uniform(0.05, 0.75) * duration)
    holds = kind in ("jacobian_nan", "infeasible_constraints")
    longest = 1.5 * HOLD_TIME_S if holds else 0.25 * duration
    section: dict[str, Any] = {
        "seed": int(rng.integers(2**31)),
        "start": start,
        "duration": float(rng.uniform(0.01, longest)),
    }
    if kind in SIZES:
        low, high = SIZES[kind]
        section[kind] = float(rng.uniform(low, high))
    elif kind == "contact_loss":
        section[kind] = str(tips[int(rng.integers(len(tips)))])
    elif kind == "jacobian_nan":
        section[kind] = str(tasks[int(rng.integers(len(tasks)))])
    elif kind == "infeasible_constraints":
        section[kind] = True
    elif kind == "object_pose_error":
        section[kind] = [float(rng.uniform(-m, m)) for m in OBJECT_POSE_ERROR]
    return section


def campaign_jobs(
    scenarios: Sequence[str],
    faults: Sequence[str],
    ticks: int,
    plant: str = "both",
    solver: str = "hqp",
    seed: int = 0,
    records: str | Path = "records",
) -> list[Job]:
    """The jobs of a campaign of at least ``ticks`` ticks in all.

    Every (scenario, fault, plant) case gets the same number of runs, the smallest that
    makes the campaign's ticks (whole runs) reach ``ticks``.

    Raises:
        InvalidInput: for an unknown fault or plant, or ``ticks`` < 1.
        UnknownScenario: for an unknown scenario.
    """
    from .control.build import build_stack
    from .scenario import load_scenario

    if plant not in PLANT_CHOICES:
        raise InvalidInput(f"plant must be one of {', '.join(PLANT_CHOICES)}, got {plant!r}")
    if isinstance(ticks, bool) or not isinstance(ticks, int) or ticks < 1:
        raise InvalidInput(f"ticks must be an integer >= 1, got {ticks!r}")
    for kind in faults:
        if kind not in KINDS:
            raise InvalidInput(f"unknown fault {kind!r} (known: {', '.join(KINDS)})")
    cases = []
    for name in scenarios:
        scenario = load_scenario(name)
        robot = scenario.load_robot(load_collision=False)
        tasks = [t.name for t in build_stack(scenario, robot).tasks]
        for kind in faults:
            if solver == "projection" and kind in ("backend_failure", "infeasible_constraints"):
                continue  # no QP hierarchy, no hard rows
            for where in _plants(kind, plant):
                if where == "bullet" and scenario["object"]["shape"] not in BULLET_SHAPES:
                    continue  # no PyBullet plant for this object yet
                run = scenario.for_plant(where)
                length = math.ceil(run.duration / run.dt - 1e-9)
                cases.append((scenario.name, kind, where, length, robot.fingertips, tasks))
    if not cases:
        raise InvalidInput("the campaign has no case (scenarios x faults x plants is empty)")
    runs = max(1, math.ceil(ticks / sum(case[3] for case in cases)))
    root = np.random.SeedSequence(seed)
    jobs = []
    for (name, kind, where, _, tips, tasks), case_seed in zip(cases, root.spawn(len(cases))):
        for run_index, run_seed in enumerate(case_seed.spawn(runs)):
            rng = np.random.default_rng(run_seed)
            duration = load_scenario(name).duration
            params = {
                "scenario": name,
                "fault": kind,
                "plant": where,
                "solver": solver,
                "faults": fault_parameters(kind, rng, duration, tips, tasks),
                "records": str(records),
            }
            key = f"{name}/{kind}/{where}/{run_index}"
            jobs.append(Job(key, int(run_seed.generate_state(1)[0]), params))
    return jobs


def _plants(kind: str, plant: str) -> tuple[str, ...]:
    if kind in PLANT_ONLY:
        return ("bullet",) if plant in ("bullet", "both") else ()
    return ("kinematic", "bullet") if plant == "both" else (plant,)


def run_stress_job(job: Job) -> dict[str, Any]:
    """Run one faulty scenario and say how it ended (a :func:`run_campaign` job function)."""
    from .record import Record
    from .scenario import load_scenario
    from .simulation import prepare_run, simulate

    p = job.params
    base = load_scenario(p["scenario"])
    data = base.copied_data()
    data["faults"] = {**data["faults"], **p["faults"]}
    plan = FaultPlan.from_mapping(data["faults"])
    scenario = replace(base, data=data).for_plant(p["plant"])
    watch = _CommandWatch(plan, scenario.dt)
    row: dict[str, Any] = {"scenario": p["scenario"], "fault": p["fault"], "plant": p["plant"]}
    try:
        controller, plant, feedback = prepare_run(scenario, p["solver"], "proxqp", p["plant"])
        try:
            record = simulate(
                scenario,
                controller,
                plant,
                progress=False,
                on_measurement=feedback,
                on_controller_error="stop",
                on_command=watch,
            )
        finally:
            close = getattr(plant, "close", None)
            if close is not None:
                close()
    except WbqpError as exc:  # refused before the first tick: nothing to keep
        return {**row, "ticks": 0, "completed": False, "stopped": type(exc).__name__,
                "unhandled": None, "stop_message": str(exc)}  # fmt: skip
    except Exception as exc:  # the campaign counts what escapes
        return {**row, "ticks": watch.ticks, "completed": False, "stopped": None,
                "unhandled": f"{type(exc).__name__}: {exc}"}  # fmt: skip
    error = record.meta.get("error")
    row.update(
        ticks=len(record),
        completed=error is None,
        stopped=None if error is None else error["type"],
        stop_message=None if error is None else error["message"],
        unhandled=None,
        nonfinite_commands=watch.nonfinite,
        worst_violation=watch.worst_violation,
        worst_limit_excursion=_limit_excursion(record, controller),
        held_ticks=watch.held,
        retried_ticks=watch.retried,
        events=len(record.meta.get("fault_events", [])),
        fault_counts=dict(record.meta.get("fault_counts", {})),
    )
    if error is not None:  # a stopped run keeps its record: written and read back
        path = Path(p["records"]) / (re.sub(r"[^A-Za-z0-9_.-]+", "_", job.key) + ".npz")
        path.parent.mkdir(parents=True, exist_ok=True)
        written = record.save(path)
        row["record"] = str(path)
        row["record_ok"] = len(Record.load(written)) == len(record)
    return row


class _CommandWatch:
    """Per-command checks of a stress run (a :func:`~wbqp.simulate` ``on_command`` hook).

    Args:
        plan: The run's faults.
        dt: The controller's tick (s): a command's tick started ``dt`` before its time.
    """

    def __init__(self, plan: FaultPlan, dt: float):
        self.plan, self.dt = plan, dt
        self.ticks = self.nonfinite = self.held = self.retried = 0
        self.worst_violation = 0.0

    def __call__(self, command: Any) -> None:
        self.ticks += 1
        finite = all(np.isfinite(a).all() for a in (command.q, command.qdot, command.forces))
        self.nonfinite += not finite
        status = command.diagnostics.status
        if status.startswith("held"):
            self.held += 1
            return
        self.retried += status == "solved_after_retry"
        started = command.time - self.dt
        deliberate = self.plan.infeasible_constraints and self.plan.active(started)
        violation = command.diagnostics.constraint_violation
        if not deliberate and math.isfinite(violation):
            self.worst_violation = max(self.worst_violation, float(violation))


def _limit_excursion(record: Any, controller: Any) -> float:
    """How far (rad) the measured joints went past the robot's position limits (0: never)."""
    if len(record) == 0:
        return 0.0
    robot = controller.grasp.robot
    q = np.asarray(record["q"])  # every URDF joint: back to the robot's coordinates
    if not robot.urdf_layout.is_identity or not robot.actuation.identity:
        q = np.array([robot.configuration_from_urdf(row) for row in q])
    beyond = np.maximum(robot.lower_limits - q, q - robot.upper_limits)
    return float(max(0.0, beyond.max()))


COLUMNS = (
    Column("scenario"),
    Column("fault"),
    Column("plant"),
    Column("runs"),
    Column("ticks"),
    Column("completed"),
    Column("stopped cleanly", "stopped_cleanly"),
    Column("unhandled"),
    Column("non-finite commands", "nonfinite_commands"),
    Column("worst violation", "worst_violation", ".2g"),
    Column("worst limit excursion (rad)", "worst_limit_excursion", ".2g"),
    Column("held ticks", "held_ticks"),
    Column("retried ticks", "retried_ticks"),
    Column("runs with events", "with_events"),
    Column("records kept", "records_kept"),
)
"""The report's table: one row per (scenario, fault, plant)."""


def summarize_campaign(
    results: Sequence[Mapping[str, Any]], jobs: Sequence[Job]
) -> list[dict[str, Any]]:
    """One row per (scenario, fault, plant), in job order: the counts and worsts of its runs."""
    table: dict[tuple[str, str, str], dict[str, Any]] = {}
    for r, job in zip(results, jobs):
        key = (job.params["scenario"], job.params["fault"], job.params["plant"])
        row = table.setdefault(
            key,
            {"scenario": key[0], "fault": key[1], "plant": key[2], "runs": 0, "ticks": 0,
             "completed": 0, "stopped_cleanly": 0, "unhandled": 0, "nonfinite_commands": 0,
             "worst_violation": 0.0, "worst_limit_excursion": 0.0, "held_ticks": 0,
             "retried_ticks": 0, "with_events": 0, "records_kept": 0, "stopped": 0},
        )  # fmt: skip
        row["runs"] += 1
        row["ticks"] += int(r.get("ticks", 0))
        if "error" in r or r.get("unhandled"):
            row["unhandled"] += 1
            continue
        row["completed"] += bool(r.get("completed"))
        if r.get("stopped"):
            row["stopped"] += 1
            row["stopped_cleanly"] += bool(r.get("record_ok", r.get("ticks", 0) == 0))
            row["records_kept"] += bool(r.get("record_ok"))
        row["nonfinite_commands"] += int(r.get("nonfinite_commands", 0))
        row["worst_violation"] = max(row["worst_violation"], float(r.get("worst_violation", 0)))
        row["worst_limit_excursion"] = max(
            row["worst_limit_excursion"], float(r.get("worst_limit_excursion", 0))
        )
        row["held_ticks"] += int(r.get("held_ticks", 0))
        row["retried_ticks"] += int(r.get("retried_ticks", 0))
        row["with_events"] += int(r.get("events", 0)) > 0
    return list(table.values())


def run_stress(
    scenarios: Sequence[str],
    faults: Sequence[str],
    ticks: int,
    out: str | Path,
    plant: str = "both",
    solver: str = "hqp",
    seed: int = 0,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = False,
) -> tuple[list[dict[str, Any]], tuple[Path, Path]]:
    """Run a campaign and write its report (``REPORT.md``, ``results.json``) into ``out``.

    Returns:
        The table's rows (:func:`summarize_campaign`) and the two files written.
    """
    out = Path(out)
    jobs = campaign_jobs(scenarios, faults, ticks, plant, solver, seed, out / "records")
    results = run_campaign(
        run_stress_job, jobs, workers=workers, scheduler=scheduler, progress=progress,
        desc="stress runs",
    )  # fmt: skip
    table = summarize_campaign(results, jobs)
    notes = (
        f"seed {seed}; {len(jobs)} runs of {', '.join(scenarios)}; each run is the whole "
        "scenario with one fault (its window and size drawn from the run's seed: see "
        "results.json)",
        "worst violation: largest violation of a hard constraint row by a command, on the "
        "ticks solved (not held) and not made infeasible on purpose",
        "stopped cleanly: ended early by a WbqpError with its record written and read back",
    )
    files = write_report(results, out, "wbqp stress", COLUMNS, rows=table, jobs=jobs, notes=notes)
    return table, files
