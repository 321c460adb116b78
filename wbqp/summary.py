"""The end-of-run summary: what a run achieved and how close it came to its constraints."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .record import Record

IDEAL_PLANTS = ("kinematic",)
"""Plants that measure neither object motion nor force errors: the object stays at its
reference and the sensed forces are the desired ones (:class:`~wbqp.plants.KinematicPlant`)."""


@dataclass(frozen=True)
class RunSummary:
    """Headline numbers of one run (SI units; margins negative where violated).

    A value that does not apply to the run is NaN (:func:`format_summary` prints ``n/a``).

    Attributes:
        eps_f, eps_m: Smallest residuals while all contacts were active (NaN if never).
        all_contacts: Whether all contacts were active at some tick.
        final_contacts: Indices (0-based) of the contacts active at the end.
        contact_names: The fingertip of each contact (the scenario's ``[[contacts]]``; for a
            record without them, ``contact 1``, ``contact 2``, ...).
        pose_error_m, pose_error_rad: Worst object pose error through any active chain.
        joint_band_margin_rad: Smallest distance to the safe band.
        finger_distance_margin_m: Smallest fingertip distance minus ``d_s``.
        manipulability_ratio: Smallest ``w_i / w_bar``.
        palm_function: Smallest palm function ``F`` (>= 0: outside S).
        link_clearance_m: Smallest finger-link to object distance (NaN without an
            object-clearance constraint).
        tick_median_s, tick_p95_s: Stage-1 wall time per tick.
        removals: Task removals by the paper's supervisor (0 for the hierarchy).
        object_motion_m, object_motion_rad: Largest distance and rotation angle of the
            plant's object from its first recorded pose (NaN on an ideal plant,
            :data:`IDEAL_PLANTS`: its object does not move).
        force_rms_n: Largest per-tip RMS normal-force error ``force - force_ref`` over the
            ticks where that tip is active with a force demand (NaN on an ideal plant, whose
            forces are the desired ones, and when no tip had a demand).
        wall_per_simulated_s: Wall time of the whole run (control and plant) per
            simulated second (< 1: faster than real time; NaN if not recorded).
        held_ticks: Ticks whose references stage 1 held still (a tick it could not solve).
        retried_ticks: Ticks solved only after a cold retry of the hierarchy.
        faults: The injected faults (``meta["faults"]["enabled"]``; empty: none).
        fault_counts: What the faults did (``meta["fault_counts"]``).
    """

    eps_f: float
    eps_m: float
    all_contacts: bool
    final_contacts: tuple[int, ...]
    pose_error_m: float
    pose_error_rad: float
    joint_band_margin_rad: float
    finger_distance_margin_m: float
    manipulability_ratio: float
    palm_function: float
    link_clearance_m: float
    tick_median_s: float
    tick_p95_s: float
    removals: int
    object_motion_m: float
    object_motion_rad: float
    force_rms_n: float
    wall_per_simulated_s: float
    contact_names: tuple[str, ...] = ()
    held_ticks: int = 0
    retried_ticks: int = 0
    faults: tuple[str, ...] = ()
    fault_counts: tuple[tuple[str, int], ...] = ()


def summarize(record: Record) -> RunSummary:
    """Headline numbers of a record."""
    limits = record.meta.get("parameters", {}).get("limits", {})
    active = record["contact_active"]
    every = active.all(axis=1)
    d_s = float(limits.get("finger_safety_distance", 0.0))
    w_bar = float(limits.get("manipulability_threshold_m2", np.nan))
    pose = record["pose_error"]
    events = record.meta.get("solver_events", [])
    measured = record.meta.get("plant") not in IDEAL_PLANTS
    motion_m, motion_rad = object_motion(record["object_pose"]) if measured else (math.nan,) * 2
    return RunSummary(
        eps_f=float(record["eps_f"][every].min()) if every.any() else float("nan"),
        eps_m=float(record["eps_m"][every].min()) if every.any() else float("nan"),
        all_contacts=bool(every.any()),
        final_contacts=tuple(int(i) for i in np.flatnonzero(active[-1])),
        pose_error_m=_extreme(pose[:, :, 0], largest=True),
        pose_error_rad=_extreme(pose[:, :, 1], largest=True),
        joint_band_margin_rad=_extreme(record["joint_band_margin"]),
        finger_distance_margin_m=_extreme(record["finger_distance_min"]) - d_s,
        manipulability_ratio=_extreme(record["manipulability"]) / w_bar,
        palm_function=_extreme(record["palm_sigma"]),
        link_clearance_m=_extreme(record["link_clearance_min"]),
        tick_median_s=float(np.median(record["tick_time"])),
        tick_p95_s=float(np.percentile(record["tick_time"], 95)),
        removals=sum(1 for _, text in events if " removed " in str(text)),
        object_motion_m=motion_m,
        object_motion_rad=motion_rad,
        force_rms_n=_force_rms(record) if measured else math.nan,
        wall_per_simulated_s=float(record.meta.get("wall_time", np.nan))
        / max(float(record["t"][-1]), 1e-12),
        contact_names=_contact_names(record, active.shape[1]),
        held_ticks=sum(1 for _, text in events if str(text).startswith("held")),
        retried_ticks=sum(1 for _, text in events if str(text).startswith("retried cold")),
        faults=tuple(record.meta.get("faults", {}).get("enabled", ())),
        fault_counts=tuple(sorted(record.meta.get("fault_counts", {}).items())),
    )


def _contact_names(record: Record, n: int) -> tuple[str, ...]:
    """The fingertip of each of the record's ``n`` contacts, from the scenario's contacts."""
    contacts = record.meta.get("parameters", {}).get("contacts")
    if isinstance(contacts, list) and len(contacts) == n:
        if all(isinstance(c, dict) and isinstance(c.get("tip"), str) for c in contacts):
            return tuple(c["tip"] for c in contacts)
    return tuple(f"contact {i + 1}" for i in range(n))


def _extreme(values: np.ndarray, largest: bool = False) -> float:
    """Smallest (or largest) entry, NaN ("does not apply") ignored; NaN if there is none.

    A run without contacts has only NaN pose errors, a stack without palm tasks no palm
    column: their rows of the summary are ``n/a``, not an error.
    """
    known = np.asarray(values, dtype=float)
    known = known[~np.isnan(known)]
    if known.size == 0:
        return math.nan
    return float(known.max() if largest else known.min())


def object_motion(pose: np.ndarray) -> tuple[float, float]:
    """Largest distance (m) and rotation angle (rad) of poses ``(T, 7)`` from the first.

    The angle between unit quaternions ``q_0`` and ``q`` is ``2 acos(|q_0 . q|)``.
    """
    distance = np.linalg.norm(pose[:, :3] - pose[0, :3], axis=1).max()
    cos_half = np.clip(np.abs(pose[:, 3:] @ pose[0, 3:]), 0.0, 1.0)
    return float(distance), float(2.0 * np.arccos(cos_half).max())


def _force_rms(record: Record) -> float:
    error = record["force"] - record["force_ref"]
    demanded = record["contact_active"] & (record["force_ref"] > 0.0)
    rms = [
        np.sqrt(np.mean(error[demanded[:, i], i] ** 2))
        for i in range(error.shape[1])
        if demanded[:, i].any()
    ]
    return float(max(rms, default=np.nan))


def _shown(*values: tuple[float, str]) -> str:
    """``value unit`` pairs joined by commas (``.3g``), or ``n/a`` if any value is NaN."""
    if any(math.isnan(v) for v, _ in values):
        return "n/a"
    return ", ".join(f"{v:.3g}{' ' + unit if unit else ''}" for v, unit in values)


def format_summary(summary: RunSummary, title: str) -> str:
    """A small text table of a summary; a value that does not apply to the run is ``n/a``."""
    s = summary
    n = len(s.contact_names)

    def name(i: int) -> str:
        return s.contact_names[i] if i < n else f"contact {i + 1}"

    tick_ms = (s.tick_median_s * 1e3, s.tick_p95_s * 1e3)
    tick = "n/a" if math.isnan(sum(tick_ms)) else f"{tick_ms[0]:.3g} / {tick_ms[1]:.3g} ms"
    rows = [
        (f"force closure eps_f ({n} contacts, min)", _shown((s.eps_f, ""))),
        (f"force closure eps_m ({n} contacts, min, m^2)", _shown((s.eps_m, ""))),
        ("contacts active at the end", ", ".join(map(name, s.final_contacts)) or "none"),
        ("worst object pose error", _shown((s.pose_error_m, "m"), (s.pose_error_rad, "rad"))),
        ("joint band margin (min)", _shown((np.degrees(s.joint_band_margin_rad), "deg"))),
        ("fingertip distance - d_s (min)", _shown((s.finger_distance_margin_m * 1e3, "mm"))),
        ("manipulability / w_bar (min)", _shown((s.manipulability_ratio, ""))),
        ("palm function F (min, >= 0 outside S)", _shown((s.palm_function, ""))),
        ("finger link clearance (min)", _shown((s.link_clearance_m * 1e3, "mm"))),
        ("stage-1 tick median / p95", tick),
        ("task removals (supervisor)", str(s.removals)),
        (
            "object motion (max)",
            _shown((s.object_motion_m * 1e3, "mm"), (s.object_motion_rad, "rad")),
        ),
        ("normal-force error RMS (worst tip)", _shown((s.force_rms_n, "N"))),
        ("wall time per simulated s", _shown((s.wall_per_simulated_s, "s"))),
        ("ticks held / retried (stage 1)", f"{s.held_ticks} / {s.retried_ticks}"),
    ]
    if s.faults:
        counts = ", ".join(f"{name} {count}" for name, count in s.fault_counts)
        rows.append(("faults injected", ", ".join(s.faults) + (f" ({counts})" if counts else "")))
    width = max(len(r[0]) for r in rows)
    lines = [title, "-" * len(title)]
    lines += [f"{name:<{width}}  {value}" for name, value in rows]
    return "\n".join(lines)
