"""How a command of the package ends, and its signals.

``finish`` ends a command with its exit status through the interpreter's own exit
(``sys.exit``: the ``atexit`` handlers, the standard streams flushed, live threads
joined). Results are always written and closed before: the commands write every file
through ``cosim.output``'s atomic writers.

Signals (SIGINT, SIGTERM) of a command, whatever arrives when:

- ``starting`` (called first thing by a command's module) makes the first signal end
  the command at once with one line and exit status 130 while it starts (the heavy
  imports, parsing the options: nothing is written yet).
- ``deferred_signals`` (around a run) records SIGINT and SIGTERM and does nothing else:
  the run polls ``GUARD.first`` where it can stop cleanly (between communication
  steps, between phases), writes its partial results and summary and ends with 130;
  every further signal is counted and ignored until then. ``settle`` (when the run
  begins) makes the starting handler ignore signals too, so that nothing ends the
  process between the run's last summary and its exit.
"""
from __future__ import annotations

import os
import signal
import sys
import threading
from contextlib import contextmanager
from typing import NoReturn

__all__ = ["finish", "starting", "settle", "deferred_signals", "Guard", "GUARD", "STOP_SIGNALS"]

#: The signals that stop a command.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def finish(code: int | None) -> NoReturn:
    """End the process with exit status ``code`` (None: 0).

    Parameters
    ----------
    code : int or None
        The exit status, as ``sys.exit`` takes it.
    """
    sys.exit(0 if code is None else int(code))


class Guard:
    """Records SIGINT/SIGTERM while installed: ``first`` (the first signal's name, None
    before one arrives) and ``count``; never raises, never exits."""

    def __init__(self):
        self.first: str | None = None
        self.count = 0
        self.depth = 0

    def handler(self, signum, _frame) -> None:
        """The signal handler: record the signal.

        Parameters
        ----------
        signum : int
            The signal.
        _frame : frame
            Unused.
        """
        self.count += 1
        if self.first is None:
            self.first = signal.Signals(signum).name


#: The process's guard (``deferred_signals``).
GUARD = Guard()


@contextmanager
def deferred_signals():
    """SIGINT and SIGTERM are recorded in ``GUARD`` (not acted on) inside the block;
    nested blocks share the outermost one's record, which is cleared on entering it.
    Off the main thread signals cannot be handled: the block yields a guard of its own
    that no signal reaches.

    Yields
    ------
    Guard
        ``GUARD`` (main thread), else a fresh ``Guard``.
    """
    if threading.current_thread() is not threading.main_thread():
        yield Guard()
        return
    outer = GUARD.depth == 0
    if outer:
        GUARD.first, GUARD.count = None, 0
        old = {s: signal.signal(s, GUARD.handler) for s in STOP_SIGNALS}
    GUARD.depth += 1
    try:
        yield GUARD
    finally:
        GUARD.depth -= 1
        if outer:
            for s, h in old.items():
                signal.signal(s, h)


_STARTING = {"prog": "", "exit": True}


def _starting(signum, _frame) -> None:
    if not _STARTING["exit"]:
        return
    name = signal.Signals(signum).name
    try:
        os.write(2, f"{_STARTING['prog']}: interrupted by {name} while starting\n".encode())
    except OSError:
        pass
    os._exit(130)


def settle() -> None:
    """From now on the starting handler (``starting``) ignores signals: the run that begins
    handles them itself (``deferred_signals``)."""
    _STARTING["exit"] = False


def starting(prog: str) -> None:
    """Until ``settle``, SIGINT or SIGTERM ends the process at once with one line on
    stderr (``<prog>: interrupted by SIGINT while starting``) and exit status 130; a
    signal the process was started with ignored stays ignored.

    Parameters
    ----------
    prog : str
        The command's name, for the message.
    """
    _STARTING["prog"], _STARTING["exit"] = prog, True
    for s in STOP_SIGNALS:
        if signal.getsignal(s) is not signal.SIG_IGN:
            signal.signal(s, _starting)
