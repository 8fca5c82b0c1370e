"""Fixtures of the native backend's tests: the built-in FMUs built natively once per
session (through ``fmu_build.builtin.fmu_path(..., backend="native")``), unpacked."""
from __future__ import annotations

import pytest

from fmu_build.builtin import NAMES, fmu_path

from .host import unpack


@pytest.fixture(scope="session")
def native_cache(tmp_path_factory):
    return tmp_path_factory.mktemp("native_cache")


@pytest.fixture(scope="session")
def native_fmus(native_cache) -> dict:
    """{"EHA": path, "QFT_N": path, "QFT_FTC": path} of the native FMUs."""
    return {name: fmu_path(name, cache_dir=native_cache, backend="native") for name in NAMES}


@pytest.fixture(scope="session")
def python_fmus(native_cache) -> dict:
    """The same FMUs from the pythonfmu backend."""
    return {name: fmu_path(name, cache_dir=native_cache, backend="python") for name in NAMES}


@pytest.fixture(scope="session")
def unpacked(native_fmus, tmp_path_factory) -> dict:
    """{"EHA": folder, ...}: the native FMUs extracted."""
    root = tmp_path_factory.mktemp("native_unpacked")
    return {name: unpack(path, root / name) for name, path in native_fmus.items()}
