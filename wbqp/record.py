"""The run record: one row per control tick, kept in memory while a run goes.

The file format (``.npz``) comes with the object-exchange scenario; in memory a
:class:`Record` is a dictionary of stacked per-tick arrays plus metadata.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from .errors import RecordError


class Record:
    """Per-tick arrays of a run (``record["q"]`` has shape ``(T, nq)``) and metadata.

    Args:
        meta: Run metadata (scenario, solver, backend, plant, dt, parameters).
    """

    def __init__(self, meta: Mapping[str, Any] | None = None):
        self.meta: dict[str, Any] = dict(meta or {})
        self._rows: dict[str, list[Any]] = {}
        self._arrays: dict[str, np.ndarray] | None = None

    def append(self, **values: Any) -> None:
        """Add one tick's values; every tick must give the same fields."""
        if self._rows and set(values) != set(self._rows):
            missing = sorted(set(self._rows) ^ set(values))
            raise RecordError(f"every tick must record the same fields; differing: {missing}")
        for key, value in values.items():
            self._rows.setdefault(key, []).append(np.array(value, copy=True))
        self._arrays = None

    def __len__(self) -> int:
        return len(next(iter(self._rows.values()))) if self._rows else 0

    def __contains__(self, key: object) -> bool:
        return key in self._rows

    def keys(self) -> list[str]:
        """Names of the recorded fields."""
        return list(self._rows)

    def __getitem__(self, key: str) -> np.ndarray:
        if key not in self._rows:
            raise RecordError(f"no field {key!r} in the record (fields: {', '.join(self._rows)})")
        if self._arrays is None:
            self._arrays = {k: np.stack(v) for k, v in self._rows.items()}
        return self._arrays[key]
