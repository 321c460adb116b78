"""wbqp.campaign: the same rows in this process, on local workers and on a Dask cluster."""

from __future__ import annotations

import json
import math
import multiprocessing
import os
import signal
import socket
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests import campaign_jobs
from wbqp.campaign import CampaignInfo, Column, Job, run_campaign, write_report
from wbqp.errors import ClusterUnavailable, InvalidInput

JOBS = [
    *(
        Job(f"stream/{n}/{seed}", seed, {"n": n, "ticks": 3})
        for n, seed in ((6, 0), (8, 1), (8, 7))
    ),
    Job("stream/fails", 5, {"fail": True}),
    Job("closed_loop/object_exchange", 0, {"scenario": "object_exchange", "ticks": 20}),
]


def same(a: Any, b: Any) -> bool:
    """Equal, bit for bit (floats, arrays: dtype, shape and bytes; NaN equals NaN)."""
    if isinstance(a, dict):
        return isinstance(b, dict) and list(a) == list(b) and all(same(a[k], b[k]) for k in a)
    if isinstance(a, np.ndarray):
        return (
            isinstance(b, np.ndarray)
            and (a.dtype, a.shape) == (b.dtype, b.shape)
            and a.tobytes() == b.tobytes()
        )
    if isinstance(a, float):
        return type(b) is float and np.float64(a).tobytes() == np.float64(b).tobytes()
    return type(a) is type(b) and a == b


@pytest.fixture(scope="module")
def cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """A two-process Dask cluster on 127.0.0.1 (no dashboard); its scheduler's address."""
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
        local_directory=str(tmp_path_factory.mktemp("dask")),
    ) as local:
        yield local.scheduler_address


def test_rows_do_not_depend_on_the_engine(cluster: str) -> None:
    in_process = run_campaign(campaign_jobs.stream_or_loop, JOBS, workers=0)
    pool = run_campaign(campaign_jobs.stream_or_loop, JOBS, workers=2)
    dask = run_campaign(campaign_jobs.stream_or_loop, JOBS, scheduler=cluster)
    assert [r["key"] for r in in_process] == [j.key for j in JOBS]
    assert [r["seed"] for r in in_process] == [j.seed for j in JOBS]
    for a, b, c in zip(in_process, pool, dask):
        assert same(a, b), a["key"]
        assert same(a, c), a["key"]
    failed = in_process[3]
    assert set(failed) == {"key", "seed", "error"}
    assert failed["error"]["type"] == "ValueError"
    assert failed["error"]["message"] == "job stream/fails fails on purpose"
    assert failed["error"]["where"].startswith("campaign_jobs.py:")
    assert in_process[4]["ticks"] == 20 and in_process[4]["q"].shape[0] == 20
    assert not same(in_process[1]["x"], in_process[2]["x"])  # the seed matters
    assert (in_process.info.engine, pool.info.engine, dask.info.engine) == (
        "in-process",
        "processes",
        "dask",
    )
    assert pool.info.slots == 2 and pool.info.concurrent
    assert dask.info.slots == 2 and dask.info.scheduler == cluster
    assert not in_process.info.concurrent
    assert all(s is not None and s >= 0.0 for s in pool.info.job_seconds)


def test_workers_that_cannot_import_the_job_module_are_refused(
    cluster: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "late_jobs.py").write_text("def job(job):\n    return {}\n")
    monkeypatch.syspath_prepend(str(tmp_path))  # here, not on the workers started before
    import late_jobs

    with pytest.raises(ClusterUnavailable, match=r"cannot import 'late_jobs'.*every worker"):
        run_campaign(late_jobs.job, [Job("a", 0)], scheduler=cluster)
    assert run_campaign(late_jobs.job, [Job("a", 0)], workers=1)[0] == {"key": "a", "seed": 0}


def test_a_dead_worker_loses_only_its_own_job() -> None:
    jobs = [Job(f"j{i}", i, {"n": 5, "ticks": 1, "die": i == 1}) for i in range(4)]
    rows = run_campaign(campaign_jobs.stream_or_loop, jobs, workers=2)
    assert rows[1]["error"]["type"] == "WorkerDied"
    assert rows.info.job_seconds[1] is None
    expected = run_campaign(campaign_jobs.stream_or_loop, [jobs[0], *jobs[2:]], workers=0)
    for row, want in zip([rows[0], *rows[2:]], expected):
        assert same(row, want)


def test_keyboard_interrupt_cancels_the_pending_jobs(tmp_path: Path) -> None:
    jobs = [Job(f"wait{i}", i, {"dir": str(tmp_path), "sleep": 60.0}) for i in range(4)]
    before = set(multiprocessing.active_children())

    def interrupt_once_two_run() -> None:
        deadline = time.monotonic() + 30.0
        while len(list(tmp_path.iterdir())) < 2 and time.monotonic() < deadline:
            time.sleep(0.02)
        os.kill(os.getpid(), signal.SIGINT)

    thread = threading.Thread(target=interrupt_once_two_run, daemon=True)
    thread.start()
    with pytest.raises(KeyboardInterrupt):
        run_campaign(campaign_jobs.wait, jobs, workers=2)
    thread.join()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["wait0", "wait1"]  # 2, 3 cancelled
    # the running two were terminated (not left to sleep 60 s); a loaded machine may take a
    # moment to reap them, and processes of earlier tests (Dask's) may still be ending
    deadline = time.monotonic() + 10.0
    while not set(multiprocessing.active_children()) <= before and time.monotonic() < deadline:
        time.sleep(0.05)
    assert set(multiprocessing.active_children()) <= before


def test_the_inputs_are_checked() -> None:
    fn = campaign_jobs.stream_or_loop
    with pytest.raises(InvalidInput, match="repeated: a"):
        run_campaign(fn, [Job("a", 0), Job("b", 1), Job("a", 2)], workers=0)
    for workers in (-1, True, 1.5):
        with pytest.raises(InvalidInput, match="workers"):
            run_campaign(fn, [Job("a", 0)], workers=workers)  # type: ignore[arg-type]
    with pytest.raises(InvalidInput, match="pass workers=None"):
        run_campaign(fn, [Job("a", 0)], workers=2, scheduler="tcp://127.0.0.1:8786")
    with pytest.raises(InvalidInput, match="module-level function"):
        run_campaign(lambda job: {}, [Job("a", 0)], workers=1)
    assert run_campaign(lambda job: {"k": 1}, [Job("a", 0)], workers=0)[0]["k"] == 1
    with pytest.raises(InvalidInput, match="JSON"):
        Job("a", 0, {"x": np.zeros(2)})
    with pytest.raises(InvalidInput, match="JSON"):
        Job("a", 0, {"x": math.nan})
    with pytest.raises(InvalidInput, match="seed"):
        Job("a", 0.5)  # type: ignore[arg-type]
    with pytest.raises(InvalidInput, match="key"):
        Job("", 0)
    odd: dict[Any, Any] = {"t": (1, 2), 4: "x"}  # a tuple, an integer key
    assert Job("a", np.int64(3), odd) == Job("a", 3, {"t": [1, 2], "4": "x"})
    assert run_campaign(fn, [], workers=2) == []


def test_a_job_returning_no_dict_gets_an_error_row() -> None:
    row = run_campaign(campaign_jobs.not_a_dict, [Job("a", 0)], workers=0)[0]
    assert row["error"]["type"] == "TypeError" and "list" in row["error"]["message"]


def test_without_dask_the_error_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed: ImportError
    with pytest.raises(ClusterUnavailable, match=r"pip install 'wbqp\[cluster\]'"):
        run_campaign(campaign_jobs.stream_or_loop, [Job("a", 0)], scheduler="tcp://127.0.0.1:1")


def test_an_unreachable_scheduler_names_its_address() -> None:
    pytest.importorskip("distributed")
    with socket.socket() as probe:  # a port nothing listens on
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    address = f"tcp://127.0.0.1:{port}"
    with pytest.raises(ClusterUnavailable, match=rf"{address}.* within 0\.5 s"):
        run_campaign(campaign_jobs.stream_or_loop, [Job("a", 0)], scheduler=address, timeout_s=0.5)


def _info(wall: float) -> CampaignInfo:
    return CampaignInfo("processes", 2, 3, None, wall, (wall / 3, None, 0.1))


def test_the_report_is_one_table_and_one_deterministic_json(tmp_path: Path) -> None:
    jobs = [Job("f/a/0", 0, {"fault": "a"}), Job("f/a/1", 1, {"fault": "a"}), Job("f/b/0", 7)]
    results = [
        {"key": "f/a/0", "seed": 0, "ticks": 20, "worst": 1.5e-7, "ok": True, "x": np.ones(2)},
        {"key": "f/a/1", "seed": 1, "ticks": 19, "worst": math.inf, "ok": False, "x": [math.nan]},
        {"key": "f/b/0", "seed": 7, "error": {"type": "ObjectLost", "message": "a | b"}},
    ]
    columns: list[Column | str] = [
        Column("job", "key"),
        "seed",
        "ticks",
        Column("worst violation", "worst", ".1e"),
        Column("stopped cleanly", "ok"),
        Column("error type", "error.type"),
    ]
    kwargs: dict[str, Any] = {"jobs": jobs, "command": ["wbqp", "stress", "--runs", "2"]}
    md, data = write_report(results, tmp_path / "a", "Stress", columns, info=_info(3.0), **kwargs)
    _, again = write_report(results, tmp_path / "b", "Stress", columns, info=_info(9.0), **kwargs)
    text = md.read_text()
    assert text.startswith("# Stress\n")
    assert "- Command: `wbqp stress --runs 2`" in text
    assert "- Ran on 2 local worker processes (spawn), jobs ran concurrently" in text
    assert "| job | seed | ticks | worst violation | stopped cleanly | error type | error |" in text
    assert "|---|---:|---:|---:|---|---|---|" in text
    assert "| f/a/0 | 0 | 20 | 1.5e-07 | yes | - | - |" in text
    assert "| f/a/1 | 1 | 19 | inf | no | - | - |" in text
    assert "| f/b/0 | 7 | - | - | - | ObjectLost | ObjectLost: a \\| b |" in text
    first, second = json.loads(data.read_text()), json.loads(again.read_text())
    assert first["timing"]["wall_time_s"] == 3.0 and second["timing"]["wall_time_s"] == 9.0
    assert first["timing"]["job_seconds"] == {"f/a/0": 1.0, "f/a/1": None, "f/b/0": 0.1}
    first.pop("timing"), second.pop("timing")
    assert first == second  # only the timing differs
    assert (
        data.read_text()
        == json.dumps(json.loads(data.read_text()), sort_keys=True, indent=1) + "\n"
    )
    assert first["results"][0]["x"] == [1.0, 1.0]
    assert first["results"][1]["worst"] == "inf" and first["results"][1]["x"] == ["nan"]
    assert first["reproduce"]["jobs"][2] == {"key": "f/b/0", "seed": 7, "params": {}}
    assert first["reproduce"]["command"] == "wbqp stress --runs 2"
    assert {"python", "wbqp", "numpy"} <= set(first["reproduce"]["versions"])
    assert first["table"]["columns"][-1] == "error"


def test_the_table_can_hold_aggregated_rows(tmp_path: Path) -> None:
    results = run_campaign(
        campaign_jobs.stream_or_loop, [Job("a", 0, {"n": 5, "ticks": 1}), Job("b", 1)], workers=0
    )
    rows = [{"fault": "none", "runs": 2, "worst": max(r["norm"] for r in results)}]
    md, data = write_report(results, tmp_path, "T", ["fault", "runs", "worst"], rows=rows)
    assert "| none | 2 |" in md.read_text()
    assert "- Ran in the calling process, one job at a time" in md.read_text()
    document = json.loads(data.read_text())
    assert [r["key"] for r in document["results"]] == ["a", "b"]
    assert document["table"]["rows"] == [["none", 2, rows[0]["worst"]]]
    assert document["timing"]["engine"] == "in-process"
    with pytest.raises(InvalidInput, match=r"report\.results\[0\]\.obj"):
        write_report([{"obj": object()}], tmp_path, "T", ["obj"])
