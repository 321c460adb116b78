"""Stopping a run cleanly on SIGINT (Ctrl-C) and SIGTERM.

:class:`StopSignals` replaces the handlers of both signals, for the time of a ``with``
block, by one that only notes which signal came (no other work is done inside a signal
handler); the loop that owns the block checks :attr:`StopSignals.received` between ticks
and stops there. The previous handlers are restored when the block ends. The command line
exits with :func:`exit_status` of the signal: ``128 + signal number``, the shells'
convention (130 for SIGINT, 143 for SIGTERM).
"""

from __future__ import annotations

import signal
import threading
from types import FrameType, TracebackType
from typing import Any

STOP_SIGNALS: tuple[signal.Signals, ...] = (signal.SIGINT, signal.SIGTERM)
"""The signals that stop a run cleanly."""


def exit_status(signum: int) -> int:
    """Exit status of a command stopped by signal ``signum``: ``128 + signum`` (130, 143)."""
    return 128 + int(signum)


def signal_name(signum: int) -> str:
    """``"SIGINT"``, ``"SIGTERM"``, ... of a signal number."""
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def signal_number(name: str) -> int:
    """The number of a signal called ``name`` (``"SIGINT"`` -> 2)."""
    return int(signal.Signals[name])


class Interrupted(BaseException):
    """A stop signal arrived outside a run's tick loop (raised by :class:`RaiseOnSignals`).

    A :class:`BaseException`, as :class:`KeyboardInterrupt`: no ``except Exception`` on the
    way (a QP backend's crash guard, say) mistakes it for a failure and carries on.

    Attributes:
        signum: The signal number.
    """

    def __init__(self, signum: int):
        self.signum = int(signum)
        super().__init__(f"interrupted by {signal_name(signum)}")


class _SignalHandlers:
    """Handlers of SIGINT and SIGTERM installed for a ``with`` block, the old ones restored.

    Installing needs the main thread; elsewhere nothing is installed.
    """

    def __init__(self) -> None:
        self._previous: dict[int, Any] = {}

    def _install(self, handler: Any) -> bool:
        """Install ``handler`` for both signals; whether it was (main thread only)."""
        if threading.current_thread() is not threading.main_thread():
            return False
        for sig in STOP_SIGNALS:
            self._previous[sig] = signal.signal(sig, handler)
        return True

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()


class StopSignals(_SignalHandlers):
    """Note SIGINT and SIGTERM instead of acting on them, while the ``with`` block runs.

    Blocks nest: an inner block starts with the signal its enclosing block already noted
    (a stop asked for before a loop began ends it before its first tick) and passes the
    signals it notes on to the enclosing block. Signal handlers can only be installed from
    the main thread; elsewhere the block does nothing (signals keep their handlers,
    :attr:`received` stays None).

    Attributes:
        received: The first stop signal received in the block (None: none yet).
    """

    def __init__(self) -> None:
        super().__init__()
        self.received: int | None = None
        self._outer: StopSignals | None = None

    def _note(self, signum: int, frame: FrameType | None) -> None:
        if self.received is None:
            self.received = signum
        if self._outer is not None:
            self._outer._note(signum, frame)

    def __enter__(self) -> StopSignals:
        if self._install(self._note):
            outer = getattr(self._previous[STOP_SIGNALS[0]], "__self__", None)
            if isinstance(outer, StopSignals):
                self._outer = outer
                self.received = outer.received
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        super().__exit__(exc_type, exc, traceback)
        self._outer = None


class RaiseOnSignals(_SignalHandlers):
    """Turn SIGINT and SIGTERM into :class:`Interrupted` while the ``with`` block runs.

    For the work around a run (loading, start-up, writing the outputs): there, stopping
    means abandoning what is being done, which Python does by raising. A no-op outside the
    main thread.
    """

    @staticmethod
    def _raise(signum: int, frame: FrameType | None) -> None:
        raise Interrupted(signum)

    def __enter__(self) -> RaiseOnSignals:
        self._install(self._raise)
        return self
