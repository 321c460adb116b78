"""Every script in examples/ runs as a user would run it, and does what it says."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _run(script: str, *args: str) -> str:
    done = subprocess.run(
        [sys.executable, str(EXAMPLES / script), *args],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    return done.stdout


def _number(pattern: str, text: str) -> float:
    found = re.search(pattern, text)
    assert found is not None, f"{pattern!r} not in the output:\n{text}"
    return float(found.group(1))


def test_every_example_has_a_test() -> None:
    tested = set(re.findall(r'_run\("([a-z0-9_]+\.py)"', Path(__file__).read_text()))
    assert {p.name for p in EXAMPLES.glob("*.py")} == tested


def test_alex_fingertip_ik() -> None:
    out = _run("alex_fingertip_ik.py")
    assert "alex_psyonic_hands: 29 coordinates, 10 fingertips" in out
    assert _number(r"max ([0-9.e+-]+) mm", out) < 1e-3  # level 1 reached to a micrometre


def test_planar_exchange_stops_by_its_own_rule() -> None:
    out = _run("planar_exchange.py")
    stopped = _number(r"stopped at t = ([0-9.]+) s of 4.5 s", out)
    assert 0.1 < stopped < 2.0  # well before the scenario's end
    assert _number(r"eps_f = ([0-9.e+-]+) <", out) < 0.05
    assert re.search(r"contacts active at the end\s+tip_1, tip_2, tip_3, tip_4", out)
    assert re.search(r"object motion \(max\)\s+n/a", out)  # the ideal plant does not measure it


def test_custom_task_jacobian_and_stack() -> None:
    out = _run("custom_task.py")
    assert _number(r"finite differences: max error ([0-9.e+-]+)", out) < 1e-7
    assert _number(r"largest aperture error after .*: ([0-9.e+-]+) mm", out) < 1e-3
    assert "gripper A aperture: 89.860 -> 99.860 mm" in out  # opened by 1 cm


def test_hierarchy_backends_agree() -> None:
    from wbqp.hierarchy import available_backends

    out = _run("hierarchy_backends.py")
    deviations = dict(re.findall(r"^  (\S+)\s+max \|x - x_ref\| = ([0-9.e+-]+)", out, re.M))
    assert set(deviations) == {"closed-form", *available_backends()}
    assert max(float(d) for d in deviations.values()) < 1e-5


def test_record_and_replay_writes_a_self_contained_page(tmp_path: Path) -> None:
    out = _run("record_and_replay.py", str(tmp_path))
    assert "loaded back identical (q, force): True" in out
    assert (tmp_path / "exchange.npz").is_file()
    html = (tmp_path / "exchange.html").read_text(encoding="utf-8")
    assert html.startswith("<!DOCTYPE html>") and "MeshCat" in html
    # self-contained: nothing to fetch (no external script, stylesheet, image or frame)
    assert not re.search(r"<script[^>]*\bsrc=|<link\b|\b(?:src|href)\s*=\s*[\"']?https?:", html)
    assert html.count("handle_command_bytearray") > 10  # the animation is in the page


def test_stage2_robot_loop_holds_the_forces() -> None:
    out = _run("stage2_robot_loop.py")
    desired = re.search(r"f_d \(N\): \[([^\]]+)\]", out)
    sensed = re.search(r"f_m \(N\): \[([^\]]+)\]", out)
    assert desired is not None and sensed is not None, out
    f_d, f_m = (np.array(m.group(1).split(), dtype=float) for m in (desired, sensed))
    assert np.allclose(f_d, [2.0, 2.0, 0.05, 0.05])
    assert np.allclose(f_m[:2], 2.0, atol=0.01)  # the holding tips, stage 2's force loop
    assert (f_m[2:] > 0.0).all()  # tips 3, 4 touch
    assert _number(r"from its reference: ([0-9.]+) mm", out) < 0.5
