"""``wbqp stress``: jobs drawn from the seed, rows that say how each run ended, the report."""

from __future__ import annotations

import json

import numpy as np
import pytest

from wbqp.cli import main
from wbqp.errors import InvalidInput
from wbqp.faults import KINDS, PLANT_ONLY
from wbqp.stress import campaign_jobs, fault_parameters, run_stress_job, summarize_campaign


def test_jobs_repeat_from_the_seed_and_cover_every_case():
    a = campaign_jobs(["object_exchange"], list(KINDS), ticks=1, seed=7)
    b = campaign_jobs(["object_exchange"], list(KINDS), ticks=1, seed=7)
    assert [(j.key, j.seed, j.params) for j in a] == [(j.key, j.seed, j.params) for j in b]
    c = campaign_jobs(["object_exchange"], list(KINDS), ticks=1, seed=8)
    assert [j.params["faults"] for j in a] != [j.params["faults"] for j in c]
    cases = {(j.params["fault"], j.params["plant"]) for j in a}
    for kind in KINDS:
        plants = {"bullet"} if kind in PLANT_ONLY else {"kinematic", "bullet"}
        assert {p for k, p in cases if k == kind} == plants


def test_the_tick_budget_sets_the_runs_per_case():
    one = campaign_jobs(["object_exchange"], ["sensor_noise"], ticks=1, plant="kinematic")
    assert len(one) == 1  # 2250 ticks
    three = campaign_jobs(["object_exchange"], ["sensor_noise"], ticks=6000, plant="kinematic")
    assert len(three) == 3


def test_fault_sizes_stay_in_their_ranges():
    rng = np.random.default_rng(0)
    for _ in range(50):
        f = fault_parameters("jacobian_nan", rng, 4.5, ["tip_1"], ["object_pose", "posture"])
        assert 0.05 * 4.5 <= f["start"] <= 0.75 * 4.5 and 0.01 <= f["duration"] <= 0.15
        assert f["jacobian_nan"] in ("object_pose", "posture")
    with pytest.raises(InvalidInput, match="unknown fault 'nope'"):
        fault_parameters("nope", rng, 4.5, [], [])
    with pytest.raises(InvalidInput, match="plant must be one of kinematic, bullet, both"):
        campaign_jobs(["object_exchange"], ["sensor_noise"], 1, plant="mujoco")


def test_a_stopped_run_says_so_and_keeps_its_record(tmp_path):
    (job,) = campaign_jobs(
        ["object_exchange"], ["infeasible_constraints"], 1, plant="kinematic",
        records=tmp_path / "records",
    )  # fmt: skip
    params = dict(job.params)
    params["faults"] = {**params["faults"], "start": 0.05, "duration": 0.0}
    row = run_stress_job(type(job)(job.key, job.seed, params))
    assert row["stopped"] == "SolverFailure" and not row["completed"]
    assert row["record_ok"] and row["nonfinite_commands"] == 0 and row["unhandled"] is None
    assert row["held_ticks"] == 50 and row["worst_violation"] <= 1e-7
    (table,) = summarize_campaign([row], [job])
    assert table["stopped_cleanly"] == 1 and table["records_kept"] == 1


def test_the_command_writes_the_report(tmp_path, capsys):
    out = tmp_path / "stress"
    status = main(["stress", "--scenario", "object_exchange", "--fault", "backend_failure",
                   "--plant", "kinematic", "--ticks", "1", "--workers", "0", "--out", str(out),
                   "--quiet"])  # fmt: skip
    printed = capsys.readouterr().out
    assert status == 0
    assert "| object_exchange | backend_failure | kinematic | 1 | 2250 | 1 |" in printed
    data = json.loads((out / "results.json").read_text())
    (result,) = data["results"]
    assert result["completed"] and result["retried_ticks"] > 0 and result["events"] > 0


def test_a_3d_scenario_runs_on_both_plants():
    """PyBullet simulates 3-D objects (issue 15): Alex's hold is a case on both plants."""
    jobs = campaign_jobs(["alex_bimanual_hold"], list(KINDS), ticks=1)
    assert {j.params["plant"] for j in jobs} == {"kinematic", "bullet"}
    on_bullet = {j.params["fault"] for j in jobs if j.params["plant"] == "bullet"}
    assert set(PLANT_ONLY) <= on_bullet
    assert {j.params["fault"] for j in jobs if j.params["plant"] == "kinematic"} == set(
        KINDS
    ) - set(PLANT_ONLY)
