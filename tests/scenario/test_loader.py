import os
import subprocess
import sys

import pytest

from wbqp.errors import ScenarioError, UnknownScenario
from wbqp.scenario import bundled_scenarios, load_scenario

BUNDLED = bundled_scenarios()
DURATIONS = {"alex_bimanual_hold": 3.0, "alex_hand_over": 3.5}


def test_bundled_scenarios_are_listed_and_valid():
    assert {"object_exchange", "object_exchange_tight"} <= set(BUNDLED)
    for name in BUNDLED:
        scenario = load_scenario(name)
        assert scenario.name == name
        # the planar exchanges on 14 joints, 4.5 s; Alex's 3-D hold (3 s) and hand-over (3.5 s)
        # on 29 coordinates
        size, duration = (14, 4.5) if scenario.planar else (29, DURATIONS[name])
        assert scenario.start_q.shape == (size,)
        assert scenario.duration == pytest.approx(duration)
        assert scenario.dt == pytest.approx(0.002)


def test_tight_scenario_tightens_the_constraints():
    default, tight = load_scenario("object_exchange"), load_scenario("object_exchange_tight")
    assert tight["limits"]["joint_band_deg"] == 104.0 < default["limits"]["joint_band_deg"]
    assert tight["limits"]["manipulability_threshold_m2"] == 0.066
    assert tight["limits"]["finger_safety_distance"] == 0.08


def write_variant(tmp_path, old, new, name="bad.toml"):
    text = BUNDLED["object_exchange"].read_text()
    assert old in text, old
    path = tmp_path / name
    path.write_text(text.replace(old, new, 1))
    return path


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("dt = 0.002", "dt = 0.002\nspeed = 3", r"unknown key scenario\.speed"),
        ("dt = 0.002", 'dt = "fast"', r"scenario\.dt must be a finite number, got 'fast'"),
        ("dt = 0.002", "", r"missing key scenario\.dt"),
        ('integrator = "euler"', 'integrator = "midpoint"', r"integrator = 'midpoint' \(allowed"),
        ("[pads]", "[padz]", r"unknown section \[padz\]"),
        ("position = [0.0, 0.0, 0.0]", "position = [0.0, 0.0]", r"object\.position must have 3"),
        ("dt = 0.002", "dt = -0.002", r"scenario\.dt must be in \[1e-05, 0\.1\] s, got -0\.002"),
        (
            "deadline = 2.6",
            "deadline = 9.0",
            r"phases\[1\]\.deadline = 9 s \(reconfigure\) is not in \(0\.3, 4\.5\) s",
        ),
        ("dt = 0.002", "dt = 0.002 0.003", r"not valid TOML"),
        ("position = [0.0, 0.0, 0.0]", 'position = [0.0, "a", 0.0]', r"list of numbers"),
        ("duration = 4.5", "duration = true", r"finite number, got True"),
    ],
)
def test_bad_files_name_the_file_and_the_key(tmp_path, old, new, message):
    path = write_variant(tmp_path, old, new)
    with pytest.raises(ScenarioError, match=message) as info:
        load_scenario(path)
    assert str(path) in str(info.value)


def test_unknown_scenario_lists_the_bundled_ones():
    with pytest.raises(UnknownScenario, match="object_exchange, object_exchange_tight"):
        load_scenario("object_swap")


def test_scenarios_found_from_an_installed_package(tmp_path):
    """After `pip install .` the bundled files load from any working directory."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    code = (
        "import wbqp, wbqp.scenario as s, wbqp.model.robot as r; print(wbqp.__file__); "
        "print(sorted(s.bundled_scenarios())); print(r.Robot.load('planar_bimanual').nq); "
        "print(s.load_scenario('object_exchange').path)"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True
    )
    if result.returncode != 0 and "No module named 'wbqp'" in result.stderr:
        pytest.skip("wbqp is not installed (running from the source tree)")
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    if "site-packages" not in lines[0]:
        pytest.skip(f"wbqp is installed in editable mode ({lines[0]})")
    assert "object_exchange_tight" in lines[1] and lines[2] == "14"
    assert "site-packages" in lines[3]
