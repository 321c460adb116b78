"""The paper's figures explain themselves: labels with units, legends, notes on empty panels."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from wbqp.cli import main
from wbqp.control import Controller
from wbqp.plants import KinematicPlant
from wbqp.plots import FIGURES, paper_figures, plot_paper_figures
from wbqp.record import Record
from wbqp.scenario import load_scenario
from wbqp.simulation import simulate

UNIT = re.compile(r"\((s|m|rad|N|m\^2|dimensionless[^)]*)\)")


@pytest.fixture(scope="module")
def ideal_record() -> Record:
    scenario = load_scenario("object_exchange")
    controller = Controller.from_scenario(scenario)
    plant = KinematicPlant(scenario)
    return simulate(scenario, controller, plant, duration=0.1, progress=False)


@pytest.fixture(scope="module")
def bullet_record(tmp_path_factory: pytest.TempPathFactory) -> Record:
    pytest.importorskip("pybullet")
    out = tmp_path_factory.mktemp("bullet") / "run.npz"
    args = ["run", "object_exchange", "--plant", "bullet", "--duration", "0.3", "--quiet"]
    assert main([*args, "--out", str(out)]) == 0
    return Record.load(out)


def _axes_problems(figures: dict[str, Any]) -> list[str]:
    """Every axis labelled with a quantity and a unit; every encoding explained."""
    problems = []
    for name, fig in figures.items():
        for k, ax in enumerate(fig.axes):
            where = f"{name} axes {k} ({ax.get_title()!r})"
            if ax.get_label() == "<colorbar>":  # a colour bar names its values only
                if not ax.get_ylabel():
                    problems.append(f"{where}: colour bar without a label")
                continue
            for axis, label in (("x", ax.get_xlabel()), ("y", ax.get_ylabel())):
                if not label:
                    problems.append(f"{where}: no {axis} label")
            if not UNIT.search(ax.get_xlabel()):
                problems.append(f"{where}: x label {ax.get_xlabel()!r} has no unit")
            # Fig. 9's rows are tasks (no unit), named by their tick labels
            if not UNIT.search(ax.get_ylabel()) and not ax.get_images():
                problems.append(f"{where}: y label {ax.get_ylabel()!r} has no unit")
            if len(ax.get_lines()) > 1 and ax.get_legend() is None:
                problems.append(f"{where}: {len(ax.get_lines())} lines and no legend")
            for image in ax.get_images():
                if image.colorbar is None:
                    problems.append(f"{where}: image without a colour bar")
    return problems


def _note(ax: Any) -> str:
    """The centred note of a panel with nothing to show ('' if none)."""
    return " ".join(t.get_text() for t in ax.texts if t.get_position() == (0.5, 0.5))


def test_ideal_plant_figures_are_labelled_and_say_what_they_cannot_show(ideal_record):
    figures = paper_figures(ideal_record)
    assert list(figures) == list(FIGURES)
    assert _axes_problems(figures) == []
    (force,) = figures["fig6_force_error"].axes
    assert not force.get_lines() and "ideal plant" in _note(force)
    assert np.all(ideal_record["palm_sigma"] >= 0.0)  # no palm inside S in this run
    manipulability, palm = figures["fig8_manipulability_palm"].axes
    assert not palm.get_lines() and "sigma_P = 0 throughout" in _note(palm)
    assert len(manipulability.get_lines()) == 5  # four fingers and w_bar
    assert _note(manipulability) == ""


def test_bullet_figures_are_labelled_and_show_the_force_error(bullet_record):
    figures = paper_figures(bullet_record)
    assert _axes_problems(figures) == []
    (force,) = figures["fig6_force_error"].axes
    assert len(force.get_lines()) == 4 and _note(force) == ""
    hqp_bar = next(ax for ax in figures["fig9_stack_status"].axes if ax.get_label() == "<colorbar>")
    assert [t.get_text() for t in hqp_bar.get_yticklabels()] == ["0: not met", "1: met"]


def test_overlaid_runs_of_two_plants_are_told_apart(ideal_record, bullet_record):
    figures = paper_figures([ideal_record, bullet_record])
    assert _axes_problems(figures) == []
    (force,) = figures["fig6_force_error"].axes  # only the PyBullet run has a force error
    labels = [line.get_label() for line in force.get_lines()]
    assert len(labels) == 4 and all(label.endswith("on bullet") for label in labels)


def test_projection_colour_bar_is_the_activation(ideal_record):
    scenario = load_scenario("object_exchange")
    controller = Controller.from_scenario(scenario, solver="projection")
    plant = KinematicPlant(scenario)
    record = simulate(scenario, controller, plant, duration=0.02, progress=False)
    figures = paper_figures(record)
    assert _axes_problems(figures) == []
    bar = next(ax for ax in figures["fig9_stack_status"].axes if ax.get_label() == "<colorbar>")
    assert "rho" in bar.get_ylabel()


def test_plot_paper_figures_writes_one_png_per_figure(ideal_record, tmp_path: Path):
    paths = plot_paper_figures(ideal_record, tmp_path / "figures")
    assert [p.name for p in paths] == [f"{name}.png" for name in FIGURES]
    assert all(p.read_bytes().startswith(b"\x89PNG") for p in paths)
