"""The C toolchain of the native FMUs: zig's ``cc`` from the ``ziglang`` wheel, the
platforms it builds for, and the system compilers that may stand in for it.

zig's ``cc`` is clang with the C library of every target it supports, so one install
builds the Linux, Windows and macOS binaries of an FMU from any machine. Every build
names its target (``-target``), so the code is generated for the target's baseline CPU,
never for the build machine's (no FMA or AVX the Python model does not use either),
and Linux binaries link against an old glibc (2.17) so they load on old and new
distributions alike.

``PLATFORMS`` is the table of the platforms (one ``binaries/`` folder each); a
platform is added by adding a row.
"""
from __future__ import annotations

import functools
import importlib.metadata
import importlib.util
import os
import platform as _platform
import shlex
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

from .. import guard

__all__ = ["DEFAULT_PLATFORMS", "MINGW", "PLATFORMS", "NativeBuildError", "Platform", "buildable_platforms",
           "compiler_identity", "find_compiler", "host_platform", "is_zig", "parse_platforms",
           "platform_compiler", "sanitizer_compiler", "system_compilers", "toolchain_report",
           "zig_command", "zig_version"]

#: The mingw-w64 cross compiler, a system stand-in for zig on win64 (Debian gcc-mingw-w64-x86-64).
MINGW = "x86_64-w64-mingw32-gcc"

#: The system compilers looked for (in this order) when zig is not installed.
SYSTEM_CC = ("cc", "gcc", "clang")


class NativeBuildError(RuntimeError):
    """A native FMU cannot be built here (no C compiler, a compiler error)."""


@dataclass(frozen=True)
class Platform:
    """One platform of a native FMU: its ``binaries/`` folder and how to build for it.

    Attributes
    ----------
    folder : str
        The folder under ``binaries/`` of an FMI 2.0 FMU (the FMI 2.0 platform name, or
        the FMI 3.0 platform tuple where FMI 2.0 names none); also the platform's key.
    fmi3_folder : str
        The folder under ``binaries/`` of an FMI 3.0 FMU (its platform tuple,
        ``<arch>-<os>``).
    zig_target : str
        The ``-target`` of zig's cc (architecture-os-abi, glibc version for Linux).
    suffix : str
        The shared library's file suffix.
    system_cc : tuple of str
        System compilers that build for it without a target flag, in order of
        preference (used when zig is not installed).
    runs_here : str
        How this machine's tests run it (documentation, shown by ``python -m fmu_build env``).
    """

    folder: str
    fmi3_folder: str
    zig_target: str
    suffix: str
    system_cc: tuple[str, ...]
    runs_here: str

    @property
    def name(self) -> str:
        """The platform's name (its folder)."""
        return self.folder

    def folder_for(self, fmi_version: int) -> str:
        """The folder under ``binaries/`` in an FMU of ``fmi_version`` (2 or 3)."""
        return self.fmi3_folder if fmi_version == 3 else self.folder

    @property
    def windows(self) -> bool:
        """Whether it is a Windows target (DLL, no -fPIC, no libm)."""
        return "windows" in self.zig_target

    @property
    def linux(self) -> bool:
        """Whether it is a Linux target."""
        return "linux" in self.zig_target


#: Every platform a native FMU can carry, by folder name.
PLATFORMS: dict[str, Platform] = {p.folder: p for p in (
    Platform("linux64", "x86_64-linux", "x86_64-linux-gnu.2.17", ".so", SYSTEM_CC,
             "the whole test suite, in-process and in the C host"),
    Platform("win64", "x86_64-windows", "x86_64-windows-gnu", ".dll", (MINGW,),
             "the C host built for Windows, under wine"),
    Platform("darwin64", "x86_64-darwin", "x86_64-macos", ".dylib", (),
             "not run: Mach-O header, architecture and exports inspected"),
    Platform("aarch64-linux", "aarch64-linux", "aarch64-linux-gnu.2.17", ".so", ("aarch64-linux-gnu-gcc",),
             "the C host built for aarch64, under qemu-aarch64"),
    Platform("aarch64-darwin", "aarch64-darwin", "aarch64-macos", ".dylib", (),
             "not run: Mach-O header, architecture and exports inspected"),
)}

#: The platforms built when none are named: all of them (those the toolchain can build).
DEFAULT_PLATFORMS = tuple(PLATFORMS)


def host_platform() -> str:
    """The platform of this machine (the one ``$CC`` and ``--cc`` build for).

    Returns
    -------
    str
        A key of ``PLATFORMS``; NativeBuildError on a machine none describes.
    """
    machine = _platform.machine().lower()
    key = {("linux", "x86_64"): "linux64", ("linux", "amd64"): "linux64",
           ("linux", "aarch64"): "aarch64-linux", ("linux", "arm64"): "aarch64-linux",
           ("win32", "amd64"): "win64", ("win32", "x86_64"): "win64",
           ("darwin", "x86_64"): "darwin64", ("darwin", "arm64"): "aarch64-darwin"}.get((sys.platform, machine))
    if key is None:
        raise NativeBuildError(f"no native FMU platform for this machine ({sys.platform}, {machine})")
    return key


def zig_command() -> list[str] | None:
    """zig's cc command from the ``ziglang`` wheel, or None where it is not installed.

    Returns
    -------
    list of str or None
        ``[<site-packages>/ziglang/zig, "cc"]``.
    """
    spec = importlib.util.find_spec("ziglang")
    if spec is None or not spec.submodule_search_locations:
        return None
    for folder in spec.submodule_search_locations:
        exe = Path(folder) / ("zig.exe" if sys.platform == "win32" else "zig")
        if exe.is_file():
            return [str(exe), "cc"]
    return None


def is_zig(cmd) -> bool:
    """Whether a compiler command is zig's cc (which takes ``-target``).

    Parameters
    ----------
    cmd : sequence of str
        A compiler command.

    Returns
    -------
    bool
        True for ``zig cc`` and ``python -m ziglang cc``.
    """
    cmd = list(cmd)
    return len(cmd) >= 2 and cmd[-1] == "cc" and (Path(cmd[-2]).stem == "zig" or cmd[-2] == "ziglang")


def zig_version() -> str | None:
    """The installed ``ziglang`` version (zig's own), or None.

    Returns
    -------
    str or None
        e.g. "0.17.1".
    """
    try:
        return importlib.metadata.version("ziglang")
    except importlib.metadata.PackageNotFoundError:
        return None


def _from_env() -> list[str] | None:
    env = os.environ.get("CC")
    if not env:
        return None
    cmd = shlex.split(env)
    if cmd and shutil.which(cmd[0]):
        return cmd
    raise NativeBuildError(f"the C compiler CC={env!r} is not found; install it or unset CC")


def find_compiler() -> list[str]:
    """The C compiler command for this machine's platform: ``$CC``, else zig's cc, else the
    first of cc, gcc, clang on PATH.

    Returns
    -------
    list of str
        The command (``$CC`` may carry arguments). zig's cc needs ``-target``, which
        ``fmu_build.native.compile_library`` adds (``is_zig`` tells).

    Raises
    ------
    NativeBuildError
        When there is none, with a one-line message naming what to install.
    """
    guard.check("the C compiler (find_compiler)")
    cmd = _from_env() or zig_command()
    if cmd:
        return cmd
    for name in SYSTEM_CC:
        path = shutil.which(name)
        if path:
            return [path]
    raise NativeBuildError("no C compiler found (looked for $CC, the ziglang package, cc, gcc, clang): "
                           "reinstall the project (pip install -e .) to get ziglang, or install one, e.g. "
                           "'apt-get install gcc' (Debian/Ubuntu)")


def platform_compiler(platform: str, compiler: list[str] | None = None) -> list[str]:
    """The compiler command that builds for ``platform``.

    Parameters
    ----------
    platform : str
        A key of ``PLATFORMS``.
    compiler : list of str, optional
        An explicit compiler (``--cc``); used for this machine's platform, or for any
        platform when it is zig's cc.

    Returns
    -------
    list of str
        For this machine's platform ``compiler`` or ``find_compiler()``; for the others
        zig's cc, else the platform's system cross compiler.

    Raises
    ------
    NativeBuildError
        When nothing here builds for it.
    """
    guard.check(f"the C compiler for {platform} (platform_compiler)")
    plat = PLATFORMS[platform]
    if compiler and (is_zig(compiler) or platform == host_platform()):
        return list(compiler)
    if platform == host_platform():
        return find_compiler()
    zig = zig_command()
    if zig:
        return zig
    for name in plat.system_cc:
        path = shutil.which(name)
        if path:
            return [path]
    raise NativeBuildError(f"no compiler for platform {platform}: install the ziglang package "
                           f"(pip install ziglang){' or ' + plat.system_cc[0] if plat.system_cc else ''}")


def sanitizer_compiler() -> list[str]:
    """gcc, the compiler of the AddressSanitizer build (whose libasan runtime it needs).

    Returns
    -------
    list of str
        ``[<path of gcc>]``.

    Raises
    ------
    NativeBuildError
        Without gcc, naming the package.
    """
    guard.check("the sanitizer compiler (sanitizer_compiler)")
    path = shutil.which("gcc")
    if path is None:
        raise NativeBuildError("the AddressSanitizer build needs gcc and its libasan runtime "
                               "(Debian: apt-get install gcc)")
    return [path]


def buildable_platforms(compiler: list[str] | None = None) -> list[str]:
    """The platforms this machine's toolchain builds for, in table order.

    Parameters
    ----------
    compiler : list of str, optional
        An explicit compiler for this machine's platform.

    Returns
    -------
    list of str
        Keys of ``PLATFORMS``.
    """
    out = []
    for name in PLATFORMS:
        try:
            platform_compiler(name, compiler)
        except NativeBuildError:
            continue
        out.append(name)
    return out


def parse_platforms(text: str | None, compiler: list[str] | None = None) -> tuple[str, ...]:
    """The platforms of ``--platforms`` (comma-separated, "all"), checked.

    Parameters
    ----------
    text : str or None
        e.g. "linux64,win64"; None or "all": every buildable platform.
    compiler : list of str, optional
        An explicit compiler for this machine's platform.

    Returns
    -------
    tuple of str
        Keys of ``PLATFORMS``, in table order.

    Raises
    ------
    ValueError
        An unknown platform (naming the valid ones), or one nothing here builds.
    """
    if text is None or text.strip() == "all":
        found = tuple(buildable_platforms(compiler))
        if not found:
            find_compiler()  # raises naming what to install
        return found
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise ValueError("--platforms: empty list; valid platforms: " + ", ".join(PLATFORMS))
    for n in names:
        if n not in PLATFORMS:
            raise ValueError(f"--platforms: unknown platform {n!r}; valid platforms: {', '.join(PLATFORMS)}")
        platform_compiler(n, compiler)
    return tuple(n for n in PLATFORMS if n in names)


@functools.cache
def compiler_identity(cmd: tuple[str, ...]) -> str:
    """What a compiler is, for cache keys and reports: zig's version, else the first line
    of ``--version``.

    Parameters
    ----------
    cmd : tuple of str
        A compiler command.

    Returns
    -------
    str
        e.g. "zig 0.17.1" or "gcc (Debian 12.2.0-14) 12.2.0".
    """
    if is_zig(cmd) and cmd == tuple(zig_command() or ()):
        return f"zig {zig_version()}"
    try:
        out = subprocess.run([*cmd, "--version"], capture_output=True, text=True, timeout=60)
        return out.stdout.splitlines()[0] if out.stdout else " ".join(cmd)
    except (OSError, subprocess.SubprocessError):
        return " ".join(cmd)


def system_compilers() -> dict[str, str]:
    """The system C compilers on PATH and what they are.

    Returns
    -------
    dict of str
        Command name -> first line of its ``--version``.
    """
    names = dict.fromkeys([*SYSTEM_CC, *(c for p in PLATFORMS.values() for c in p.system_cc)])
    return {n: compiler_identity((shutil.which(n),)) for n in names if shutil.which(n)}


def toolchain_report(compiler: list[str] | None = None) -> str:
    """The text ``python -m fmu_build env`` prints about the C toolchain.

    Parameters
    ----------
    compiler : list of str, optional
        An explicit compiler (``--cc``).

    Returns
    -------
    str
        zig's version and path, ``$CC``, the system compilers, and per platform the
        compiler that builds it (or why none does) and how this machine's tests run it.
    """
    zig = zig_command()
    lines = ["C toolchain of the native FMUs:",
             f"  zig cc:    {'zig ' + str(zig_version()) + ' (' + zig[0] + ')' if zig else 'not installed'}",
             f"  $CC:       {os.environ.get('CC') or 'not set'}"]
    found = system_compilers()
    lines.append("  system:    " + ("; ".join(f"{n}: {v}" for n, v in found.items()) or "none"))
    lines += ["", "Platforms (binaries/<folder>):"]
    for name, plat in PLATFORMS.items():
        try:
            cmd = platform_compiler(name, compiler)
            how = compiler_identity(tuple(cmd)) + (f", -target {plat.zig_target}" if is_zig(cmd) else "")
        except NativeBuildError as exc:
            how = f"not buildable: {exc}"
        lines.append(f"  {name:<14} {how}")
        lines.append(f"  {'':<14} tested here: {plat.runs_here}")
    return "\n".join(lines)
