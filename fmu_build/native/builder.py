"""Build a native FMU: generate, compile with the machine's C compiler, zip.

Layout of the archive::

    modelDescription.xml             (fmu_build.model_description, <SourceFiles> listed)
    binaries/linux64/<id>.so         (cc/gcc/clang; libc and libm only; FMI 3.0: x86_64-linux)
    binaries/win64/<id>.dll          (when x86_64-w64-mingw32-gcc is installed; FMI 3.0: x86_64-windows)
    sources/                         (every C file and header, compiles on its own)

The C sources are the version-neutral core, one FMI adapter (``fmi2_layer.c`` or
``fmi3_layer.c``, by ``fmi_version``) and the model file.
"""
from __future__ import annotations

import functools
import hashlib
import json
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
import threading
import zipfile
from pathlib import Path

from ..model_description import build_description_xml
from . import generate

__all__ = ["C_DIR", "FMI_VERSIONS", "MINGW", "NativeBuildError", "build", "build_builtin", "c_files", "c_sources",
           "compile_library", "find_compiler", "sanitizer_runtime", "source_key"]

C_DIR = Path(__file__).resolve().parent / "c"

#: The model file of each kind, next to the shared layer.
MODEL_FILES = {"plant": "eha_plant.c", "controller": "qft_controller.c"}
#: The version-neutral core every FMU carries.
CORE_FILES = ("fmu_core.c", "fmu_core.h", "model.h")
#: FMI version -> its adapter, the headers it needs from fmpy (model.h reads the FMI 2.0
#: status enumeration in both) and the platform folders of linux64 / win64 binaries.
FMI_VERSIONS = {
    2: {"adapter": "fmi2_layer.c", "platforms": ("linux64", "win64"),
        "headers": ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")},
    3: {"adapter": "fmi3_layer.c", "platforms": ("x86_64-linux", "x86_64-windows"),
        "headers": ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h",
                    "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")},
}

#: The mingw-w64 cross compiler for binaries/win64 (Debian: gcc-mingw-w64-x86-64).
MINGW = "x86_64-w64-mingw32-gcc"

#: Flags of every build. -ffp-contract=off: no fused multiply-add, so the C plant
#: rounds exactly as the Python plant does.
COMMON_FLAGS = ["-std=c99", "-ffp-contract=off", "-Wall", "-Wextra"]
RELEASE_FLAGS = ["-O2"]
SANITIZE_FLAGS = ["-O1", "-g", "-fno-omit-frame-pointer", "-fsanitize=address,undefined",
                  "-fno-sanitize-recover=all"]


class NativeBuildError(RuntimeError):
    """A native FMU cannot be built here (no C compiler, a compiler error)."""


def _fmi_header_dir() -> Path:
    import fmpy

    return Path(fmpy.__file__).resolve().parent / "c-code"


def find_compiler() -> list[str]:
    """The C compiler command: ``$CC``, else the first of cc, gcc, clang on PATH.

    Returns
    -------
    list of str
        The command (``$CC`` may carry arguments).

    Raises
    ------
    NativeBuildError
        When there is none, with a one-line message naming what to install.
    """
    env = os.environ.get("CC")
    if env:
        cmd = shlex.split(env)
        if cmd and shutil.which(cmd[0]):
            return cmd
        raise NativeBuildError(f"the C compiler CC={env!r} is not found; install it or unset CC")
    for name in ("cc", "gcc", "clang"):
        path = shutil.which(name)
        if path:
            return [path]
    raise NativeBuildError("no C compiler found (looked for $CC, cc, gcc, clang): install one, e.g. "
                           "'apt-get install gcc' (Debian/Ubuntu), 'dnf install gcc' (Fedora) or "
                           "'xcode-select --install' (macOS)")


@functools.cache
def _compiler_identity(cmd: tuple[str, ...]) -> str:
    try:
        out = subprocess.run([*cmd, "--version"], capture_output=True, text=True, timeout=60)
        return out.stdout.splitlines()[0] if out.stdout else " ".join(cmd)
    except (OSError, subprocess.SubprocessError):
        return " ".join(cmd)


def _check_fmi_version(fmi_version: int) -> None:
    if fmi_version not in FMI_VERSIONS:
        raise ValueError(f"unknown FMI version {fmi_version!r}; valid: {', '.join(map(str, FMI_VERSIONS))}")


def c_files(kind: str, fmi_version: int = 2) -> list[str]:
    """The translation units of one kind of FMU: the adapter, the core, the model file.

    Parameters
    ----------
    kind : str
        "plant" or "controller".
    fmi_version : int
        2 or 3.

    Returns
    -------
    list of str
        File names under ``sources/``.
    """
    _check_fmi_version(fmi_version)
    return [FMI_VERSIONS[fmi_version]["adapter"], "fmu_core.c", MODEL_FILES[kind]]


def c_sources(kind: str, fmi_version: int = 2) -> dict[str, bytes]:
    """The hand-written C files of one kind of FMU.

    Parameters
    ----------
    kind : str
        "plant" or "controller".
    fmi_version : int
        2 or 3: which adapter.

    Returns
    -------
    dict
        File name -> content (bytes): the adapter, the core, ``model.h`` and the model file.
    """
    if kind not in MODEL_FILES:
        raise ValueError(f"unknown FMU kind {kind!r}")
    _check_fmi_version(fmi_version)
    names = (FMI_VERSIONS[fmi_version]["adapter"], *CORE_FILES, MODEL_FILES[kind])
    return {n: (C_DIR / n).read_bytes() for n in names}


def _code_parts(kind: str, fmi_version: int = 2) -> list:
    """Everything whose change must change a native FMU (its sources, its generators)."""
    root = Path(__file__).resolve().parent.parent.parent
    files = [Path(generate.__file__), Path(__file__), root / "fmu_build" / "model_description.py",
             root / "model" / "interface.py", root / "model" / "params.py", root / "model" / "plant.py",
             root / "controllers" / "interface.py", root / "controllers" / "discrete.py"]
    parts: list = []
    for name, data in sorted(c_sources(kind, fmi_version).items()):
        parts += [name, data]
    for f in files:
        parts += [f.name, f.read_bytes()]
    return parts


def source_key(name: str, kind: str, config: dict | None = None, sanitize: bool = False,
               fmi_version: int = 2) -> str:
    """Cache key of one native FMU: backend, C sources, generators, config, compilers.

    Parameters
    ----------
    name : str
        Model identifier.
    kind : str
        "plant" or "controller".
    config : dict, optional
        Controller design config.
    sanitize : bool
        The ASan+UBSan variant.
    fmi_version : int
        2 or 3.

    Returns
    -------
    str
        12 hex digits.
    """
    h = hashlib.sha256()
    try:
        cc = _compiler_identity(tuple(find_compiler()))
    except NativeBuildError:
        cc = "no compiler"
    mingw = _compiler_identity((MINGW,)) if shutil.which(MINGW) and not sanitize else "no mingw"
    for p in ["native", name, kind, json.dumps(config, sort_keys=True), sanitize, cc, mingw,
              f"fmi{fmi_version}", *_code_parts(kind, fmi_version)]:
        h.update(p if isinstance(p, bytes) else str(p).encode())
        h.update(b"\0")
    return h.hexdigest()[:12]


def compile_library(sources: Path, c_files, out: Path, compiler: list[str] | None = None,
                    sanitize: bool = False, windows: bool = False) -> Path:
    """Compile the C files in ``sources`` into the shared library ``out``.

    Parameters
    ----------
    sources : Path
        Folder with the C files and headers.
    c_files : sequence of str
        The translation units, relative to ``sources``.
    out : Path
        The .so (or .dll) to write.
    compiler : list of str, optional
        Compiler command; default ``find_compiler()`` (``MINGW`` for ``windows``).
    sanitize : bool
        AddressSanitizer + UndefinedBehaviorSanitizer instrumentation (-O1 -g).
    windows : bool
        Cross-compile a win64 DLL with mingw-w64.

    Returns
    -------
    Path
        ``out``.

    Raises
    ------
    NativeBuildError
        On a compiler error, with the compiler's first error line.
    """
    sources = Path(sources)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if windows:
        cmd = [*(compiler or [MINGW]), *COMMON_FLAGS, *RELEASE_FLAGS, "-shared",
               "-static-libgcc"]
    else:
        cmd = [*(compiler or find_compiler()), *COMMON_FLAGS,
               *(SANITIZE_FLAGS if sanitize else RELEASE_FLAGS),
               "-fPIC", "-shared", "-fvisibility=hidden"]
    cmd += ["-I", str(sources), *[str(sources / f) for f in c_files], "-o", str(out)]
    if not windows:
        cmd.append("-lm")
    try:
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    except (OSError, subprocess.SubprocessError) as exc:
        raise NativeBuildError(f"cannot run the C compiler {cmd[0]}: {exc}") from None
    if res.returncode != 0:
        lines = [ln for ln in res.stderr.splitlines() if "error" in ln] or res.stderr.splitlines() or ["?"]
        raise NativeBuildError(f"{Path(cmd[0]).name} failed building {out.name}: {lines[0].strip()}")
    return out


def sanitizer_runtime(compiler: list[str] | None = None) -> Path:
    """The AddressSanitizer runtime a host must preload to load a sanitize build.

    Parameters
    ----------
    compiler : list of str, optional
        Default ``find_compiler()``.

    Returns
    -------
    Path
        e.g. ``/usr/lib/gcc/x86_64-linux-gnu/12/libasan.so``.
    """
    cmd = compiler or find_compiler()
    res = subprocess.run([*cmd, "-print-file-name=libasan.so"], capture_output=True, text=True)
    path = Path(res.stdout.strip()).resolve()
    if res.returncode != 0 or not path.is_file():
        raise NativeBuildError(f"{cmd[0]} has no AddressSanitizer runtime (libasan.so)")
    return path


def _check_controller(config: dict) -> None:
    from controllers.discrete import TwoDofController

    try:
        TwoDofController((config["G"]["num"], config["G"]["den"]),
                         (config["F"]["num"], config["F"]["den"]), config["Ts"],
                         u_max=config["u_max"], discrete=bool(config.get("Ts_fixed")))
    except (ValueError, ZeroDivisionError) as exc:
        raise ValueError(f"controller design: {exc}") from None


def build(name: str, kind: str, dest, config: dict | None = None, *, sanitize: bool = False,
          windows: bool | None = None, fmi_version: int = 2) -> Path:
    """Build ``<dest>/<name>.fmu`` as a native co-simulation FMU (FMI 2.0 or 3.0).

    Parameters
    ----------
    name : str
        Model name and identifier ("EHA", "QFT_FTC", a design's name).
    kind : str
        "plant" or "controller".
    dest : path-like
        Output folder (created).
    config : dict, optional
        Controller design config (``fmu_build.builtin.design_config`` format).
    sanitize : bool
        Build the ASan+UBSan variant (Linux binary only). See ``fmu_build.native``
        for how a host loads it.
    windows : bool, optional
        Add ``binaries/win64``; default: when ``x86_64-w64-mingw32-gcc`` is on PATH
        (and not ``sanitize``).
    fmi_version : int
        2 (default) or 3.

    Returns
    -------
    Path
        The .fmu, written to a temporary name and renamed into place.

    Raises
    ------
    NativeBuildError
        No C compiler, or the compiler failed.
    ValueError
        A bad name or controller design.
    """
    if not name.isidentifier():
        raise ValueError(f"FMU name {name!r} must be a valid identifier (letters, digits, _)")
    _check_fmi_version(fmi_version)
    if kind == "controller":
        _check_controller(config)
    compiler = find_compiler()
    if windows is None:
        windows = shutil.which(MINGW) is not None and not sanitize
    interface = generate.interface_for(kind, name, config)
    sources = c_sources(kind, fmi_version)
    guid = generate.guid_for(name, [repr(interface), json.dumps(config, sort_keys=True), f"fmi{fmi_version}",
                                    *sources.values(), Path(generate.__file__).read_bytes()])
    header = generate.model_data_header(kind, interface, guid, config)
    units = c_files(kind, fmi_version)
    md = generate.model_description(interface, guid, units,
                                    f"eha-cosim fmu_build.native ({'sanitize' if sanitize else 'C99'})",
                                    fmi_version=fmi_version)
    linux, win = FMI_VERSIONS[fmi_version]["platforms"]
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="eha_native_") as stage:
        stage = Path(stage)
        src = stage / "sources"
        src.mkdir()
        for fname, data in sources.items():
            (src / fname).write_bytes(data)
        (src / "model_data.h").write_text(header)
        for h in FMI_VERSIONS[fmi_version]["headers"]:
            shutil.copyfile(_fmi_header_dir() / h, src / h)
        (stage / "modelDescription.xml").write_text(md, encoding="utf-8")
        if fmi_version == 3:
            (src / "buildDescription.xml").write_text(build_description_xml(name, units), encoding="utf-8")
        compile_library(src, units, stage / "binaries" / linux / f"{name}.so", compiler, sanitize=sanitize)
        if windows:
            compile_library(src, units, stage / "binaries" / win / f"{name}.dll", windows=True)
        tmp = dest / f".{name}.{os.getpid()}.{threading.get_ident()}.native.tmp.fmu"
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
            for path in sorted(stage.rglob("*")):
                if path.is_file():
                    zf.write(path, path.relative_to(stage).as_posix())
        final = dest / f"{name}.fmu"
        os.replace(tmp, final)
    return final


def build_builtin(name: str, dest, *, sanitize: bool = False, windows: bool | None = None,
                  fmi_version: int = 2) -> Path:
    """Build the built-in FMU ``name`` ("EHA", "QFT_N", "QFT_FTC") natively into ``dest``.

    Parameters
    ----------
    name : str
        Built-in name.
    dest : path-like
        Output folder.
    sanitize : bool
        The ASan+UBSan variant.
    windows : bool, optional
        As for ``build``.
    fmi_version : int
        2 (default) or 3.

    Returns
    -------
    Path
        The .fmu.
    """
    from .. import builtin

    kind, config = builtin.spec(name)
    return build(name, kind, dest, config, sanitize=sanitize, windows=windows, fmi_version=fmi_version)


if __name__ == "__main__":  # pragma: no cover - python -m fmu_build.native.builder NAME DEST
    print(build_builtin(sys.argv[1], sys.argv[2]))
