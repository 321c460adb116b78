"""The ``[faults]`` section: declared once, validated where it enters, windows and kinds."""

from __future__ import annotations

import pytest

from wbqp.errors import InvalidInput, ScenarioError
from wbqp.faults import KINDS, PLANT_ONLY, SCHEMA, STATIC, TRANSIENT, FaultPlan
from wbqp.scenario import OPTIONAL_SCHEMA, bundled_scenarios, load_scenario


def test_the_scenario_schema_declares_every_fault_key_once():
    assert OPTIONAL_SCHEMA["faults"] is SCHEMA
    assert set(KINDS) == set(TRANSIENT) | set(STATIC)
    assert set(PLANT_ONLY) <= set(STATIC)
    assert set(KINDS) < set(SCHEMA)


def test_defaults_switch_every_fault_off():
    assert FaultPlan().enabled == ()
    assert FaultPlan.from_mapping(load_scenario("object_exchange")["faults"]).enabled == ()


@pytest.mark.parametrize(
    ("key", "value", "fragment"),
    [
        ("sensor_dropout", 1.5, "in [0, 1]"),
        ("sensor_noise", -0.1, ">= 0"),
        ("link_length_error", 0.5, "in [0, 0.01] m"),
        ("pad_stiffness_error", -1.0, "in [-0.9, 10]"),
        ("object_pose_error", [0.0, 0.0], "3 numbers"),
        ("start", -1.0, ">= 0"),
        ("infeasible_constraints", 1, "bool"),
    ],
)
def test_a_fault_out_of_range_is_refused_naming_it(key, value, fragment):
    with pytest.raises(InvalidInput) as info:
        FaultPlan.from_mapping({key: value})
    assert f"faults.{key}" in str(info.value) and fragment in str(info.value)


def test_an_unknown_fault_is_refused_listing_the_known_ones():
    with pytest.raises(InvalidInput, match=r"unknown fault key.*sensor_nois.*known: start"):
        FaultPlan.from_mapping({"sensor_nois": 0.1})


def test_a_scenario_file_with_a_bad_fault_names_file_and_key(tmp_path):
    text = bundled_scenarios()["object_exchange"].read_text(encoding="utf-8")
    path = tmp_path / "bad.toml"
    path.write_text(text.replace("sensor_dropout = 0.0", "sensor_dropout = 2.0"))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert str(info.value).startswith(f"{path}: ") and "faults.sensor_dropout" in str(info.value)


def test_the_window_is_half_open_and_zero_means_to_the_end():
    plan = FaultPlan(start=1.0, duration=0.5)
    assert [plan.active(t) for t in (0.99, 1.0, 1.49, 1.5)] == [False, True, True, False]
    assert FaultPlan(start=1.0).active(1e9)


def test_enabled_lists_the_faults_on_in_kind_order():
    plan = FaultPlan(object_pose_error=(0.0, 0.0, 1e-3), sensor_noise=0.1, contact_loss="tip_1")
    assert plan.enabled == ("sensor_noise", "contact_loss", "object_pose_error")
    assert plan.as_dict()["enabled"] == list(plan.enabled)
