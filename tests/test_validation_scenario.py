"""Scenario files: every key declared once (range, sign, finite) and the relations between keys.

Issue 17: each input class is refused with a ScenarioError naming the file, the key, the
value and what is allowed.
"""

from __future__ import annotations

import re

import pytest

from wbqp.errors import ScenarioError
from wbqp.scenario import (
    ARRAY_SCHEMA,
    OBJECT_SHAPES,
    OPTIONAL_SCHEMA,
    PHASE_KINDS,
    RELATIONS,
    SCHEMA,
    bundled_scenarios,
    load_scenario,
)

BUNDLED = bundled_scenarios()


# assignments that start more than one line of the bundled file: the first one is meant
FIRST_OF_SEVERAL = (
    "seed = 0",
    "force = 2.0",
    "force = 0.0",
    "active = true",
    'type = "planar_sliding"',
)


def variant(tmp_path, old: str, new: str, name: str = "bad.toml"):
    """The bundled exchange with the assignment whose line starts with ``old`` replaced.

    The whole assignment goes: its line, or its lines if its list spans several.
    """
    text = BUNDLED["object_exchange"].read_text(encoding="utf-8")
    starts = [m.start() for m in re.finditer(rf"^{re.escape(old)}", text, re.M)]
    assert len(starts) == 1 or (starts and old in FIRST_OF_SEVERAL), old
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
    ("duration = 0.6", "duration = 0", ("phases[2].duration", "> 0 s", "got 0")),
    ("duration = 0.6", "duration = -0.6", ("phases[2].duration", "> 0 s", "-0.6")),
    ("duration = 4.5", "duration = 0.0", ("scenario.duration", "> 0 s", "got 0.0")),
    ("deadline = 0.3", "deadline = -0.3", ("phases[0].deadline", "> 0 s")),
    # forces >= 0 (issue: holding_force = -2 moved the object 9 mm on PyBullet)
    ("force = 2.0", "force = -2.0", ("contacts[0].force", ">= 0 N", "-2.0")),
    ("force = 0.05", "force = -0.05", ("phases[0].force", ">= 0 N")),
    ("forces = [2.0", "forces = [2.0, -2.0, 0.0, 0.0]", ("phases[2].forces", ">= 0 N")),
    ("stop_below = 0.01", "stop_below = -1", ("phases[2].stop_below", ">= 0 N")),
    ("tolerance = 0.0", "tolerance = -1e-9", ("phases[1].tolerance", ">= 0")),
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
    ("depth = 0.0005", "depth = -0.0005", ("phases[0].depth", ">= 0 m")),
    # angles and limits
    ("joint_band_deg = 110.0", "joint_band_deg = 0.0", ("limits.joint_band_deg", "(0, 180] deg")),
    ("joint_band_deg = 110.0", "joint_band_deg = 400.0", ("limits.joint_band_deg", "400.0")),
    ("palm_semi_axes", "palm_semi_axes = [0.10, -0.07]", ("limits.palm_semi_axes", "> 0 m")),
    (
        "palm_semi_axes",
        "palm_semi_axes = [0.10]",
        ("limits.palm_semi_axes", "has 2 entries, or 3 with 3-D contacts", "1 entries"),
    ),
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
    # the robot's source (issue 14): a name, or a URDF file, and a profile
    ('urdf = ""', "urdf = 3", ("robot.urdf", "must be a str", "3")),
    ('profile = ""', "profile = false", ("robot.profile", "must be a str", "False")),
    # the object: its shape, the size keys of that shape, its pose
    (
        'shape = "rounded_rectangle"',
        'shape = "torus"',
        ("object.shape = 'torus'", "allowed: rounded_rectangle, sphere, spheroid, cylinder"),
    ),
    (
        'shape = "rounded_rectangle"',
        'shape = "sphere"',
        ("unknown key object.flat_half_x (known: shape, mass", "radius)", "for shape = 'sphere'"),
    ),
    ("orientation", "orientation = [0.0, 0.0]", ("object.orientation", "must have 3")),
    ("orientation", "orientation = [0.0, 0.0, inf]", ("object.orientation", "finite")),
    # contacts: a fingertip, a contact type, whether in contact at the start
    ('tip = "tip_1"', 'tip = ""', ("contacts[0].tip", "non-empty string")),
    (
        'type = "planar_sliding"',
        'type = "rolling"',
        ("contacts[2].type = 'rolling'", "allowed: fixed, sliding, planar_fixed, planar_sliding"),
    ),
    ("active = true", "active = 1", ("contacts[0].active", "bool", "got 1")),
    # the phase script: a kind, the keys of that kind, their lists
    (
        'kind = "approach"',
        'kind = "wave"',
        ("phases[0].kind = 'wave'", "allowed: hold, approach, reconfigure, ramp, release"),
    ),
    ('name = "transfer"', "name = 3", ("phases[2].name", "must be a str")),
    ('tips = ["tip_3", "tip_4"]', "tips = []", ("phases[0].tips", "non-empty strings")),
    ('tips = ["tip_3", "tip_4"]', 'tips = ["tip_3", " "]', ("phases[0].tips", "non-empty")),
    ('fix = ["tip_3", "tip_4"]', 'fix = "tip_3"', ("phases[2].fix", "list of strings")),
    (
        "offsets",
        "offsets = [[-0.03, 0.03, 0.0], [-0.03, nan, 0.0]]",
        ("phases[4].offsets[1]", "finite"),
    ),
    ("offsets", "offsets = [[-0.03, 0.03], [-0.03, -0.03]]", ("phases[4].offsets[0]", "have 3")),
    ("offsets", "offsets = [-0.03, 0.03, 0.0]", ("phases[4].offsets[0]", "list of numbers")),
    (
        "depth = 0.0005",
        "depth = 0.0005\nduration = 1.0",
        ("unknown key phases[0].duration (known: kind, name, tips, depth", "kind = 'approach'"),
    ),
    ("depth = 0.0005", "", ("missing key phases[0].depth for kind = 'approach'",)),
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
        "duration = 0.6",
        "duration = 3.0",
        ("phases[2] (ramp) ends at 5.6 s, after scenario.duration = 4.5 s",),
    ),
    (
        "deadline = 2.6",
        "deadline = 0.2",
        ("phases[1].deadline = 0.2 s (reconfigure) is not in (0.3, 4.5) s",),
    ),
    ("deadline = 2.6", "deadline = 4.5", ("phases[1].deadline = 4.5 s", "(0.3, 4.5) s")),
    # the ramp's stop below the force it lowers: else tips 1, 2 let go at once
    (
        "stop_below = 0.01",
        "stop_below = 2.5",
        ("a ramp's stop_below <", "phases[2].stop_below = 2.5 N is not below 2 N", "tip_1"),
    ),
    # a pad cannot be compressed beyond its length: 500 N / 5e4 N/m = 10 mm > 5 mm
    (
        "force = 2.0",
        "force = 500.0",
        ("pads.stiffness < pads.rest_length", "contacts[0].force = 500 N", "0.01 m"),
    ),
    (
        "forces = [2.0",
        "forces = [2.0, 500.0, 0.0, 0.0]",
        ("phases[2].forces[1] = 500 N compresses the pads",),
    ),
    (
        "depth = 0.0005",
        "depth = 0.006",
        ("every approach depth < pads.rest_length", "phases[0].depth = 0.006 m"),
    ),
    ("C_low = 0.5", "C_low = 2.0", ("projection.C_low <= projection.C_bar",)),
    # K dt = 2000 * 0.002 = 4: the explicit-Euler task loop diverges
    (
        "object_pose = 50.0",
        "object_pose = 2000.0",
        ("scenario.dt < 2", "gains.object_pose = 2000.0"),
    ),
    ("stage1_period = 0.01", "stage1_period = 1e-9", ("bullet.stage1_period == 0 or",)),
    ("link_influence", "link_influence = 1e-5", ("limits.link_influence > 1e-4",)),
    # the robot: a name or a URDF file, not both
    ('urdf = ""', 'urdf = "robot.urdf"', ("exactly one of robot.name and robot.urdf",)),
    ('name = "planar_bimanual"', 'name = ""', ("exactly one of robot.name and robot.urdf",)),
    # contacts: one per tip, all planar or none, no force before the contact
    (
        'tip = "tip_2"',
        'tip = "tip_1"',
        ("the contacts' tips are distinct", "tips tip_1, tip_1, tip_3, tip_4"),
    ),
    (
        'type = "planar_sliding"',
        'type = "sliding"',
        ("every contact type is planar", "planar_fixed, planar_fixed, sliding, planar_sliding"),
    ),
    ("force = 0.0", "force = 1.0", ("contacts[2]: active or force == 0 must hold",)),
    # the script acts on the contacts' tips, in a state it can act on
    (
        'tips = ["tip_3", "tip_4"]',
        'tips = ["tip_3", "tip_9"]',
        ("phases[0].tips names 'tip_9', which no contact has", "contacts: tip_1, tip_2"),
    ),
    (
        'tips = ["tip_3", "tip_4"]',
        'tips = ["tip_1", "tip_4"]',
        ("phases[0].tips: 'tip_1' must be inactive",),
    ),
    ('fix = ["tip_3", "tip_4"]', 'fix = ["tip_5"]', ("phases[2].fix names 'tip_5'",)),
    (
        'tips = ["tip_3", "tip_4", "tip_1", "tip_2"]',
        'tips = ["tip_3", "tip_4", "tip_1", "tip_1"]',
        ("phases[2]: no tip named twice in tips must hold",),
    ),
    (
        "forces = [2.0",
        "forces = [2.0, 2.0, 0.0]",
        ("phases[2]: len(forces) == len(tips) must hold", "one target force per tip"),
    ),
    (
        "offsets",
        "offsets = [[-0.03, 0.03, 0.0]]",
        ("phases[4]: len(offsets) == len(tips) must hold",),
    ),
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
    tables = {
        **{f"object/{shape}": keys for shape, keys in OBJECT_SHAPES.items()},
        **{f"phases/{kind}": keys for kind, keys in PHASE_KINDS.items()},
        **{name: array.table.fields for name, array in ARRAY_SCHEMA.items()},
    }
    for section, fields in {**SCHEMA, **OPTIONAL_SCHEMA, **tables}.items():
        for key, field in fields.items():
            if section in OPTIONAL_SCHEMA:
                assert not field.required, (section, key)
            if not field.required:
                assert field.problem(f"{section}.{key}", field.default) is None, (section, key)
    assert [k for k, f in SCHEMA["robot"].items() if not f.required] == [
        "name",
        "urdf",
        "profile",
        "allow_outside_limits",
    ]
    known = {f"{s}.{k}" for s, fields in {**SCHEMA, **OPTIONAL_SCHEMA}.items() for k in fields}
    for relation in RELATIONS:
        assert set(relation.keys) <= known | set(ARRAY_SCHEMA), relation.text
    for name, array in ARRAY_SCHEMA.items():
        every = set(array.table.every_key())
        for relation in array.table.relations:
            assert set(relation.keys) <= every, (name, relation.text)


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
