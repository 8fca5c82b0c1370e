"""What the tests need from the system beyond pip: a test that lacks it skips with the
reason, through ``missing``; with ``CI=true`` such a skip fails the run (tests/conftest.py),
since ``.ci/run`` installs every package named here."""
from __future__ import annotations

import shutil

import pytest

__all__ = ["MISSING", "missing", "require"]

#: The start of every skip reason ``missing`` gives (tests/conftest.py looks for it).
MISSING = "needs a system package:"


def missing(what: str, package: str) -> None:
    """Skip the running test for a missing system tool.

    Parameters
    ----------
    what : str
        The tool and what it is for, e.g. "wine (runs the win64 C host)".
    package : str
        The Debian package that brings it.
    """
    pytest.skip(f"{MISSING} {what} not found (Debian: apt-get install {package}; .ci/run installs it)")


def require(program: str, package: str, purpose: str) -> str:
    """The path of ``program`` on PATH, else skip the test naming the package.

    Parameters
    ----------
    program : str
        e.g. "valgrind".
    package : str
        The Debian package.
    purpose : str
        What the test uses it for.

    Returns
    -------
    str
        The program's path.
    """
    path = shutil.which(program)
    if path is None:
        missing(f"{program} ({purpose})", package)
    return path
