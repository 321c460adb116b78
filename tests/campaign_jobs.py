"""Job functions of tests/test_campaign.py, importable by worker processes (tests.campaign_jobs).

Each result depends only on the job: seeded generators, a deterministic solver stream, a
fixed 20-tick closed loop.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from wbqp.campaign import Job


def stream(job: Job) -> dict[str, Any]:
    """A few warm-started ProxSuite solves of a seeded hierarchy stream, and seeded draws.

    ``params["fail"]``: raise ValueError instead; ``params["die"]``: end the worker process
    abruptly (``os._exit``) when in one, else raise RuntimeError.
    """
    if job.params.get("die"):
        import multiprocessing

        if multiprocessing.parent_process() is not None:
            os._exit(3)
        raise RuntimeError("would have died")
    if job.params.get("fail"):
        raise ValueError(f"job {job.key} fails on purpose")
    from wbqp.hierarchy import HierarchySolver
    from wbqp.hierarchy.random_problems import HierarchyStream

    source = HierarchyStream(int(job.params.get("n", 8)), seed=job.seed)
    solver = HierarchySolver("proxqp", warm_start=True)
    xs = []
    for k in range(int(job.params.get("ticks", 3))):
        problem = source.problem(k)
        xs.append(solver.solve(problem.levels, problem.constraints).x)
    rng = np.random.default_rng(job.seed)
    x = np.array(xs)
    return {"x": x, "norm": float(np.linalg.norm(x)), "draw": rng.standard_normal(4)}


def closed_loop(job: Job) -> dict[str, Any]:
    """``wbqp.simulate`` of the scenario ``params["scenario"]`` on the ideal plant, 20 ticks."""
    from wbqp.control import Controller
    from wbqp.plants import KinematicPlant
    from wbqp.scenario import load_scenario
    from wbqp.simulation import simulate

    scenario = load_scenario(job.params["scenario"])
    controller = Controller.from_scenario(scenario, solver="hqp", backend="proxqp")
    ticks = int(job.params.get("ticks", 20))
    record = simulate(
        scenario, controller, KinematicPlant(scenario), ticks * scenario.dt, progress=False
    )
    return {"ticks": len(record), "q": record["q"], "pose_error": record["pose_error"]}


def wait(job: Job) -> dict[str, Any]:
    """Touch ``params["dir"]/<key>`` (the job has started), then sleep ``params["sleep"]`` s."""
    (Path(job.params["dir"]) / job.key).touch()
    time.sleep(float(job.params["sleep"]))
    return {"slept": True}


def stream_or_loop(job: Job) -> dict[str, Any]:
    """:func:`closed_loop` for a job with a ``scenario`` parameter, else :func:`stream`."""
    return closed_loop(job) if "scenario" in job.params else stream(job)


def not_a_dict(job: Job) -> Any:
    """A job function that breaks the contract: it returns a list."""
    return [job.seed]
