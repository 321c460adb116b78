"""Record files: every field checked on reading; errors name the file and the field (issue 17)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from wbqp.cli import main
from wbqp.control import Controller
from wbqp.errors import InvalidInput, RecordError
from wbqp.plants import KinematicPlant
from wbqp.record import FIELD_SPECS, REQUIRED_FIELDS, Record
from wbqp.scenario import load_scenario
from wbqp.simulation import simulate
from wbqp.summary import summarize


@pytest.fixture(scope="module")
def good_file(tmp_path_factory) -> Path:
    scenario = load_scenario("object_exchange")
    controller = Controller.from_scenario(scenario)
    record = simulate(scenario, controller, KinematicPlant(scenario), duration=0.01, progress=False)
    return record.save(tmp_path_factory.mktemp("records") / "good.npz")


def rewrite(good: Path, tmp_path: Path, **changes) -> Path:
    """A copy of the record file ``good`` with some entries replaced (None: removed)."""
    with np.load(good, allow_pickle=False) as archive:
        arrays = {k: archive[k] for k in archive.files}
    for key, value in changes.items():
        if value is None:
            arrays.pop(key)
        else:
            arrays[key] = value
    path = tmp_path / "bad.npz"
    np.savez(path, **arrays)
    return path


def refused(path: Path, *fragments: str) -> str:
    with pytest.raises(RecordError) as info:
        Record.load(path)
    message = str(info.value)
    assert message.startswith(f"{path}: "), message
    for fragment in fragments:
        assert fragment in message, (fragment, message)
    return message


def test_the_specification_covers_every_required_field():
    assert set(FIELD_SPECS) == set(REQUIRED_FIELDS)


def test_a_good_record_loads(good_file):
    record = Record.load(good_file)
    assert len(record) == 5 and record["force"].shape == (5, 4)


def test_force_with_the_wrong_number_of_columns(good_file, tmp_path):
    force = np.load(good_file)["force"]
    path = rewrite(good_file, tmp_path, force=force[:, :3])
    refused(
        path, "field 'force' has shape (5, 3)", "(T, N)", "N: contacts = 4 (from contact_active)"
    )


def test_meta_that_is_a_json_list(good_file, tmp_path):
    path = rewrite(good_file, tmp_path, meta=np.array(json.dumps([1, 2])))
    refused(path, "field 'meta' must be a JSON object, got a JSON list")


def test_meta_that_is_not_json(good_file, tmp_path):
    path = rewrite(good_file, tmp_path, meta=np.array("{not json"))
    refused(path, "field 'meta' is not valid JSON")


def test_meta_that_is_not_one_string(good_file, tmp_path):
    path = rewrite(good_file, tmp_path, meta=np.zeros(3))
    refused(path, "field 'meta' must be one JSON string")


@pytest.mark.parametrize(
    ("change", "fragment"),
    [
        ({"parameters": {"robot": 5}}, "meta 'parameters' [robot] must be a JSON object"),
        ({"parameters": [1]}, "meta 'parameters' must be a JSON object"),
        ({"dt": "fast"}, "meta 'dt' must be a number, got 'fast'"),
        ({"dt": -0.002}, "meta 'dt' must be > 0 s, got -0.002"),
        ({"events": "none"}, "meta 'events' must be a list"),
    ],
)
def test_meta_entries_that_readers_rely_on(good_file, tmp_path, change, fragment):
    meta = json.loads(str(np.load(good_file)["meta"]))
    meta.update(change)
    refused(rewrite(good_file, tmp_path, meta=np.array(json.dumps(meta))), fragment)


def test_q_holding_strings(good_file, tmp_path):
    q = np.load(good_file)["q"]
    path = rewrite(good_file, tmp_path, q=q.astype(str))
    refused(path, "field 'q' must be numeric, got dtype <U")


def test_q_holding_nan(good_file, tmp_path):
    q = np.load(good_file)["q"].copy()
    q[3, 7] = np.nan
    path = rewrite(good_file, tmp_path, q=q)
    refused(path, "field 'q' must be finite; entry (3, 7) (tick 3) is nan")


def test_inf_where_nan_means_does_not_apply(good_file, tmp_path):
    eta = np.load(good_file)["eta"].copy()
    eta[0, 0, 0] = np.inf
    path = rewrite(good_file, tmp_path, eta=eta)
    refused(path, "field 'eta' must be finite or NaN; entry (0, 0, 0) (tick 0) is inf")


def test_time_that_does_not_increase(good_file, tmp_path):
    t = np.load(good_file)["t"].copy()
    t[2] = t[1]
    path = rewrite(good_file, tmp_path, t=t)
    refused(path, "field 't' must increase from tick to tick; t[2]")


def test_contact_flags_that_are_not_boolean(good_file, tmp_path):
    active = np.load(good_file)["contact_active"].astype(float)
    refused(rewrite(good_file, tmp_path, contact_active=active), "'contact_active' must be boolean")


def test_task_columns_that_disagree_with_the_task_names(good_file, tmp_path):
    names = np.load(good_file)["task_names"]
    path = rewrite(good_file, tmp_path, task_names=names[:-1])
    refused(path, "field 'task_active' has shape", "tasks = ", "(from task_names)")


def test_task_names_that_are_not_strings(good_file, tmp_path):
    path = rewrite(good_file, tmp_path, task_names=np.zeros(3))
    refused(path, "field 'task_names' must be a 1-D array of strings")


def test_a_field_with_another_number_of_ticks(good_file, tmp_path):
    tick_time = np.load(good_file)["tick_time"]
    refused(
        rewrite(good_file, tmp_path, tick_time=tick_time[:-1]), "field 'tick_time' has shape (4,)"
    )


def test_an_extra_field_must_have_one_row_per_tick(good_file, tmp_path):
    refused(
        rewrite(good_file, tmp_path, extra=np.zeros(2)), "field 'extra'", "not one row per tick"
    )


def test_a_missing_field_is_named(good_file, tmp_path):
    refused(rewrite(good_file, tmp_path, eps_m=None), "missing fields ['eps_m']")


def test_replay_and_summary_of_a_bad_record_are_clear_errors(good_file, tmp_path, capsys):
    force = np.load(good_file)["force"]
    path = rewrite(good_file, tmp_path, force=force[:, :3])
    assert main(["replay", str(path), "--html", str(tmp_path / "out.html")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("wbqp: error: RecordError:") and "'force'" in err
    assert not (tmp_path / "out.html").exists()


def test_nan_residuals_of_ticks_without_contacts_load_and_summarize(good_file, tmp_path):
    """NaN in eps_f / eps_m is the record's "no active contact" (Grasp.residuals refuses)."""
    nan = np.full(5, np.nan)
    record = Record.load(rewrite(good_file, tmp_path, eps_f=nan, eps_m=nan))
    assert np.isnan(record["eps_f"]).all()
    summary = summarize(record)
    assert np.isnan(summary.eps_f)  # never all four contacts with a residual: n/a


def test_save_appends_the_suffix_returns_the_real_name_and_refuses_a_folder(good_file, tmp_path):
    record = Record.load(good_file)
    written = record.save(tmp_path / "run")
    assert written == tmp_path / "run.npz" and written.is_file()
    assert not (tmp_path / "run").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.npz"]  # no partial file left
    (tmp_path / "folder").mkdir()
    with pytest.raises(InvalidInput, match=r"^path '.*folder' is a folder"):
        record.save(tmp_path / "folder")
    with pytest.raises(RecordError, match="no tick"):
        Record({}).save(tmp_path / "empty.npz")
