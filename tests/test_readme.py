"""The README's Python snippets run as written."""

from __future__ import annotations

from pathlib import Path

import numpy as np

README = Path(__file__).resolve().parents[1] / "README.md"


def _snippet(section: str) -> str:
    text = README.read_text(encoding="utf-8")
    body = text[text.index(f"## {section}") :]
    return body.split("```python", 1)[1].split("```", 1)[0]


def test_your_own_robot_snippet() -> None:
    namespace: dict[str, object] = {}
    exec(compile(_snippet("Your own robot"), "README.md", "exec"), namespace)
    robot, q, tips = namespace["robot"], namespace["q"], namespace["tips"]
    for task in tips:  # type: ignore[attr-defined]
        error = task.target - robot.frame_position(task.tip, q)  # type: ignore[attr-defined]
        assert np.linalg.norm(error) < 1e-5  # 100 ticks of gain 10 /s close 2 cm to ~1e-6
    assert namespace["v"].shape == (robot.nv,)  # type: ignore[attr-defined]


def test_viewing_a_run_snippet(tmp_path, monkeypatch) -> None:
    """The viewer snippet defines every name it uses, and writes a self-contained page."""
    monkeypatch.chdir(tmp_path)
    namespace: dict[str, object] = {}
    exec(compile(_snippet("Viewing a run"), "README.md", "exec"), namespace)
    namespace["viewer"].close()  # type: ignore[attr-defined]
    page = (tmp_path / "run.html").read_text(encoding="utf-8")
    assert "<script" in page and "http://" not in page.split("<body", 1)[0]
