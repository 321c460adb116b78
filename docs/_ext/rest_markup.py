"""Griffe extension: the reST markup of wbqp's docstrings, rendered as Markdown for mkdocstrings.

wbqp's docstrings are Google style with a few reST constructs (they read well in ``help()``
and in editors). mkdocstrings renders docstring text as Markdown, so before rendering this
extension rewrites, in every docstring of the loaded package:

* Sphinx roles (``:class:`Level```, ``:meth:`~.stack.TaskStack.levels```, ``:mod:`.config```)
  into *optional* autorefs cross-references: a link where the target is documented in the
  site, plain code where it is not (an optional reference never fails ``mkdocs build
  --strict``). The target is resolved in the docstring's scope (its module's imports and
  members), as Sphinx would; a leading ``~`` shows only the last component.
* ``:math:`x``` into inline math and ``.. math::`` blocks into display math (arithmatex).
* A paragraph ending in ``::`` (a reST literal block follows) into one ending in ``:``.
* ``a, b: description`` in an ``Args:`` section (two parameters described together) into one
  entry per parameter, so that each is checked against the signature.

Configured in ``mkdocs.yml`` under the Python handler's ``extensions``; not part of wbqp.
"""

from __future__ import annotations

import ast
import html
import re
from typing import Any

import griffe

ROLE = re.compile(r":(?:py:)?(class|func|meth|mod|data|attr|exc|obj|const):`([^`]+)`")
MATH_ROLE = re.compile(r":math:`([^`]+)`")
MATH_DIRECTIVE = re.compile(r"^(?P<indent>[ \t]*)\.\. math::[ \t]*(?P<inline>.*)$")


def _resolve(obj: griffe.Object, target: str, lazy: dict[str, dict[str, str]]) -> str:
    """Full dotted path of a role's target, seen from ``obj`` (the target itself if unknown).

    ``lazy`` maps the names a package re-exports lazily (``wbqp._LAZY``: ``wbqp.Robot`` is
    ``wbqp.model.robot.Robot``) to their modules.
    """
    module = obj if isinstance(obj, griffe.Module) else obj.module
    if target.startswith("."):
        package = module if module.is_init_module else module.parent
        base = package.path if package is not None else module.path
        return f"{base}{target}"
    head, _, rest = target.partition(".")
    try:
        path = obj.resolve(head)
    except (griffe.NameResolutionError, AttributeError, KeyError):
        path = head
    path = f"{path}.{rest}" if rest else path
    package, _, name = path.partition(".")
    first, _, tail = name.partition(".")
    if first in lazy.get(package, {}):
        path = f"{lazy[package][first]}.{first}" + (f".{tail}" if tail else "")
    return path


def _role(obj: griffe.Object, match: re.Match[str], lazy: dict[str, dict[str, str]]) -> str:
    kind, text = match.group(1), match.group(2).strip()
    short = text.startswith("~")
    target = text.lstrip("~")
    shown = target.lstrip(".")
    if short:
        shown = shown.rsplit(".", 1)[-1]
    if kind in ("func", "meth"):
        shown += "()"
    identifier = _resolve(obj, target, lazy)
    return (
        f'<autoref identifier="{html.escape(identifier)}" optional>'
        f"<code>{html.escape(shown)}</code></autoref>"
    )


def _math_blocks(text: str) -> str:
    """``.. math::`` (inline or followed by an indented block) into ``$$ ... $$``."""
    lines = text.splitlines()
    out: list[str] = []
    i = 0
    while i < len(lines):
        found = MATH_DIRECTIVE.match(lines[i])
        if found is None:
            out.append(lines[i])
            i += 1
            continue
        indent = found.group("indent")
        body = [found.group("inline").strip()] if found.group("inline").strip() else []
        i += 1
        while i < len(lines) and (
            not lines[i].strip() or len(lines[i]) - len(lines[i].lstrip()) > len(indent)
        ):
            body.append(lines[i].strip())
            i += 1
        while body and not body[-1]:
            body.pop()
        while body and not body[0]:
            body.pop(0)
        out += [f"{indent}$$", *(f"{indent}{line}" for line in body if line), f"{indent}$$", ""]
    return "\n".join(out)


def _literal_markers(text: str) -> str:
    """``text::`` before an indented block into ``text:`` (Markdown's indented code block)."""
    return re.sub(r"(?<=\S)::[ \t]*$", ":", text, flags=re.MULTILINE)


SECTION = re.compile(r"^(?P<indent>[ \t]*)(?P<title>[A-Z][A-Za-z ]*):[ \t]*$")
JOINT_PARAMETERS = re.compile(r"^(?P<indent>[ \t]+)(?P<names>\w+(?:, \w+)+): (?P<text>.*)$")


def _split_joint_parameters(text: str) -> str:
    """``a, b: text`` under ``Args:`` into ``a: text`` and ``b: text`` (continuations kept)."""
    lines = text.splitlines()
    out: list[str] = []
    in_args = False
    i = 0
    while i < len(lines):
        line = lines[i]
        section = SECTION.match(line)
        if section is not None:
            in_args = section.group("title") in ("Args", "Arguments", "Parameters")
        joint = JOINT_PARAMETERS.match(line) if in_args else None
        if joint is None:
            out.append(line)
            i += 1
            continue
        indent = joint.group("indent")
        body = [joint.group("text")]
        i += 1
        while i < len(lines) and len(lines[i]) - len(lines[i].lstrip()) > len(indent):
            body.append(lines[i].strip())
            i += 1
        for name in joint.group("names").split(", "):
            out.append(f"{indent}{name}: {body[0]}")
            out += [f"{indent}    {line}" for line in body[1:]]
    return "\n".join(out)


def convert(obj: griffe.Object, text: str, lazy: dict[str, dict[str, str]]) -> str:
    """The docstring ``text`` of ``obj`` with its reST markup rewritten as Markdown."""
    text = _split_joint_parameters(text)
    text = _math_blocks(text)
    text = MATH_ROLE.sub(lambda m: f"${m.group(1)}$", text)
    text = ROLE.sub(lambda m: _role(obj, m, lazy), text)
    return _literal_markers(text)


def _lazy_exports(pkg: griffe.Module) -> dict[str, str]:
    """The package's ``_LAZY`` dictionary (name -> module), empty if it has none."""
    member = pkg.members.get("_LAZY")
    value = getattr(member, "value", None)
    if value is None:
        return {}
    try:
        lazy = ast.literal_eval(str(value))
    except (ValueError, SyntaxError):
        return {}
    return {str(k): str(v) for k, v in lazy.items()} if isinstance(lazy, dict) else {}


class RestMarkup(griffe.Extension):
    """Rewrite every docstring of a loaded package once the whole package is known."""

    def on_package(self, *, pkg: griffe.Module, **kwargs: Any) -> None:
        """Visit every object of ``pkg`` (aliases excluded: their targets are visited)."""
        lazy = {pkg.name: _lazy_exports(pkg)}
        stack: list[griffe.Object] = [pkg]
        while stack:
            obj = stack.pop()
            if obj.docstring is not None:
                obj.docstring.value = convert(obj, obj.docstring.value, lazy)
            stack.extend(m for m in obj.members.values() if not m.is_alias)  # type: ignore[misc]
