"""SIGINT and SIGTERM during ``wbqp run``: the record up to the last tick, the summary, 130/143.

The subprocess tests run ``wbqp run`` with its stderr on a pseudo-terminal, as a user at a
terminal would (so the progress bar shows), wait for the bar (the ticks have started),
then a random, seeded 1-3 s, and send the signal.
"""

from __future__ import annotations

import os
import random
import signal
import struct
import subprocess
import sys
import threading
import time

import pytest

from wbqp.cli import main
from wbqp.control import Controller
from wbqp.interrupts import RaiseOnSignals, StopSignals, exit_status
from wbqp.plants import KinematicPlant
from wbqp.record import Record
from wbqp.scenario import load_scenario
from wbqp.simulation import simulate

pty = pytest.importorskip("pty", reason="the interrupt tests need a POSIX pseudo-terminal")
fcntl = pytest.importorskip("fcntl")
termios = pytest.importorskip("termios")


def test_exit_statuses_are_the_shells():
    assert exit_status(signal.SIGINT) == 130
    assert exit_status(signal.SIGTERM) == 143


class _Drain:
    """Read a pseudo-terminal's output in the background (a full terminal would block)."""

    def __init__(self, fd: int, marker: bytes):
        self.fd, self.marker = fd, marker
        self.data = bytearray()
        self.seen = threading.Event()
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self) -> None:
        while True:
            try:
                chunk = os.read(self.fd, 4096)
            except OSError:  # EIO: the other side closed
                break
            if not chunk:
                break
            self.data.extend(chunk)
            if self.marker in self.data:
                self.seen.set()

    def text(self) -> str:
        return self.data.decode(errors="replace")


@pytest.mark.parametrize(
    ("sig", "status", "seed"),
    [(signal.SIGINT, 130, 1701), (signal.SIGTERM, 143, 1702)],
    ids=["SIGINT", "SIGTERM"],
)
def test_interrupted_run_keeps_a_record_that_replay_accepts(tmp_path, capsys, sig, status, seed):
    out = tmp_path / "X.npz"
    command = [sys.executable, "-m", "wbqp.cli", "run", "object_exchange"]
    command += ["--duration", "60", "--out", str(out)]  # 30000 ticks: far longer than 3 s
    master, terminal = pty.openpty()
    # a terminal of 24 x 100 characters (a fresh pseudo-terminal is 0 x 0: no bar fits)
    fcntl.ioctl(terminal, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
    process = subprocess.Popen(
        command, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=terminal
    )
    os.close(terminal)
    stderr = _Drain(master, b"hqp run")  # the progress bar's label: the ticks have started
    try:
        assert stderr.seen.wait(60), stderr.text()
        time.sleep(random.Random(seed).uniform(1.0, 3.0))
        assert process.poll() is None, "the run ended before the signal"
        process.send_signal(sig)
        stdout, _ = process.communicate(timeout=120)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
        stderr.thread.join(timeout=10)
        os.close(master)
    text = stdout.decode()
    assert process.returncode == status, (text, stderr.text())
    assert f"record written to {out}" in text
    assert "object_exchange: hqp (proxqp)" in text and "wall time per simulated s" in text
    assert f"interrupted by {sig.name}" in stderr.text() and "Traceback" not in stderr.text()
    record = Record.load(out)
    ticks = len(record)
    assert 0 < ticks < 30000
    assert record.meta["interrupted"]["signal"] == sig.name
    assert record.meta["interrupted"]["time"] == pytest.approx(record["t"][-1])
    assert record.meta["duration"] == pytest.approx(ticks * record.meta["dt"])
    html = tmp_path / "OUT.html"
    capsys.readouterr()
    assert main(["replay", str(out), "--html", str(html)]) == 0
    assert html.stat().st_size > 0 and str(html) in capsys.readouterr().out


# -- in-process: the loop's flag, nesting, restored handlers -------------------------------------


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("object_exchange")


def test_simulate_stops_after_the_tick_in_progress_and_restores_the_handlers(scenario):
    controller = Controller.from_scenario(scenario)
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}

    ticks = []

    def interrupt_at_the_fourth_tick(t, ctrl):
        ticks.append(t)
        if len(ticks) == 4:
            os.kill(os.getpid(), signal.SIGINT)

    record = simulate(
        scenario,
        controller,
        KinematicPlant(scenario),
        duration=1.0,
        progress=False,
        on_tick=interrupt_at_the_fourth_tick,
        stop_on_signal=True,
    )
    assert len(record) == 4 and len(ticks) == 4  # the tick the signal came in finished; no more
    assert record.meta["interrupted"] == {"signal": "SIGINT", "time": record["t"][-1]}
    assert record.meta["duration"] == pytest.approx(4 * controller.dt)
    assert {s: signal.getsignal(s) for s in before} == before


def test_a_signal_before_the_loop_ends_the_run_before_its_first_tick(scenario):
    controller = Controller.from_scenario(scenario)
    with StopSignals() as outer:
        os.kill(os.getpid(), signal.SIGTERM)
        assert outer.received == signal.SIGTERM
        record = simulate(
            scenario, controller, KinematicPlant(scenario), 1.0, progress=False, stop_on_signal=True
        )
    assert len(record) == 0 and record.meta["interrupted"]["signal"] == "SIGTERM"


def test_without_stop_on_signal_ctrl_c_acts_as_usual(scenario):
    controller = Controller.from_scenario(scenario)

    def interrupt(t, ctrl):
        os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(KeyboardInterrupt):
        simulate(
            scenario, controller, KinematicPlant(scenario), 1.0, progress=False, on_tick=interrupt
        )


def test_raise_on_signals_turns_sigterm_into_an_exception_and_restores_the_handler():
    from wbqp.interrupts import Interrupted

    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(Interrupted) as info, RaiseOnSignals():
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(1.0)  # the handler raises here
    assert info.value.signum == signal.SIGTERM and not isinstance(info.value, Exception)
    assert signal.getsignal(signal.SIGTERM) is before


def test_cli_interrupted_before_the_first_tick_writes_nothing(tmp_path, capsys, monkeypatch):
    import wbqp.simulation

    real = wbqp.simulation.simulate

    def signal_first(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGINT)  # noted by wbqp run's handler, not acted on
        return real(*args, **kwargs)

    monkeypatch.setattr(wbqp.simulation, "simulate", signal_first)
    out = tmp_path / "X.npz"
    assert main(["run", "object_exchange", "--quiet", "--out", str(out)]) == 130
    captured = capsys.readouterr()
    assert "interrupted by SIGINT before the first tick: nothing written" in captured.err
    assert captured.out == "" and not out.exists()
