"""Refusal of FMU builds and C compiler use where none may happen (the ``unit`` test tier).

Every path that hands out a built FMU or a C compiler calls ``check`` first:
``fmu_build.builtin.fmu_path`` (cache hits included, so a machine with a warm cache
behaves as a fresh one), ``fmu_build.assemble.build`` (pythonfmu),
``fmu_build.native.toolchain.find_compiler``, ``platform_compiler`` and
``sanitizer_compiler``, and ``fmu_build.native.builder.compile_library``.

With the environment variable ``EHA_NO_FMU_BUILD`` set to a file path, ``check``
appends a line naming the request to that file and raises ``BuildRefused``. The file
reaches child processes through their environment, so a refusal is seen even where the
code under test catches the error or runs in a worker process (``tests/conftest.py``
fails a ``unit`` test whose file is not empty afterwards).
"""
from __future__ import annotations

import os

__all__ = ["ENV", "BuildRefused", "check"]

#: The environment variable that turns refusal on; its value is the refusal log.
ENV = "EHA_NO_FMU_BUILD"


class BuildRefused(RuntimeError):
    """An FMU build, built-in FMU or C compiler was requested while ``EHA_NO_FMU_BUILD`` is set."""


def check(what: str) -> None:
    """Refuse ``what`` when ``EHA_NO_FMU_BUILD`` is set; otherwise do nothing.

    Parameters
    ----------
    what : str
        The request, e.g. ``"fmu_path('EHA', backend='python')"``.

    Raises
    ------
    BuildRefused
        When ``EHA_NO_FMU_BUILD`` is set, after appending ``what`` to the file it names.
    """
    log = os.environ.get(ENV)
    if not log:
        return
    with open(log, "a", encoding="utf-8") as f:
        f.write(f"{what} (pid {os.getpid()})\n")
    raise BuildRefused(f"{what} refused: {ENV} is set (this test tier builds no FMU and uses no C compiler; "
                       f"mark the test 'fmu')")
