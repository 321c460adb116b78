"""Scenario files: every key declared once (range, sign, finite) and the relations between keys.

Issue 17: each input class is refused with a ScenarioError naming the file, the key, the
value and what is allowed.
"""

from __future__ import annotations

import re

import pytest

from wbqp.errors import ScenarioError
from wbqp.scenario import OPTIONAL_SCHEMA, RELATIONS, SCHEMA, bundled_scenarios, load_scenario

BUNDLED = bundled_scenarios()


def variant(tmp_path, old: str, new: str, name: str = "bad.toml"):
    """The bundled exchange with the assignment whose line starts with ``old`` replaced.

    The whole assignment goes: its line, or its lines if its list spans several.
    """
    text = BUNDLED["object_exchange"].read_text(encoding="utf-8")
    starts = [m.start() for m in re.finditer(rf"^{re.escape(old)}", text, re.M)]
    # "seed = 0" is in [bullet] and, later, in [faults]: the first one is meant
    assert len(starts) == 1 or old == "seed = 0", old
    start = starts[0]
    end = text.index("\n", start)
    line = text[start:end]
    if "[" in line.split("#")[0] and "]" not in line:
        end = text.index("\n", text.index("]", start))
    path = tmp_path / name
    path.write_text(text[:start] + new + text[end:])
    return path


def refused(path, *fragments: str) -> str:
    """Load ``path``, expect a ScenarioError naming the file and every fragment."""
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    message = str(info.value)
    assert message.startswith(f"{path}: "), message
    for fragment in fragments:
        assert fragment in message, (fragment, message)
    return message


# (old line start, new line, fragments the message must contain: key, value, what is allowed)
FIELD_CASES = [
    # durations and ramps > 0 (issue: ramp_duration = 0 crashed 2.6 s into the run)
    ("ramp_duration = 0.6", "ramp_duration = 0", ("phases.ramp_duration", "> 0 s", "got 0")),
    ("ramp_duration = 0.6", "ramp_duration = -0.6", ("phases.ramp_duration", "> 0 s", "-0.6")),
    ("duration = 4.5", "duration = 0.0", ("scenario.duration", "> 0 s", "got 0.0")),
    ("approach_end = 0.3", "approach_end = -0.3", ("phases.approach_end", "> 0 s")),
    # forces >= 0 (issue: holding_force = -2 moved the object 9 mm on PyBullet)
    ("holding_force = 2.0", "holding_force = -2.0", ("phases.holding_force", ">= 0 N", "-2.0")),
    ("sliding_force = 0.05", "sliding_force = -0.05", ("phases.sliding_force", ">= 0 N")),
    ("release_force = 0.01", "release_force = -1", ("phases.release_force", ">= 0 N")),
    # dt in a sane range (issue: dt = 1e-300 hung with no output)
    ("dt = 0.002", "dt = 1e-300", ("scenario.dt", "in [1e-05, 0.1] s", "1e-300")),
    ("dt = 0.002", "dt = 0.5", ("scenario.dt", "in [1e-05, 0.1] s", "0.5")),
    ("dt = 0.002", "dt = inf", ("scenario.dt", "finite number", "inf")),
    ("dt = 0.002", "dt = nan", ("scenario.dt", "finite number", "nan")),
    # gains >= 0, lengths and masses > 0
    ("object_pose = 50.0", "object_pose = -50.0", ("gains.object_pose", ">= 0 1/s", "-50.0")),
    ("posture = 1.0", "posture = -1.0", ("gains.posture", ">= 0 1/s")),
    ("moment_scale = 0.05", "moment_scale = 0", ("gains.moment_scale", "> 0 m")),
    ("mass = 0.2", "mass = 0.0", ("object.mass", "> 0 kg")),
    ("radius = 0.02", "radius = -0.02", ("object.radius", "> 0 m")),
    ("flat_half_x = 0.05", "flat_half_x = -0.05", ("object.flat_half_x", ">= 0 m")),
    ("rest_length = 0.005", "rest_length = 0", ("pads.rest_length", "> 0 m")),
    ("stiffness = 5.0e4", "stiffness = -5.0e4", ("pads.stiffness", "> 0 N/m")),
    ("damping = 5.0", "damping = -5.0", ("pads.damping", ">= 0 N s/m")),
    # angles and limits
    ("joint_band_deg = 110.0", "joint_band_deg = 0.0", ("limits.joint_band_deg", "(0, 180] deg")),
    ("joint_band_deg = 110.0", "joint_band_deg = 400.0", ("limits.joint_band_deg", "400.0")),
    ("palm_semi_axes", "palm_semi_axes = [0.10, -0.07]", ("limits.palm_semi_axes", "> 0 m")),
    ("palm_semi_axes", "palm_semi_axes = [0.10]", ("limits.palm_semi_axes", "must have 2")),
    ("contact_speed = 0.05", "contact_speed = 0.0", ("limits.contact_speed", "> 0 m/s")),
    (
        "finger_safety_distance",
        "finger_safety_distance = 0.0",
        ("finger_safety_distance", "> 0.001 m"),
    ),
    ("mu = 10.0", "mu = 0.0", ("projection.mu", "> 0 1/s")),
    # strings, booleans, choices
    ('name = "object_exchange"', 'name = " "', ("scenario.name", "non-empty string")),
    (
        'variant = "successive"',
        'variant = "other"',
        ("projection.variant", "allowed: successive, paper"),
    ),
    ("allow_outside_limits", "allow_outside_limits = 1", ("robot.allow_outside_limits", "bool")),
    ("start_q", 'start_q = ["a"]', ("robot.start_q", "list of numbers")),
    ("retreat_offset", "retreat_offset = [-0.03, nan]", ("phases.retreat_offset", "finite")),
    # optional sections: the same declarations
    ("stage1_period = 0.01", "stage1_period = -0.01", ("bullet.stage1_period", ">= 0 s")),
    ("force_noise = 0.0", "force_noise = -1.0", ("bullet.force_noise", ">= 0 N")),
    ("substeps = 5", "substeps = 0", ("bullet.substeps", ">= 1")),
    ("seed = 0", "seed = 1.5", ("bullet.seed", "must be an int")),
    ("arm_damping = 80.0", "arm_damping = -80.0", ("force_control.arm_damping", ">= 0 1/s")),
]


@pytest.mark.parametrize(("old", "new", "fragments"), FIELD_CASES, ids=[c[1] for c in FIELD_CASES])
def test_a_value_outside_its_field_is_refused_naming_file_key_value_and_range(
    tmp_path, old, new, fragments
):
    refused(variant(tmp_path, old, new), *fragments)


RELATION_CASES = [
    # the hand-over must finish within the run
    (
        "ramp_duration = 0.6",
        "ramp_duration = 3.0",
        ("phases.reconfigure_end + phases.ramp_duration <= scenario.duration", "= 3.0"),
    ),
    ("reconfigure_end = 2.6", "reconfigure_end = 0.2", ("0 < phases.approach_end <",)),
    # release below holding: else tips 1, 2 let go at once
    (
        "release_force = 0.01",
        "release_force = 2.5",
        ("phases.release_force < phases.holding_force",),
    ),
    # a pad cannot be compressed beyond its length: 500 N / 5e4 N/m = 10 mm > 5 mm
    (
        "holding_force = 2.0",
        "holding_force = 500.0",
        ("pads.stiffness < pads.rest_length", "500.0"),
    ),
    ("approach_depth", "approach_depth = 0.006", ("phases.approach_depth < pads.rest_length",)),
    ("C_low = 0.5", "C_low = 2.0", ("projection.C_low <= projection.C_bar",)),
    # K dt = 2000 * 0.002 = 4: the explicit-Euler task loop diverges
    (
        "object_pose = 50.0",
        "object_pose = 2000.0",
        ("scenario.dt < 2", "gains.object_pose = 2000.0"),
    ),
    ("stage1_period = 0.01", "stage1_period = 1e-9", ("bullet.stage1_period == 0 or",)),
    ("link_influence", "link_influence = 1e-5", ("limits.link_influence > 1e-4",)),
]


@pytest.mark.parametrize(
    ("old", "new", "fragments"), RELATION_CASES, ids=[c[1] for c in RELATION_CASES]
)
def test_a_failed_relation_is_refused_naming_the_keys_and_their_values(
    tmp_path, old, new, fragments
):
    message = refused(variant(tmp_path, old, new), *fragments)
    assert "must hold" in message


def test_non_utf8_file_is_a_scenario_error_not_a_unicode_traceback(tmp_path):
    text = BUNDLED["object_exchange"].read_bytes()
    path = tmp_path / "latin1.toml"
    path.write_bytes(text.replace(b"# SI units", b"# \xe9t\xe9 SI units", 1))
    message = refused(path, "not UTF-8 text")
    assert "byte" in message


def test_defaults_satisfy_their_own_fields_and_relations_name_declared_keys():
    for section, fields in {**SCHEMA, **OPTIONAL_SCHEMA}.items():
        for key, field in fields.items():
            if section in OPTIONAL_SCHEMA:
                assert not field.required, (section, key)
            if not field.required:
                assert field.problem(f"{section}.{key}", field.default) is None, (section, key)
    assert [k for k, f in SCHEMA["robot"].items() if not f.required] == ["allow_outside_limits"]
    known = {f"{s}.{k}" for s, fields in {**SCHEMA, **OPTIONAL_SCHEMA}.items() for k in fields}
    for relation in RELATIONS:
        assert set(relation.keys) <= known, relation.text


def test_bundled_scenarios_satisfy_every_field_and_relation():
    for name in BUNDLED:
        scenario = load_scenario(name)
        assert scenario["robot"]["allow_outside_limits"] is False
        assert scenario.dt == pytest.approx(0.002)


def test_start_outside_the_joint_limits_is_refused_unless_the_scenario_allows_it(tmp_path):
    from wbqp.control import Controller

    start = "0.587, -1.177, 0.306, 1.404, -1.658, -0.887, 1.597"
    rest = "-0.903, 1.391, -0.013, -1.094, 1.658, 0.757, -1.206"
    bad = variant(tmp_path, "start_q", f"start_q = [{start.replace('0.587', '3.0')}, {rest}]")
    with pytest.raises(ScenarioError) as info:
        Controller.from_scenario(bad)
    message = str(info.value)
    assert message.startswith(f"{bad}: robot.start_q: joint ")
    assert "= 3 " in message and "[-2.618, 2.618]" in message
    assert "robot.allow_outside_limits = true" in message
    allowed = tmp_path / "allowed.toml"
    allowed.write_text(
        re.sub(
            r"^allow_outside_limits = false",
            "allow_outside_limits = true",
            bad.read_text(),
            flags=re.M,
        )
    )
    controller = Controller.from_scenario(allowed)
    assert controller.state.q.shape == (14,)


def test_start_of_the_wrong_length_names_the_key_and_the_robot(tmp_path):
    from wbqp.control import Controller

    text = BUNDLED["object_exchange"].read_text(encoding="utf-8")
    short = re.sub(r"start_q = \[[^\]]*\]", "start_q = [0.1, 0.2]", text, count=1)
    path = tmp_path / "short.toml"
    path.write_text(short)
    with pytest.raises(ScenarioError, match=r"robot\.start_q must have 14 numbers .*got 2"):
        Controller.from_scenario(path)
