"""Scenario files at random (wbqp/scenario.py, wbqp/_validate.py, wbqp/_toml.py; issue 17).

Starting from the bundled exchange: keys set to random values their :class:`Field` allows
are accepted (or refused by a :data:`RELATIONS` condition on a changed key) and the loaded
data written back as TOML loads to the same data, bit for bit; one key set to a value its
``Field`` does not allow is refused with a :class:`ScenarioError` naming the file and the
key; random bytes, broken UTF-8, random TOML and random names give nothing but a
:class:`WbqpError`.
"""

from __future__ import annotations

import datetime
import math
import re
from pathlib import Path
from typing import Any

import pytest
from hypothesis import event, given, settings
from hypothesis import strategies as st

from wbqp._toml import tomllib  # tomli on Python 3.10
from wbqp._validate import Field
from wbqp.errors import ScenarioError, WbqpError
from wbqp.scenario import (
    ARRAY_SCHEMA,
    OPTIONAL_SCHEMA,
    RELATIONS,
    SCHEMA,
    TABLES,
    bundled_scenarios,
    load_scenario,
)

from .strategies import same

SCHEMA_ALL = {**SCHEMA, **OPTIONAL_SCHEMA}
SECTIONS = sorted([*SCHEMA_ALL, *ARRAY_SCHEMA])
BUNDLED_PATH = bundled_scenarios()["object_exchange"]
BUNDLED = tomllib.loads(BUNDLED_PATH.read_text(encoding="utf-8"))
TAGS = {"object.shape", *(f"{name}[{i}].kind" for name in ARRAY_SCHEMA for i in range(9))}
"""Keys that select the others (a new value asks for other keys, so no relation decides)."""


def table_keys(section: str, entry: dict[str, Any]) -> dict[str, Field]:
    """The keys of one table of the bundled file (an array's entry: ``entry``)."""
    if section in ARRAY_SCHEMA:
        return ARRAY_SCHEMA[section].table.keys_of(entry)
    return TABLES[section].keys_of(entry) if section in BUNDLED else dict(SCHEMA_ALL[section])


def bundled_keys() -> dict[str, Field]:
    """Every key of the bundled exchange (``section.key``, ``array[i].key``): its field."""
    keys = {}
    for section in SECTIONS:
        if section in ARRAY_SCHEMA:
            for i, entry in enumerate(BUNDLED[section]):
                for key, field in table_keys(section, entry).items():
                    keys[f"{section}[{i}].{key}"] = field
        else:
            for key, field in table_keys(section, BUNDLED.get(section, {})).items():
                keys[f"{section}.{key}"] = field
    return keys


FIELDS = bundled_keys()
KEYS = sorted(FIELDS)
RELATION_KEYS = {key for relation in RELATIONS for key in relation.keys}
# an array's entries are read by the relations on their whole array
FREE_KEYS = [
    key
    for key in KEYS
    if key not in RELATION_KEYS and key not in TAGS and key.split("[")[0] not in RELATION_KEYS
]
VALID_KEYS = [key for key in KEYS if key not in TAGS]


def field_of(dotted: str) -> Field:
    return FIELDS[dotted]


def locate(dotted: str) -> tuple[str, int | None, str]:
    """``section.key`` -> (section, None, key); ``array[i].key`` -> (array, i, key)."""
    head, key = dotted.split(".")
    if "[" in head:
        name, index = head.rstrip("]").split("[")
        return name, int(index), key
    return head, None, key


def copied(document: dict[str, Any]) -> dict[str, Any]:
    """A copy of a scenario document: tables and array entries copied (one level)."""
    return {
        s: [dict(e) for e in values] if isinstance(values, list) else dict(values)
        for s, values in document.items()
    }


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("scenarios")


# -- a TOML writer (tomllib reads only) ------------------------------------------------------------


def toml_string(text: str) -> str:
    """A TOML basic string: quotes, backslashes and control characters escaped."""
    out = []
    for char in text:
        if char in '"\\':
            out.append("\\" + char)
        elif ord(char) < 0x20 or ord(char) == 0x7F:
            out.append(f"\\u{ord(char):04x}")
        else:
            out.append(char)
    return '"' + "".join(out) + '"'


def toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)  # 1e-05, inf, -inf, nan: TOML floats; repr round-trips the bits
    if isinstance(value, str):
        return toml_string(value)
    if isinstance(value, datetime.date | datetime.time):
        return value.isoformat()
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return (
            "{" + ", ".join(f"{toml_string(k)} = {toml_value(v)}" for k, v in value.items()) + "}"
        )
    raise TypeError(type(value))


def toml_text(document: dict[str, Any]) -> str:
    """The document as TOML: its non-table values first, then one ``[table]`` per dict."""
    lines = [
        f"{toml_string(k)} = {toml_value(v)}"
        for k, v in document.items()
        if not isinstance(v, dict)
    ]
    for name, table in document.items():
        if isinstance(table, dict):
            lines.append(f"[{toml_string(name)}]")
            lines += [f"{toml_string(k)} = {toml_value(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


def write(folder: Path, document: dict[str, Any], name: str = "random.toml") -> Path:
    path = folder / name
    path.write_text(toml_text(document), encoding="utf-8")
    return path


def with_value(dotted: str, value: Any, base: dict[str, Any] = BUNDLED) -> dict[str, Any]:
    section, index, key = locate(dotted)
    document = copied(base)
    if index is None:
        document.setdefault(section, {})[key] = value
    else:
        document[section][index][key] = value
    return document


# -- values a Field allows, and values it does not -------------------------------------------------

TEXT = st.text(max_size=12)
LARGE = 10**309  # an int beyond the float range (TOML allows 64 bits; tomllib reads any)


def outside(field: Field, v: float) -> bool:
    """Whether ``v`` breaks the field's declared bounds."""
    return (
        (field.minimum is not None and v < field.minimum)
        or (field.maximum is not None and v > field.maximum)
        or (field.exclusive_minimum is not None and v <= field.exclusive_minimum)
        or (field.exclusive_maximum is not None and v >= field.exclusive_maximum)
    )


def integers_in(field: Field) -> st.SearchStrategy[int] | None:
    """64-bit ints within the field's bounds (None: there is none, as in [1e-05, 0.1])."""
    low, high = -(2**63), 2**63 - 1
    if field.minimum is not None:
        low = max(low, math.ceil(field.minimum))
    if field.exclusive_minimum is not None:
        low = max(low, math.floor(field.exclusive_minimum) + 1)
    if field.maximum is not None:
        high = min(high, math.floor(field.maximum))
    if field.exclusive_maximum is not None:
        high = min(high, math.ceil(field.exclusive_maximum) - 1)
    return st.integers(low, high) if low <= high else None


def numbers_in(field: Field, integers: bool = True) -> st.SearchStrategy[Any]:
    """Finite floats, and ints, that the field's bounds allow."""
    low = field.minimum if field.minimum is not None else field.exclusive_minimum
    high = field.maximum if field.maximum is not None else field.exclusive_maximum
    floats = st.floats(
        min_value=low,
        max_value=high,
        exclude_min=field.exclusive_minimum is not None,
        exclude_max=field.exclusive_maximum is not None,
        allow_nan=False,
        allow_infinity=False,
    )
    ints = integers_in(field) if integers else None
    return floats if ints is None else st.one_of(floats, ints)


def valid_values(field: Field) -> st.SearchStrategy[Any]:
    """Values the field allows (TOML-representable)."""
    kind = field.kind
    if kind == "number":
        return numbers_in(field)
    if kind == "integer":
        ints = integers_in(field)
        assert ints is not None
        return ints
    if kind == "boolean":
        return st.booleans()
    if kind == "string":
        return TEXT.filter(lambda s: s.strip()) if field.nonempty else TEXT
    if kind == "choice":
        return st.sampled_from(field.choices)
    if kind == "strings":
        item = TEXT.filter(lambda s: s.strip()) if field.nonempty else TEXT
        return st.lists(item, min_size=1 if field.nonempty else 0, max_size=4)
    size = field.size
    vector = st.lists(numbers_in(field), min_size=size or 0, max_size=size if size else 16)
    return st.lists(vector, max_size=4) if kind == "vectors" else vector


WRONG_TYPES = {  # values of another TOML type than the kind's
    "number": st.one_of(st.booleans(), TEXT, st.lists(st.floats(), max_size=2), st.dates()),
    "integer": st.one_of(st.booleans(), st.floats(), TEXT, st.datetimes()),
    "boolean": st.one_of(st.integers(), st.floats(), TEXT, st.just([True])),
    "string": st.one_of(st.integers(), st.floats(), st.booleans(), st.just(["x"]), st.times()),
    "choice": st.one_of(st.integers(), st.booleans(), st.just({"a": 1})),
    "vector": st.one_of(st.integers(), st.floats(), TEXT, st.booleans(), st.just({"x": 1.0})),
    "strings": st.one_of(st.integers(), TEXT, st.booleans(), st.just([1]), st.just({"a": "b"})),
    "vectors": st.one_of(st.integers(), TEXT, st.just([1.0, 2.0]), st.just([["a"]])),
}


def invalid_values(field: Field) -> st.SearchStrategy[Any]:
    """Values the field refuses: another type, out of range, non-finite, the wrong size."""
    kind = field.kind
    options = [WRONG_TYPES[kind], st.dictionaries(TEXT, st.integers(), max_size=2)]
    bounded = any(
        b is not None
        for b in (field.minimum, field.maximum, field.exclusive_minimum, field.exclusive_maximum)
    )
    if kind == "number":
        options.append(st.sampled_from((math.nan, math.inf, -math.inf, LARGE, -LARGE)))
    if kind in ("number", "integer") and bounded:
        options.append(st.integers(-(2**63), 2**63 - 1).filter(lambda k: outside(field, k)))
    if kind == "number" and bounded:
        options.append(st.floats(allow_nan=False).filter(lambda v: outside(field, v)))
    if kind == "string" and field.nonempty:
        options.append(st.text(alphabet=" \t\n\r\x0b\x0c\u3000", max_size=3))
    if kind == "choice":
        options.append(TEXT.filter(lambda s: s not in field.choices))
    if kind == "strings" and field.nonempty:
        options.append(st.sampled_from(([], [" "], ["a", ""])))
    if kind == "vectors" and field.size is not None:
        options.append(st.just([[0.0] * (field.size + 1)]))
    if kind == "vector":
        size = field.size
        good = numbers_in(field, integers=False)
        entry_bad = [
            st.booleans(),
            TEXT,
            st.lists(st.floats(), max_size=2),
            st.sampled_from((math.nan, math.inf, -math.inf, LARGE)),
        ]
        if bounded:
            entry_bad.append(st.floats(allow_nan=False).filter(lambda v: outside(field, v)))
        options.append(  # a bad entry among good ones
            st.tuples(
                st.lists(good, max_size=size or 4), st.one_of(*entry_bad), st.integers(0, 4)
            ).map(lambda t: [*t[0][: t[2]], t[1], *t[0][t[2] :]])
        )
        if size is not None:  # the wrong number of entries
            options.append(
                st.lists(good, max_size=size + 3).filter(lambda v, size=size: len(v) != size)
            )
    return st.one_of(*options)


# -- valid scenarios round-trip --------------------------------------------------------------------


@st.composite
def changed_scenarios(draw, keys=VALID_KEYS):
    """The bundled exchange with 1 to 3 keys set to values their fields allow."""
    chosen = draw(st.lists(st.sampled_from(keys), min_size=1, max_size=3, unique=True))
    document = copied(BUNDLED)
    for dotted in chosen:
        document = with_value(dotted, draw(valid_values(field_of(dotted))), document)
    return chosen, document


def check_round_trip(folder: Path, document: dict[str, Any]) -> None:
    """Loaded data = the document (defaults filled); written back as TOML it loads the same."""
    scenario = load_scenario(write(folder, document))
    for section in SECTIONS:
        tables = (
            list(zip(document[section], scenario.data[section]))
            if section in ARRAY_SCHEMA
            else [(document.get(section, {}), scenario.data[section])]
        )
        for entry, loaded in tables:
            keys = table_keys(section, entry) if entry else dict(SCHEMA_ALL[section])
            assert set(loaded) == set(keys), section
            for key, field in keys.items():
                assert same(loaded[key], entry.get(key, field.default)), (section, key)
    again = load_scenario(write(folder, copied(dict(scenario.data)), "again.toml"))
    assert same(dict(again.data), dict(scenario.data))
    assert again.name == scenario.name == document["scenario"]["name"]


@given(changed_scenarios())
def test_valid_values_load_and_round_trip_unless_a_relation_on_them_fails(folder, changed):
    chosen, document = changed
    try:
        check_round_trip(folder, document)
        event("accepted")
    except ScenarioError as exc:
        event("refused by a relation")
        # every field is valid, and the bundled file meets every relation: only a relation
        # that reads a changed key can fail
        message = str(exc)
        assert " must hold " in message, message
        # a relation on a whole array reads each entry's keys; one of an array's entries
        # reads the entry's keys (named without the array)
        read = {locate(k)[0] if "[" in k else k for k in chosen}
        read |= {f"{locate(k)[0]}.{locate(k)[2]}" for k in chosen if "[" in k}
        relations = [(r.text, set(r.keys)) for r in RELATIONS] + [
            (r.text, {f"{name}.{key}" for key in r.keys})
            for name, array in ARRAY_SCHEMA.items()
            for r in array.table.relations
        ]
        failed = [keys for text, keys in relations if f"{text} must hold" in message]
        assert len(failed) == 1 and failed[0] & read, (message, chosen)


@given(changed_scenarios(FREE_KEYS))
def test_valid_values_of_keys_no_relation_reads_always_load_and_round_trip(folder, changed):
    check_round_trip(folder, changed[1])


@given(
    st.dictionaries(
        st.sampled_from(sorted(OPTIONAL_SCHEMA)),
        st.lists(st.sampled_from(sorted({k for f in OPTIONAL_SCHEMA.values() for k in f}))),
    )
)
def test_optional_keys_left_out_take_their_defaults(folder, dropped):
    document = copied(BUNDLED)
    for section, keys in dropped.items():
        if section not in document:
            continue  # the bundled file leaves it out already
        for key in keys:
            document[section].pop(key, None)
        if not keys:
            document.pop(section)
    check_round_trip(folder, document)


# -- one invalid value is refused, naming the key --------------------------------------------------


@st.composite
def invalid_changes(draw):
    dotted = draw(st.sampled_from(KEYS))
    return dotted, draw(invalid_values(field_of(dotted)))


@settings(max_examples=200)  # 115 keys
@given(invalid_changes())
def test_a_value_its_field_refuses_is_a_scenario_error_naming_the_file_and_key(folder, change):
    dotted, value = change
    path = write(folder, with_value(dotted, value))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    message = str(info.value)
    assert message.startswith(f"{path}: "), message
    assert dotted in message, (dotted, message)


@given(st.sampled_from(SECTIONS), TEXT, st.integers())
def test_an_unknown_key_or_section_is_named(folder, section, name, value):
    document = copied(BUNDLED)
    where = f"{section}[0]" if section in ARRAY_SCHEMA else section
    table = document[section][0] if section in ARRAY_SCHEMA else document.setdefault(section, {})
    if name not in table_keys(section, table):
        table[name] = value
        with pytest.raises(ScenarioError, match="unknown key") as info:
            load_scenario(write(folder, document))
        assert f"{where}.{name} (known: " in str(info.value)
    if name not in SECTIONS:
        document = {**BUNDLED, name: {section: value}}
        with pytest.raises(ScenarioError, match="unknown section") as info:
            load_scenario(write(folder, document))
        assert f"[{name}] (known: " in str(info.value)


@given(
    st.sampled_from(
        [k for k in KEYS if field_of(k).required and locate(k)[0] not in OPTIONAL_SCHEMA]
    )
)
def test_a_missing_required_key_is_named(folder, dotted):
    section, index, key = locate(dotted)
    document = copied(BUNDLED)
    del (document[section] if index is None else document[section][index])[key]
    with pytest.raises(ScenarioError) as info:
        load_scenario(write(folder, document))
    message = str(info.value)
    assert re.search(f"missing key {re.escape(dotted)}( for [a-z]+ = '[a-z_]+')?$", message)


# -- anything else: a WbqpError, never another exception -------------------------------------------


def load_or_wbqp_error(path_or_name: Any) -> None:
    """Load; a refusal must be a WbqpError (pytest reports any other exception)."""
    try:
        load_scenario(path_or_name)
    except WbqpError:
        pass


@given(st.binary(max_size=200))
def test_random_bytes_are_refused_with_a_wbqp_error(folder, content):
    path = folder / "bytes.toml"
    path.write_bytes(content)
    with pytest.raises(ScenarioError, match=f"^{path}: "):
        load_scenario(path)


@given(
    st.lists(
        st.tuples(
            st.integers(0, len(BUNDLED_PATH.read_bytes())),
            st.sampled_from(("insert", "replace", "delete")),
            st.binary(min_size=1, max_size=2)
            | st.sampled_from((b"\xff", b"\xc3", b"\x80", b"\x00")),
        ),
        min_size=1,
        max_size=3,
    )
)
def test_corrupted_bytes_of_the_bundled_file_give_a_wbqp_error(folder, edits):
    """Insertions, replacements, deletions (non-UTF-8 bytes among them) anywhere in the file."""
    content = bytearray(BUNDLED_PATH.read_bytes())
    for position, edit, data in edits:
        position = min(position, len(content))
        if edit == "insert":
            content[position:position] = data
        elif edit == "replace":
            content[position : position + len(data)] = data
        else:
            del content[position : position + len(data)]
    path = folder / "edited.toml"
    path.write_bytes(bytes(content))
    load_or_wbqp_error(path)


SCHEMA_NAMES = st.sampled_from(sorted({*SECTIONS, *(locate(k)[2] for k in KEYS)}))
TOML_SCALARS = st.one_of(
    st.booleans(),
    st.integers(-LARGE, LARGE),
    st.floats(),
    TEXT,
    st.datetimes(),
    st.dates(),
    st.times(),
)
TOML_VALUES = st.recursive(
    TOML_SCALARS,
    lambda inner: (
        st.lists(inner, max_size=3) | st.dictionaries(SCHEMA_NAMES | TEXT, inner, max_size=3)
    ),
    max_leaves=8,
)


@given(
    st.dictionaries(
        SCHEMA_NAMES | TEXT,
        st.dictionaries(SCHEMA_NAMES | TEXT, TOML_VALUES, max_size=6) | TOML_VALUES,
        max_size=6,
    )
)
def test_random_toml_documents_give_a_wbqp_error(folder, document):
    load_or_wbqp_error(write(folder, document))


RAW = "@@raw@@"
PATHOLOGICAL = st.one_of(
    st.integers(4000, 6000).map(lambda n: "7" * n),  # past int()'s 4300-digit limit
    st.integers(1, 3000).map(lambda n: "[" * n + "]" * n),  # tomllib recurses per level
    st.integers(1, 3000).map(lambda n: "{a = " * n + "1" + "}" * n),
)


@settings(max_examples=20)
@given(st.sampled_from(KEYS), PATHOLOGICAL)
def test_pathological_values_give_a_wbqp_error(folder, dotted, raw):
    """Integers of thousands of digits, arrays and inline tables nested thousands deep."""
    text = toml_text(with_value(dotted, RAW)).replace(toml_string(RAW), raw)
    path = folder / "pathological.toml"
    path.write_text(text, encoding="utf-8")
    load_or_wbqp_error(path)


@given(st.sampled_from(SECTIONS), TOML_VALUES)
def test_a_section_replaced_by_any_value_gives_a_wbqp_error(folder, section, value):
    document = copied(BUNDLED)
    document[section] = value
    load_or_wbqp_error(write(folder, document))


@given(
    st.one_of(
        st.text(max_size=20),
        st.text(alphabet="ab", min_size=200, max_size=600),  # one path component > 255 bytes
        st.text(alphabet="ab/.", min_size=200, max_size=5000),
    )
)
def test_any_name_is_a_bundled_scenario_a_file_or_a_wbqp_error(name):
    """Also names too long for the file system (ENAMETOOLONG is an OSError of stat)."""
    load_or_wbqp_error(name)
