"""The argument parser of every command: one style of usage error.

A usage error is one line on stderr, ``PROG: error: MESSAGE (see --help)``, and exit
code 2, with no usage block, for ``eha-run``, ``eha-sweep``, ``eha-fmu-build``,
``python -m cosim.ssp``, ``eha-qft-verify`` and ``eha-loopshape`` alike.
"""
from __future__ import annotations

import argparse

__all__ = ["CommandParser"]


class CommandParser(argparse.ArgumentParser):
    """``argparse.ArgumentParser`` whose usage errors are one line (exit code 2)."""

    def error(self, message):
        """Print ``PROG: error: MESSAGE (see --help)`` on stderr and exit with code 2.

        Parameters
        ----------
        message : str
            argparse's message.
        """
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")
