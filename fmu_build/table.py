"""Signal table FMUs: sampled signals packed as a source FMU other tools can run.

``build_signal_table(dest, columns, times, rows)`` writes ``<dest>/<model>.fmu``, a
co-simulation FMU whose Real outputs play signals back. The co-simulation master uses
it to carry its generated signals into an SSP archive, since SSP itself has no signal
generators. Two backends:

- ``"python"`` (pythonfmu, standard library only): the samples ``times``, ``rows`` as
  sample and hold (``fmu_build/runtime/table_slave.py``);
- ``"native"`` (C, libc and libm only: runs in any tool without Python): each column is a
  table of its own (``fmu_build/native/c/signal_table.c``), either the breakpoints the
  column gives with "linear" (``numpy.interp``) or "previous" (sample and hold)
  interpolation, or else its samples held (repeated values dropped, which changes no
  value).

Both carry the samples as ``resources/table.csv`` (a header ``time,<name>,...``, one row
per sample): the pythonfmu slave plays them, and ``cosim.ssp`` reads them back when it
imports an archive.
"""
from __future__ import annotations

import hashlib
import math
import os
import tempfile
import zipfile
from collections.abc import Sequence
from pathlib import Path

from . import assemble
from .catalog import BACKENDS, TABLE_MODEL

__all__ = ["build_signal_table", "TABLE_MODEL"]


def _samples_csv(names: list[str], times: Sequence[float], rows: Sequence[Sequence[float]]) -> str:
    if not names or len(set(names)) != len(names) or not all(n.isidentifier() for n in names):
        raise ValueError(f"signal table columns must be distinct identifiers, got {names}")
    if len(times) < 2 or any(b <= a for a, b in zip(times, times[1:])):
        raise ValueError("signal table times must be strictly increasing, at least two samples")
    if len(rows) != len(times):
        raise ValueError(f"signal table: {len(times)} times but {len(rows)} rows")
    lines = ["time," + ",".join(names)]
    for t, row in zip(times, rows):
        if len(row) != len(names) or not all(math.isfinite(v) for v in row):
            raise ValueError(f"signal table row at t = {t!r} must hold {len(names)} finite values")
        lines.append(",".join(repr(float(v)) for v in (t, *row)))
    return "\n".join(lines) + "\n"


def _held(times: Sequence[float], values: Sequence[float]) -> tuple[list[float], list[float]]:
    """The breakpoints of samples held: a sample equal to the one before adds nothing."""
    keep = [i for i in range(len(values)) if i == 0 or values[i] != values[i - 1]]
    return [float(times[i]) for i in keep], [float(values[i]) for i in keep]


def _native_columns(columns: Sequence[dict], times, rows) -> list[dict]:
    out = []
    for j, c in enumerate(columns):
        if c.get("time") is not None:
            t, v = [float(x) for x in c["time"]], [float(x) for x in c["value"]]
            interpolation = c.get("interpolation", "linear")
            if not all(math.isfinite(x) for x in (*t, *v)):
                raise ValueError(f"signal table column {c['name']!r}: times and values must be finite")
        else:
            (t, v), interpolation = _held(times, [row[j] for row in rows]), "previous"
        out.append({"name": c["name"], "unit": c.get("unit"), "description": c.get("description", ""),
                    "interpolation": interpolation, "time": t, "value": v})
    return out


def _build_native(dest: Path, model: str, columns, times, rows, text: str, time_slack) -> Path:
    from .native import build  # the C backend, loaded only when used

    if time_slack is None or not (math.isfinite(time_slack) and time_slack >= 0.0):
        raise ValueError(f"signal table: time_slack must be a finite number >= 0 for the native backend, "
                         f"got {time_slack!r}")
    h = (times[-1] - times[0]) / (len(times) - 1)
    config = {"columns": _native_columns(columns, times, rows), "time_slack": float(time_slack),
              "experiment": [float(times[0]), float(times[-1]), float(h)]}
    dest.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=".eha_table_", dir=dest) as tmp:
        fmu = build(model, "table", tmp, config)
        with zipfile.ZipFile(fmu, "a", zipfile.ZIP_DEFLATED) as zf:
            zf.writestr("resources/table.csv", text)
        final = dest / f"{model}.fmu"
        os.replace(fmu, final)
    return final


def build_signal_table(dest, columns: Sequence[dict], times: Sequence[float],
                       rows: Sequence[Sequence[float]], model: str = TABLE_MODEL, *,
                       backend: str = "python", time_slack: float | None = None) -> Path:
    """Build a signal table FMU.

    Parameters
    ----------
    dest : path-like
        Folder the FMU is written to (created if needed).
    columns : sequence of dict
        One per output: ``{"name": str, "unit": str or None, "description": str}``; for
        the native backend optionally the column's own table: "time" (breakpoints [s],
        strictly increasing), "value" (as many) and "interpolation" ("linear", the
        default, or "previous").
    times : sequence of float
        Sample times [s], strictly increasing, at least two.
    rows : sequence of sequence of float
        ``rows[i][j]`` is output ``j`` at ``times[i]`` (its unit); finite.
    model : str
        modelName and model identifier of the FMU.
    backend : str
        "python" (pythonfmu) or "native" (C).
    time_slack : float, optional
        Native backend (required there): the tolerance [s] of held columns on the time,
        so that a master's time a few ulps before a breakpoint reaches it.

    Returns
    -------
    pathlib.Path
        The path of the built ``.fmu``.

    Raises
    ------
    ValueError
        For an empty or non-increasing table, non-finite values, bad names, an unknown
        backend or interpolation.
    fmu_build.native.NativeBuildError
        Native backend: no C compiler, or it failed.
    """
    names = [c["name"] for c in columns]
    text = _samples_csv(names, times, rows)
    if backend == "native":
        return _build_native(Path(dest), model, columns, times, rows, text, time_slack)
    if backend != "python":
        raise ValueError(f"signal table backend {backend!r} is not one of {BACKENDS}")
    h = (times[-1] - times[0]) / (len(times) - 1)
    config = {"columns": [{"name": c["name"], "unit": c.get("unit"), "description": c.get("description", "")}
                          for c in columns],
              "experiment": [float(times[0]), float(times[-1]), float(h)],
              "table": hashlib.sha256(text.encode()).hexdigest()}
    with tempfile.TemporaryDirectory(prefix="eha_table_") as tmp:
        csv_path = Path(tmp) / "table.csv"
        csv_path.write_text(text)
        return assemble.build(model, "table", Path(dest), config, resources=[csv_path])
