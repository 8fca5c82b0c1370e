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


def host_requirements() -> dict:
    """{"libpython": path, "PYTHONHOME": dir, "shared": bool, "version": "3.x"}."""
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
    """Environment variables for a non-Python host process (LD_PRELOAD, PYTHONHOME)."""
    req = host_requirements()
    return {"LD_PRELOAD": req["libpython"], "PYTHONHOME": req["PYTHONHOME"]}


def env_text() -> str:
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
