"""The run record: one row per control tick, in memory and as a ``.npz`` file.

A :class:`Record` maps field names to arrays stacked over ticks (``record["q"]`` has shape
``(T, nq)``) and carries ``meta``, a JSON-serialisable dictionary. Files are written with
:func:`numpy.savez_compressed` and read with ``allow_pickle=False``: only plain numeric,
boolean and string arrays, plus ``meta`` as a JSON string. The fields are documented in
``docs/record.md`` (and the README's "The run record").
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ._paths import output_file
from .errors import InvalidInput, RecordError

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


@dataclass(frozen=True)
class FieldSpec:
    """What one per-tick field of a record file must hold (checked by :meth:`Record.load`).

    Attributes:
        dims: The shape of one tick's value: ints, or names of sizes shared by fields
            (``"nq"``, ``"N"`` contacts, ``"tips"``, ``"palms"``, ``"tasks"``); a size is
            fixed by the first field that has it, in :data:`FIELD_SPECS` order (``"tasks"``
            by ``task_names``).
        boolean: A boolean field (else numeric, read as float).
        finite: Every entry finite; else NaN is allowed (it means "does not apply": an
            inactive contact, a constraint not in the stack), but not +-inf.
    """

    dims: tuple[int | str, ...] = ()
    boolean: bool = False
    finite: bool = False


FIELD_SPECS: dict[str, FieldSpec] = {
    "t": FieldSpec(finite=True),
    "q": FieldSpec(("nq",), finite=True),
    "q_ref": FieldSpec(("nq",), finite=True),
    "contact_active": FieldSpec(("N",), boolean=True),
    "eta": FieldSpec(("N", 5)),
    "object_pose": FieldSpec((7,), finite=True),
    "object_pose_ref": FieldSpec((7,), finite=True),
    "tip_pos": FieldSpec(("tips", 3), finite=True),
    "contact_pos": FieldSpec(("N", 3)),
    "contact_normal": FieldSpec(("N", 3)),
    "pose_error": FieldSpec(("N", 2)),
    "force": FieldSpec(("N",), finite=True),
    "force_ref": FieldSpec(("N",), finite=True),
    "eps_f": FieldSpec(),
    "eps_m": FieldSpec(),
    "manipulability": FieldSpec(("tips",)),
    "palm_sigma": FieldSpec(("palms",)),
    "task_active": FieldSpec(("tasks",)),
    "finger_distance_min": FieldSpec(),
    "link_clearance_min": FieldSpec(),
    "joint_band_margin": FieldSpec(),
    "tick_time": FieldSpec(finite=True),
}
"""The shape and content of every field of :data:`REQUIRED_FIELDS` (one tick's value)."""

META_ENTRIES: dict[str, tuple[type | tuple[type, ...], str]] = {
    "scenario": ((str, type(None)), "a string or null"),
    "robot": (str, "a string (the robot's name)"),
    "fingertips": (list, "a list of fingertip frame names (the tip_pos columns)"),
    "contacts": (list, "a list of fingertip frame names (one per contact)"),
    "joint_names": (list, "a list of joint names (URDF order: the columns of q)"),
    "twist_rows": (list, "a list of twist rows (0-5) the tasks keep"),
    "solver": (str, "a string"),
    "backend": (str, "a string"),
    "plant": (str, "a string"),
    "dt": ((int, float), "a number"),
    "duration": ((int, float), "a number"),
    "parameters": (dict, "a JSON object (the scenario's sections)"),
    "events": (list, "a list"),
    "solver_events": (list, "a list"),
}
"""Entries of ``meta`` that readers rely on, checked when present (older files lack some).

``fingertips`` names the fingertips in the order of the ``"tips"`` axis (``tip_pos``,
``manipulability``) and ``contacts`` the fingertip of each contact, in the order of the
``"N"`` axis (``contact_active``, ``contact_pos``, ``force``, ...); both are checked against
those sizes. ``joint_names`` are the URDF's joints whose coordinates are the columns of
``q`` and ``q_ref`` (one each, a free flyer's seven).
"""

NAME_LISTS = {"fingertips": "tip_pos", "contacts": "contact_active"}
"""The ``meta`` lists of names and the field whose second axis they name."""

_SIZE_NAMES = {
    "nq": "joint coordinates",
    "N": "contacts",
    "tips": "fingertips",
    "palms": "palms",
    "tasks": "tasks",
}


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
        rows = self._rows
        if not rows:
            rows.update((key, []) for key in values)
        elif values.keys() != rows.keys():
            differing = sorted(set(rows) ^ set(values))
            raise RecordError(f"every tick must record the same fields; differing: {differing}")
        for key, value in values.items():
            # a float is kept as it is (immutable; stacked as a float64 like its 0-d array)
            rows[key].append(value if type(value) is float else np.array(value, copy=True))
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
            self._arrays = {k: _stack(v) for k, v in self._rows.items()}
        return self._arrays[key]

    def save(self, path: str | Path) -> Path:
        """Write the record as a compressed ``.npz`` file; returns the path written.

        ``.npz`` is appended to a path that does not end with it (as :func:`numpy.savez`
        does): the returned path is the file's real name. Missing parent folders are
        created. The file is written next to its destination and then renamed onto it, so
        an interrupted save never leaves a truncated record.

        Raises:
            InvalidInput: if ``path`` is a folder or cannot be written.
            RecordError: if the record has no tick.
        """
        target = output_file("path", path, ".npz")
        if not self._rows:
            raise RecordError(f"{target}: the record has no tick to write")
        arrays = {k: self[k] for k in self._rows}
        arrays.update(self.static)
        arrays["meta"] = np.array(json.dumps(self.meta, default=_jsonable))
        savez: Any = np.savez_compressed  # its stubs type **kwds as its own options
        partial = target.with_name(f".{target.name}.part")
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
            with partial.open("wb") as handle:
                savez(handle, **arrays)
            os.replace(partial, target)
        except OSError as exc:
            reason = exc.strerror or exc
            raise InvalidInput(f"path: cannot write {str(target)!r} ({reason})") from exc
        finally:
            if partial.exists():
                partial.unlink()
        return target

    @classmethod
    def load(cls, path: str | Path) -> Record:
        """Read a record file written by :meth:`save`, checking every field.

        Raises:
            RecordError: naming the file and the field, if the file is missing, not an
                ``.npz`` archive or truncated; if ``meta`` is not a JSON object, or an
                entry of :data:`META_ENTRIES` has the wrong type or (``fingertips``,
                ``contacts``) not one name per column of its field; if a field
                is missing, has the wrong type or shape (:data:`FIELD_SPECS`), a non-finite
                entry where it must be finite, or another number of ticks than ``t``; or
                if ``t`` does not increase.
        """
        path = Path(path)
        if not path.is_file():
            raise RecordError(f"{path}: no such record file")
        arrays: dict[str, np.ndarray] = {}
        field: str | None = None
        try:
            with np.load(path, allow_pickle=False) as archive:
                for field in archive.files:
                    arrays[field] = archive[field]
        except Exception as exc:  # zipfile, ValueError, EOFError: all mean a bad file
            which = "" if field is None else f" at field {field!r}"  # object arrays: pickles
            raise RecordError(f"{path}: not a readable record file{which} ({exc})") from exc
        if "meta" not in arrays:
            raise RecordError(f"{path}: no 'meta' entry: not a wbqp record")
        missing = [k for k in (*REQUIRED_FIELDS, "task_names") if k not in arrays]
        if missing:
            raise RecordError(f"{path}: missing fields {missing}")
        meta = _read_meta(path, arrays.pop("meta"))
        task_names = arrays.pop("task_names")
        if task_names.ndim != 1 or task_names.dtype.kind not in "US":
            raise RecordError(
                f"{path}: field 'task_names' must be a 1-D array of strings, got "
                f"{task_names.dtype} of shape {task_names.shape}"
            )
        _check_fields(path, arrays, {"tasks": len(task_names)})
        for key, field_name in NAME_LISTS.items():
            if key in meta and len(meta[key]) != arrays[field_name].shape[1]:
                raise RecordError(
                    f"{path}: meta {key!r} has {len(meta[key])} names, but field "
                    f"{field_name!r} has {arrays[field_name].shape[1]} columns (one per name)"
                )
        record = cls(meta, {"task_names": task_names})
        record._rows = {k: list(v) for k, v in arrays.items()}
        record._arrays = arrays
        return record


def _stack(values: list[Any]) -> np.ndarray:
    """One field's per-tick values as one array (ticks first): ``np.stack`` of their arrays."""
    if all(type(v) is float for v in values):
        return np.array(values, dtype=np.float64)
    return np.stack([np.asarray(v) for v in values])


def _read_meta(path: Path, entry: np.ndarray) -> dict[str, Any]:
    """The ``meta`` entry, which must be a JSON object (a string array of shape ())."""
    if entry.shape != () or entry.dtype.kind not in "US":
        raise RecordError(
            f"{path}: field 'meta' must be one JSON string, got {entry.dtype} of shape "
            f"{entry.shape}"
        )
    try:
        meta = json.loads(str(entry))
    except json.JSONDecodeError as exc:
        raise RecordError(f"{path}: field 'meta' is not valid JSON ({exc})") from exc
    except RecursionError as exc:  # json parses nested arrays and objects recursively
        raise RecordError(f"{path}: field 'meta' is nested too deeply to be read") from exc
    if not isinstance(meta, dict):
        raise RecordError(
            f"{path}: field 'meta' must be a JSON object, got a JSON {type(meta).__name__}"
        )
    for key, (kinds, what) in META_ENTRIES.items():
        if key in meta and not (isinstance(meta[key], kinds) and not isinstance(meta[key], bool)):
            raise RecordError(f"{path}: meta {key!r} must be {what}, got {meta[key]!r}")
    for key in ("fingertips", "contacts", "joint_names"):
        if key in meta and not all(isinstance(name, str) for name in meta[key]):
            raise RecordError(f"{path}: meta {key!r} must be a list of strings, got {meta[key]!r}")
    parameters = meta.get("parameters", {})
    for section, values in parameters.items():
        entries = values if isinstance(values, list) else [values]
        if not all(isinstance(v, dict) for v in entries):  # a table, or an array of tables
            raise RecordError(
                f"{path}: meta 'parameters' [{section}] must be a JSON object (a scenario "
                f"section) or a list of them ([[contacts]], [[phases]]), got {values!r}"
            )
    if "dt" in meta and not meta["dt"] > 0:
        raise RecordError(f"{path}: meta 'dt' must be > 0 s, got {meta['dt']!r}")
    return meta


def _check_fields(path: Path, arrays: dict[str, np.ndarray], sizes: dict[str, int]) -> None:
    """Check every per-tick field against :data:`FIELD_SPECS` (in place: floats stay floats).

    Fields outside the specification (written by newer versions) must still be numeric,
    boolean or string arrays with one row per tick.
    """
    t = arrays["t"]
    if t.ndim != 1:
        raise RecordError(f"{path}: field 't' must have shape (T,), got {t.shape}")
    ticks = t.shape[0]
    sizes = {**sizes}
    sources = {"tasks": "task_names"}
    for name, spec in FIELD_SPECS.items():
        array = arrays[name]
        kind = array.dtype.kind
        if spec.boolean and kind != "b":
            raise RecordError(f"{path}: field {name!r} must be boolean, got dtype {array.dtype}")
        if not spec.boolean and kind not in "biuf":
            raise RecordError(f"{path}: field {name!r} must be numeric, got dtype {array.dtype}")
        expected: list[int] = [ticks]
        for dim, size in zip(spec.dims, array.shape[1:]):
            if isinstance(dim, str) and dim not in sizes:
                sizes[dim] = size
                sources[dim] = name
            expected.append(sizes[dim] if isinstance(dim, str) else dim)
        if array.ndim != 1 + len(spec.dims) or list(array.shape) != expected:
            symbols = ", ".join(["T", *(str(d) for d in spec.dims)])
            known = [
                f"{d}: {_SIZE_NAMES[d]} = {sizes[d]} (from {sources[d]})"
                for d in spec.dims
                if isinstance(d, str) and d in sizes
            ]
            note = f"; {'; '.join(known)}" if known else ""
            raise RecordError(
                f"{path}: field {name!r} has shape {array.shape}, expected ({symbols}) with "
                f"T = {ticks} ticks (from t){note}"
            )
        if not spec.boolean:
            values = array.astype(np.float64, copy=False)
            bad = ~np.isfinite(values) if spec.finite else np.isinf(values)
            if bad.any():
                where = tuple(int(i) for i in np.argwhere(bad)[0])
                what = "finite" if spec.finite else "finite or NaN"
                raise RecordError(
                    f"{path}: field {name!r} must be {what}; entry {where} (tick {where[0]}) "
                    f"is {values[where]}"
                )
    increasing = t[1:] > t[:-1]  # not np.diff: unsigned and int64 differences wrap around
    if not increasing.all():
        tick = int(np.argmax(~increasing)) + 1
        raise RecordError(
            f"{path}: field 't' must increase from tick to tick; t[{tick}] = {t[tick]} after "
            f"t[{tick - 1}] = {t[tick - 1]}"
        )
    for name, array in arrays.items():
        if name in FIELD_SPECS:
            continue
        if array.dtype.kind not in "biufUS":
            raise RecordError(f"{path}: field {name!r} has unsupported dtype {array.dtype}")
        if array.ndim == 0 or array.shape[0] != ticks:
            raise RecordError(
                f"{path}: field {name!r} has shape {array.shape}: not one row per tick "
                f"(T = {ticks} ticks, from t)"
            )


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")
