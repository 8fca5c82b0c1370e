"""The output folder of one run: claimed for the whole run, never left looking current.

``claim(directory, running)`` (a context manager) does, in this order:

1. creates the folder and takes an exclusive lock on its lock file ``.eha-run.lock``
   (``fcntl.flock``, held until the run ends). A folder another live run holds is
   refused with ``FolderBusy`` (an ``OutputError``: exit code 4) naming the folder and
   the holder's pid; the lock of a run that died (the kernel released it, the pid in
   the file no longer runs) is taken over with a warning on stderr;
2. removes the stray temporary files (``.<name>.<pid>.<hex>.tmp``) of runs that are no
   longer running, and the results of the previous run: the files its summary.json
   lists, ``results.csv``, ``results.arrow``, ``signals*.png`` and ``check_*_envelope.png`` (nothing
   else in the folder is touched);
3. writes ``summary.json`` with ``"status": "running"`` (and the pid), atomically, so a
   run killed later (SIGKILL, power loss) leaves that, never the previous run's result;
   in a scratch folder (``cosim.output.unsynced``: a sweep's run, which its ledger
   records) none, the previous one being gone with step 2: a killed run leaves no summary.

A run that then fails with ``OutputError`` (a full disk, say) or any other exception
gets a summary saying so (``"status": "write_failed"`` or ``"error"``), where the disk
still takes it. The lock file is removed when the run ends.
"""
from __future__ import annotations

import fcntl
import json
import os
import re
import sys
from contextlib import contextmanager
from pathlib import Path

from .output import OutputError, synced, write_summary

__all__ = ["LOCK", "SUMMARY", "FolderBusy", "claim", "pid_alive", "stale_temporaries", "previous_results"]

#: The lock file in an output folder.
LOCK = ".eha-run.lock"
#: The summary file.
SUMMARY = "summary.json"

#: Temporary files of ``cosim.output.atomic_write`` and ``ResultsStream``: ``.<name>.<pid>.<8 hex>.tmp``.
_TMP = re.compile(r"^\..+\.(\d+)\.[0-9a-f]{8}\.tmp$")
#: Result files a run writes besides summary.json.
_RESULTS = re.compile(r"^(results\.(csv|arrow)|report\.html|signals(_\d+)?\.png|check_\d+_(envelope|bounds)\.png)$")


class FolderBusy(OutputError):
    """The output folder is held by another running run; str(err) names folder and pid."""


def pid_alive(pid: int) -> bool:
    """Whether a process exists, another user's included.

    Parameters
    ----------
    pid : int
        The process id; 0 and below name no process.

    Returns
    -------
    bool
        True while process ``pid`` exists.
    """
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        return True
    return True


def _holder(fd: int) -> int | None:
    try:
        text = os.pread(fd, 64, 0).decode("ascii", "replace").strip()
        return int(text.split()[0]) if text else None
    except (OSError, ValueError, IndexError):
        return None


def _lock(directory: Path) -> int:
    """An fd holding the exclusive lock of ``directory``'s lock file, the pid written in it."""
    path = directory / LOCK
    while True:
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as e:
            raise OutputError(f"cannot lock the output directory {directory} ({e.strerror})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            pid = _holder(fd)
            os.close(fd)
            who = f"pid {pid}" if pid else "a process that has not written its pid yet"
            raise FolderBusy(f"the output directory {directory} is in use by another run ({who}); "
                             "wait for it or choose another --output") from None
        except OSError as e:
            os.close(fd)
            raise OutputError(f"cannot lock the output directory {directory} ({e.strerror})") from None
        try:  # the file may have been removed by the run that held it: lock the one in place
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    old = _holder(fd)
    if old is not None and old != os.getpid():
        print(f"warning: {directory}: taking over the lock of pid {old}, which no longer runs "
              "(its results are removed)", file=sys.stderr)
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
    except OSError:  # a full disk: the lock holds all the same, only the pid is not shown
        pass
    return fd


def stale_temporaries(directory: Path) -> list[Path]:
    """The temporary files in ``directory`` whose writing process no longer runs.

    Parameters
    ----------
    directory : Path
        An output folder.

    Returns
    -------
    list of Path
        ``.<name>.<pid>.<hex>.tmp`` files of dead pids.
    """
    out = []
    for p in directory.iterdir():
        m = _TMP.match(p.name)
        if m and not pid_alive(int(m.group(1))) and p.is_file():
            out.append(p)
    return sorted(out)


def previous_results(directory: Path) -> list[Path]:
    """The files of an earlier run in ``directory``: those its summary.json lists (plain
    names only), every results.csv and results.arrow, report.html, signals*.png, check_*_envelope.png and
    check_*_bounds.png, and the summary itself.

    Parameters
    ----------
    directory : Path
        An output folder.

    Returns
    -------
    list of Path
        Existing files, sorted.
    """
    names = {p.name for p in directory.iterdir() if _RESULTS.match(p.name)}
    try:
        listed = json.loads((directory / SUMMARY).read_text(encoding="utf-8")).get("files", [])
        names.update(n for n in listed if isinstance(n, str) and n == Path(n).name and not n.startswith("."))
    except (OSError, ValueError, AttributeError):
        pass
    names.add(SUMMARY)
    return sorted(p for p in (directory / n for n in names) if p.is_file() and not p.is_symlink())


def _remove(paths: list[Path]) -> None:
    for p in paths:
        try:
            p.unlink()
        except FileNotFoundError:
            pass
        except OSError as e:
            raise OutputError(f"cannot remove the earlier result {p} ({e.strerror})") from None


def _ending(summary: dict, exc: BaseException) -> dict:
    out = dict(summary)
    if isinstance(exc, OutputError):
        out["status"], out["error"] = "write_failed", str(exc)
    else:
        first = str(exc).strip().splitlines()
        out["status"], out["error"] = "error", f"{type(exc).__name__}: {first[0] if first else ''}".rstrip(": ")
    out.pop("pid", None)
    return out


@contextmanager
def claim(directory, running: dict):
    """Hold ``directory`` for one run (see the module docstring).

    Parameters
    ----------
    directory : str or Path
        The output folder (created).
    running : dict
        The summary to write with ``"status": "running"`` before the run steps (the
        status and the pid are set here).

    Yields
    ------
    Path
        The folder.

    Raises
    ------
    FolderBusy
        Another live run holds the folder (exit code 4).
    cosim.output.OutputError
        The folder cannot be created, locked, cleaned or written.
    """
    directory = Path(directory)
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(f"cannot create the output directory {directory} ({e.strerror})") from None
    fd = _lock(directory)
    try:
        _remove(stale_temporaries(directory) + previous_results(directory))
        running = {**running, "status": "running", "error": None, "pid": os.getpid()}
        if synced():  # a scratch folder's summary is read once the run is done (cosim.output.unsynced)
            write_summary(directory / SUMMARY, running)
        try:
            yield directory
        except BaseException as exc:
            if not isinstance(exc, (KeyboardInterrupt, SystemExit, GeneratorExit)):
                try:
                    write_summary(directory / SUMMARY, _ending(running, exc))
                except OutputError:  # no space left even for that: "running" stays
                    pass
            raise
    finally:
        try:
            os.unlink(directory / LOCK)
        except OSError:
            pass
        os.close(fd)
