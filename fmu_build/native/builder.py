"""Build a native FMU: generate, compile for every platform with zig's cc, zip.

Layout of the archive::

    modelDescription.xml             (fmu_build.model_description, <SourceFiles> listed)
    binaries/<platform>/<id>.<ext>   (one per platform of fmu_build.native.toolchain.PLATFORMS:
                                      linux64 .so, win64 .dll, darwin64 .dylib,
                                      aarch64-linux .so, aarch64-darwin .dylib; libc
                                      and libm only; FMI 3.0: x86_64-linux,
                                      x86_64-windows, x86_64-darwin, aarch64-linux,
                                      aarch64-darwin)
    sources/                         (every C file and header, compiles on its own)

The C sources are the version-neutral core, one FMI adapter (``fmi2_layer.c`` or
``fmi3_layer.c``, by ``fmi_version``) and the model file. The platforms compile in
parallel (one compiler process each). Each compiled library is cached under a hash of
everything that goes into it (``binary_key``), so a rebuild of unchanged sources copies
files and starts no compiler.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from .. import guard
from ..catalog import cache_root, spec
from ..model_description import build_description_xml
from . import generate
from .toolchain import (
    MINGW,
    PLATFORMS,
    NativeBuildError,
    compiler_identity,
    find_compiler,
    host_platform,
    is_zig,
    parse_platforms,
    platform_compiler,
    sanitizer_compiler,
)

__all__ = ["C_DIR", "FMI_VERSIONS", "MINGW", "NativeBuildError", "binary_key", "build", "build_builtin", "c_files",
           "c_sources", "compile_library", "find_compiler", "resolve_platforms", "sanitizer_compiler",
           "sanitizer_runtime", "source_key"]

C_DIR = Path(__file__).resolve().parent / "c"

#: The model file of each kind, next to the shared layer.
MODEL_FILES = {"plant": "eha_plant.c", "controller": "qft_controller.c", "table": "signal_table.c"}
#: The version-neutral core every FMU carries.
CORE_FILES = ("fmu_core.c", "fmu_core.h", "model.h")
#: FMI version -> its adapter and the headers it needs from fmpy (model.h reads the FMI
#: 2.0 status enumeration in both). The platform folders of each version are columns of
#: ``toolchain.PLATFORMS`` (``Platform.folder_for``).
FMI_VERSIONS = {
    2: {"adapter": "fmi2_layer.c",
        "headers": ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")},
    3: {"adapter": "fmi3_layer.c",
        "headers": ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h",
                    "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")},
}

#: Flags of every build. -ffp-contract=off: no fused multiply-add (which aarch64 and
#: x86-64 with FMA would otherwise use), so the C plant rounds exactly as the Python
#: plant does on every platform.
COMMON_FLAGS = ["-std=c99", "-ffp-contract=off", "-Wall", "-Wextra"]
#: -s: no symbol table or debug data, which would carry the build machine's paths.
RELEASE_FLAGS = ["-O2", "-s"]
SANITIZE_FLAGS = ["-O1", "-g", "-fno-omit-frame-pointer", "-fsanitize=address,undefined",
                  "-fno-sanitize-recover=all"]


def _fmi_header_dir() -> Path:
    import fmpy

    return Path(fmpy.__file__).resolve().parent / "c-code"


def _check_fmi_version(fmi_version: int) -> None:
    if fmi_version not in FMI_VERSIONS:
        raise ValueError(f"unknown FMI version {fmi_version!r}; valid: {', '.join(map(str, FMI_VERSIONS))}")


def c_files(kind: str, fmi_version: int = 2) -> list[str]:
    """The translation units of one kind of FMU: the adapter, the core, the model file.

    Parameters
    ----------
    kind : str
        "plant", "controller" or "table".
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
    files = [Path(generate.__file__), Path(__file__), Path(__file__).with_name("toolchain.py"),
             root / "fmu_build" / "model_description.py",
             root / "model" / "interface.py", root / "model" / "params.py", root / "model" / "plant.py",
             root / "controllers" / "interface.py", root / "controllers" / "discrete.py"]
    parts: list = []
    for name, data in sorted(c_sources(kind, fmi_version).items()):
        parts += [name, data]
    for f in files:
        parts += [f.name, f.read_bytes()]
    return parts


def resolve_platforms(platforms=None, *, sanitize: bool = False, windows: bool | None = None,
                      compiler: list[str] | None = None) -> tuple[str, ...]:
    """The platforms a build compiles for.

    Parameters
    ----------
    platforms : str or sequence of str, optional
        Keys of ``PLATFORMS`` (or "all", or a comma-separated string); default every
        platform the toolchain here builds.
    sanitize : bool
        The sanitizer build: this machine's platform only.
    windows : bool, optional
        Without ``platforms``: False builds this machine's platform only, True adds win64.
    compiler : list of str, optional
        An explicit compiler for this machine's platform.

    Returns
    -------
    tuple of str
        Keys of ``PLATFORMS`` in table order; ValueError for an unknown or unbuildable one.
    """
    if sanitize:
        return (host_platform(),)
    if platforms is None and windows is not None:
        platforms = [host_platform(), *(["win64"] if windows else [])]
    if platforms is None or isinstance(platforms, str):
        return parse_platforms(platforms, compiler)
    return parse_platforms(",".join(platforms), compiler)


def _platform_compilers(platforms, sanitize: bool, compiler) -> dict[str, list[str]]:
    if sanitize:
        return {p: list(compiler or sanitizer_compiler()) for p in platforms}
    return {p: platform_compiler(p, compiler) for p in platforms}


def source_key(name: str, kind: str, config: dict | None = None, sanitize: bool = False,
               platforms=None, compiler: list[str] | None = None, fmi_version: int = 2) -> str:
    """Cache key of one native FMU: backend, C sources, generators, config, platforms and
    the compiler of each, FMI version.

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
    platforms : sequence of str, optional
        As for ``build``.
    compiler : list of str, optional
        As for ``build``.
    fmi_version : int
        2 or 3.

    Returns
    -------
    str
        12 hex digits.
    """
    h = hashlib.sha256()
    try:
        chosen = resolve_platforms(platforms, sanitize=sanitize, compiler=compiler)
        compilers = _platform_compilers(chosen, sanitize, compiler)
        tools = [f"{p}={PLATFORMS[p].zig_target}:{compiler_identity(tuple(c))}" for p, c in compilers.items()]
    except (NativeBuildError, ValueError) as exc:
        tools = [f"unbuildable: {exc}"]
    for p in ["native", name, kind, json.dumps(config, sort_keys=True), sanitize, *tools,
              f"fmi{fmi_version}", *_code_parts(kind, fmi_version)]:
        h.update(p if isinstance(p, bytes) else str(p).encode())
        h.update(b"\0")
    return h.hexdigest()[:12]


def _compile_command(compiler: list[str], platform: str, sanitize: bool, out_name: str) -> list[str]:
    plat = PLATFORMS[platform]
    cmd = [*compiler]
    if is_zig(compiler):
        cmd += ["-target", plat.zig_target]
    cmd += [*COMMON_FLAGS, *(SANITIZE_FLAGS if sanitize else RELEASE_FLAGS), "-shared"]
    if plat.windows:
        if not is_zig(compiler):
            cmd.append("-static-libgcc")  # mingw: no libgcc DLL next to the FMU's
    else:
        cmd += ["-fPIC", "-fvisibility=hidden"]
    if plat.suffix == ".dylib":  # the install name, else the (temporary) output path
        cmd.append(f"-Wl,-install_name,@rpath/{out_name}")
    return cmd


def _library_command(compiler: list[str], platform: str, sanitize: bool, out_name: str, sources: Path,
                     c_files, target: Path) -> list[str]:
    """The whole command that compiles ``c_files`` of ``sources`` into ``target``."""
    cmd = [*_compile_command(compiler, platform, sanitize, out_name), "-I", str(sources),
           *[str(sources / f) for f in c_files], "-o", str(target)]
    if not PLATFORMS[platform].windows:
        cmd.append("-lm")
    return cmd


def compile_library(sources: Path, c_files, out: Path, compiler: list[str] | None = None,
                    sanitize: bool = False, windows: bool = False, *, platform: str | None = None) -> Path:
    """Compile the C files in ``sources`` into the shared library ``out``.

    Parameters
    ----------
    sources : Path
        Folder with the C files and headers.
    c_files : sequence of str
        The translation units, relative to ``sources``.
    out : Path
        The .so, .dll or .dylib to write (nothing else is left beside it).
    compiler : list of str, optional
        Compiler command; default the platform's (``toolchain.platform_compiler``: zig's
        cc, or ``$CC`` for this machine's platform), gcc for ``sanitize``. zig's cc gets
        ``-target`` of the platform.
    sanitize : bool
        AddressSanitizer + UndefinedBehaviorSanitizer instrumentation (-O1 -g), this
        machine's platform only.
    windows : bool
        Short for ``platform="win64"``.
    platform : str, optional
        A key of ``toolchain.PLATFORMS``; default this machine's.

    Returns
    -------
    Path
        ``out``.

    Raises
    ------
    NativeBuildError
        On a compiler error, with the compiler's first error line.
    """
    guard.check(f"compiling {out.name} (compile_library)")
    platform = "win64" if windows else (platform or host_platform())
    if platform not in PLATFORMS:
        raise ValueError(f"unknown platform {platform!r}; valid platforms: {', '.join(PLATFORMS)}")
    if sanitize and platform != host_platform():
        raise NativeBuildError(f"the sanitizer build runs on this machine's platform only, not {platform}")
    compiler = _platform_compilers([platform], sanitize, compiler)[platform]
    sources, out = Path(sources), Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=".cc_", dir=out.parent) as tmp:
        # A folder of its own: zig writes an import library and debug data beside a DLL.
        target = Path(tmp) / out.name
        cmd = _library_command(compiler, platform, sanitize, out.name, sources, c_files, target)
        try:
            res = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
        except (OSError, subprocess.SubprocessError) as exc:
            raise NativeBuildError(f"cannot run the C compiler {cmd[0]}: {exc}") from None
        if res.returncode != 0:
            lines = [ln for ln in res.stderr.splitlines() if "error" in ln] or res.stderr.splitlines() or ["?"]
            raise NativeBuildError(f"{Path(cmd[0]).name} failed building {out.name} for {platform}: "
                                   f"{lines[0].strip()}")
        os.replace(target, out)
    return out


def sanitizer_runtime(compiler: list[str] | None = None) -> Path:
    """The AddressSanitizer runtime a host must preload to load a sanitize build.

    Parameters
    ----------
    compiler : list of str, optional
        Default gcc (``toolchain.sanitizer_compiler``).

    Returns
    -------
    Path
        e.g. ``/usr/lib/gcc/x86_64-linux-gnu/12/libasan.so``.

    Raises
    ------
    NativeBuildError
        Without gcc or its libasan.
    """
    cmd = compiler or sanitizer_compiler()
    res = subprocess.run([*cmd, "-print-file-name=libasan.so"], capture_output=True, text=True)
    path = Path(res.stdout.strip()).resolve()
    if res.returncode != 0 or not path.is_file():
        raise NativeBuildError(f"{cmd[0]} has no AddressSanitizer runtime (libasan.so; Debian: apt-get install gcc)")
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
          windows: bool | None = None, platforms=None, compiler: list[str] | None = None,
          fmi_version: int = 2) -> Path:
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
        Build the ASan+UBSan variant (this machine's platform only, with gcc). See
        ``fmu_build.native`` for how a host loads it.
    windows : bool, optional
        Without ``platforms``: False builds this machine's platform only, True it and
        win64; default every platform.
    platforms : str or sequence of str, optional
        Keys of ``toolchain.PLATFORMS`` (or "all"); default every platform the toolchain
        here builds (with zig: all of them). An FMI 3.0 FMU puts them in the folders of
        their FMI 3.0 platform tuples (``Platform.fmi3_folder``).
    compiler : list of str, optional
        The compiler of this machine's platform (``--cc``); default ``$CC``, else zig's cc.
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
        A bad name, platform or controller design.

    Examples
    --------
    The built-in controller G_N for this machine's platform only:

    >>> import tempfile, zipfile
    >>> import fmpy
    >>> from fmu_build import native
    >>> from fmu_build.builtin import spec
    >>> kind, config = spec("QFT_N")
    >>> with tempfile.TemporaryDirectory() as d:
    ...     fmu = native.build("QFT_N", kind, d, config, platforms=[native.host_platform()])
    ...     binaries = [n for n in zipfile.ZipFile(fmu).namelist() if n.startswith("binaries/")]
    ...     fmu.name, fmpy.read_model_description(fmu).modelName, len(binaries)
    ('QFT_N.fmu', 'QFT_N', 1)
    """
    if not name.isidentifier():
        raise ValueError(f"FMU name {name!r} must be a valid identifier (letters, digits, _)")
    _check_fmi_version(fmi_version)
    if kind == "controller":
        _check_controller(config)
    chosen = resolve_platforms(platforms, sanitize=sanitize, windows=windows, compiler=compiler)
    compilers = _platform_compilers(chosen, sanitize, compiler)
    interface = generate.interface_for(kind, name, config)
    sources = c_sources(kind, fmi_version)
    guid = generate.guid_for(name, [repr(interface), json.dumps(config, sort_keys=True), f"fmi{fmi_version}",
                                    *sources.values(), Path(generate.__file__).read_bytes()])
    header = generate.model_data_header(kind, interface, guid, config)
    units = c_files(kind, fmi_version)
    md = generate.model_description(interface, guid, units,
                                    f"eha-cosim fmu_build.native ({'sanitize' if sanitize else 'C99'})",
                                    fmi_version=fmi_version)
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    files = {**sources, "model_data.h": header.encode()}
    files.update({h: (_fmi_header_dir() / h).read_bytes() for h in FMI_VERSIONS[fmi_version]["headers"]})
    if fmi_version == 3:
        files["buildDescription.xml"] = build_description_xml(name, units).encode()
    src = _source_folder(files)
    with tempfile.TemporaryDirectory(prefix="eha_native_") as stage:
        stage = Path(stage)
        shutil.copytree(src, stage / "sources")
        (stage / "modelDescription.xml").write_text(md, encoding="utf-8")
        _compile_platforms(files, src, units, stage / "binaries", name, compilers, sanitize, fmi_version)
        tmp = dest / f".{name}.{os.getpid()}.{threading.get_ident()}.native.tmp.fmu"
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
            for path in sorted(stage.rglob("*")):
                if path.is_file():
                    zf.write(path, path.relative_to(stage).as_posix())
        final = dest / f"{name}.fmu"
        os.replace(tmp, final)
    return final


def _source_folder(files: dict[str, bytes]) -> Path:
    """The C sources of a build in a folder named by their hash, written once.

    zig's cc caches a compilation by its inputs including the files' paths, so the same
    sources compiled from the same folder are a hit of zig's cache too (for a library the
    binary cache of ``_cached_library`` does not hold). The folder lives in
    ``native-sources/`` of the FMU cache (``fmu_build.catalog.cache_root``) and is
    renamed into place complete, so concurrent builds share it safely.
    """
    folder = cache_root() / "native-sources" / _files_digest(files)[:16]
    if folder.is_dir():
        return folder
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".tmp_", dir=folder.parent))
    for fname, data in files.items():
        (tmp / fname).write_bytes(data)
    try:
        os.rename(tmp, folder)
    except OSError:  # another build put the same folder in place first
        shutil.rmtree(tmp, ignore_errors=True)
    return folder


def _files_digest(files: dict[str, bytes]) -> str:
    """sha256 (hex) of file names and contents."""
    h = hashlib.sha256()
    for fname, data in sorted(files.items()):
        h.update(fname.encode() + b"\0" + hashlib.sha256(data).digest())
    return h.hexdigest()


def binary_key(files: dict[str, bytes], c_files, out_name: str, compiler: list[str], platform: str,
               sanitize: bool = False) -> str:
    """Cache key of one compiled library: everything that goes into the binary.

    The hash covers every file of the sources folder (hand-written C, the generated
    ``model_data.h`` with its tables, the FMI headers), the whole compile command as
    ``compile_library`` runs it (compiler, ``-target``, every flag, the translation
    units, the output's name, with the folders replaced by fixed names), the platform
    and its target (named even where a system compiler takes no ``-target``) and what the
    compiler is (``toolchain.compiler_identity``: zig's version, or a system compiler's
    ``--version`` line).

    Parameters
    ----------
    files : dict
        File name -> content of the sources folder.
    c_files : sequence of str
        The translation units.
    out_name : str
        File name of the library (``EHA.so``): a Mach-O library records it.
    compiler : list of str
        The compiler command of ``platform``.
    platform : str
        A key of ``toolchain.PLATFORMS``.
    sanitize : bool
        The ASan+UBSan variant.

    Returns
    -------
    str
        64 hex digits.
    """
    cmd = _library_command(compiler, platform, sanitize, out_name, Path("sources"), c_files, Path("out") / out_name)
    h = hashlib.sha256()
    parts = ["native-binary", _files_digest(files), platform, PLATFORMS[platform].zig_target,
             compiler_identity(tuple(compiler)), *cmd]
    for part in parts:
        h.update(part.encode() + b"\0")
    return h.hexdigest()


def _cached_library(files: dict[str, bytes], src: Path, c_files, out: Path, compiler: list[str], platform: str,
                    sanitize: bool) -> Path:
    """``compile_library`` through the binary cache: ``native-binaries/<binary_key>/`` of the
    FMU cache (``fmu_build.catalog.cache_root``) holds each library once.

    A hit copies the cached file and starts no compiler (zig's cc costs about 0.15 s of CPU
    even when its own cache has the result, which made a warm build of five platforms
    cost 2.2x one platform; ``benchmarks/native_build.py``). A miss compiles into the
    cache folder under a temporary name and renames it into place, so concurrent builds
    share the cache safely.
    """
    cached = cache_root() / "native-binaries" / binary_key(files, c_files, out.name, compiler, platform,
                                                           sanitize)[:24] / out.name
    if not cached.is_file():
        # compiled under its own name (a Mach-O library records it) in a folder of its own
        tmp = cached.parent / f".tmp-{os.getpid()}-{threading.get_ident()}"
        try:
            compile_library(src, c_files, tmp / out.name, compiler, sanitize=sanitize, platform=platform)
            os.replace(tmp / out.name, cached)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    out.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(cached, out)
    return out


def _compile_platforms(files: dict[str, bytes], src: Path, c_files, binaries: Path, name: str, compilers: dict,
                       sanitize: bool, fmi_version: int) -> None:
    """Put ``binaries/<folder>/<name><suffix>`` for every platform (the folder of
    ``fmi_version``) from the binary cache, compiling the missing ones in parallel (each
    compiler is a process of its own; the first error is raised)."""
    def one(platform):
        plat = PLATFORMS[platform]
        out = binaries / plat.folder_for(fmi_version) / f"{name}{plat.suffix}"
        return _cached_library(files, src, c_files, out, compilers[platform], platform, sanitize)

    with ThreadPoolExecutor(max_workers=max(1, min(len(compilers), os.cpu_count() or 1))) as pool:
        for future in [pool.submit(one, p) for p in compilers]:
            future.result()


def build_builtin(name: str, dest, *, sanitize: bool = False, windows: bool | None = None,
                  platforms=None, compiler: list[str] | None = None, fmi_version: int = 2) -> Path:
    """Build the built-in FMU ``name`` ("EHA", "QFT_N", "QFT_FTC") natively into ``dest``.

    Parameters
    ----------
    name : str
        Built-in name.
    dest : path-like
        Output folder.
    sanitize : bool
        The ASan+UBSan variant.
    windows, platforms, compiler
        As for ``build``.
    fmi_version : int
        2 (default) or 3.

    Returns
    -------
    Path
        The .fmu.
    """
    kind, config = spec(name)
    return build(name, kind, dest, config, sanitize=sanitize, windows=windows, platforms=platforms,
                 compiler=compiler, fmi_version=fmi_version)


if __name__ == "__main__":  # pragma: no cover - python -m fmu_build.native.builder NAME DEST
    print(build_builtin(sys.argv[1], sys.argv[2]))
