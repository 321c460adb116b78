"""``wbqp run`` output paths and run-length arguments, checked before the run starts (issue 17).

A refused argument must not cost the run: each refusal is asserted to come before the
controller is even built, with exit status 2 and a message naming the argument. What is
printed is what was written.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

from wbqp.cli import main
from wbqp.control import Controller
from wbqp.record import Record

RUN = ["run", "object_exchange", "--duration", "0.004", "--quiet"]


@pytest.fixture
def no_run(monkeypatch):
    """Fail the test if the run's controller is built (the refusal came too late)."""

    def built(*args, **kwargs):
        raise AssertionError("the run started although an argument was bad")

    monkeypatch.setattr(Controller, "from_scenario", built)


def refused(capsys, argv, *fragments: str) -> str:
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert captured.out == ""  # no summary: nothing ran
    err = captured.err
    assert err.startswith("wbqp: error: InvalidInput: "), err
    for fragment in fragments:
        assert fragment in err, (fragment, err)
    return err


def written(stdout: str, what: str) -> list[Path]:
    prefix = f"{what} written to "
    return [Path(line[len(prefix) :]) for line in stdout.splitlines() if line.startswith(prefix)]


# -- --out ---------------------------------------------------------------------------------------


def test_out_naming_an_existing_folder_is_refused(tmp_path, capsys, no_run):
    folder = tmp_path / "some_dir"
    folder.mkdir()
    err = refused(capsys, [*RUN, "--out", str(folder)], "--out", "is a folder", "run.npz")
    assert str(folder) in err
    assert list(tmp_path.iterdir()) == [folder] and not list(folder.iterdir())


def test_out_ending_with_a_slash_names_a_folder_and_is_refused(tmp_path, capsys, no_run):
    refused(capsys, [*RUN, "--out", f"{tmp_path}/new_dir/"], "--out", "is a folder")
    assert not (tmp_path / "new_dir").exists() and not (tmp_path / "new_dir.npz").exists()


def test_out_without_the_suffix_gets_it_and_the_real_name_is_printed(tmp_path, capsys):
    assert main([*RUN, "--out", str(tmp_path / "some_dir")]) == 0
    out = capsys.readouterr().out
    assert written(out, "record") == [tmp_path / "some_dir.npz"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["some_dir.npz"]
    assert len(Record.load(tmp_path / "some_dir.npz")) == 2


def test_out_in_missing_folders_creates_them_and_prints_what_it_wrote(tmp_path, capsys):
    target = tmp_path / "a" / "b" / "run.npz"
    assert main([*RUN, "--out", str(target)]) == 0
    paths = written(capsys.readouterr().out, "record")
    assert paths == [target] and Record.load(target).meta["scenario"] == "object_exchange"


def test_out_under_a_file_is_refused(tmp_path, capsys, no_run):
    blocker = tmp_path / "afile"
    blocker.write_text("not a folder")
    refused(
        capsys,
        [*RUN, "--out", str(blocker / "sub" / "run.npz")],
        "--out",
        f"'{blocker}' is a file, not a folder",
    )


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc is Linux's")
def test_out_where_nothing_can_be_written_is_refused(capsys, no_run):
    refused(capsys, [*RUN, "--out", "/proc/wbqp-test/run.npz"], "--out", "cannot write in '/proc'")


@pytest.mark.skipif(
    os.name != "posix" or os.geteuid() == 0, reason="root may write in a read-only folder"
)
def test_out_in_a_read_only_folder_is_refused(tmp_path, capsys, no_run):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        refused(capsys, [*RUN, "--out", str(folder / "run.npz")], "--out", "cannot write in")
    finally:
        folder.chmod(0o755)


# -- --plots -------------------------------------------------------------------------------------


def test_plots_pointing_at_a_file_is_refused_before_the_run(tmp_path, capsys, no_run):
    target = tmp_path / "figures.png"
    target.write_text("a file")
    refused(capsys, [*RUN, "--plots", str(target)], "--plots", "is a file, not a folder")
    assert target.read_text() == "a file"


def test_plots_under_a_file_is_refused(tmp_path, capsys, no_run):
    blocker = tmp_path / "afile"
    blocker.write_text("")
    refused(capsys, [*RUN, "--plots", str(blocker / "figs")], "--plots", "is a file, not a folder")


def test_plots_and_out_print_exactly_what_they_wrote(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    out, figures = tmp_path / "rec", tmp_path / "new" / "figures"
    assert main([*RUN, "--out", str(out), "--plots", str(figures)]) == 0
    stdout = capsys.readouterr().out
    records, pngs = written(stdout, "record"), written(stdout, "figure")
    assert records == [tmp_path / "rec.npz"]
    assert len(pngs) == 5 and all(p.parent == figures for p in pngs)
    on_disk = sorted(figures.iterdir())
    assert sorted(pngs) == on_disk and all(p.stat().st_size > 0 for p in on_disk)


# -- run length ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("extra", "fragments"),
    [
        (["--duration", "1e300"], ("--duration = 1e+300 s", "more than --max-ticks = 1000000")),
        (["--duration", "nan"], ("--duration must be a finite number, got nan",)),
        (["--duration", "-1"], ("--duration must be > 0 s, got -1.0",)),
        (["--duration", "1", "--max-ticks", "10"], ("500 ticks", "--max-ticks = 10")),
        (["--max-ticks", "0"], ("--max-ticks must be >= 1, got 0",)),
    ],
)
def test_run_length_arguments_are_checked_before_the_run(capsys, no_run, extra, fragments):
    refused(capsys, ["run", "object_exchange", "--quiet", *extra], *fragments)


def test_max_ticks_raises_the_cap_explicitly(capsys):
    assert main([*RUN, "--max-ticks", "2"]) == 0  # 0.004 s at 2 ms: exactly 2 ticks
    assert capsys.readouterr().out.startswith("object_exchange: hqp (proxqp)")


@pytest.mark.parametrize(("speed", "fragment"), [("0", "> 0, got 0.0"), ("nan", "finite number")])
def test_replay_speed_is_checked_before_anything_is_served(tmp_path, capsys, speed, fragment):
    assert main(["replay", str(tmp_path / "none.npz"), "--speed", speed]) == 2
    err = capsys.readouterr().err
    assert err.startswith("wbqp: error: InvalidInput: --speed must be") and fragment in err


def test_a_file_name_longer_than_the_file_system_allows_is_refused(tmp_path, capsys, no_run):
    long = tmp_path / ("a" * 300)
    assert main(["run", "object_exchange", "--out", str(long), "--quiet"]) == 2
    assert "more than the 255 a file name may have" in capsys.readouterr().err
    assert main(["run", "object_exchange", "--plots", str(long), "--quiet"]) == 2
