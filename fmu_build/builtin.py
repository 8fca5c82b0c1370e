"""The built-in FMUs by name, built on demand into a cache.

``fmu_path(name, backend=...)`` turns "EHA", "QFT_N" or "QFT_FTC" into the path of a
built ``.fmu``, from one of ``BACKENDS``: "python" (pythonfmu, ``fmu_build.assemble``)
or "native" (C, ``fmu_build.native``); both give the same modelName, variables,
value references, units, starts and DefaultExperiment. The cache lives in
``$EHA_FMU_CACHE`` or ``~/.cache/eha-cosim/fmus/``, one folder per backend and source
key (a hash of every file that goes into the FMU, the controller design and, for
native FMUs, the C sources, the platforms and their compilers), so a code change rebuilds and old
builds stay valid for the code they came from. Builds write to a temporary file and
rename it into place, so two processes building at once are safe.
"""
from __future__ import annotations

from pathlib import Path

from . import assemble, guard
from .catalog import BACKENDS, NAMES, cache_root, design_config, spec
from .catalog import check_backend as _check_backend
from .table import TABLE_MODEL, build_signal_table

__all__ = ["BACKENDS", "NAMES", "TABLE_MODEL", "build", "build_signal_table", "cache_root", "design_config",
           "fmu_path", "native_compiler_found", "spec"]


def native_compiler_found() -> bool:
    """Whether the native backend finds a C compiler for this machine (``fmu_build.native``).

    Returns
    -------
    bool
        True when ``fmu_build.native.find_compiler`` finds one.
    """
    from .native import NativeBuildError, find_compiler

    try:
        find_compiler()
    except NativeBuildError:
        return False
    return True


def _check_fmi_version(backend: str, fmi_version: int) -> None:
    if fmi_version not in (2, 3):
        raise ValueError(f"unknown FMI version {fmi_version!r}; valid: 2, 3")
    if fmi_version != 2 and backend != "native":
        raise ValueError(f"FMI {fmi_version} FMUs come from the native backend only (backend {backend!r})")


def fmu_path(name: str, cache_dir=None, backend: str = "python", platforms=None, fmi_version: int = 2) -> Path:
    """Path of the built-in FMU ``name``, building it into the cache if needed.

    Parameters
    ----------
    name : str
        "EHA", "QFT_N" or "QFT_FTC".
    cache_dir : path-like, optional
        Cache folder (see ``cache_root``).
    backend : str
        One of ``BACKENDS``: "python" (pythonfmu) or "native" (C).
    platforms : sequence of str, optional
        Native only: the platforms (``fmu_build.native.PLATFORMS`` keys); default all
        the toolchain builds. Part of the cache key.
    fmi_version : int
        2 (default) or 3 (native backend only).

    Returns
    -------
    Path
        The cached ``<name>.fmu``.

    Examples
    --------
    >>> import fmpy
    >>> from fmu_build.builtin import fmu_path
    >>> path = fmu_path("QFT_N")  # built on first use, then from the cache
    >>> path.name, fmpy.read_model_description(path).modelName
    ('QFT_N.fmu', 'QFT_N')
    >>> fmu_path("QFT_N") == path
    True
    """
    _check_backend(backend)
    _check_fmi_version(backend, fmi_version)
    guard.check(f"the built-in FMU {name!r}, backend {backend!r} (fmu_path)")
    kind, config = spec(name)
    if backend == "native":
        from . import native

        key = native.source_key(name, kind, config, platforms=platforms, fmi_version=fmi_version)
        folder = cache_root(cache_dir) / f"native-{key}"
        path = folder / f"{name}.fmu"
        if path.is_file():
            return path
        return native.build(name, kind, folder, config, platforms=platforms, fmi_version=fmi_version)
    folder = cache_root(cache_dir) / assemble.source_key(name, config)
    path = folder / f"{name}.fmu"
    if path.is_file():
        return path
    return assemble.build(name, kind, folder, config)


def build(name: str, dest, backend: str = "python", platforms=None, compiler=None, fmi_version: int = 2) -> Path:
    """Build the built-in FMU ``name`` into the folder ``dest`` (no cache).

    Parameters
    ----------
    name : str
        "EHA", "QFT_N" or "QFT_FTC".
    dest : path-like
        Output folder (created).
    backend : str
        One of ``BACKENDS``.
    platforms : sequence of str, optional
        Native only: as for ``fmu_build.native.build``.
    compiler : list of str, optional
        Native only: the compiler of this machine's platform (``--cc``).
    fmi_version : int
        2 (default) or 3 (native backend only).

    Returns
    -------
    Path
        ``<dest>/<name>.fmu``.
    """
    _check_backend(backend)
    _check_fmi_version(backend, fmi_version)
    kind, config = spec(name)
    if backend == "native":
        from . import native

        return native.build(name, kind, Path(dest), config, platforms=platforms, compiler=compiler,
                            fmi_version=fmi_version)
    return assemble.build(name, kind, Path(dest), config)
