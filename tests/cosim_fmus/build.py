"""Build the small generic test FMUs of the co-simulation master tests.

``build_all(dest)`` returns ``{"lag": path, "gain": path, "echo": path}``; the scripts sit next to
this file and each has a unique module name (pythonfmu FMUs share ``sys.modules``).
"""
from __future__ import annotations

from pathlib import Path

from fmu_build import guard

HERE = Path(__file__).resolve().parent
SCRIPTS = {"lag": "cosim_test_lag.py", "gain": "cosim_test_gain.py", "echo": "cosim_test_echo.py"}


def build_all(dest) -> dict[str, Path]:
    from pythonfmu import FmuBuilder

    guard.check("the cosim test FMUs (tests.cosim_fmus.build.build_all)")
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    out = {}
    for name, script in SCRIPTS.items():
        out[name] = Path(FmuBuilder.build_FMU(HERE / script, dest=dest, needsExecutionTool="false"))
    return out


def cached(tmp_path_factory) -> dict[str, Path]:
    """Build once per pytest session (shared by the test modules)."""
    guard.check("the cosim test FMUs (tests.cosim_fmus.build.cached)")
    dest = tmp_path_factory.getbasetemp() / "cosim_fmus"
    paths = {name: dest / (script[:-3].title().replace("_", "") + ".fmu") for name, script in SCRIPTS.items()}
    if all(p.is_file() for p in paths.values()):
        return paths
    return build_all(dest)


def write_scenario(directory, text: str, **fmus) -> Path:
    """Write ``scenario.toml`` into ``directory``; ``{lag}``-style fields of ``text``
    are replaced by the FMU paths given as keywords (TOML-quoted)."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    for name, path in fmus.items():
        text = text.replace("{" + name + "}", '"' + Path(path).as_posix() + '"')
    p = directory / "scenario.toml"
    p.write_text(text)
    return p
