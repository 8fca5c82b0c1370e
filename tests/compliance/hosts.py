"""Helpers of the tests that run FMUs in hosts other than this Python process: the
project's C host (tests/compliance/fmi2_host.c), built for Linux or Windows, and one
reference case per built-in FMU that every host runs and compares.
"""
from __future__ import annotations

import subprocess
import zipfile
from dataclasses import dataclass
from pathlib import Path

from .fmi_host import OK, Slave, uniform

__all__ = ["CASES", "Case", "case", "compile_host", "compile_me_host", "extract", "parse_output", "reference",
           "trajectory"]

HERE = Path(__file__).resolve().parent
HOST_C = HERE / "fmi2_host.c"
ME_HOST_C = HERE / "me_fmi3_host.c"

#: One run per FMU: the input held from t = 0, the output read at the end.
CASES = {"EHA": ("u", 2.0, "x_p"), "QFT_N": ("r", 0.1, "u"), "QFT_FTC": ("r", 0.1, "u")}
STEP, N_STEPS = 1e-3, 1000


@dataclass(frozen=True)
class Case:
    """A reference run of one FMU: hold ``input`` at ``value``, ``n`` steps of ``step``."""

    name: str
    guid: str
    input: str
    value: float
    output: str
    vr_in: int
    vr_out: int
    step: float = STEP
    n: int = N_STEPS

    def host_args(self, binary, resources_uri) -> list[str]:
        """Arguments of fmi2_host after the executable.

        Parameters
        ----------
        binary : path-like or str
            The FMU's shared library (.so, or .dll for the Windows host).
        resources_uri : str
            The fmuResourceLocation URI passed to fmi2Instantiate.

        Returns
        -------
        list of str
            BINARY RESOURCE_URI GUID VR_IN VALUE VR_OUT STEP N_STEPS.
        """
        return [str(binary), resources_uri, self.guid, str(self.vr_in), repr(self.value),
                str(self.vr_out), repr(self.step), str(self.n)]


def case(name: str, fmu) -> Case:
    """The reference case of a built-in FMU.

    Parameters
    ----------
    name : str
        "EHA", "QFT_N" or "QFT_FTC" (a key of ``CASES``).
    fmu : path-like
        The built .fmu (either backend); value references and GUID are read from it.

    Returns
    -------
    Case
        Input, value [V or m], output and their value references.
    """
    s = Slave(fmu, "case")
    inp, value, out = CASES[name]
    c = Case(name, s.md.guid, inp, value, out, s.vars[inp].valueReference, s.vars[out].valueReference)
    s.free()
    return c


def trajectory(c: Case, fmu) -> list[float]:
    """The output of a case after each of its steps, run through fmpy in this process.

    Parameters
    ----------
    c : Case
        The case.
    fmu : path-like
        The .fmu to run.

    Returns
    -------
    list of float
        ``c.n`` values of ``c.output`` (in its unit: m for x_p, V for u).
    """
    s = Slave(fmu, "reference")
    assert s.init(**{c.input: c.value}) == OK
    ys = []
    for t, h in uniform(c.step * c.n, c.step):
        assert s.step(t, h) == OK
        ys.append(s.get(c.output))
    s.free()
    return ys


def reference(c: Case, fmu) -> float:
    """The output of a case at its end, run through fmpy in this process.

    Parameters
    ----------
    c : Case
        The case.
    fmu : path-like
        The .fmu to run.

    Returns
    -------
    float
        ``c.output`` after ``c.n`` steps (m for x_p, V for u).
    """
    return trajectory(c, fmu)[-1]


def extract(fmu, dest: Path) -> Path:
    """Unzip an FMU.

    Parameters
    ----------
    fmu : path-like
        The .fmu.
    dest : Path
        A fresh folder to unzip into.

    Returns
    -------
    Path
        ``dest``.
    """
    with zipfile.ZipFile(fmu) as z:
        z.extractall(dest)
    return dest


def compile_host(dest: Path, *, platform: str | None = None, compiler=None, flags=()) -> Path:
    """Build the C host fmi2_host.c for a platform (zig's cc by default, as the FMUs).

    Parameters
    ----------
    dest : Path
        Folder for the executable.
    platform : str, optional
        A key of ``fmu_build.native.PLATFORMS`` ("linux64", "win64", "aarch64-linux");
        default this machine's.
    compiler : list of str, optional
        Compiler command; default the platform's (``toolchain.platform_compiler``);
        zig's cc gets the platform's ``-target``.
    flags : sequence of str
        Extra compiler flags (e.g. the sanitizer flags).

    Returns
    -------
    Path
        ``dest/fmi2_host`` or ``dest/fmi2_host.exe``.
    """
    from fmu_build.native.toolchain import PLATFORMS, host_platform, is_zig, platform_compiler

    platform = platform or host_platform()
    plat = PLATFORMS[platform]
    cmd = list(compiler or platform_compiler(platform))
    if is_zig(cmd):
        cmd += ["-target", plat.zig_target]
    exe = dest / ("fmi2_host.exe" if plat.windows else "fmi2_host")
    libs = [] if plat.windows else ["-ldl"]
    cmd += ["-std=c99", "-O1", "-Wall", "-Wextra", "-Werror", *flags, "-o", str(exe), str(HOST_C), *libs]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return exe


def compile_me_host(dest: Path, *, compiler=None, flags=()) -> Path:
    """Build the C host of the plant's other forms, me_fmi3_host.c, for this machine
    against fmpy's FMI headers (zig's cc by default).

    Parameters
    ----------
    dest : Path
        Folder for the executable.
    compiler : list of str, optional
        Compiler command; default this machine's (``toolchain.platform_compiler``).
    flags : sequence of str
        Extra compiler flags (e.g. the sanitizer flags).

    Returns
    -------
    Path
        ``dest/me_fmi3_host``.
    """
    import fmpy

    from fmu_build.native.toolchain import PLATFORMS, host_platform, is_zig, platform_compiler

    cmd = list(compiler or platform_compiler(host_platform()))
    if is_zig(cmd):
        cmd += ["-target", PLATFORMS[host_platform()].zig_target]
    exe = dest / "me_fmi3_host"
    headers = Path(fmpy.__file__).resolve().parent / "c-code"
    cmd += ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", *flags, "-I", str(headers), str(ME_HOST_C),
            "-o", str(exe), "-ldl"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return exe


def parse_output(stdout: str) -> float:
    """The value fmi2_host printed.

    Parameters
    ----------
    stdout : str
        The host's standard output (last line "x_p=<%.17g>").

    Returns
    -------
    float
        The output value, exactly as computed (17 significant digits).
    """
    return float(stdout.strip().splitlines()[-1].split("=")[1])
