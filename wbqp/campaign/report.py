"""The merged report of a campaign: one markdown table and one deterministic JSON file."""

from __future__ import annotations

import contextlib
import importlib.metadata
import json
import math
import numbers
import platform
import shlex
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import InvalidInput
from .engine import PACKAGES, CampaignInfo, Job

__all__ = ["Column", "versions", "write_report"]


@dataclass(frozen=True)
class Column:
    """A column of :func:`write_report`'s table.

    Attributes:
        header: The column's title.
        value: A row key (``"a.b"`` reads ``row["a"]["b"]``) or a function of the row.
        fmt: Format spec of a float cell (integers print whole, booleans yes/no, missing
            values ``-``).
    """

    header: str
    value: str | Callable[[Mapping[str, Any]], Any] | None = None
    fmt: str = ".3g"

    def get(self, row: Mapping[str, Any]) -> Any:
        """The cell's value in ``row`` (``None`` when missing)."""
        value = self.header if self.value is None else self.value
        if callable(value):
            return value(row)
        current: Any = row
        for part in value.split("."):
            if not isinstance(current, Mapping) or part not in current:
                return None
            current = current[part]
        return current


def versions(packages: Sequence[str] = PACKAGES) -> dict[str, str]:
    """Python's version and those of the installed ``packages`` (sorted by name)."""
    found = {"python": platform.python_version()}
    for name in packages:
        with contextlib.suppress(importlib.metadata.PackageNotFoundError):
            found[name] = importlib.metadata.version(name)
    return dict(sorted(found.items()))


def write_report(
    results: Sequence[Mapping[str, Any]],
    out_dir: str | Path,
    title: str,
    columns: Sequence[Column | str],
    *,
    rows: Sequence[Mapping[str, Any]] | None = None,
    jobs: Sequence[Job] | None = None,
    command: str | Sequence[str] | None = None,
    packages: Sequence[str] = PACKAGES,
    notes: Sequence[str] = (),
    info: CampaignInfo | None = None,
    markdown_name: str = "REPORT.md",
    json_name: str = "results.json",
) -> tuple[Path, Path]:
    """Write one markdown table and one JSON file of a campaign into ``out_dir`` (created).

    The JSON file holds everything needed to repeat the campaign: the command, the
    versions, the platform, every job's key, seed and parameters (with ``jobs``), every
    result row, and the table's rows. It is deterministic: keys sorted, floats exact
    (non-finite ones as the strings ``"nan"``, ``"inf"``, ``"-inf"``), arrays as lists, and
    the times (date, wall time, per-job seconds) and how the campaign ran (engine, workers,
    concurrency) under its top-level ``"timing"`` key alone, so two runs of one campaign
    differ in ``"timing"`` only, whatever their engines.

    Args:
        results: Rows of :func:`run_campaign` (a :class:`CampaignResults` brings its
            ``info``).
        out_dir: Output directory (created).
        title: The report's title.
        columns: The table's columns (a string is ``Column(name)``: the row key ``name``).
        rows: The table's rows, when not one per result (e.g. one per fault, aggregated);
            default: ``results``. An ``"error"`` column is added when a row has one.
        jobs: The campaign's jobs (their parameters are recorded).
        command: The command that ran the campaign (default: this process's arguments).
        packages: Packages whose versions are recorded (:func:`versions`).
        notes: Lines printed under the header (e.g. what a column means).
        info: How the campaign ran (default: ``results.info`` if any).
        markdown_name: Name of the markdown file.
        json_name: Name of the JSON file.

    Returns:
        The paths of the markdown file and of the JSON file.

    Raises:
        InvalidInput: if a result holds a value JSON cannot represent (an object).
    """
    info = info if info is not None else getattr(results, "info", None)
    table_rows = list(results if rows is None else rows)
    cols = [c if isinstance(c, Column) else Column(c) for c in columns]
    if any(isinstance(r.get("error"), Mapping) for r in table_rows) and not any(
        c.header == "error" for c in cols
    ):
        cols.append(Column("error", _error_text))
    if command is None:
        command = [Path(sys.argv[0]).name, *sys.argv[1:]] if sys.argv and sys.argv[0] else []
    command_text = command if isinstance(command, str) else shlex.join(command)
    found = versions(packages)
    cells = [[c.get(r) for c in cols] for r in table_rows]
    document: dict[str, Any] = {
        "title": title,
        "reproduce": {
            "command": command_text,
            "versions": found,
            "platform": f"{platform.system()} {platform.machine()}",
        },
        "results": [dict(r) for r in results],
        "table": {"columns": [c.header for c in cols], "rows": cells},
        "timing": {"date": time.strftime("%Y-%m-%d %H:%M:%S %Z")},
    }
    if info is not None:
        document["timing"].update(info.as_dict())
        if len(info.job_seconds) == len(results):
            keys = [str(r.get("key", i)) for i, r in enumerate(results)]
            document["timing"]["job_seconds"] = dict(zip(keys, info.job_seconds))
    if jobs is not None:
        document["reproduce"]["jobs"] = [
            {"key": j.key, "seed": j.seed, "params": dict(j.params)} for j in jobs
        ]
    text = json.dumps(_jsonable(document, "report"), sort_keys=True, indent=1, allow_nan=False)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    md_path, json_path = out / markdown_name, out / json_name
    json_path.write_text(text + "\n", encoding="utf-8")
    header = [
        f"# {title}",
        "",
        f"- Command: `{command_text}`",
        f"- Versions: {', '.join(f'{k} {v}' for k, v in found.items())}.",
        f"- Jobs: {len(results)}; every job's key, seed"
        + (" and parameters" if jobs is not None else "")
        + f", and every result, are in `{json_name}` (a job's result depends only on them).",
    ]
    if info is not None:
        header.append(f"- Ran {info.describe()}; wall time {info.wall_time_s:.1f} s.")
    header += [f"- {note}" for note in notes]
    md_path.write_text("\n".join([*header, "", *_table(cols, cells), ""]) + "\n", encoding="utf-8")
    return md_path, json_path


def _error_text(row: Mapping[str, Any]) -> str | None:
    error = row.get("error")
    if not isinstance(error, Mapping):
        return None
    message = str(error.get("message", ""))
    if len(message) > 100:
        message = message[:99] + "…"
    return f"{error.get('type', '?')}: {message}"


def _table(cols: Sequence[Column], cells: Sequence[Sequence[Any]]) -> list[str]:
    def numeric(j: int) -> bool:
        values = [row[j] for row in cells if row[j] is not None]
        return bool(values) and all(
            isinstance(v, numbers.Real) and not isinstance(v, bool) for v in values
        )

    lines = [
        "| " + " | ".join(_escape(c.header) for c in cols) + " |",
        "|" + "".join("---:|" if numeric(j) else "---|" for j in range(len(cols))),
    ]
    for row in cells:
        lines.append("| " + " | ".join(_cell(v, c.fmt) for v, c in zip(row, cols)) + " |")
    return lines


def _escape(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _cell(value: Any, fmt: str) -> str:
    if hasattr(value, "item") and getattr(value, "ndim", None) == 0:
        value = value.item()  # NumPy scalar
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        return format(float(value), fmt)
    return _escape(str(value))


def _jsonable(value: Any, where: str) -> Any:
    """A JSON-ready copy: arrays to lists, NumPy scalars to numbers, non-finite as strings."""
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v, f"{where}.{k}") for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v, f"{where}[{i}]") for i, v in enumerate(value)]
    if hasattr(value, "tolist") and hasattr(value, "dtype"):  # NumPy array or scalar
        return _jsonable(value.tolist(), where)
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real):
        number = float(value)
        return number if math.isfinite(number) else str(number)
    if isinstance(value, Path):
        return str(value)
    raise InvalidInput(f"{where}: {type(value).__name__} is not JSON-serialisable")
