"""Signal table FMUs: sampled signals packed as a source FMU other tools can run.

``build_signal_table(dest, columns, times, rows)`` writes ``<dest>/<model>.fmu``, a
co-simulation FMU (pythonfmu backend, standard library only) whose Real outputs
play the table back as sample and hold (``fmu_build/runtime/table_slave.py``). The
co-simulation master uses it to carry its generated signals into an SSP archive, since
SSP itself has no signal generators.
"""
from __future__ import annotations

import hashlib
import math
import tempfile
from collections.abc import Sequence
from pathlib import Path

from . import assemble

__all__ = ["build_signal_table", "TABLE_MODEL"]

#: modelName of every signal table FMU; importers recognize the FMU by it.
TABLE_MODEL = "SignalTable"


def build_signal_table(dest, columns: Sequence[dict], times: Sequence[float],
                       rows: Sequence[Sequence[float]], model: str = TABLE_MODEL) -> Path:
    """Build a signal table FMU.

    Parameters
    ----------
    dest : path-like
        Folder the FMU is written to (created if needed).
    columns : sequence of dict
        One per output: ``{"name": str, "unit": str or None, "description": str}``.
    times : sequence of float
        Sample times [s], strictly increasing, at least two.
    rows : sequence of sequence of float
        ``rows[i][j]`` is output ``j`` at ``times[i]`` (its unit); finite.
    model : str
        modelName and model identifier of the FMU.

    Returns
    -------
    pathlib.Path
        The path of the built ``.fmu``.

    Raises
    ------
    ValueError
        For an empty or non-increasing table, non-finite values or bad names.
    """
    names = [c["name"] for c in columns]
    if not names or len(set(names)) != len(names) or not all(n.isidentifier() for n in names):
        raise ValueError(f"signal table columns must be distinct identifiers, got {names}")
    if len(times) < 2 or any(b <= a for a, b in zip(times, times[1:])):
        raise ValueError("signal table times must be strictly increasing, at least two samples")
    lines = ["time," + ",".join(names)]
    for t, row in zip(times, rows):
        if len(row) != len(names) or not all(math.isfinite(v) for v in row):
            raise ValueError(f"signal table row at t = {t!r} must hold {len(names)} finite values")
        lines.append(",".join(repr(float(v)) for v in (t, *row)))
    text = "\n".join(lines) + "\n"
    h = (times[-1] - times[0]) / (len(times) - 1)
    config = {"columns": [{"name": c["name"], "unit": c.get("unit"), "description": c.get("description", "")}
                          for c in columns],
              "experiment": [float(times[0]), float(times[-1]), float(h)],
              "table": hashlib.sha256(text.encode()).hexdigest()}
    with tempfile.TemporaryDirectory(prefix="eha_table_") as tmp:
        csv_path = Path(tmp) / "table.csv"
        csv_path.write_text(text)
        return assemble.build(model, "table", Path(dest), config, resources=[csv_path])
