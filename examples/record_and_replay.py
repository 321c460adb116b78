"""Record a run, save it, load it back and replay it in the browser (one HTML file).

The record holds one row per control tick (joint positions, object pose, contacts, forces,
residuals, solver status ...; the format is in the README, "The run record"). Saved as
``.npz``, it loads without pickle; ``wbqp.viewer.export_html`` turns it into one
self-contained page (Meshcat's JavaScript inlined, the whole run as an animation) that opens
from ``file://`` with no server and no network. ``wbqp.viewer.replay(path)`` plays the same
record on a live Meshcat server on 127.0.0.1 instead.

Run: python examples/record_and_replay.py [OUT_DIR]   (default: the current directory)
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

import wbqp
from wbqp.viewer import export_html


def main(out_dir: Path = Path("."), duration: float = 0.2) -> tuple[Path, Path]:
    """Simulate ``duration`` s of the exchange; write the record and its page; return both."""
    scenario = wbqp.load_scenario("object_exchange")
    controller = wbqp.Controller.from_scenario(scenario)
    plant = wbqp.plants.KinematicPlant(scenario)
    record = wbqp.simulate(scenario, controller, plant, duration=duration, progress=False)
    saved = record.save(out_dir / "exchange.npz")

    loaded = wbqp.Record.load(saved)  # what a later session (or `wbqp replay`) reads
    same = all(np.array_equal(loaded[k], record[k], equal_nan=True) for k in ("q", "force"))
    print(f"record: {len(loaded)} ticks, {len(loaded.keys())} fields -> {saved}")
    print(f"loaded back identical (q, force): {same}; meta: solver {loaded.meta['solver']}")

    page = export_html(loaded, out_dir / "exchange.html")
    print(f"replay page: {page} ({page.stat().st_size / 1e6:.1f} MB), open it in a browser")
    return saved, page


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("."))
