"""Alex's distance queries: the profile's simplified shapes against the collision meshes.

    PYTHONPATH=. python benchmarks/alex_distance_queries.py [--repeat N] [--samples N]

Alex (``alex_psyonic_hands``) is loaded twice: with its profile's ``[collision]`` shapes
(finger-link capsules, convex hulls elsewhere: wbqp.model.collision) and with the meshes
(the same profile less that section). For each a few single coal queries are timed at the
spheroid hand-over placement B (ALEX.md section 6; the best of ``--repeat`` runs of a loop,
per query): a finger link against the object's ellipsoid, the closest finger links of the
two hands against each other, palm against palm; then the constraints' whole evaluations
(ObjectClearance of the 10 proximal links, HandClearance of the two hands), and what the
shapes cost in accuracy (over-coverage ``h`` from ``--samples`` surface samples, the
distance of the closest hand pair on both). Times are on a machine shared with other jobs:
compare the rows of one run, not absolute times across runs.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
import warnings
from collections.abc import Callable
from functools import partial
from typing import Any

import coal
import numpy as np

from tests.model.test_grasp_3d import setup
from wbqp.constraints import HandClearance, ObjectClearance
from wbqp.constraints._common import geometry_transform, robot_geometries
from wbqp.model.profile import load_profile
from wbqp.model.robot import Robot


def best_time(function: Callable[[], Any], repeat: int, number: int) -> float:
    """Best of ``repeat`` loops of ``number`` calls, per call (s)."""
    best = float("inf")
    for _ in range(repeat):
        start = time.perf_counter()
        for _ in range(number):
            function()
        best = min(best, (time.perf_counter() - start) / number)
    return best


def load(simplified: bool) -> Robot:
    profile = load_profile("alex_psyonic_hands")
    if not simplified:
        profile = dataclasses.replace(profile, collision_capsules=(), collision_convex=())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        start = time.perf_counter()
        robot = Robot.load("alex_psyonic_hands", profile=profile)
    print(
        f"  load ({'simplified' if simplified else 'meshes'}): {time.perf_counter() - start:.2f} s"
    )
    return robot


def single_queries(robot: Robot, state: Any, object_shape: Any, repeat: int) -> dict[str, float]:
    robot.update(state.q)
    shapes = {g.name: g for g in robot_geometries(robot)}
    request, result = coal.DistanceRequest(), coal.DistanceResult()
    request.enable_signed_distance = True
    object_pose = coal.Transform3s(state.object_rotation, state.object_position)

    def query(a: Any, b: Any) -> Callable[[], float]:
        ta, tb = (geometry_transform(robot, g)[0] for g in (a, b))

        def run() -> float:
            result.clear()
            return float(coal.distance(a.shape, ta, b.shape, tb, request, result))

        return run

    def against_object(a: Any) -> Callable[[], float]:
        ta = geometry_transform(robot, a)[0]

        def run() -> float:
            result.clear()
            return float(coal.distance(a.shape, ta, object_shape, object_pose, request, result))

        return run

    cases = {
        "Left_index_L1 / object ellipsoid": against_object(shapes["Left_index_L1_0"]),
        "Left_ring_L2 / Right_thumb_L2": query(
            shapes["Left_ring_L2_0"], shapes["Right_thumb_L2_0"]
        ),
        "Left_thumb_base / Right_thumb_base": query(
            shapes["Left_thumb_base_0"], shapes["Right_thumb_base_0"]
        ),
    }
    out = {}
    for name, run in cases.items():
        number = 2000 if type(shapes["Left_ring_L2_0"].shape).__name__ == "Capsule" else 50
        out[name] = best_time(run, repeat, number)
        out[name + " (d, mm)"] = run() * 1e3
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--samples", type=int, default=20000)
    args = parser.parse_args()
    rows: dict[str, dict[str, float]] = {}
    for simplified in (True, False):
        robot = load(simplified)
        grasp, state = setup(robot, "spheroid")
        shape = coal.Ellipsoid(0.035, 0.035, 0.060)
        label = "shapes" if simplified else "meshes"
        rows[label] = single_queries(robot, state, shape, args.repeat)
        clearance = ObjectClearance(min_distance=0.0, influence=0.05)
        hands = HandClearance(min_distance=0.003, influence=0.01)
        fresh = state.replace()  # _clearances / _distances: no cache, computed each call
        rows[label]["ObjectClearance, 10 links (one state)"] = best_time(
            partial(clearance._clearances, grasp, fresh), args.repeat, 20
        )
        rows[label]["HandClearance, 13 x 13 pairs (one state)"] = best_time(
            partial(hands._distances, grasp, fresh), args.repeat, 50 if simplified else 5
        )
        closest = hands.smallest(grasp, state.replace())
        rows[label]["closest hand pair (mm)"] = (
            float("nan") if closest is None else closest.distance * 1e3
        )
        if simplified:
            print(f"  over-coverage h (mm), {args.samples} samples:")
            seen: set[int] = set()
            for name, fit in robot.collision_fits.items():
                if id(fit.shape) in seen or not name.startswith(("Left_", "Right_thumb")):
                    continue
                seen.add(id(fit.shape))
                print(
                    f"    {name:24s} {fit.kind:8s} h = {fit.coverage(args.samples) * 1e3:5.2f}"
                    f"  outside = {fit.max_outside():.1e} m  volume / hull = {fit.volume_ratio:.2f}"
                )
    print(f"  {'query':48s} {'shapes':>12s} {'meshes':>12s}")
    for key in rows["shapes"]:
        a, b = rows["shapes"][key], rows["meshes"][key]
        if "mm" in key:
            print(f"  {key:48s} {a:12.3f} {b:12.3f}")
        else:
            print(f"  {key:48s} {a * 1e6:10.1f}us {b * 1e6:10.1f}us  ({b / a:6.1f}x)")


if __name__ == "__main__":
    np.set_printoptions(precision=4)
    main()
