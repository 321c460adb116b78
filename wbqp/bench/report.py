"""``REPORT.md`` (header, headline, one table per test set) and ``results.json``."""

from __future__ import annotations

import importlib.metadata
import json
import math
import os
import platform
import time
from pathlib import Path
from typing import Any

from .metrics import DECIDING_TOLERANCE, FEASIBILITY_TOLERANCE, GAP_TOLERANCE, SHIFT_US
from .solvers import REFERENCE

PACKAGES = (
    "wbqp",
    "numpy",
    "numba",
    "scipy",
    "pin",
    "proxsuite",
    "daqp",
    "qpsolvers",
    "quadprog",
    "piqp",
    "osqp",
    "clarabel",
)
HEADLINE = (
    "hqp-proxqp-warm",
    "hqp-proxqp-pure",
    "hqp-proxqp-cold",
    "projection",
    "weighted-proxqp",
    "weighted-daqp",
)


def cpu_name() -> str:
    """The CPU model (``/proc/cpuinfo``), else ``platform.processor()``."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def environment() -> dict[str, Any]:
    """Date, CPU, cores, load average and package versions."""
    versions = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            continue
    load = os.getloadavg() if hasattr(os, "getloadavg") else (math.nan,) * 3
    return {
        "date": time.strftime("%Y-%m-%d %H:%M %Z"),
        "cpu": cpu_name(),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "load_average_start": [round(x, 2) for x in load],
        "versions": versions,
    }


def _clean(value: Any) -> Any:
    """JSON-safe copy: NaN/inf become ``None``, floats keep 4 significant digits."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, float):
        return float(f"{value:.4g}") if math.isfinite(value) else None
    return value


def write_report(results: dict[str, Any], out_dir: str | Path) -> tuple[Path, Path]:
    """Write ``REPORT.md`` and ``results.json`` into ``out_dir`` (created); returns both."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    report, data = out / "REPORT.md", out / "results.json"
    report.write_text(markdown(results))
    data.write_text(json.dumps(_clean(results), indent=1) + "\n")
    return report, data


def _f(value: Any, spec: str = ".3g") -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return format(value, spec)


def _pct(value: Any) -> str:
    return "-" if value is None or not math.isfinite(value) else f"{100 * value:.0f} %"


def markdown(results: dict[str, Any]) -> str:
    """The report's text."""
    env, config = results["environment"], results["config"]
    versions = ", ".join(f"{k} {v}" for k, v in env["versions"].items())
    lines = [
        "# wbqp benchmark report",
        "",
        f"- Date: {env['date']}; configuration `{config['name']}`; "
        f"wall time {results['wall_time_s']:.0f} s.",
        f"- CPU: {env['cpu']} ({env['machine']}); load average at start "
        f"{', '.join(str(x) for x in env['load_average_start'])} (shared machine: compare "
        "ratios within this run, not absolute times across runs).",
        f"- Versions: {versions}.",
        *_campaign_lines(results),
        "",
    ]
    lines += _headline(results)
    lines += _definitions()
    for entry in results["sets"].values():
        lines += _set_table(entry)
    if results.get("closed_loop"):
        lines += _closed_loop_table(results["closed_loop"], results)
        lines += _split_table(results["closed_loop"])
    if results.get("ik_loop"):
        lines += _ik_loop_table(results["ik_loop"])
    return "\n".join(lines) + "\n"


def _campaign_lines(results: dict[str, Any]) -> list[str]:
    """Where the units ran (concurrently or not), and the units that failed."""
    lines = []
    campaign = results.get("campaign")
    if campaign is not None:
        if campaign["concurrent"]:
            lines.append(
                f"- Timings taken concurrently: units ran {campaign['description']}, "
                "sharing the cores: absolute times are inflated; ratios within a set "
                "(solvers interleaved problem by problem) stay comparable."
            )
        else:
            lines.append(
                f"- Timings: units (a test set, a closed-loop run) ran {campaign['description']}."
            )
    for key, error in results.get("failed", {}).items():
        lines.append(f"- **Failed unit** `{key}`: {error}")
    return lines


def _headline(results: dict[str, Any]) -> list[str]:
    real = results["sets"].get("real", {}).get("solvers", {})
    loop = results.get("closed_loop", {})
    if not real and not loop:
        return []
    names = [n for n in (*HEADLINE, REFERENCE) if n in real or n in loop]
    lines = [
        "## Headline",
        "",
        "### Stage-1 cost of each redundancy resolution on the object exchange",
        "",
        "| solver | closed-loop tick median (ms) | real set: solve median (us) "
        "| real set: ratio to DAQP native | real set: worst level gap "
        "| real set: worst hard violation |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for name in names:
        r, c = real.get(name, {}), loop.get(name, {})
        tick = c.get("tick", {}).get("median_us")
        gaps = [g for g in r.get("gap_per_level", []) if g is not None and math.isfinite(g)]
        lines.append(
            f"| {name} | {_f(tick / 1e3 if tick is not None else None, '.3f')} "
            f"| {_f(r.get('median_us'), '.0f')} | {_f(r.get('ratio'), '.2f')} "
            f"| {_f(max(gaps) if gaps else None, '.1e')} "
            f"| {_f(r.get('worst_hard_violation'), '.1e')} |"
        )
    return [*lines, ""]


def _definitions() -> list[str]:
    return [
        "## How to read the tables",
        "",
        "- Reference: DAQP's native hierarchical mode with one residual variable per level "
        "row (exact lexicographic least squares; only its `daqp.solve` call is timed, the "
        "array building is not).",
        "- success: a finite x was returned; feasible: and every hard row holds to "
        f"{FEASIBILITY_TOLERANCE:g}. The projection law has no hard rows: its feasibility "
        "and hard violation show how far its constraint costs keep it from them.",
        "- gap of level k: (v_k - v_k_ref) / max(1, v_k_ref), v_k the level's violation norm "
        "at x, compared lexicographically: the first level with |gap| > "
        f"{DECIDING_TOLERANCE:g} decides a problem and the levels below it are not compared "
        "there; each column is the worst positive gap over the problems; exact: share of "
        f"problems with every compared gap <= {GAP_TOLERANCE:g}; better: share decided in "
        "the solver's favour (the reference's tolerance left a level above its optimum).",
        "- Times: time.perf_counter around the call (us); p95/p99 percentiles; sgm: shifted "
        f"geometric mean exp(mean(log(t + s))) - s with s = {SHIFT_US:g} us (qpbenchmark); "
        "ratio: median / reference median, solvers interleaved problem by problem.",
        "- Warm: QP objects kept and warm-started tick to tick (the problems of a set are "
        "solved in stream order); cold: rebuilt every solve.",
        "- Weighted QP: one QP, level k weighted 1e4 * 100^-k, hard rows kept hard, one "
        "slack per inequality row.",
        "",
    ]


def _set_table(entry: dict[str, Any]) -> list[str]:
    labels = entry["level_labels"]
    head = " | ".join(f"gap {label}" for label in labels)
    lines = [
        f"### {entry['title']}",
        "",
        f"| solver | success | feasible | exact | better | {head} | worst hard violation "
        "| median us | p95 us | p99 us | sgm us | ratio |",
        "|---|---:|---:|---:|---:|" + "---:|" * len(labels) + "---:|---:|---:|---:|---:|---:|",
    ]
    for name, r in entry["solvers"].items():
        gaps = r.get("gap_per_level", [math.nan] * len(labels))
        cells = " | ".join(_f(g, ".1e") for g in gaps)
        lines.append(
            f"| {name} | {_pct(r['success_rate'])} | {_pct(r['feasible_rate'])} "
            f"| {_pct(r.get('exact_rate', math.nan))} | {_pct(r.get('better_rate', math.nan))} "
            f"| {cells} "
            f"| {_f(r['worst_hard_violation'], '.1e')} | {_f(r['median_us'], '.0f')} "
            f"| {_f(r['p95_us'], '.0f')} | {_f(r['p99_us'], '.0f')} | {_f(r['sgm_us'], '.0f')} "
            f"| {_f(r.get('ratio'), '.2f')} |"
        )
    info = ", ".join(f"{k}: {v}" for k, v in entry["info"].items())
    return [*lines, "", f"Set: {info}.", ""]


def _closed_loop_table(loop: dict[str, Any], results: dict[str, Any]) -> list[str]:
    lines = [
        f"### Closed loop: {results['closed_loop_title']}",
        "",
        "| solver | ticks | worst pose error (mm / mrad) | joint band margin (deg) "
        "| finger distance margin (mm) | link clearance margin (mm) | violated ticks "
        "| eps_f / eps_m (min) | largest qdot jump (rad/s) | tick median ms | p95 ms "
        "| p99 ms | sgm ms |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, r in loop.items():
        if not r.get("completed"):
            lines.append(f"| {name} | failed: {r.get('error', '?')} |" + " |" * 11)
            continue
        t = r["tick"]
        lines.append(
            f"| {name} | {r['ticks']} | {_f(r['pose_error_m'] * 1e3, '.2g')} / "
            f"{_f(r['pose_error_rad'] * 1e3, '.2g')} "
            f"| {_f(math.degrees(r['joint_band_margin_rad']), '.3g')} "
            f"| {_f(r['finger_distance_margin_m'] * 1e3, '.3g')} "
            f"| {_f(r['link_clearance_margin_m'] * 1e3, '.3g')} | {r['violated_ticks']} "
            f"| {_f(r['eps_f_min'], '.2g')} / {_f(r['eps_m_min'], '.2g')} "
            f"| {_f(r['qdot_jump_max_rad_s'], '.3g')} | {_f(t['median_us'] / 1e3, '.3f')} "
            f"| {_f(t['p95_us'] / 1e3, '.3f')} | {_f(t['p99_us'] / 1e3, '.3f')} "
            f"| {_f(t['sgm_us'] / 1e3, '.3f')} |"
        )
    return [
        *lines,
        "",
        "Margins: smallest over the run, negative where a constraint was violated; violated "
        "ticks: ticks with any negative margin; eps_f / eps_m: smallest force-closure residuals "
        "while all four contacts were active (the residual tasks' errors); qdot jump: largest "
        "|qdot_d[k] - qdot_d[k-1]| over joints and ticks (phase switches included); "
        "tick: the whole Controller.step.",
        "",
    ]


def _ik_loop_table(loop: dict[str, Any]) -> list[str]:
    lines = [
        "### Closed loop: Alex fingertip IK (39 joints, 3 levels, joint limits hard)",
        "",
        "| solver | ticks | held | retried | fallback | level-1 residual max "
        "| joint-limit violation max (rad) | tick median us | p95 us | p99 us | p99 / median "
        "| final q (sha256) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for name, r in loop.items():
        if "error" in r:
            lines.append(f"| {name} | failed: {r['error']} |" + " |" * 10)
            continue
        t = r["tick"]
        lines.append(
            f"| {name} | {r['ticks']} | {r['held']} | {r['retried']} | {r['fallback']} "
            f"| {_f(r['level1_residual_max'], '.1e')} "
            f"| {_f(r['joint_limit_violation_max'], '.1e')} | {_f(t['median_us'], '.0f')} "
            f"| {_f(t['p95_us'], '.0f')} | {_f(t['p99_us'], '.0f')} "
            f"| {_f(r['p99_over_median'], '.2f')} | `{r['q_sha256']}` |"
        )
    return [
        *lines,
        "",
        "Each solver drives the problem from q0 with the same targets (its own trajectory). "
        "Tick: the whole Controller.step (kinematics, rows, solve, integration); for pink its "
        "solve_ik call (its kinematics, tasks and QP). Level-1 residual: |A_1 qdot - b_1| at "
        "the command, worst over the run (level 1 can always be met here; the pushed level-2 "
        "target conflicts with it, and the weighted solvers trade one for the other). "
        "Joint-limit violation: largest excursion of q outside the URDF limits.",
        "",
    ]


def _split_table(loop: dict[str, Any]) -> list[str]:
    lines: list[str] = []
    for name, r in loop.items():
        split = r.get("split")
        if not split:
            continue
        lines += [
            f"### Where a stage-1 tick goes ({name}, closed loop)",
            "",
            "| part | median us | share of total time |",
            "|---|---:|---:|",
        ]
        for part, v in split.items():
            lines.append(f"| {part} | {v['median_us']:.0f} | {_pct(v['share'])} |")
        lines += [
            "",
            "kinematics+rows: `TaskStack.solver_levels` (Pinocchio kinematics, every task's "
            "and constraint's rows, the Levels); hierarchy solve: `HierarchySolver.solve`; "
            "rest: Controller.step minus both (diagnostics, integration, state update). "
            "`benchmarks/tick_profile.py --profile` splits it further.",
            "",
        ]
    return lines
