"""The documentation site (docs/, mkdocs.yml) covers what the code has, and its snippets run.

These tests read the Markdown sources and the mkdocstrings directives (``::: module``); they
do not build the site (CI runs ``mkdocs build --strict``, which fails on a broken reference).
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import math
import pkgutil
import re
import sys
import textwrap
from dataclasses import fields
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pytest

import wbqp

yaml = pytest.importorskip("yaml")  # comes with mkdocs (the docs extra, in the test extra)

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
API = DOCS / "api"
DIRECTIVE = re.compile(r"^::: *(?P<path>[\w.]+)[ \t]*\n(?P<options>(?:(?:[ \t]+\S.*)?\n)*)", re.M)
NUMBER = re.compile(r"(?<![\w.])(±|-)?(\d+(?:\.\d+)?(?:e[+-]?\d+)?)(?![\w.]*\w)")


def _page(name: str) -> str:
    return (DOCS / name).read_text(encoding="utf-8")


def _directives() -> list[tuple[str, dict[str, Any]]]:
    """Every ``::: path`` of the API pages, with its options."""
    found = []
    for page in sorted(API.glob("*.md")):
        for match in DIRECTIVE.finditer(page.read_text(encoding="utf-8")):
            block = match.group("options").strip("\n")
            options = yaml.safe_load(textwrap.dedent(block)) if block.strip() else None
            found.append((match.group("path"), (options or {}).get("options", {})))
    return found


def _module(path: str) -> ModuleType | None:
    try:
        return importlib.import_module(path)
    except ImportError:
        return None


def _public_names(module: ModuleType) -> list[str]:
    """``__all__``, else the classes and functions the module defines (not ``_``-prefixed)."""
    names = getattr(module, "__all__", None)
    if names is not None:
        return list(names)
    return [
        name
        for name, value in vars(module).items()
        if not name.startswith("_")
        and (inspect.isclass(value) or inspect.isfunction(value))
        and value.__module__ == module.__name__
    ]


def _documented() -> tuple[set[str], set[int], set[str]]:
    """Paths rendered by the API pages, the ids of their objects, and the modules rendered."""
    paths: set[str] = set()
    objects: set[int] = set()
    modules: set[str] = set()
    for path, options in _directives():
        module = _module(path)
        if module is not None:
            modules.add(path)
            members = options.get("members")
            if members is False:
                names: list[str] = []
            elif isinstance(members, list):
                names = [str(m) for m in members]
            else:
                names = _public_names(module)
            for name in names:
                assert hasattr(module, name), f"{path}.{name} is documented but does not exist"
                paths.add(f"{path}.{name}")
                objects.add(id(getattr(module, name)))
        else:
            parent, _, name = path.rpartition(".")
            owner = _module(parent)
            assert owner is not None and hasattr(owner, name), f"::: {path} resolves to nothing"
            paths.add(path)
            objects.add(id(getattr(owner, name)))
    return paths, objects, modules


def _required() -> dict[str, list[str]]:
    """Public names that the API reference must list, per module."""
    required: dict[str, list[str]] = {}
    for sub in ("tasks", "constraints", "hierarchy", "control", "plants"):
        required[f"wbqp.{sub}"] = list(importlib.import_module(f"wbqp.{sub}").__all__)
    model = importlib.import_module("wbqp.model")
    for info in pkgutil.iter_modules(model.__path__):
        if not info.name.startswith("_"):
            name = f"wbqp.model.{info.name}"
            required[name] = _public_names(importlib.import_module(name))
    # every other public module that declares its public names
    for info in pkgutil.walk_packages(wbqp.__path__, "wbqp."):
        if any(part.startswith("_") for part in info.name.split(".")):
            continue
        module = importlib.import_module(info.name)
        if hasattr(module, "__all__") and info.name != "wbqp":
            required.setdefault(info.name, list(module.__all__))
    for name in ("errors", "scenario", "simulation", "record", "ik"):
        required.setdefault(f"wbqp.{name}", _public_names(importlib.import_module(f"wbqp.{name}")))
    return required


def test_every_directive_resolves() -> None:
    directives = _directives()
    assert len(directives) > 20
    _documented()  # raises on a directive naming nothing


def test_api_reference_lists_every_public_name_of_the_subpackages() -> None:
    paths, objects, _ = _documented()
    missing = [
        f"{module}.{name}"
        for module, names in _required().items()
        for name in names
        if f"{module}.{name}" not in paths
        and id(getattr(importlib.import_module(module), name)) not in objects
    ]
    assert missing == []


def test_api_reference_lists_every_name_of_wbqp_all() -> None:
    paths, objects, modules = _documented()
    index = (API / "index.md").read_text(encoding="utf-8")
    subpackages = {"model", "tasks", "constraints", "hierarchy", "control", "plants"}
    for name in wbqp.__all__:
        assert f"`wbqp.{name}`" in index, f"wbqp.{name} is not in the table of api/index.md"
        if name in subpackages:
            assert f"wbqp.{name}" in modules, f"no API page renders wbqp.{name}"
        elif name == "__version__":
            assert "wbqp.__version__" in paths
        else:
            assert id(getattr(wbqp, name)) in objects, f"wbqp.{name} is rendered nowhere"


def test_the_namespace_table_links_each_name_to_its_own_object() -> None:
    index = (API / "index.md").read_text(encoding="utf-8")
    rows = dict(re.findall(r"^\| `wbqp\.(\w+)` \|.*\]\[([\w.]+)\] \|$", index, re.M))
    assert set(rows) == set(wbqp._LAZY) | {"WbqpError"}
    for name, target in rows.items():
        parent, _, attribute = target.rpartition(".")
        assert getattr(importlib.import_module(parent), attribute) is getattr(wbqp, name)


def test_every_page_is_in_the_nav() -> None:
    config = (ROOT / "mkdocs.yml").read_text(encoding="utf-8")
    pages = {p.relative_to(DOCS).as_posix() for p in DOCS.rglob("*.md") if "_ext" not in p.parts}
    assert pages, "no pages"
    assert sorted(p for p in pages if f": {p}" not in config) == []


def _numbers(text: str) -> list[float]:
    """Every number of the text; ``±x`` counts as ``x`` and ``-x``."""
    numbers = []
    for sign, digits in NUMBER.findall(text):
        value = float(digits)
        numbers += [value, -value] if sign == "±" else [-value if sign == "-" else value]
    return numbers


def _appears(value: float, numbers: list[float]) -> bool:
    return any(math.isclose(value, n, rel_tol=1e-9, abs_tol=1e-12) for n in numbers)


def _build_urdf_params() -> Any:
    path = ROOT / "robots" / "planar_bimanual" / "build_urdf.py"
    spec = importlib.util.spec_from_file_location("_planar_build_urdf", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    try:
        spec.loader.exec_module(module)
        return module.PlanarBimanualParams()
    finally:
        del sys.modules[spec.name]


def test_case_study_page_gives_every_geometric_value_of_the_planar_scenario() -> None:
    text = _page("case-study.md")
    numbers = _numbers(text)
    missing: list[str] = []

    params = _build_urdf_params()
    for f in fields(params):
        value = getattr(params, f.name)
        if f.name == "grippers":
            for g in value:
                for v in (*g.base_xyz, g.base_yaw):
                    if not (_appears(v, numbers) or (math.isclose(v, math.pi) and "pi" in text)):
                        missing.append(f"{g.name}.base {v}")
        elif isinstance(value, float | int) and not isinstance(value, bool):
            if not _appears(float(value), numbers):
                missing.append(f"{f.name} = {value}")
        elif isinstance(value, tuple) and all(isinstance(v, float) for v in value):
            if "color" in f.name:
                continue
            missing += [f"{f.name} {v}" for v in value if not _appears(v, numbers)]

    scenario = wbqp.load_scenario("object_exchange")
    from wbqp.scenario import ARRAY_SCHEMA, SCHEMA

    tables = [(f"[{section}]", scenario[section]) for section in SCHEMA]
    tables += [(f"{n}[{i}]", e) for n in ARRAY_SCHEMA for i, e in enumerate(scenario[n])]
    for where, table in tables:
        for key, value in table.items():
            values = value if isinstance(value, list) else [value]
            values = [x for v in values for x in (v if isinstance(v, list) else [v])]
            for v in values:
                if isinstance(v, bool) or not isinstance(v, int | float) or v == 0:
                    continue
                if not _appears(float(v), numbers):
                    missing.append(f"{where} {key} = {v}")
    tight = wbqp.load_scenario("object_exchange_tight")
    for section, key in (
        ("limits", "joint_band_deg"),
        ("limits", "finger_safety_distance"),
        ("limits", "manipulability_threshold_m2"),
    ):
        if not _appears(float(tight[section][key]), numbers):
            missing.append(f"tight [{section}] {key}")

    perimeter = scenario.object_surface().perimeter
    if not _appears(round(perimeter, 4), numbers):
        missing.append(f"perimeter {perimeter}")
    assert missing == []


def test_cli_page_lists_every_command_and_option() -> None:
    from wbqp.cli import build_parser

    text = _page("cli.md")
    parser = build_parser()
    commands = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    missing = []
    for name, sub in commands.choices.items():  # type: ignore[attr-defined]
        if f"## `wbqp {name}`" not in text:
            missing.append(name)
        for action in sub._actions:
            missing += [
                f"{name} {o}"
                for o in action.option_strings
                if o != "-h" and o != "--help"
                if f"`{o}" not in text
            ]
            for choice in action.choices or ():
                if isinstance(choice, str) and choice not in text:
                    missing.append(f"{name} {choice}")
    assert missing == []


def test_scenario_page_names_every_section_and_includes_the_documented_file() -> None:
    from wbqp.scenario import ARRAY_SCHEMA, OBJECT_SHAPES, OPTIONAL_SCHEMA, PHASE_KINDS, SCHEMA

    text = _page("scenarios.md")
    assert [s for s in (*SCHEMA, *OPTIONAL_SCHEMA) if f"`[{s}]`" not in text] == []
    assert [s for s in ARRAY_SCHEMA if f"`[[{s}]]`" not in text] == []
    # every shape and phase kind, and each of their keys, is documented on the page
    for variants in (OBJECT_SHAPES, PHASE_KINDS):
        assert [v for v in variants if f"`{v}`" not in text] == []
        keys = {k for fields in variants.values() for k in fields}
        assert [k for k in keys if f"`{k}`" not in text] == []
    assert '--8<-- "scenarios/object_exchange.toml"' in text
    bundled = (ROOT / "scenarios" / "object_exchange.toml").read_text(encoding="utf-8")
    scenario = wbqp.load_scenario("object_exchange")
    keys = [
        (section, key)
        for schema in (SCHEMA, OPTIONAL_SCHEMA)
        for section, entries in schema.items()
        for key in entries
    ]
    keys += [("object", k) for k in OBJECT_SHAPES[scenario["object"]["shape"]]]
    keys += [
        (n, k) for n, a in ARRAY_SCHEMA.items() for e in scenario[n] for k in a.table.keys_of(e)
    ]
    assert [k for k in keys if not re.search(rf"^{k[1]}\s*=", bundled, re.M)] == []


def test_record_page_documents_every_field() -> None:
    from wbqp.record import REQUIRED_FIELDS

    table = _page("record.md")
    documented = set(re.findall(r"^\|([^|]+)\|", table, re.M))
    names = {n.strip(" `") for cell in documented for n in cell.split(",")}
    assert [f for f in (*REQUIRED_FIELDS, "task_names", "meta") if f not in names] == []


def _python_blocks(page: str) -> list[str]:
    return re.findall(r"^```python\n(.*?)^```", _page(page), re.M | re.S)


def test_getting_started_snippets_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    blocks = _python_blocks("getting-started.md")
    assert len(blocks) == 2
    namespace: dict[str, Any] = {}
    exec(compile(blocks[0], "getting-started.md", "exec"), namespace)
    record = namespace["record"]
    assert (tmp_path / "run.npz").is_file()
    assert len(record) == 100  # 0.2 s at 2 ms
    assert any("tip_3 touches" in what for _, what in record.meta["events"])
    exec(compile(blocks[1], "getting-started.md", "exec"), namespace)
    solution = namespace["solution"]
    assert np.all(np.abs(solution.x) <= 1 + 1e-6)  # the hard box holds


def test_custom_task_snippet_runs_and_checks_its_jacobian() -> None:
    blocks = _python_blocks("concepts.md")
    assert len(blocks) == 2
    namespace: dict[str, Any] = {}
    for block in blocks:
        exec(compile(block, "concepts.md", "exec"), namespace)
    robot, q, v, task = namespace["robot"], namespace["q"], namespace["v"], namespace["task"]
    assert v.shape == (robot.nv,)
    # level 1 of the IK step closes the midpoint error at the task's rate (gain 10 /s)
    J = task.compute_jacobian(
        namespace["grasp"], namespace["SystemState"](q, np.zeros((0, 5)), np.zeros(0))
    )
    np.testing.assert_allclose(-J @ v, -task.gain * namespace["error"](q), atol=1e-9)
