"""``python -m cosim.sweep``: the sweep command (``cosim.sweep.cli``).

A signal while the command's modules import ends the process at once with one line
(``cosim.sweep.signals.guard_start``); the command then takes the signals over.
"""
from cosim.sweep import signals

signals.guard_start()

from cosim.sweep.cli import cli  # noqa: E402 - after the guard

cli()
