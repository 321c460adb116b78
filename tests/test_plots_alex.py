"""Figs. 5-9 of a 3-D run (Alex: 6 contacts of 10 fingertips), fingers named from the record."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from wbqp.model import erd
from wbqp.plots import FIGURES, paper_figures

from .alex_record import short_alex_run
from .test_plots import _axes_problems, _note

pytestmark = pytest.mark.skipif(not erd.is_installed(), reason="needs example-robot-data")


@pytest.fixture(scope="module")
def figures():
    _, record = short_alex_run()
    return paper_figures(record)


def _labels(ax: Any) -> list[str]:
    return [line.get_label() for line in ax.get_lines()]


def test_every_panel_is_labelled_and_shows_the_six_contacts(figures, monkeypatch):
    import tests.test_plots as planar

    # the 3-D manipulability is a product of three singular values: m^3
    monkeypatch.setattr(planar, "UNIT", re.compile(r"\((s|m|rad|N|m\^[23]|dimensionless[^)]*)\)"))
    assert _axes_problems(figures) == []
    position, orientation = figures["fig5_pose_error"].axes[:2]
    expected = ["Left_thumb", "Left_index", "Left_middle", "Right_thumb", "Right_index",
                "Right_middle"]  # fmt: skip
    for ax in (position, orientation):
        assert _labels(ax) == expected and _note(ax) == ""
        for line in ax.get_lines():  # a real error through every chain, not a flat zero
            assert np.nanmax(line.get_ydata()) > 0
    assert "alex_psyonic_hands" in figures["fig5_pose_error"].texts[0].get_text()


def test_a_fingertip_has_one_colour_in_every_figure(figures):
    pose = {
        line.get_label(): line.get_color()
        for line in figures["fig5_pose_error"].axes[0].get_lines()
    }
    manipulability = figures["fig8_manipulability_palm"].axes[0]
    colours = {line.get_label(): line.get_color() for line in manipulability.get_lines()}
    assert all(colours[name] == colour for name, colour in pose.items())


def test_manipulability_of_the_ten_fingertips_in_m3(figures):
    manipulability, palm = figures["fig8_manipulability_palm"].axes[:2]
    labels = _labels(manipulability)
    fingers = [
        f"{s}_{f}" for s in ("Left", "Right") for f in ("thumb", "index", "middle", "ring", "pinky")
    ]
    assert labels == [*fingers, "threshold w_bar"]
    assert manipulability.get_ylabel().endswith("(m^3)")
    assert manipulability.get_legend() is not None
    values = np.array([line.get_ydata() for line in manipulability.get_lines()[:10]])
    assert np.all(values > 0.05)  # above w_bar
    assert "sigma_P = 0 throughout" in _note(palm)


def test_residuals_force_note_and_stack_rows(figures):
    eps_f, eps_m = figures["fig7_residuals"].axes[:2]
    assert len(eps_f.get_lines()) == 1 and len(eps_m.get_lines()) == 1
    (force,) = figures["fig6_force_error"].axes
    assert "ideal plant" in _note(force)
    _, record = short_alex_run()
    stack = figures["fig9_stack_status"].axes[0]
    names = [t.get_text() for t in stack.get_yticklabels()]
    assert names == [str(n) for n in record["task_names"]] and len(names) > 20


def test_wbqp_run_plots_writes_the_five_figures(tmp_path: Path) -> None:
    from wbqp.cli import main

    out = tmp_path / "figures"
    code = main(["run", "alex_bimanual_hold", "--duration", "0.01", "--quiet", "--plots", str(out)])
    assert code == 0
    paths = sorted(out.glob("*.png"))
    assert [p.stem for p in paths] == sorted(FIGURES)
    assert all(p.read_bytes().startswith(b"\x89PNG") and p.stat().st_size > 20_000 for p in paths)
