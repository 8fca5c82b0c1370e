"""How a command of the package ends: at once, when its work is safe.

The interpreter's own exit, after the handlers registered with ``atexit``, tears down
every module and object it holds: 0.05-0.1 s with numpy, pydantic and pyarrow loaded,
paid by every ``eha-run`` and ``eha-sweep`` command (and by a sweep's wall time).
``finish`` does what of that exit matters to the outside world, the ``atexit``
handlers (temporary folders removed, logging flushed) and the standard streams
flushed, and ends the process with ``os._exit``. Results are always written and
closed before: the commands write every file through ``cosim.output``'s atomic
writers. When a thread that is not a daemon still runs, it falls back to
``sys.exit`` (the interpreter then joins the thread, as it always does).
"""
from __future__ import annotations

import atexit
import os
import sys
import threading
from typing import NoReturn

__all__ = ["finish"]


def finish(code: int | None) -> NoReturn:
    """End the process with exit status ``code`` (None: 0) without tearing down its modules.

    Parameters
    ----------
    code : int or None
        The exit status, as ``sys.exit`` takes it.
    """
    code = 0 if code is None else int(code)
    main = threading.main_thread()
    if threading.current_thread() is not main or any(
            t.is_alive() and not t.daemon for t in threading.enumerate() if t is not main):
        sys.exit(code)
    atexit._run_exitfuncs()  # what the interpreter's exit runs first, in the same order
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed or broken pipe: nothing more can be said
            pass
    os._exit(code)
