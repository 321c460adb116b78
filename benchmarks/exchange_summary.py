"""Run scenarios with both solvers and print the README's comparison table.

    PYTHONPATH=. python benchmarks/exchange_summary.py [--plots DIR] [SCENARIO ...]

The scenarios default to the two planar exchanges (the README's first table); the 3-D table
is ``alex_bimanual_hold alex_hand_over``.

One closed-loop run per (scenario, solver) on the ideal plant; the numbers are those of
``wbqp run`` (:func:`wbqp.summary.summarize`). With ``--plots`` the paper's figures of each
scenario are written with HQP and projection overlaid.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from wbqp.control import Controller
from wbqp.plants import KinematicPlant
from wbqp.plots import plot_paper_figures
from wbqp.scenario import load_scenario
from wbqp.simulation import simulate
from wbqp.summary import summarize

ROWS = (
    ("eps_f at force closure", lambda s: f"{s.eps_f:.1e}"),
    ("eps_m at force closure (m^2)", lambda s: f"{s.eps_m:.1e}"),
    ("tips holding at the end", lambda s: ", ".join(_tip(s, i) for i in s.final_contacts)),
    (
        "worst pose error (mm / mrad)",
        lambda s: f"{s.pose_error_m * 1e3:.3f} / {s.pose_error_rad * 1e3:.3f}",
    ),
    ("joint band margin (deg)", lambda s: f"{np.degrees(s.joint_band_margin_rad):.2f}"),
    ("fingertip distance - d_s (mm)", lambda s: f"{s.finger_distance_margin_m * 1e3:.3f}"),
    ("min w / w_bar", lambda s: f"{s.manipulability_ratio:.3f}"),
    ("min palm function F", lambda s: f"{s.palm_function:.2f}"),
    ("min finger-link clearance (mm)", lambda s: f"{s.link_clearance_m * 1e3:.2f}"),
    ("task removals", lambda s: str(s.removals)),
    (
        "stage-1 tick median / p95 (ms)",
        lambda s: f"{s.tick_median_s * 1e3:.2f} / {s.tick_p95_s * 1e3:.2f}",
    ),
)


def _tip(summary: object, i: int) -> str:
    """A contact by its tip's short name (``tip_3``: 3, ``Left_thumb_anchor``: L thumb)."""
    names = getattr(summary, "contact_names", ())
    if i >= len(names) or names[i].startswith("tip_"):
        return str(i + 1)
    side, finger = names[i].split("_")[:2]
    return f"{side[0]} {finger}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plots", type=Path, help="write the overlaid figures here")
    parser.add_argument(
        "scenarios", nargs="*", default=["object_exchange", "object_exchange_tight"]
    )
    args = parser.parse_args()
    columns, summaries = [], []
    for name in args.scenarios:
        scenario = load_scenario(name)
        records = []
        for solver in ("hqp", "projection"):
            controller = Controller.from_scenario(scenario, solver=solver)
            record = simulate(scenario, controller, KinematicPlant(scenario), progress=False)
            records.append(record)
            columns.append(f"{name} {solver}")
            summaries.append(summarize(record))
        if args.plots:
            plot_paper_figures(records, args.plots / name)
    print("| | " + " | ".join(columns) + " |")
    print("|---" * (len(columns) + 1) + "|")
    for title, cell in ROWS:
        print(f"| {title} | " + " | ".join(cell(s) for s in summaries) + " |")


if __name__ == "__main__":
    main()
