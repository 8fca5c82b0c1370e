"""Command line of fmu_build: build the FMUs, a controller from a design file, and more.

    python -m fmu_build [all] [--backend python|native] [--fmi-version 2|3] [--out DIR] [--platforms P,...] [--cc CC]
    python -m fmu_build controller DESIGN.toml [--backend python|native] [--fmi-version 2|3] [--out DIR] [...]
    python -m fmu_build env
    python -m fmu_build cross-check [--out DIR]

Every user mistake (a bad design file, an unwritable output folder, no C compiler for
``--backend native``) is reported in one line on stderr with exit code 2, without a
traceback.
"""
from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from model.cli import CommandParser

__all__ = ["main"]

DEFAULT_OUT = Path("build/fmus")

_EPILOG = """\
commands:
  all (default)   EHA.fmu, QFT_N.fmu, QFT_FTC.fmu and OspSystemStructure.xml
  controller      a controller FMU from a design file (format: fmu_build/design_file.py)
  env             the C toolchain and the platforms it builds; what a non-Python host
                  needs to load the pythonfmu FMUs here
  cross-check     the FMI cross-check layout from reference runs (build/cross-check/)

backends:
  python          pythonfmu FMUs (need a Python 3.11 in the host process)
  native          C FMUs (libc/libm only; any FMI 2.0 host), compiled by zig's cc
                  (the ziglang package) for linux64, win64, darwin64, aarch64-linux and
                  aarch64-darwin;
                  --platforms selects, --cc (or $CC) compiles this machine's with a
                  system compiler

FMI versions (--fmi-version):
  2 (default)     FMI 2.0 co-simulation, both backends (native EHA.fmu: Model Exchange too)
  3               FMI 3.0, native backend only (the same platforms, in binaries/
                  x86_64-linux, x86_64-windows, x86_64-darwin, aarch64-linux,
                  aarch64-darwin):
                  co-simulation, and Model Exchange for EHA.fmu

examples:
  python -m fmu_build                                   # pythonfmu FMUs into build/fmus/
  python -m fmu_build --backend native --out build/native
  python -m fmu_build --backend native --platforms linux64,win64
  python -m fmu_build controller my_design.toml --backend native
  python -m fmu_build --backend native --fmi-version 3 --out build/fmi3
  python -m fmu_build cross-check --out build/cross-check

exit codes: 0 built; 2 a user error (one line on stderr naming it).
"""


def _parser() -> argparse.ArgumentParser:
    from .builtin import BACKENDS
    from .native.toolchain import PLATFORMS

    ap = CommandParser(prog="python -m fmu_build", description=__doc__.split("\n")[0],
                 epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("command", nargs="?", default="all",
                    choices=["all", "controller", "env", "cross-check"], help="what to build (default: all)")
    ap.add_argument("design", nargs="?", help="design TOML file (controller only)")
    ap.add_argument("--backend", choices=BACKENDS, default="python",
                    help="python (pythonfmu, default) or native (C, no Python on the target)")
    ap.add_argument("--fmi-version", type=int, choices=(2, 3), default=2,
                    help="2 (FMI 2.0, default) or 3 (FMI 3.0; --backend native)")
    ap.add_argument("--out", type=Path, default=None,
                    help=f"output folder (default {DEFAULT_OUT}/, build/cross-check/ for cross-check)")
    ap.add_argument("--platforms", default=None, metavar="P,...",
                    help=f"native: the platforms, comma-separated, of {', '.join(PLATFORMS)} "
                         "(default: all the toolchain builds)")
    ap.add_argument("--cc", default=None, metavar="CC",
                    help="native: a system compiler command for this machine's platform (default $CC, "
                         "else zig's cc)")
    return ap


def _native_options(args) -> dict:
    """platforms= and compiler= of a native build, checked before anything is built."""
    if args.backend != "native":
        for opt in ("platforms", "cc"):
            if getattr(args, opt) is not None:
                raise ValueError(f"--{opt} applies to --backend native only")
        return {}
    from .native import resolve_platforms

    compiler = shlex.split(args.cc) if args.cc else None
    if compiler is not None and not compiler:
        raise ValueError("--cc: empty compiler command")
    if compiler is not None:
        import shutil

        if shutil.which(compiler[0]) is None:
            raise ValueError(f"--cc: compiler {compiler[0]!r} not found")
    return {"platforms": resolve_platforms(args.platforms, compiler=compiler), "compiler": compiler}


def _out_folder(out: Path) -> Path:
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"cannot create the output folder {str(out)!r}: {exc.strerror or exc}") from None
    if not out.is_dir():
        raise ValueError(f"output folder {str(out)!r} is not a folder")
    return out


def _build_all(out: Path, backend: str, native: dict, fmi_version: int = 2) -> None:
    from . import builtin
    from .osp import write_osp_structure

    for name in builtin.NAMES:
        print(builtin.build(name, out, backend=backend, **native, fmi_version=fmi_version))
    if fmi_version == 2:  # OSP (libcosim) imports FMI 2.0 only
        print(write_osp_structure(out))


def _build_controller(design: str, out: Path, backend: str, native_options: dict, fmi_version: int = 2) -> None:
    from . import assemble, builtin
    from .design_file import DesignError, load_design

    name, config = load_design(design)
    if name in builtin.NAMES:
        raise DesignError(f"{design}: name {name!r} is taken by a built-in FMU; choose another")
    from controllers.discrete import TwoDofController  # check it discretizes at the default Ts

    try:
        TwoDofController((config["G"]["num"], config["G"]["den"]),
                         (config["F"]["num"], config["F"]["den"]), config["Ts"],
                         u_max=config["u_max"], discrete=config["Ts_fixed"])
    except (ValueError, ZeroDivisionError) as exc:
        raise DesignError(f"{design}: {exc}") from None
    if backend == "native":
        from . import native

        print(native.build(name, "controller", out, config, **native_options, fmi_version=fmi_version))
    else:
        print(assemble.build(name, "controller", out, config))


def main(argv=None) -> int:
    """Run the command line.

    Parameters
    ----------
    argv : list of str, optional
        Arguments without the program name; default ``sys.argv[1:]``.

    Returns
    -------
    int
        Exit code: 0 done, 2 a user error (printed as one line on stderr).
    """
    ap = _parser()
    args = ap.parse_args(argv)
    from .native import NativeBuildError

    if args.fmi_version != 2 and args.backend != "native" and args.command in ("all", "controller"):
        ap.error(f"--fmi-version {args.fmi_version} needs --backend native (pythonfmu builds FMI 2.0 only)")
    try:
        if args.command == "env":
            from .env import env_text
            from .native.toolchain import toolchain_report

            print(toolchain_report(shlex.split(args.cc) if args.cc else None))
            print()
            print(env_text())
        elif args.command == "controller":
            if not args.design:
                ap.error("controller needs a design file: python -m fmu_build controller my_design.toml")
            native = _native_options(args)
            _build_controller(args.design, _out_folder(args.out or DEFAULT_OUT), args.backend, native,
                              args.fmi_version)
        elif args.command == "cross-check":
            from .crosscheck import write_cross_check

            for folder in write_cross_check(_out_folder(args.out or Path("build/cross-check"))):
                print(folder)
        else:
            if args.design:
                ap.error(f"unexpected argument {args.design!r}")
            native = _native_options(args)
            _build_all(_out_folder(args.out or DEFAULT_OUT), args.backend, native, args.fmi_version)
    except (ValueError, NativeBuildError) as exc:  # user mistakes: one line, no traceback
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # e.g. a folder that became unwritable
        print(f"error: {exc.strerror or exc}: {exc.filename or ''}".rstrip(": "), file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
