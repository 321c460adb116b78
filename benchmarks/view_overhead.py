"""Measure how much ``wbqp run --view`` slows the control loop (not a test: run it by hand).

    PYTHONPATH=. python benchmarks/view_overhead.py [--duration 1.0] [--repeats 3]

Runs the bundled object exchange on the kinematic plant with and without a live viewer
(alternating, so that machine load affects both alike) and prints the wall time per run
and the slowdown of the median. No browser needs to be connected: the server still
receives every frame.
"""

from __future__ import annotations

import argparse
import statistics
import time

from wbqp.control import Controller
from wbqp.plants import KinematicPlant
from wbqp.scenario import load_scenario
from wbqp.simulation import simulate
from wbqp.viewer import Viewer


def one_run(duration: float, view: bool, rate_hz: float = 30.0) -> tuple[float, int]:
    scenario = load_scenario("object_exchange")
    controller = Controller.from_scenario(scenario)
    plant = KinematicPlant(scenario)
    viewer = (
        Viewer(scenario["robot"]["name"], scenario.data, rate_hz=rate_hz, quiet=True)
        if view
        else None
    )
    start = time.perf_counter()
    simulate(
        scenario,
        controller,
        plant,
        duration,
        progress=False,
        on_record=viewer.on_record() if viewer else None,
    )
    elapsed = time.perf_counter() - start
    frames = viewer.frames_sent if viewer else 0
    if viewer:
        viewer.close()
    return elapsed, frames


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--duration", type=float, default=1.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--rate", type=float, default=30.0, help="display rate (Hz)")
    args = parser.parse_args()
    plain, viewed = [], []
    for _ in range(args.repeats):
        plain.append(one_run(args.duration, False)[0])
        elapsed, frames = one_run(args.duration, True, args.rate)
        viewed.append(elapsed)
        print(
            f"without view {plain[-1]:.2f} s, with view {elapsed:.2f} s "
            f"({frames} frames, {frames / elapsed:.0f} fps)"
        )
    base, live = statistics.median(plain), statistics.median(viewed)
    print(f"median: {base:.2f} s -> {live:.2f} s: slowdown {100 * (live / base - 1):+.1f} %")


if __name__ == "__main__":
    main()
