"""Command line of fmu_build.

    python -m fmu_build [--out DIR]                      EHA, QFT_N, QFT_FTC and
                                                         OspSystemStructure.xml (build/fmus/)
    python -m fmu_build controller DESIGN.toml [--out DIR]   a controller from a design file
    python -m fmu_build env                              what non-Python hosts need here
    python -m fmu_build cross-check [--out DIR]          FMI cross-check layout (build/cross-check/)

The design file format is described in ``fmu_build.design_file``.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _build_all(out: Path) -> None:
    from . import builtin
    from .osp import write_osp_structure

    for name in builtin.NAMES:
        print(builtin.build(name, out))
    print(write_osp_structure(out))


def _build_controller(design: str, out: Path) -> None:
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
    print(assemble.build(name, "controller", out, config))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m fmu_build", description=__doc__.split("\n")[0])
    ap.add_argument("command", nargs="?", default="all",
                    choices=["all", "controller", "env", "cross-check"])
    ap.add_argument("design", nargs="?", help="design TOML file (controller)")
    ap.add_argument("--out", type=Path, default=None, help="output folder")
    args = ap.parse_args(argv)
    try:
        if args.command == "env":
            from .env import env_text

            print(env_text())
        elif args.command == "controller":
            if not args.design:
                ap.error("controller needs a design file: python -m fmu_build controller my_design.toml")
            _build_controller(args.design, args.out or Path("build/fmus"))
        elif args.command == "cross-check":
            from .crosscheck import write_cross_check

            for folder in write_cross_check(args.out or Path("build/cross-check")):
                print(folder)
        else:
            if args.design:
                ap.error(f"unexpected argument {args.design!r}")
            _build_all(args.out or Path("build/fmus"))
    except ValueError as exc:  # user mistakes: one line, no traceback
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
