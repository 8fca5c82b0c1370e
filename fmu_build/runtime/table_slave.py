"""FMI adapter of a signal table source (``SignalTable`` FMUs): outputs played from a table.

Runs inside the FMU; standard library only. The generated slave class sets
``COLUMNS`` (plain JSON, written by ``fmu_build.table``)::

    [{"name": "ref", "unit": "m", "description": "..."}, ...]

and the FMU carries ``resources/table.csv``: a header ``time,<name>,...`` and one row
per sample, times strictly increasing. The outputs are sample and hold: after a step
to time t each output holds the value of the last row whose time is <= t (the first
row before it). They change only in doStep, so they are discrete and depend on
nothing. A master that sets inputs at the communication points t_k from these
outputs sees exactly the sampled values, which is how ``cosim`` exports its
generated signals to other tools (SSP).
"""
from __future__ import annotations

import bisect
import csv
import os

from fmu_build.runtime.fmi_base import RobustSlave
from model.interface import UNIT_DEFINITIONS, DefaultExperiment, FMUInterface, Variable

__all__ = ["TableSlave", "TABLE_FILE", "table_interface"]

#: Name of the table inside the FMU's resources folder.
TABLE_FILE = "table.csv"

#: Relative slack on "the last row at or before t" [s, relative to max(1, |t|)]: the
#: master's times are sums of steps and may land a few ulps before a sample time.
_TIME_SLACK = 1e-9


def table_interface(model_name: str, columns: list, experiment) -> FMUInterface:
    """The interface of a signal table FMU.

    Parameters
    ----------
    model_name : str
        modelName of the FMU.
    columns : list of dict
        One per output: "name", optional "unit" (kept where the project defines it),
        "description" and "interpolation" (a "linear" column is continuous, any other
        discrete).
    experiment : sequence of float
        (start time, stop time, step) [s] of the table, its DefaultExperiment.

    Returns
    -------
    model.interface.FMUInterface
        Real outputs, one per column, that depend on nothing.
    """
    variables = tuple(
        Variable(name=c["name"], value_reference=i, type="Real", causality="output",
                 variability="continuous" if c.get("interpolation") == "linear" else "discrete",
                 initial="calculated",
                 unit=c.get("unit") if c.get("unit") in UNIT_DEFINITIONS else None,
                 description=c.get("description", ""), dependencies=(), initial_dependencies=())
        for i, c in enumerate(columns))
    t0, t1, h = (float(x) for x in experiment)
    return FMUInterface(model_name=model_name,
                        description="Signal table: outputs held at the samples of a table",
                        variables=variables, default_experiment=DefaultExperiment(t0, t1, h, 1e-6))


class TableSlave(RobustSlave):
    """A source FMU whose Real outputs follow a table of samples (sample and hold).

    The generated subclass sets MODEL_NAME, COLUMNS (the output names) and EXPERIMENT
    (start, stop, step [s]).

    Parameters
    ----------
    **kwargs
        pythonfmu's ``instance_name``, ``resources``, ``visible`` (pythonfmu instantiates
        the class at fmi2Instantiate).
    """

    COLUMNS: list = []
    EXPERIMENT = (0.0, 1.0, 1e-3)
    MODEL_NAME = "SignalTable"

    def __init__(self, **kwargs):
        super().__init__(interface=table_interface(self.MODEL_NAME, self.COLUMNS, self.EXPERIMENT),
                         **kwargs)
        self._times: list[float] = []
        self._rows: list[list[float]] = []
        self._read_table(os.path.join(self.resources or "", TABLE_FILE))
        self._row = 0
        self.bind({c["name"]: (self._column_getter(j), None) for j, c in enumerate(self.COLUMNS)})

    def _read_table(self, path: str) -> None:
        # At build time (no resources yet) the table is absent: the variables come
        # from COLUMNS; an instance without it refuses to initialize.
        if not os.path.isfile(path):
            return
        with open(path, newline="") as fh:
            rows = list(csv.reader(fh))
        for row in rows[1:]:
            self._times.append(float(row[0]))
            self._rows.append([float(v) for v in row[1:]])

    def _column_getter(self, j: int):
        return lambda: self._rows[self._row][j] if self._rows else 0.0

    def _seek(self, t: float) -> None:
        slack = _TIME_SLACK * max(1.0, abs(t))
        self._row = max(0, bisect.bisect_right(self._times, t + slack) - 1)

    def _apply_parameters(self):
        if not self._rows:
            return f"resources/{TABLE_FILE} is missing or holds no samples"
        self._seek(self._t_start)
        return None

    def _advance(self, t, h):
        self._seek(t + h)
        return None

    def _state(self):
        return {"row": self._row}

    def _restore(self, s):
        self._row = int(s["row"])
