"""What a non-Python FMI host needs to run our FMUs on this machine.

pythonfmu's binary does not link libpython: inside a Python process (fmpy,
libcosimpy) it uses the running interpreter; any other host (a C program, a
Modelica tool, a Java master) must load libpython first and tell it where its
standard library is. The FMU runtime imports only the standard library and the
``pythonfmu`` package shipped inside the FMU, so no virtual environment is needed.
"""
from __future__ import annotations

import sys
import sysconfig
from pathlib import Path

__all__ = ["env_text", "host_environment", "host_requirements"]


def host_requirements() -> dict:
    """What a non-Python host needs to run the pythonfmu FMUs built here.

    Returns
    -------
    dict
        "libpython" (path of the shared library), "PYTHONHOME" (folder), "shared"
        (whether that library exists), "version" ("3.x").
    """
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    soname = sysconfig.get_config_var("INSTSONAME") or sysconfig.get_config_var("LDLIBRARY") or ""
    lib = Path(libdir) / soname
    if not lib.exists():
        lib = Path(libdir) / (sysconfig.get_config_var("LDLIBRARY") or "")
    return {
        "libpython": str(lib),
        "PYTHONHOME": sys.base_prefix,
        "shared": bool(sysconfig.get_config_var("Py_ENABLE_SHARED")) and lib.exists(),
        "version": f"{sys.version_info.major}.{sys.version_info.minor}",
    }


def host_environment() -> dict[str, str]:
    """Environment variables for a non-Python host process.

    Returns
    -------
    dict of str
        LD_PRELOAD and PYTHONHOME.
    """
    req = host_requirements()
    return {"LD_PRELOAD": req["libpython"], "PYTHONHOME": req["PYTHONHOME"]}


def env_text() -> str:
    """The text ``python -m fmu_build env`` prints.

    Returns
    -------
    str
        The export lines and what they are for (plus a warning without a shared
        libpython).
    """
    req = host_requirements()
    lines = [
        "Hosts that are not Python processes (C/C++ masters, Modelica tools, Java) need,",
        f"for the FMUs built here (pythonfmu, Python {req['version']}):",
        "",
        f"  export LD_PRELOAD={req['libpython']}",
        f"  export PYTHONHOME={req['PYTHONHOME']}",
        "",
        "LD_PRELOAD loads libpython before the FMU binary (which does not link it);",
        "PYTHONHOME points it at its standard library. PYTHONPATH is not needed: the",
        "FMUs import only the standard library and the code they carry in resources/.",
        "Inside Python hosts (fmpy, libcosimpy) nothing is needed.",
    ]
    if not req["shared"]:
        lines += ["", "WARNING: this Python has no shared libpython; build Python with "
                      "--enable-shared for non-Python hosts."]
    return "\n".join(lines)
