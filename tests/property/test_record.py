"""Run records at random (wbqp/record.py; issue 17).

A random record that meets :data:`FIELD_SPECS` (random sizes, dtypes, NaN where "does not
apply", extra fields, random JSON metadata) is saved and loaded back bit for bit. One
corrupted entry (a wrong shape, an object, string or complex dtype, NaN or inf where not
allowed, time that does not increase, ``meta`` that is not a JSON object, a missing field)
is refused with a :class:`RecordError` naming the file and the field; random bytes,
truncated files and random archives give nothing but a :class:`RecordError`.
"""

from __future__ import annotations

import itertools
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from wbqp.errors import RecordError
from wbqp.record import FIELD_SPECS, META_ENTRIES, REQUIRED_FIELDS, Record

from .strategies import same

RESERVED = {*FIELD_SPECS, "meta", "task_names"}
NUMERIC = (np.float64, np.float32, np.int64, np.int32, np.uint16)


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("records")


def elements(dtype: Any, finite: bool) -> st.SearchStrategy[Any]:
    dtype = np.dtype(dtype)
    if dtype.kind == "f":
        return st.floats(width=8 * dtype.itemsize, allow_nan=not finite, allow_infinity=False)
    return hnp.from_dtype(dtype)


@st.composite
def increasing_times(draw, ticks: int) -> np.ndarray:
    dtype = draw(st.sampled_from(NUMERIC))
    values = draw(
        st.lists(elements(dtype, finite=True), min_size=ticks, max_size=ticks, unique=True)
    )
    return np.array(sorted(values), dtype=dtype)


JSON = st.recursive(
    st.none()
    | st.booleans()
    | st.integers()
    | st.floats(allow_nan=False)  # NaN is not JSON (Python writes a non-standard token)
    | st.text(max_size=8),
    lambda inner: (
        st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=5), inner, max_size=3)
    ),
    max_leaves=10,
)
META_VALUES = {
    "scenario": st.none() | st.text(max_size=8),
    "solver": st.text(max_size=8),
    "backend": st.text(max_size=8),
    "plant": st.text(max_size=8),
    "dt": st.floats(min_value=0.0, exclude_min=True, allow_infinity=False),
    "duration": st.integers() | st.floats(allow_nan=False),
    "parameters": st.dictionaries(st.text(max_size=5), st.dictionaries(st.text(max_size=5), JSON)),
    "events": st.lists(JSON, max_size=3),
    "solver_events": st.lists(JSON, max_size=3),
}
metas = st.tuples(
    st.dictionaries(st.text(max_size=8).filter(lambda k: k not in META_ENTRIES), JSON, max_size=4),
    st.fixed_dictionaries({}, optional=META_VALUES),
).map(lambda parts: {**parts[0], **parts[1]})
NAMES = st.from_regex(r"[a-z][a-z0-9_]{0,8}", fullmatch=True).filter(lambda k: k not in RESERVED)


@st.composite
def records(draw) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Per-tick arrays (specified fields, extra fields, ``task_names``) and ``meta``."""
    ticks = draw(st.integers(1, 4))
    sizes = {
        "nq": draw(st.integers(1, 4)),
        "N": draw(st.integers(0, 3)),
        "tips": draw(st.integers(0, 3)),
        "palms": draw(st.integers(0, 2)),
        "tasks": draw(st.integers(0, 3)),
    }
    arrays = {"t": draw(increasing_times(ticks))}
    for name, spec in FIELD_SPECS.items():
        if name == "t":
            continue
        shape = (ticks, *(sizes[d] if isinstance(d, str) else d for d in spec.dims))
        dtype = np.bool_ if spec.boolean else draw(st.sampled_from(NUMERIC))
        arrays[name] = draw(hnp.arrays(dtype, shape, elements=elements(dtype, spec.finite)))
    for name in draw(st.lists(NAMES, max_size=2, unique=True)):
        dtype = draw(st.sampled_from((*NUMERIC, np.bool_, np.str_)))
        shape = (ticks, *draw(hnp.array_shapes(min_dims=0, max_dims=2, min_side=0, max_side=3)))
        if dtype is np.str_:  # the width numpy gives the strings (appending keeps it)
            text = st.text(alphabet=st.characters(exclude_characters="\x00"), max_size=4)
            size = int(np.prod(shape))
            words = draw(st.lists(text, min_size=size, max_size=size))
            arrays[name] = np.array(words, dtype=str).reshape(shape)
        else:
            arrays[name] = draw(hnp.arrays(dtype, shape, elements=elements(dtype, False)))
    names = draw(
        st.lists(
            st.text(alphabet=st.characters(exclude_characters="\x00"), max_size=6),
            min_size=sizes["tasks"],
            max_size=sizes["tasks"],
        )
    )
    arrays["task_names"] = np.array(names, dtype=str)
    return arrays, draw(metas)


def build(arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> Record:
    """A record filled tick by tick through :meth:`Record.append`."""
    record = Record(meta, {"task_names": arrays["task_names"]})
    per_tick = {k: v for k, v in arrays.items() if k != "task_names"}
    for tick in range(len(arrays["t"])):
        record.append(**{k: v[tick] for k, v in per_tick.items()})
    return record


def bitwise_equal(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


@given(records())
def test_a_valid_record_saves_and_loads_bit_for_bit(folder, drawn):
    arrays, meta = drawn
    record = build(arrays, meta)
    for key, array in arrays.items():  # appending and stacking keep dtypes and bits
        assert bitwise_equal(record[key], array), key
    path = record.save(folder / "valid.npz")
    loaded = Record.load(path)
    assert sorted(loaded.keys()) == sorted(arrays) and len(loaded) == len(arrays["t"])
    for key, array in arrays.items():
        assert bitwise_equal(loaded[key], array), key
    assert same(loaded.meta, json.loads(json.dumps(meta)))  # tuples would come back as lists
    again = Record.load(loaded.save(folder / "again.npz"))
    for key in arrays:
        assert bitwise_equal(again[key], loaded[key]), key


# -- one corrupted entry is refused, naming the field -------------------------------------------


def saved_arrays(folder: Path, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> dict:
    path = build(arrays, meta).save(folder / "good.npz")
    with np.load(path, allow_pickle=False) as archive:
        return {k: archive[k] for k in archive.files}


def names_field(message: str, name: str) -> bool:
    """The message names the field: quoted, as the source of a size (``(from q)``), or for
    an entry of ``meta`` as ``meta 'dt'``."""
    quoted = f"'{name}'" in message or f"(from {name})" in message
    return quoted or (name == "meta" and "meta '" in message)


SIZE_USERS = {
    dim: sum(dim in spec.dims for spec in FIELD_SPECS.values())
    for spec in FIELD_SPECS.values()
    for dim in spec.dims
    if isinstance(dim, str)
}


@st.composite
def wrong_shapes(draw, name: str, array: np.ndarray) -> np.ndarray:
    """Zeros of another shape: one axis more, one less, or one axis one longer or shorter."""
    how = draw(st.sampled_from(("extra axis", "fewer axes", "resized")))
    if how == "extra axis":
        return np.zeros((*array.shape, 1), dtype=array.dtype)
    if how == "fewer axes":
        return np.zeros(array.shape[:-1], dtype=array.dtype)
    axis = draw(st.integers(0, array.ndim - 1))
    spec = FIELD_SPECS.get(name)
    if spec is not None and axis and SIZE_USERS.get(spec.dims[axis - 1]) == 1:
        axis = 0  # a size only this field has (palms): any value is consistent
    shape = list(array.shape)
    shape[axis] += -1 if shape[axis] and draw(st.booleans()) else 1
    return np.zeros(shape, dtype=array.dtype)


@st.composite
def corruptions(draw, arrays: dict[str, np.ndarray]) -> tuple[str, Any]:
    """``(field, new entry)``: None removes the entry."""
    name = draw(st.sampled_from(sorted(arrays)))
    array = arrays[name]
    if name == "meta":
        return name, draw(bad_metas)
    kinds = ["missing", "object", "strings", "complex", "shape"]
    spec = FIELD_SPECS.get(name)
    if spec is not None and spec.boolean:
        kinds.append("numeric")
    if spec is not None and not spec.boolean and array.size:
        kinds.append("non-finite")
    if name == "t" and array.size > 1:
        kinds.append("not increasing")
    if name == "task_names":
        kinds = ["missing", "object", "numeric", "shape"]
    if spec is None and name != "task_names":  # an extra field
        kinds = ["object", "complex", "other ticks", "0-d"]
    kind = draw(st.sampled_from(kinds))
    if kind == "missing":
        return name, None
    if kind == "object":
        return name, array.astype(object)
    if kind == "strings":
        return name, array.astype(str)
    if kind == "complex":
        return name, array.astype(np.complex128)
    if kind == "numeric":
        return name, np.zeros(array.shape)
    if kind == "other ticks":
        return name, np.concatenate([array, array[:1]])
    if kind == "0-d":
        return name, np.zeros(())
    if kind == "non-finite":
        value = np.array(array, dtype=np.float64)
        index = tuple(draw(st.integers(0, s - 1)) for s in value.shape)
        value[index] = np.nan if spec.finite else draw(st.sampled_from((np.inf, -np.inf)))
        return name, value
    if kind == "not increasing":
        value = array.copy()
        j = draw(st.integers(1, len(value) - 1))
        value[j] = value[j - 1] if draw(st.booleans()) else value[0]  # equal, or back to t[0]
        return name, value
    return name, draw(wrong_shapes(name, array))


bad_metas = st.one_of(
    st.text(max_size=10).filter(lambda s: not _is_json_object(s)).map(np.array),  # not JSON {}
    JSON.filter(lambda v: not isinstance(v, dict)).map(lambda v: np.array(json.dumps(v))),
    st.integers(1, 100_000).map(lambda n: np.array("[" * n + "]" * n)),  # deeply nested
    st.integers(5_000, 100_000).map(lambda n: np.array('{"a": ' * n + "1" + "}" * n)),
    st.just(np.array(3.0)),  # not a string
    st.just(np.array(["{}", "{}"])),  # not one string
    st.sampled_from(sorted(META_ENTRIES)).flatmap(
        lambda key: st.sampled_from(_wrong_meta_values(key)).map(
            lambda value: np.array(json.dumps({key: value}))
        )
    ),
)


def _is_json_object(text: str) -> bool:
    try:
        return isinstance(json.loads(text), dict)
    except ValueError:
        return False


def _wrong_meta_values(key: str) -> list[Any]:
    values: list[Any] = [True, [1], {"a": 1}, 1.5, "x", None]
    kinds, _ = META_ENTRIES[key]
    values = [v for v in values if not (isinstance(v, kinds) and not isinstance(v, bool))]
    if key == "dt":
        values += [0, -1e-3, -0.0]
    if key == "parameters":
        values += [{"pads": 3}, {"gains": [1, 2]}]
    return values


@given(records(), st.data())
def test_a_corrupted_entry_is_refused_naming_the_file_and_the_field(folder, drawn, data):
    arrays = saved_arrays(folder, *drawn)
    name, value = data.draw(corruptions(arrays))
    if value is None:
        arrays.pop(name)
    else:
        arrays[name] = value
    path = folder / "bad.npz"
    np.savez(path, **arrays)  # allow_pickle=True: object arrays are written (and refused)
    with pytest.raises(RecordError) as info:
        Record.load(path)
    message = str(info.value)
    assert message.startswith(f"{path}: "), message
    assert names_field(message, name), (name, message)


def minimal_arrays(ticks: int) -> dict[str, np.ndarray]:
    """Zeros for every field: one joint, no contact, tip, palm or task; ``meta = {}``."""
    sizes = {"nq": 1, "N": 0, "tips": 0, "palms": 0, "tasks": 0}
    arrays = {
        name: np.zeros(
            (ticks, *(sizes[d] if isinstance(d, str) else d for d in spec.dims)),
            dtype=bool if spec.boolean else float,
        )
        for name, spec in FIELD_SPECS.items()
    }
    return {**arrays, "task_names": np.array([], dtype=str), "meta": np.array("{}")}


@given(
    st.sampled_from((np.int8, np.int64, np.uint8, np.uint16, np.uint64)).flatmap(
        lambda dtype: st.lists(
            st.sampled_from((np.iinfo(dtype).min, np.iinfo(dtype).max, 0, 1))
            | st.integers(np.iinfo(dtype).min, np.iinfo(dtype).max),
            min_size=2,
            max_size=5,
        ).map(lambda values: np.array(values, dtype=dtype))
    )
)
def test_integer_times_are_accepted_exactly_when_they_increase(folder, t):
    """Whatever the integer dtype: no wrap-around of differences (uint8 5 - 9 = 252)."""
    arrays = {**minimal_arrays(len(t)), "t": t}
    path = folder / "times.npz"
    np.savez(path, **arrays)
    values = [int(v) for v in t]
    if all(b > a for a, b in itertools.pairwise(values)):
        assert bitwise_equal(Record.load(path)["t"], t)
    else:
        with pytest.raises(RecordError, match="field 't' must increase"):
            Record.load(path)


# -- anything else: a RecordError, never another exception ----------------------------------------


def load_or_record_error(path: Path) -> None:
    try:
        Record.load(path)
    except RecordError:
        pass


@given(st.binary(max_size=300))
def test_random_bytes_are_a_record_error(folder, content):
    path = folder / "bytes.npz"
    path.write_bytes(content)
    with pytest.raises(RecordError, match="not a readable record file"):
        Record.load(path)


@given(records(), st.data())
def test_a_truncated_or_overwritten_file_is_a_record_error(folder, drawn, data):
    content = bytearray(build(*drawn).save(folder / "whole.npz").read_bytes())
    cut = data.draw(st.integers(0, len(content) - 1))
    if data.draw(st.booleans()):
        content = content[:cut]
    else:
        content[cut : cut + 4] = data.draw(st.binary(min_size=1, max_size=4))
    path = folder / "damaged.npz"
    path.write_bytes(bytes(content))
    load_or_record_error(path)


ANY_ARRAYS = hnp.arrays(
    st.sampled_from((np.float64, np.int8, np.uint8, np.bool_, np.complex64, "<U3", "S2", "m8[s]")),
    hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=3),
)


@given(
    st.dictionaries(
        st.sampled_from(sorted(RESERVED)) | NAMES, ANY_ARRAYS, max_size=len(REQUIRED_FIELDS) + 4
    ),
    st.booleans(),
)
def test_random_archives_are_a_record_error(folder, arrays, with_all_names):
    """Any arrays under the record's names and others (all the names, or some)."""
    if with_all_names:
        for name in RESERVED:
            arrays.setdefault(name, np.zeros(1))
    path = folder / "random.npz"
    np.savez(path, **arrays)
    load_or_record_error(path)
