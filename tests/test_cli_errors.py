"""Every command reports a usage error the same way: one line, exit code 2."""
from __future__ import annotations

import importlib
import re

import pytest

from model.cli import CommandParser

#: module of each command's ``main`` -> its program name
COMMANDS = {
    "cosim.run": "python -m cosim.run",
    "cosim.sweep.cli": "python -m cosim.sweep",
    "cosim.ssp": "python -m cosim.ssp",
    "fmu_build.__main__": "python -m fmu_build",
    "controllers.verify": "python -m controllers.verify",
    "controllers.loopshape": "python -m controllers.loopshape",
}


@pytest.mark.parametrize("module", sorted(COMMANDS))
def test_an_unknown_option_is_one_line_in_the_common_style(module, capsys):
    main = importlib.import_module(module).main
    try:
        code = main(["--no-such-option"])
    except SystemExit as e:
        code = e.code
    assert code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert re.fullmatch(re.escape(COMMANDS[module]) + r": error: .+ \(see --help\)\n", err), err


def test_the_style_is_the_command_parsers():
    p = CommandParser(prog="tool")
    p.add_argument("--n", type=int)
    with pytest.raises(SystemExit) as e:
        p.parse_args(["--n", "x"])
    assert e.value.code == 2
