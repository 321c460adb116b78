"""``wbqp replay``: HTML export, and clear errors for bad records."""

from __future__ import annotations

import zipfile

from wbqp.cli import main


def test_replay_html_writes_one_self_contained_page(record_file, tmp_path, capsys):
    out = tmp_path / "sub" / "run.html"
    assert main(["replay", str(record_file), "--html", str(out)]) == 0
    assert str(out) in capsys.readouterr().out
    html = out.read_text(encoding="utf-8")
    assert html.startswith("<!DOCTYPE html>") and "set_animation" not in html[:1000]
    assert out.stat().st_size < 3_000_000


def test_truncated_record_is_a_clear_error(record_file, tmp_path, capsys):
    data = record_file.read_bytes()
    bad = tmp_path / "truncated.npz"
    bad.write_bytes(data[: len(data) // 2])
    assert main(["replay", str(bad), "--html", str(tmp_path / "x.html")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("wbqp: error: RecordError:") and "Traceback" not in err
    assert not (tmp_path / "x.html").exists()


def test_missing_and_foreign_files_are_clear_errors(tmp_path, capsys):
    assert main(["replay", str(tmp_path / "none.npz")]) == 2
    assert "no such record file" in capsys.readouterr().err
    foreign = tmp_path / "foreign.npz"
    with zipfile.ZipFile(foreign, "w") as archive:
        archive.writestr("x.npy", b"not an array")
    assert main(["replay", str(foreign), "--html", str(tmp_path / "y.html")]) == 2
    assert capsys.readouterr().err.startswith("wbqp: error: RecordError:")
