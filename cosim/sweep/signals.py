"""SIGINT and SIGTERM of a sweep, whatever arrives when.

A sweep that is told to stop must still leave its table and summary. ``Interruption``
holds the handlers of a sweep: the first signal raises ``KeyboardInterrupt`` only
inside an *armed* section (where the runs are under way, so that waiting for them
stops at once) and is only recorded elsewhere (while the sweep prepares or writes its
results, which then finish); every further signal is recorded and ignored. The
caller reads ``received`` when its results are written and ends as interrupted (exit
130). ``guard_start`` covers the command's first half second, while its modules
import: a signal then ends the process at once with one line and exit 130.
"""
from __future__ import annotations

import contextlib
import os
import signal
import threading

__all__ = ["Interruption", "guard_start", "release_start", "EXIT_INTERRUPTED"]

#: exit status of a command ended by SIGINT or SIGTERM (128 + SIGINT, the shells' convention)
EXIT_INTERRUPTED = 130


class Interruption:
    """The SIGINT (and optionally SIGTERM) handlers of one sweep, as a context manager.

    Entered in the main thread it installs the handlers (where the signal is not
    ignored already) and restores the previous ones on exit; elsewhere (a sweep run
    from a worker thread) it installs nothing, since signals reach the main thread
    only. ``Interruption.current()`` is the innermost one entered in the calling thread,
    so that a command's handlers also serve the sweep it runs.

    Parameters
    ----------
    signals : tuple of int
        The signals handled (default SIGINT only: a library call leaves SIGTERM alone).
    notify : bool
        Write one line to stderr for every further signal (the command line does).
    """

    _stack: list[Interruption] = []

    def __init__(self, signals: tuple = (signal.SIGINT,), notify: bool = False):
        self.signals = tuple(signals)
        self.notify = notify
        self.received: list[str] = []  # the signals' names, in the order they came
        self._armed = False
        self._previous: dict | None = None
        self._thread: int | None = None

    @classmethod
    def current(cls) -> Interruption | None:
        """The innermost Interruption entered in this thread, None when there is none.

        Returns
        -------
        Interruption or None
            The handlers in force.
        """
        me = threading.get_ident()
        return next((x for x in reversed(cls._stack) if x._thread == me), None)

    def __enter__(self) -> Interruption:
        self._thread = threading.get_ident()
        if threading.current_thread() is threading.main_thread():
            # a signal ignored from the start (SIGINT of a background job) stays ignored
            self._previous = {s: h for s in self.signals if (h := signal.getsignal(s)) is not signal.SIG_IGN}
            for s in self._previous:
                signal.signal(s, self._handle)
        Interruption._stack.append(self)
        return self

    def __exit__(self, *exc) -> None:
        Interruption._stack.remove(self)
        if self._previous is not None:
            for s, handler in self._previous.items():
                signal.signal(s, handler)
            self._previous = None

    def _handle(self, signum, frame) -> None:
        self.received.append(signal.Signals(signum).name)
        if len(self.received) == 1 and self._armed:
            self._armed = False
            raise KeyboardInterrupt
        if self.notify and len(self.received) > 1:
            # os.write, not print: the handler may run while the main thread is inside
            # a write to sys.stderr (a re-entrant call there raises)
            with contextlib.suppress(OSError):
                os.write(2, f"{self.received[-1]}: ignored until the table and summary are written\n".encode())

    @contextlib.contextmanager
    def armed(self):
        """A section in which the first signal raises KeyboardInterrupt (at once when
        one came before the section began)."""
        if self.received:
            raise KeyboardInterrupt
        self._armed = True
        try:
            yield self
        finally:
            self._armed = False

    @contextlib.contextmanager
    def disarmed(self):
        """A section inside an armed one that a first signal does not cut short (the
        sweep recording a finished run): the signal is recorded, and KeyboardInterrupt
        raised when the section ends."""
        was = self._armed
        self._armed = False
        try:
            yield self
        finally:
            self._armed = was
        if was and self.received:
            self._armed = False
            raise KeyboardInterrupt

    def hold(self) -> None:
        """From now on every signal is only recorded (the sweep is stopping anyway)."""
        self._armed = False


def _exit_at_once(signum, frame) -> None:
    name = signal.Signals(signum).name
    with contextlib.suppress(OSError):
        os.write(2, f"interrupted ({name}) while starting: nothing was run\n".encode())
    os._exit(EXIT_INTERRUPTED)


def guard_start() -> None:
    """Have SIGINT and SIGTERM end this process at once with one line and exit 130,
    until the command installs its own handlers; for the first moments of a command,
    while it imports (nothing is under way that a signal could lose)."""
    if threading.current_thread() is threading.main_thread():
        for s in (signal.SIGINT, signal.SIGTERM):
            if signal.getsignal(s) is not signal.SIG_IGN:  # a background job's SIGINT stays ignored
                signal.signal(s, _exit_at_once)


def release_start() -> None:
    """Ignore SIGINT and SIGTERM where ``guard_start`` put its handler: the command's
    results are written and it is ending."""
    if threading.current_thread() is threading.main_thread():
        for s in (signal.SIGINT, signal.SIGTERM):
            if signal.getsignal(s) is _exit_at_once:
                signal.signal(s, signal.SIG_IGN)
