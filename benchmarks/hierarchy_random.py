"""Random strict hierarchies in a control-loop stream: HierarchySolver vs DAQP's native mode.

Usage: PYTHONPATH=. python benchmarks/hierarchy_random.py [--quick] [--out DIR]
       [--report benchmarks/hierarchy_random.md]

For n = 22 and n = 90 (5 levels incl. a one-sided inequality level, a hard box) it solves
a stream of slowly changing problems with HierarchySolver (ProxSuite warm and cold, and
every installed qpsolvers backend) and with DAQP's native hierarchical mode given explicit
residual variables (exact least squares per level: the reference). It reports median /
p95 / p99 solve times (time.perf_counter around each solve call), the ratio to DAQP, and
each solver's worst per-level optimality gap |v_k - v_k^ref| / max(1, v_k^ref).
"""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

from wbqp.bench.reference import build_daqp_hierarchy
from wbqp.bench.report import cpu_name
from wbqp.hierarchy import HierarchySolver, available_backends
from wbqp.hierarchy.random_problems import HierarchyProblem, HierarchyStream


class DaqpHierarchical:
    """DAQP's hierarchical mode on [x; r_1; ...; r_p]: l_k <= A_k x - r_k <= u_k hard,
    then r_k = 0 as level k. The rows r_k = 0 are unit rows, so DAQP's row normalisation
    does not change what it minimises: level k minimises |r_k|^2 exactly."""

    def __init__(self, residuals: bool = True) -> None:
        import daqp

        self.daqp = daqp
        self.residuals = residuals

    def build(self, p: HierarchyProblem):
        levels = p.levels
        if not self.residuals:  # plain native mode (row-normalised, not exact LS)
            rows = [c.A for c in p.constraints] + [lv.A for lv in levels]
            lo = [c.lower for c in p.constraints] + [lv.lower for lv in levels]
            up = [c.upper for c in p.constraints] + [lv.upper for lv in levels]
            sizes = [sum(c.m for c in p.constraints)] + [lv.m for lv in levels]
            A = np.ascontiguousarray(np.vstack(rows))
            bl = np.clip(np.concatenate(lo), -1e30, 1e30)
            bu = np.clip(np.concatenate(up), -1e30, 1e30)
            sense = np.zeros(A.shape[0], dtype=np.int32)
            return A, bu, bl, sense, np.cumsum(sizes).astype(np.int32)
        return build_daqp_hierarchy(levels, p.constraints)

    def solve(self, data, n: int):
        A, bu, bl, sense, breaks = data
        start = time.perf_counter()
        x, _, flag, _ = self.daqp.solve(None, None, A, bu, bl, sense, break_points=breaks)
        elapsed = time.perf_counter() - start
        return np.asarray(x[:n]), elapsed, int(flag)


def versions() -> str:
    names = ["numpy", "scipy", "proxsuite", "daqp", "qpsolvers", "quadprog", "piqp", "osqp"]
    names.append("clarabel")
    found = [f"Python {platform.python_version()}"]
    for name in names:
        try:
            found.append(f"{name} {importlib.metadata.version(name)}")
        except importlib.metadata.PackageNotFoundError:
            pass
    return ", ".join(found)


def stats(times: list[float]) -> dict[str, float]:
    t = np.asarray(times) * 1e6
    return {
        "median_us": float(np.median(t)),
        "p95_us": float(np.percentile(t, 95)),
        "p99_us": float(np.percentile(t, 99)),
        "mean_us": float(np.mean(t)),
    }


def run_case(n: int, steps: int, seed: int, warmup: int) -> dict:
    stream = HierarchyStream(n, seed=seed)
    problems = [stream.problem(k) for k in range(steps)]
    reference = DaqpHierarchical(residuals=True)
    plain = DaqpHierarchical(residuals=False)
    ref_data = [reference.build(p) for p in problems]
    plain_data = [plain.build(p) for p in problems]

    ref_viol, ref_times, flags = [], [], []
    for p, data in zip(problems, ref_data):
        x, elapsed, flag = reference.solve(data, n)
        ref_viol.append([lv.violation_norm(x) for lv in p.levels])
        ref_times.append(elapsed)
        flags.append(flag)
    ref_viol_arr = np.array(ref_viol)

    def gaps(violations: np.ndarray) -> list[float]:
        rel = np.abs(violations - ref_viol_arr) / np.maximum(1.0, ref_viol_arr)
        return [float(v) for v in rel[warmup:].max(axis=0)]

    results: dict[str, dict] = {
        "daqp-native (residual vars, reference)": {
            **stats(ref_times[warmup:]),
            "worst_gap_per_level": [0.0] * len(problems[0].levels),
            "exitflags": sorted(set(flags)),
        }
    }
    plain_times, plain_viol = [], []
    for p, data in zip(problems, plain_data):
        x, elapsed, _ = plain.solve(data, n)
        plain_times.append(elapsed)
        plain_viol.append([lv.violation_norm(x) for lv in p.levels])
    results["daqp-native (rows as given, normalised)"] = {
        **stats(plain_times[warmup:]),
        "worst_gap_per_level": gaps(np.array(plain_viol)),
    }

    configs = [("proxqp warm", "proxqp", True), ("proxqp cold", "proxqp", False)]
    configs += [(name, name, True) for name in available_backends() if name != "proxqp"]
    for label, backend, warm in configs:
        solver = HierarchySolver(backend, warm_start=warm)
        times, viol, statuses, qps, hard = [], [], {}, [], 0.0
        closed: list[int] = []
        failures = 0
        for p in problems:
            start = time.perf_counter()
            try:
                sol = solver.solve(p.levels, p.constraints)
            except Exception as exc:  # report, do not abort the benchmark
                failures += 1
                times.append(time.perf_counter() - start)
                viol.append([np.nan] * len(p.levels))
                statuses[type(exc).__name__] = statuses.get(type(exc).__name__, 0) + 1
                continue
            times.append(time.perf_counter() - start)
            viol.append(list(sol.violations))
            statuses[sol.status] = statuses.get(sol.status, 0) + 1
            qps.append(sol.qp_solves)
            closed.append(sol.closed_form_solves)
            hard = max(hard, sol.constraint_violation)
        results[label] = {
            **stats(times[warmup:]),
            "worst_gap_per_level": gaps(np.array(viol)),
            "statuses": statuses,
            "failures": failures,
            "mean_qp_solves": float(np.mean(qps)) if qps else 0.0,
            "mean_closed_form": float(np.mean(closed)) if closed else 0.0,
            "worst_hard_violation": hard,
        }
    ref_median = results["daqp-native (residual vars, reference)"]["median_us"]
    for entry in results.values():
        entry["ratio_to_daqp"] = entry["median_us"] / ref_median
    return {
        "n": n,
        "steps": steps,
        "warmup": warmup,
        "levels": [lv.name for lv in problems[0].levels],
        "rows": [lv.m for lv in problems[0].levels],
        "results": results,
    }


def markdown(report: dict) -> str:
    lines = ["# Random hierarchy benchmark", ""]
    lines.append(f"Date: {report['date']}.")
    lines.append(f"CPU: {report['cpu']}; machine: {report['machine']}.")
    lines.append(f"Versions: {report['versions']}.")
    lines.append(
        "Times: time.perf_counter around each solve call; ratio = median / median of DAQP's "
        "native hierarchical mode with explicit residual variables (the exact reference), "
        "measured in the same run. Gap: |v_k - v_k^ref| / max(1, v_k^ref), worst tick."
    )
    lines.append("")
    for case in report["cases"]:
        lines.append(f"## n = {case['n']} ({case['steps']} ticks, first {case['warmup']} dropped)")
        lines.append("")
        described = ", ".join(f"{a} ({m} rows)" for a, m in zip(case["levels"], case["rows"]))
        lines.append(f"Levels: {described}; hard box.")
        lines.append("")
        lines.append(
            "| solver | median us | p95 us | p99 us | ratio to DAQP | worst per-level gap "
            "| QPs/tick | closed-form levels/tick | worst hard violation |"
        )
        lines.append("|---|---:|---:|---:|---:|---|---:|---:|---:|")
        for label, r in case["results"].items():
            gap = ", ".join(f"{g:.1e}" for g in r["worst_gap_per_level"])
            lines.append(
                f"| {label} | {r['median_us']:.0f} | {r['p95_us']:.0f} | {r['p99_us']:.0f} "
                f"| {r['ratio_to_daqp']:.2f} | {gap} | {r.get('mean_qp_solves', 0.0):.2f} "
                f"| {r.get('mean_closed_form', 0.0):.2f} "
                f"| {r.get('worst_hard_violation', 0.0):.1e} |"
            )
        lines.append("")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="short streams (smoke run)")
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results"))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--report", type=Path, default=None, help="also write the markdown summary here"
    )
    args = parser.parse_args()
    plan = [(22, 60, 10), (90, 30, 5)] if args.quick else [(22, 400, 20), (90, 150, 10)]
    report = {
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "cpu": cpu_name(),
        "versions": versions(),
        "date": time.strftime("%Y-%m-%d %H:%M"),
        "cases": [run_case(n, steps, args.seed, warmup) for n, steps, warmup in plan],
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "hierarchy_random.json").write_text(json.dumps(report, indent=2))
    text = markdown(report)
    (args.out / "hierarchy_random.md").write_text(text)
    if args.report is not None:
        args.report.write_text(text)
    print(text)


if __name__ == "__main__":
    main()
