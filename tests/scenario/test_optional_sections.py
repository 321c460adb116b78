"""Optional scenario sections ([force_control], [bullet]): defaults, validation (issue 6)."""

from __future__ import annotations

import dataclasses
import re

import pytest

from wbqp.errors import ScenarioError
from wbqp.scenario import OPTIONAL_SCHEMA, SCHEMA, bundled_scenarios, load_scenario

BUNDLED = bundled_scenarios()
DEFAULTS = {s: {k: f.default for k, f in keys.items()} for s, keys in OPTIONAL_SCHEMA.items()}


def without_optional(text: str) -> str:
    """The file with its optional sections (everything from the first of them) cut off."""
    cut = min(text.index(f"[{section}]") for section in OPTIONAL_SCHEMA)
    return text[:cut]


def write(tmp_path, text, name="variant.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


TUNED = {
    "alex_bimanual_hold": {"force_control": {"holding_integral"}, "bullet": {"fix_start_contacts"}},
    "alex_hand_over": {
        "force_control": set(
            "position normal_position integral integral_limit arm_stiffness arm_damping"
            " arm_integral holding_integral".split()
        ),
        "bullet": {
            "friction_holding",
            "link_clearance",
            "grasp_force_planner",
            "planner_friction",
            "planner_max_change",
        },
    },
}
"""Optional keys a bundled scenario sets away from the default (each says why in its file)."""


def test_bundled_files_list_every_optional_key_at_its_default():
    for name, path in BUNDLED.items():
        text = path.read_text()
        scenario = load_scenario(name)
        for section, keys in OPTIONAL_SCHEMA.items():
            assert f"[{section}]" in text, (name, section)
            tuned = TUNED.get(name, {}).get(section, set())
            values = {k: v for k, v in scenario[section].items() if k not in tuned}
            assert values == {k: v for k, v in DEFAULTS[section].items() if k not in tuned}, (
                name,
                section,
            )
            for key in tuned:
                assert scenario[section][key] != DEFAULTS[section][key], (name, section, key)
            for key in keys:
                assert re.search(rf"^{key} = ", text, re.M), (name, section, key)


def test_defaults_are_the_stage2_defaults():
    from wbqp.control.force import ForceGains

    gains = dataclasses.asdict(ForceGains())
    assert gains == DEFAULTS["force_control"]


def test_optional_sections_may_be_left_out(tmp_path):
    text = without_optional(BUNDLED["object_exchange"].read_text())
    assert "[bullet]" not in text and "[force_control]" not in text
    scenario = load_scenario(write(tmp_path, text))
    for section in OPTIONAL_SCHEMA:
        assert dict(scenario[section]) == DEFAULTS[section]
    # the required sections are unchanged
    full = load_scenario("object_exchange")
    for section in SCHEMA:
        assert dict(scenario[section]) == dict(full[section])


def test_missing_keys_take_their_defaults(tmp_path):
    text = without_optional(BUNDLED["object_exchange"].read_text())
    text += "\n[bullet]\nsubsteps = 4\nforce_noise = 0.02\n\n[force_control]\nintegral = 10.0\n"
    scenario = load_scenario(write(tmp_path, text))
    assert scenario["bullet"]["substeps"] == 4
    assert scenario["bullet"]["force_noise"] == 0.02
    assert scenario["bullet"]["friction_holding"] == DEFAULTS["bullet"]["friction_holding"]
    assert scenario["force_control"]["integral"] == 10.0
    assert scenario["force_control"]["position"] == DEFAULTS["force_control"]["position"]
    assert set(scenario["bullet"]) == set(OPTIONAL_SCHEMA["bullet"])


@pytest.mark.parametrize(
    ("section", "line", "message"),
    [
        (
            "bullet",
            "substep = 4",
            r"unknown key bullet\.substep \(known: integration, stage1_period, substeps",
        ),
        (
            "bullet",
            'integration = "rk4"',
            r"bullet\.integration = 'rk4' \(allowed: implicit, explicit\)",
        ),
        ("force_control", "k_z = 1.0", r"unknown key force_control\.k_z"),
        ("bullet", "substeps = 4.0", r"bullet\.substeps must be an int, got 4\.0"),
        ("bullet", "substeps = true", r"bullet\.substeps must be an int, got True"),
        ("bullet", "substeps = 0", r"bullet\.substeps must be >= 1"),
        ("bullet", 'friction_holding = "high"', r"bullet\.friction_holding must be a finite"),
        ("bullet", "friction_sliding = -0.1", r"bullet\.friction_sliding must be >= 0"),
        ("bullet", "friction_velocity = 0.0", r"bullet\.friction_velocity must be > 0"),
        ("bullet", "force_noise = nan", r"bullet\.force_noise must be a finite number"),
        ("bullet", "seed = -1", r"bullet\.seed must be >= 0"),
        ("bullet", "grasp_force_planner = 1", r"grasp_force_planner must be a bool, got 1"),
        ("force_control", "integral = -40.0", r"force_control\.integral must be >= 0"),
        ("force_control", "arm_force_feedforward = 1", r"must be a bool"),
    ],
)
def test_present_keys_are_validated(tmp_path, section, line, message):
    text = without_optional(BUNDLED["object_exchange"].read_text())
    path = write(tmp_path, text + f"\n[{section}]\n{line}\n")
    with pytest.raises(ScenarioError, match=message) as info:
        load_scenario(path)
    assert str(path) in str(info.value)


def test_unknown_sections_are_still_rejected_and_optional_ones_must_be_tables(tmp_path):
    text = without_optional(BUNDLED["object_exchange"].read_text())
    with pytest.raises(ScenarioError, match=r"unknown section \[mujoco\].*bullet"):
        load_scenario(write(tmp_path, text + "\n[mujoco]\nsubsteps = 4\n"))
    bad = text.replace("[scenario]", "bullet = 3\n\n[scenario]", 1)
    with pytest.raises(ScenarioError, match=r"\[bullet\] must be a table"):
        load_scenario(write(tmp_path, bad, "bad.toml"))
