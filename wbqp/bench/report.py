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

from .metrics import (
    DECIDING_TOLERANCE,
    FEASIBILITY_TOLERANCE,
    GAP_TOLERANCE,
    ROUND_OFF,
    SHIFT_US,
)
from .solvers import REFERENCE
from .targets import targets_table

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
    lines += targets_table(results)
    lines += _scenario_headline(results)
    lines += _definitions()
    for entry in results["sets"].values():
        lines += _set_table(entry)
    if results.get("closed_loop"):
        lines += _closed_loop_table(results["closed_loop"], results)
        lines += _split_table(results["closed_loop"])
    if results.get("ik_loop"):
        lines += _ik_loop_table(results["ik_loop"])
    if results.get("cold_start"):
        lines += _cold_start_table(results["cold_start"])
    if results.get("bullet"):
        lines += _bullet_table(results["bullet"])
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
    for key, why in results.get("skipped", {}).items():
        lines.append(f"- Skipped set `{key}`: {why}.")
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
        "the solver's favour (the reference's tolerance left a level above its optimum). "
        "A gap the reference bought: below a level where the reference was worse by more "
        f"than {ROUND_OFF:g} (but not by enough to decide); the targets table also gives the "
        "worst gap the reference did not buy.",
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
    lines += ["", f"Set: {info}.", ""]
    if entry.get("level_sizes"):
        lines += _sizes_table(entry["level_sizes"])
    if len(entry.get("phase_sizes", {})) > 1:
        lines += _phase_sizes_table(entry["phase_sizes"])
    if entry.get("timing"):
        lines += _timing_table(entry["timing"])
    return lines


def _span(values: list[int] | None) -> str:
    """``"lo-hi"``, or ``"v"`` when both are equal."""
    if not values:
        return "-"
    lo, hi = values
    return f"{lo}" if lo == hi else f"{lo}-{hi}"


def _sizes_table(sizes: list[dict[str, Any]]) -> list[str]:
    lines = [
        "| level | problems | columns | rows | equalities | inequalities |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for s in sizes:
        lines.append(
            f"| {s['level']} | {s['problems']} | {_span(s.get('columns'))} "
            f"| {_span(s.get('rows'))} | {_span(s.get('equalities'))} "
            f"| {_span(s.get('inequalities'))} |"
        )
    return [
        *lines,
        "",
        "Sizes over the captured problems (min-max; a level absent from a problem is not "
        "counted there): columns = variables (q~ = [q; eta]: the joints and the free contact "
        "coordinates), equalities = rows with lower = upper; hard rows: every constraint's "
        "rows, one level.",
        "",
    ]


def _phase_sizes_table(by_phase: dict[str, list[dict[str, Any]]]) -> list[str]:
    labels = [s["level"] for s in next(iter(by_phase.values()))]
    lines = [
        "| phase | problems | columns | " + " | ".join(f"{label} rows" for label in labels) + " |",
        "|---|---:|---:|" + "---:|" * len(labels),
    ]
    for phase, sizes in by_phase.items():
        hard = sizes[-1]
        cells = " | ".join(_span(s.get("rows")) for s in sizes)
        lines.append(f"| {phase} | {hard['problems']} | {_span(hard.get('columns'))} | {cells} |")
    return [*lines, "", "Rows per level in each phase (min-max; -: the level is off there).", ""]


def _timing_table(timing: dict[str, Any]) -> list[str]:
    lines = [
        "| stage 1 | ticks run | timed | held | tick median us | p95 us | p99 us "
        "| kinematics+rows median us (share) | solve median us (share) "
        "| rest median us (share) | stopped |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for solver, r in timing.items():
        t, split = r["tick"], r.get("split", {})

        def part(name: str, split: dict[str, Any] = split) -> str:
            v = split.get(name)
            return "-" if v is None else f"{v['median_us']:.0f} ({_pct(v['share'])})"

        stopped = r.get("stopped")
        why = "-" if not stopped else f"t = {stopped['time']:.3f} s: {stopped['type']}"
        lines.append(
            f"| {solver} | {r['ticks']} | {r['timed']} | {r['held']} "
            f"| {_f(t['median_us'], '.0f')} | {_f(t['p95_us'], '.0f')} "
            f"| {_f(t['p99_us'], '.0f')} | {part('kinematics+rows')} | {part('solve')} "
            f"| {part('rest')} | {why} |"
        )
    return [
        *lines,
        "",
        *_phase_timing_lines(timing),
        "Stage-1 tick on the ideal plant, both solvers run one after the other in this unit "
        "(hqp: ProxSuite, warm; projection: the paper's law with its supervisor): "
        "time.perf_counter around Controller.step (the phase script runs before it, "
        "untimed); the HQP run's captured ticks are not timed. kinematics+rows: "
        "`TaskStack.solver_levels` (hqp) or the stack's main rows, group tasks and "
        "constraint costs (projection); solve: `HierarchySolver.solve` (hqp) or the "
        "augmented projection (projection); rest: the tick minus both (integration, "
        "diagnostics, contact rebasing). Share: of the summed tick time. Held: ticks the "
        "controller could not solve (references held); stopped: the failure that ended the "
        "run early.",
        "",
    ]


def _phase_timing_lines(timing: dict[str, Any]) -> list[str]:
    """Tick median and p95 (us) of each solver in each phase (only with several phases)."""
    phases = list(dict.fromkeys(p for r in timing.values() for p in r.get("by_phase", {})))
    if len(phases) < 2:
        return []
    head = " | ".join(f"{solver} ticks | {solver} median us | {solver} p95 us" for solver in timing)
    lines = [f"| phase | {head} |", "|---|" + "---:|" * (3 * len(timing))]
    for phase in phases:
        cells = []
        for r in timing.values():
            v = r.get("by_phase", {}).get(phase)
            if v is None:
                cells += ["0", "-", "-"]
            else:
                cells += [str(v["timed"]), _f(v["median_us"], ".0f"), _f(v["p95_us"], ".0f")]
        lines.append(f"| {phase} | {' | '.join(cells)} |")
    return [*lines, ""]


def _scenario_headline(results: dict[str, Any]) -> list[str]:
    """Stage-1 tick of both solvers on every scenario set, with its split."""
    entries = [e for e in results["sets"].values() if e.get("timing")]
    if not entries:
        return []
    lines = [
        "### Stage-1 tick on the 3-D scenarios (ideal plant)",
        "",
        "| scenario | stage 1 | ticks | tick median ms | p95 ms | kinematics+rows ms "
        "| solve ms | rest ms | levels (rows) | columns |",
        "|---|---|---:|---:|---:|---:|---:|---:|---|---:|",
    ]
    for entry in entries:
        sizes = {s["level"]: s for s in entry.get("level_sizes", [])}
        levels = ", ".join(
            f"{label} {_span(sizes.get(label, {}).get('rows'))}"
            for label in [*entry["level_labels"], "hard rows"]
            if sizes.get(label, {}).get("problems")
        )
        columns = _span(sizes.get("hard rows", {}).get("columns"))
        for solver, r in entry["timing"].items():
            t, split = r["tick"], r.get("split", {})
            parts = [
                _f(split[name]["median_us"] / 1e3, ".3f") if name in split else "-"
                for name in ("kinematics+rows", "solve", "rest")
            ]
            lines.append(
                f"| {entry['info']['scenario']} | {solver} | {r['timed']} "
                f"| {_f(t['median_us'] / 1e3, '.3f')} | {_f(t['p95_us'] / 1e3, '.3f')} "
                f"| {' | '.join(parts)} | {levels} | {columns} |"
            )
    return [*lines, "", "Split medians: each part's own median (they need not add up).", ""]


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
        "Joint-limit violation: largest excursion of q outside the URDF limits. Final q: "
        "the same bits in every run, except for the solvers that return ProxSuite's own "
        "iterate (weighted-proxqp, pink): ProxSuite's answer depends on the heap addresses "
        "of its buffers (identical inputs give two bit patterns in one process), and a "
        "closed loop carries the difference on.",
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
            "and constraint's rows, the Levels), or for the projection law the stack's main "
            "rows, group tasks and constraint costs; solve: `HierarchySolver.solve`, or the "
            "augmented projection (`compute`, and the supervisor's projectors); rest: the "
            "tick minus both (diagnostics, state update). "
            "`benchmarks/tick_profile.py --profile` splits it further.",
            "",
        ]
    return lines


COLD_START_ROWS = (
    ("interpreter", "`python -c pass`: the interpreter alone"),
    ("imports", '`python -c "import wbqp.control, wbqp.simulation"`: and the imports'),
    ("run", "`python -m wbqp run {scenario} --duration {dt} --quiet`: one whole tick"),
)


def _cold_start_table(entry: dict[str, Any]) -> list[str]:
    """The cold start of ``wbqp run`` (:func:`~wbqp.bench.cold_start.measure_cold_start`)."""
    lines = [
        f"### Cold start: a fresh `wbqp run {entry['scenario']}` process to its first tick",
        "",
        "| process | median s | min s | max s |",
        "|---|---:|---:|---:|",
    ]
    for label, text in COLD_START_ROWS:
        c = entry["commands"][label]
        what = text.format(scenario=entry["scenario"], dt=entry["dt"])
        lines.append(f"| {what} | {c['median_s']:.2f} | {c['min_s']:.2f} | {c['max_s']:.2f} |")
    cache = (
        "the kernels' cache was warm"
        if entry["cache_was_warm"]
        else "the kernels' cache was cold: that first run compiled them"
    )
    return [
        *lines,
        "",
        f"{entry['runs']} fresh processes per row, interleaved, each timed from the parent "
        "(spawn to exit: the interpreter, the imports, loading the compiled kernels from "
        "their cache, building the model, the stack and the solver, the tick, the summary "
        f"and the exit). One untimed run went first ({entry['first_run_s']:.2f} s; {cache}).",
        "",
    ]


def _bullet_table(entry: dict[str, Any]) -> list[str]:
    """The PyBullet run (:func:`~wbqp.bench.bullet_loop.bullet_loop`): time and its split."""
    from .bullet_loop import PARTS

    period = 1e3 * entry["stage1_period"]
    outcome = "completes" if entry["error"] is None else entry["error"]
    split = ", ".join(f"{entry['per_tick_ms'][part]:.3f}" for part in PARTS)
    return [
        f"### PyBullet: {entry['scenario']} with stage 1 every {period:g} ms, "
        f"{entry['substeps']} physics step(s) per tick",
        "",
        "| simulated s | outcome | wall s per simulated s | per stage-1 tick (ms): "
        f"{', '.join(PARTS)} | PyBullet alone, the same steps with no torque (s per "
        "simulated s) |",
        "|---:|---|---:|---|---:|",
        f"| {entry['simulated_s']:.2f} | {outcome} | {entry['wall_per_s']:.2f} | {split} "
        f"| {_f(entry['bare_per_s'], '.3f')} |",
        "",
        "One run as `wbqp run SCENARIO --plant bullet` runs it, every part of the loop timed "
        "(`wbqp.bench.bullet_loop.PARTS`): stage 1 (`Controller.step`), stage 2 (at every "
        "physics step), the physics (the plant's steps, sensing, sync, measurement), the "
        "record row, the phase supervisor, the object feedback, the rest of the loop.",
        "",
    ]
