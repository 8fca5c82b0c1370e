"""A runner for sweeps under stress: the fake master of ``tests/test_sweep_exec.py``
with two further modes. The sweep imports this file by path (``RUNNER``).

* ``fake.mode = "stubborn"``: the run ignores SIGTERM (and says so with a file
  ``stubborn`` in its folder) and sleeps, so that a sweep stopping it is in its grace
  period when the next signal comes.
* the environment variable ``SWEEP_TEST_DISK_FULL`` names an existing file: every run
  finds the disk full (``cosim.output`` raising for a write that found no space, as it
  does on a full file system).
"""
from __future__ import annotations

import errno
import os
import signal
import time
from pathlib import Path

from cosim.sweep.execute import resolve_runner

RUNNER = f"{Path(__file__).resolve()}:run"
DISK_FULL_FLAG = "SWEEP_TEST_DISK_FULL"
fake_run = resolve_runner(f"{Path(__file__).with_name('test_sweep_exec.py')}:fake_run")


def run(path, output=None, quiet=True, overrides=None):
    """``fake_run`` with the modes of the module docs."""
    mode = (overrides or {}).get("fake.mode", "ok")
    flag = os.environ.get(DISK_FULL_FLAG)
    if flag and Path(flag).exists():
        from cosim.output import atomic_write

        def no_space(fh):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

        atomic_write(Path(output) / "results.csv", no_space)
    if mode == "stubborn":
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        (Path(output) / "stubborn").write_text("")  # SIGTERM is ignored from now on
        time.sleep(30)
    return fake_run(path, output, quiet, overrides)
