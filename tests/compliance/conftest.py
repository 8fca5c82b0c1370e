"""Fixtures of the FMI compliance suite: the built-in FMUs of every backend, built once
per session into a private cache (which also exercises ``fmu_build.builtin.fmu_path``).

Tests that take ``fmus`` run once per backend: ``python`` (pythonfmu) and ``native``
(C). ``EHA_COMPLIANCE_BACKENDS`` (comma-separated) narrows or changes that list; the
memory-safety test (test_memory_safety.py) runs the suite in a child process with
``EHA_COMPLIANCE_BACKENDS=sanitized``: the native FMUs built with AddressSanitizer and
UBSan, under the sanitizer runtime.
"""
from __future__ import annotations

import os

import pytest

from fmu_build.builtin import BACKENDS, NAMES, fmu_path

#: The ASan+UBSan build of the native FMUs; selected only through EHA_COMPLIANCE_BACKENDS.
SANITIZED = "sanitized"


def selected_backends() -> list[str]:
    """Backends the ``fmus`` fixture runs over.

    Returns
    -------
    list of str
        ``fmu_build.builtin.BACKENDS``, or the comma-separated list in
        ``EHA_COMPLIANCE_BACKENDS`` (which may also name "sanitized").
    """
    env = os.environ.get("EHA_COMPLIANCE_BACKENDS")
    chosen = [b.strip() for b in env.split(",") if b.strip()] if env else list(BACKENDS)
    for b in chosen:
        if b not in (*BACKENDS, SANITIZED):
            raise pytest.UsageError(f"EHA_COMPLIANCE_BACKENDS: unknown backend {b!r}; "
                                    f"valid: {', '.join((*BACKENDS, SANITIZED))}")
    return chosen


def is_native(backend: str) -> bool:
    """Whether a backend's FMUs are the C ones, which report errors with fmi2Error.

    Parameters
    ----------
    backend : str
        "python", "native" or "sanitized".

    Returns
    -------
    bool
        True for "native" and "sanitized".
    """
    return backend in ("native", SANITIZED)


@pytest.fixture(scope="session")
def fmu_cache(tmp_path_factory):
    return tmp_path_factory.mktemp("fmu_cache")


@pytest.fixture(scope="session", params=selected_backends())
def backend(request) -> str:
    """The backend under test: "python", "native" or "sanitized"."""
    return request.param


def _build(name, cache, backend):
    if backend == SANITIZED:
        from fmu_build import native

        path = cache / f"{name}.fmu"
        return path if path.is_file() else native.build_builtin(name, cache, sanitize=True)
    return fmu_path(name, cache_dir=cache, backend=backend)


@pytest.fixture(scope="session")
def fmus(fmu_cache, backend) -> dict:
    """{"EHA": path, "QFT_N": path, "QFT_FTC": path} of the backend under test."""
    return {name: _build(name, fmu_cache / backend, backend) for name in NAMES}


@pytest.fixture(scope="session")
def python_fmus(fmu_cache) -> dict:
    """The pythonfmu FMUs, for the tests of what they need in other hosts."""
    return {name: fmu_path(name, cache_dir=fmu_cache / "python", backend="python") for name in NAMES}


@pytest.fixture(scope="session")
def native_fmus(fmu_cache) -> dict:
    """The native FMUs, for the tests of hosts without Python (C host, ecos, wine)."""
    return {name: fmu_path(name, cache_dir=fmu_cache / "native", backend="native") for name in NAMES}


@pytest.fixture(scope="session")
def sanitized_fmus(fmu_cache) -> dict:
    """The native FMUs built with AddressSanitizer and UBSan (by gcc; skips without it)."""
    from fmu_build.native.toolchain import NativeBuildError, sanitizer_compiler
    from tests.system import missing

    try:
        sanitizer_compiler()
    except NativeBuildError:
        missing("gcc (the AddressSanitizer builds and their libasan runtime)", "gcc")
    return {name: _build(name, fmu_cache / SANITIZED, SANITIZED) for name in NAMES}
