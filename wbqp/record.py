"""The run record: one row per control tick, in memory and as a ``.npz`` file.

A :class:`Record` maps field names to arrays stacked over ticks (``record["q"]`` has shape
``(T, nq)``) and carries ``meta``, a JSON-serialisable dictionary. Files are written with
:func:`numpy.savez_compressed` and read with ``allow_pickle=False``: only plain numeric,
boolean and string arrays, plus ``meta`` as a JSON string. The fields are documented in
``docs/record.md`` (and the README's "The run record").
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .errors import RecordError

REQUIRED_FIELDS = (
    "t",
    "q",
    "q_ref",
    "eta",
    "object_pose",
    "object_pose_ref",
    "contact_active",
    "tip_pos",
    "contact_pos",
    "contact_normal",
    "pose_error",
    "force",
    "force_ref",
    "eps_f",
    "eps_m",
    "manipulability",
    "palm_sigma",
    "task_active",
    "finger_distance_min",
    "link_clearance_min",
    "joint_band_margin",
    "tick_time",
)
"""Per-tick fields every record file must have (besides ``task_names`` and ``meta``)."""


class Record:
    """Per-tick arrays of a run and its metadata.

    Args:
        meta: Run metadata (scenario, solver, backend, plant, dt, versions, parameters).
        static: Arrays that do not change per tick (``task_names``).
    """

    def __init__(
        self, meta: Mapping[str, Any] | None = None, static: Mapping[str, np.ndarray] | None = None
    ):
        self.meta: dict[str, Any] = dict(meta or {})
        self.static: dict[str, np.ndarray] = dict(static or {})
        self._rows: dict[str, list[Any]] = {}
        self._arrays: dict[str, np.ndarray] | None = None

    def append(self, **values: Any) -> None:
        """Add one tick's values; every tick must give the same fields."""
        if self._rows and set(values) != set(self._rows):
            differing = sorted(set(self._rows) ^ set(values))
            raise RecordError(f"every tick must record the same fields; differing: {differing}")
        for key, value in values.items():
            self._rows.setdefault(key, []).append(np.array(value, copy=True))
        self._arrays = None

    def __len__(self) -> int:
        if self._arrays is not None and self._arrays:
            return len(next(iter(self._arrays.values())))
        return len(next(iter(self._rows.values()))) if self._rows else 0

    def __contains__(self, key: object) -> bool:
        return key in self._rows or key in self.static

    def keys(self) -> list[str]:
        """Names of the recorded fields (per tick, then static)."""
        return [*self._rows, *self.static]

    def __getitem__(self, key: str) -> np.ndarray:
        if key in self.static:
            return self.static[key]
        if key not in self._rows:
            raise RecordError(f"no field {key!r} in the record (fields: {', '.join(self.keys())})")
        if self._arrays is None:
            self._arrays = {k: np.stack(v) for k, v in self._rows.items()}
        return self._arrays[key]

    def save(self, path: str | Path) -> Path:
        """Write the record as a compressed ``.npz`` file; returns the path."""
        path = Path(path)
        if path.parent and not path.parent.exists():
            path.parent.mkdir(parents=True)
        arrays = {k: self[k] for k in self._rows}
        arrays.update(self.static)
        arrays["meta"] = np.array(json.dumps(self.meta, default=_jsonable))
        savez: Any = np.savez_compressed  # its stubs type **kwds as its own options
        savez(path, **arrays)
        return path

    @classmethod
    def load(cls, path: str | Path) -> Record:
        """Read a record file written by :meth:`save`.

        Raises:
            RecordError: if the file is missing, not an ``.npz`` archive, truncated, or lacks
                a field, or if the fields disagree on the number of ticks.
        """
        path = Path(path)
        if not path.is_file():
            raise RecordError(f"{path}: no such record file")
        try:
            with np.load(path, allow_pickle=False) as archive:
                arrays = {k: archive[k] for k in archive.files}
        except Exception as exc:  # zipfile, ValueError, EOFError: all mean a bad file
            raise RecordError(f"{path}: not a readable record file ({exc})") from exc
        if "meta" not in arrays:
            raise RecordError(f"{path}: no 'meta' entry: not a wbqp record")
        missing = [k for k in (*REQUIRED_FIELDS, "task_names") if k not in arrays]
        if missing:
            raise RecordError(f"{path}: missing fields {missing}")
        try:
            meta = json.loads(str(arrays.pop("meta")))
        except json.JSONDecodeError as exc:
            raise RecordError(f"{path}: 'meta' is not valid JSON ({exc})") from exc
        record = cls(meta, {"task_names": arrays.pop("task_names")})
        ticks = {k: v.shape[0] if v.ndim else -1 for k, v in arrays.items()}
        if len(set(ticks.values())) != 1:
            raise RecordError(f"{path}: fields disagree on the number of ticks: {ticks}")
        record._rows = {k: list(v) for k, v in arrays.items()}
        record._arrays = arrays
        return record


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")
