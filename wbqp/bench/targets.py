"""The speed and accuracy targets of the compiled core, read off one benchmark run.

Each target is a ratio or a bound computed from the results of the same run (solvers
interleaved), so that the report says in one table which hold: the hierarchy solve
against DAQP's native hierarchy, the whole stage-1 tick against DAQP's solve of the same
levels, the Alex IK tick against pink's, the tails of the tick, and the cold start. A
target whose inputs the run did not measure (a set left out) reads "-".
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

SOLVER = "hqp-proxqp-warm"
"""The solver the targets are about: the hierarchy with ProxSuite, warm, compiled path."""


@dataclass(frozen=True)
class Target:
    """One line of the table: what, its bound, and how to read it off the results.

    Attributes:
        what: The quantity, in words.
        bound: The target: the value must be at most this.
        value: The measured value from the results, or None when not measured.
        digits: Format of the value.
    """

    what: str
    bound: float
    value: Callable[[dict[str, Any]], float | None]
    digits: str = ".2f"


def _get(data: Any, *keys: str) -> Any:
    for key in keys:
        if not isinstance(data, dict) or key not in data:
            return None
        data = data[key]
    return data


def _ratio(top: Any, bottom: Any) -> float | None:
    if top is None or bottom is None or not bottom:
        return None
    value = float(top) / float(bottom)
    return value if math.isfinite(value) else None  # NaN: nothing measured (no tick solved)


def _set_value(name: str, key: str) -> Callable[[dict[str, Any]], float | None]:
    return lambda r: _get(r, "sets", name, "solvers", SOLVER, key)


def _worst_gap(name: str, key: str = "gap_per_level") -> Callable[[dict[str, Any]], float | None]:
    def value(results: dict[str, Any]) -> float | None:
        gaps = _get(results, "sets", name, "solvers", SOLVER, key)
        finite = [g for g in gaps or [] if g is not None and math.isfinite(g)]
        return max(finite) if finite else None

    return value


def _tick_over_same_tick_daqp(loop: str) -> Callable[[dict[str, Any]], float | None]:
    """The loop's tick over DAQP native's solve of the same ticks' levels (medians)."""

    def value(results: dict[str, Any]) -> float | None:
        tick = _get(results, loop, SOLVER, "tick", "median_us")
        return _ratio(tick, _get(results, loop, SOLVER, "same_tick_reference", "median_us"))

    return value


def _ik_tick_over_pink(results: dict[str, Any]) -> float | None:
    tick = _get(results, "ik_loop", SOLVER, "tick", "median_us")
    return _ratio(tick, _get(results, "ik_loop", "pink", "tick", "median_us"))


def _worst_tail(results: dict[str, Any]) -> float | None:
    """Largest p99 / median of the solver's times over every set and closed loop."""
    tails = []
    for entry in (results.get("sets") or {}).values():
        row = _get(entry, "solvers", SOLVER)
        if row is not None:
            tails.append(_ratio(row.get("p99_us"), row.get("median_us")))
    for loop in ("closed_loop", "ik_loop"):
        tick = _get(results, loop, SOLVER, "tick")
        if tick is not None:
            tails.append(_ratio(tick.get("p99_us"), tick.get("median_us")))
    found = [t for t in tails if t is not None]
    return max(found) if found else None


def _bullet(results: dict[str, Any]) -> float | None:
    return _get(results, "bullet", "wall_per_s")


def _cold_start(results: dict[str, Any]) -> float | None:
    return _get(results, "cold_start", "commands", "run", "median_s")


TARGETS = (
    Target("hierarchy solve / DAQP native, planar `real` set (median)", 1.0,
           _set_value("real", "ratio")),
    Target("hierarchy solve / DAQP native, Alex `ik` set (median)", 1.0,
           _set_value("ik", "ratio")),
    Target("worst level gap, `real` set", 1e-8, _worst_gap("real"), ".1e"),
    Target("worst level gap, `ik` set", 1e-8, _worst_gap("ik"), ".1e"),
    Target("worst level gap the reference did not buy with a higher level, `real` set", 1e-8,
           _worst_gap("real", "unbought_gap_per_level"), ".1e"),
    Target("worst level gap the reference did not buy with a higher level, `ik` set", 1e-8,
           _worst_gap("ik", "unbought_gap_per_level"), ".1e"),
    Target("worst hard-row violation, `real` set", 1e-9,
           _set_value("real", "worst_hard_violation"), ".1e"),
    Target("worst hard-row violation, `ik` set", 1e-9,
           _set_value("ik", "worst_hard_violation"), ".1e"),
    Target("planar stage-1 tick (closed loop) / DAQP native solve of the same ticks' levels "
           "(medians)", 2.0, _tick_over_same_tick_daqp("closed_loop")),
    Target("Alex IK tick (closed loop) / DAQP native solve of the same ticks' levels "
           "(medians)", 2.0, _tick_over_same_tick_daqp("ik_loop")),
    Target("Alex IK tick / pink's IK tick, same closed loop (medians)", 0.5, _ik_tick_over_pink),
    Target("worst p99 / median over every set and closed loop", 3.0, _worst_tail),
    Target("cold start: a fresh `wbqp run object_exchange` of one tick (s, median)", 2.0,
           _cold_start),
    Target("PyBullet exchange, stage 1 every 2 ms: wall s per simulated s", 0.5, _bullet),
)  # fmt: skip
"""The targets of the compiled core (issue 16's acceptance), in report order."""


def evaluate(results: dict[str, Any]) -> list[dict[str, Any]]:
    """``[{"what", "bound", "value", "met"}]`` per target (value and met None: not measured)."""
    rows = []
    for target in TARGETS:
        value = target.value(results)
        met = None if value is None else bool(value <= target.bound)
        rows.append({"what": target.what, "bound": target.bound, "value": value, "met": met})
    return rows


def targets_table(results: dict[str, Any]) -> list[str]:
    """The report's table of :data:`TARGETS` (empty when the run measured none of them)."""
    rows = evaluate(results)
    if all(row["value"] is None for row in rows):
        return []
    lines = [
        f"### Targets of the compiled core ({SOLVER})",
        "",
        "| target | at most | measured | met |",
        "|---|---:|---:|---|",
    ]
    for target, row in zip(TARGETS, rows):
        value = "-" if row["value"] is None else format(row["value"], target.digits)
        met = {None: "-", True: "yes", False: "**no**"}[row["met"]]
        lines.append(f"| {row['what']} | {format(target.bound, target.digits)} | {value} | {met} |")
    same = []
    for loop, label in (("closed_loop", "planar"), ("ik_loop", "Alex IK")):
        tick = _get(results, loop, SOLVER, "tick", "median_us")
        reference = _get(results, loop, SOLVER, "same_tick_reference")
        if tick is not None and reference is not None:
            failed = reference.get("failed", 0)
            same.append(
                f"{label} {tick:.0f} us per tick, DAQP native {reference['median_us']:.0f} us "
                f"on its {reference['solved']} ticks' levels"
                + (f" ({failed} ticks it did not solve left out)" if failed else "")
            )
    if same:
        lines += [
            "",
            "The whole ticks against DAQP native on the same ticks' levels, solved between the "
            "ticks of the loop (medians): " + "; ".join(same) + ".",
        ]
    return [*lines, ""]
