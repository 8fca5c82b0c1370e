"""Native C backend: the plant and the controllers as self-contained FMI 2.0 or 3.0 FMUs.

``build(name, kind, dest, config, fmi_version=2)`` (or ``build_builtin(name, dest)``)
writes an FMU whose binaries depend on libc and libm only, so any FMI host loads it
without Python. The binaries are compiled by zig's cc (the ``ziglang`` wheel, a
dependency of the project) for every platform of ``PLATFORMS`` (``toolchain.py``):
linux64 against glibc 2.17, win64, darwin64 (x86_64), aarch64-linux and
aarch64-darwin; ``platforms=`` selects, ``$CC`` or ``compiler=`` replaces zig for this machine's platform. An FMI 3.0
FMU carries the same platforms in the folders of their FMI 3.0 platform tuples
(x86_64-linux, x86_64-windows, x86_64-darwin, aarch64-linux, aarch64-darwin).
The C sources live in ``fmu_build/native/c/``, split as the Modelica Reference-FMUs
split theirs: one version-neutral core (``fmu_core.c``: the instance, call-state checks,
argument checks, logging, FMU state and its serialization), an FMI 2.0 adapter
(``fmi2_layer.c``) and an FMI 3.0 adapter (``fmi3_layer.c``) over it, and one model file
each (``eha_plant.c``, a port of ``model/plant.py``; ``qft_controller.c``, a port of
``controllers/discrete.py``; ``signal_table.c``, the signal tables of
``fmu_build.table``; the API between them is ``model.h``). Compiled with
``-DFMI2_FUNCTION_PREFIX=<id>_`` (or ``FMI3_FUNCTION_PREFIX``), the shipped ``sources/``
prefix every external symbol, so several of these FMUs link statically into one program.
``generate.py`` writes the model description and ``model_data.h`` from the interface
tables in ``model/`` and ``controllers/`` (a table's from its columns).

Sanitizer variant (ASan + UBSan), for memory-safety runs::

    from fmu_build import native
    fmu = native.build_builtin("EHA", "build/asan", sanitize=True)

The binary is compiled with ``-fsanitize=address,undefined -fno-sanitize-recover=all``
(any report aborts the process with a non-zero exit) by gcc, whose ASan runtime the host
process must load first: run the host with ::

    LD_PRELOAD=$(gcc -print-file-name=libasan.so) ASAN_OPTIONS=detect_leaks=0 python host.py

(``sanitizer_runtime()`` returns that path). In a Python host keep ``detect_leaks=0``:
the interpreter's own allocations at exit would be reported as leaks; a C host can
leave leak detection on. A sanitize build has this machine's platform only.
"""
from .builder import (
    FMI_VERSIONS,
    NativeBuildError,
    build,
    build_builtin,
    c_files,
    c_sources,
    compile_library,
    find_compiler,
    resolve_platforms,
    sanitizer_runtime,
    source_key,
)
from .toolchain import DEFAULT_PLATFORMS, MINGW, PLATFORMS, Platform, buildable_platforms, host_platform

__all__ = ["DEFAULT_PLATFORMS", "FMI_VERSIONS", "MINGW", "PLATFORMS", "NativeBuildError", "Platform", "build",
           "build_builtin", "buildable_platforms", "c_files", "c_sources", "compile_library", "find_compiler",
           "host_platform", "resolve_platforms", "sanitizer_runtime", "source_key"]
