"""FMI cross-check layout (github.com/modelica/fmi-cross-check) for our FMUs.

``write_cross_check(out)`` builds each built-in FMU and writes, per model,
``fmus/2.0/cs/<platform>/eha-cosim/<version>/<Model>/`` with ``<Model>.fmu``,
``<Model>_in.csv`` (the inputs), ``<Model>_ref.csv`` (the reference run through fmpy
with those inputs), ``<Model>_ref.opt`` (StartTime, StopTime, StepSize, RelTol) and a
``ReadMe.md``. ``fmpy.cross_check.validate_vendor_repo.validate_test_fmu`` checks it.
"""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from . import builtin
from .interfaces import interface_of

__all__ = ["VERSION", "platform", "write_cross_check"]

VERSION = "0.1.0"
START, STOP, STEP = 0.0, 10.0, 0.01  # [s]; communication step = output interval

_TIME = np.round(np.arange(START, STOP + STEP / 2, STEP), 10)


def _inputs(model: str) -> np.ndarray:
    """Input signals (structured array with 'time' first) of the reference run."""
    t = _TIME
    if model == "EHA":
        u = np.where(t < 5.0, 2.0, -2.0)  # [V] extend, then retract
        K_i = np.clip((t - 2.0) / 6.0, 0.0, 1.0) * 2.4e-11  # leak ramp [m3/(s.Pa)]
        F_ext = np.zeros_like(t)
        cols = [("u", u), ("K_i", K_i), ("F_ext", F_ext)]
    else:
        r = np.where(t < 0.5, 0.0, 0.1)  # [m] 100 mm step
        y = np.where(t < 0.5, 0.0, 0.1 * (1.0 - np.exp(-(t - 0.5) / 1.5)))  # a plausible x_p
        cols = [("r", r), ("y", y)]
    if [n for n, _ in cols] != list(interface_of(model).names("input")):
        raise ValueError(f"{model}: reference inputs {[n for n, _ in cols]} are not the FMU's "
                         f"inputs {list(interface_of(model).names('input'))}")
    arr = np.zeros(t.size, dtype=[("time", float)] + [(n, float) for n, _ in cols])
    arr["time"] = t
    for n, v in cols:
        arr[n] = v
    return arr


def _write_csv(path: Path, names, columns) -> None:
    with path.open("w") as f:
        f.write(",".join(f'"{n}"' if n != "time" else n for n in names) + "\n")
        for row in zip(*columns):
            f.write(",".join(repr(float(v)) if not isinstance(v, (bool, np.bool_)) else
                             str(int(v)) for v in row) + "\n")


def platform() -> str:
    """The FMI platform name of this machine.

    Returns
    -------
    str
        fmpy's platform tuple, e.g. "linux64".
    """
    from fmpy import platform as p

    return p


def write_cross_check(out) -> list[Path]:
    """Write the cross-check layout of every built-in FMU under ``out``.

    Parameters
    ----------
    out : str or Path
        Root folder of the layout (``fmus/2.0/cs/...`` goes below it).

    Returns
    -------
    list of Path
        The model folders written.
    """
    from fmpy import simulate_fmu

    out = Path(out)
    folders = []
    for model in builtin.NAMES:
        folder = out / "fmus" / "2.0" / "cs" / platform() / "eha-cosim" / VERSION / model
        folder.mkdir(parents=True, exist_ok=True)
        fmu = folder / f"{model}.fmu"
        shutil.copyfile(builtin.fmu_path(model), fmu)
        inputs = _inputs(model)
        outputs = list(interface_of(model).names("output"))
        res = simulate_fmu(str(fmu), start_time=START, stop_time=STOP, step_size=STEP,
                           output_interval=STEP, input=inputs, output=outputs)
        _write_csv(folder / f"{model}_in.csv", inputs.dtype.names,
                   [inputs[n] for n in inputs.dtype.names])
        names = ["time"] + outputs
        _write_csv(folder / f"{model}_ref.csv", names, [res[n] for n in names])
        (folder / f"{model}_ref.opt").write_text(
            f"StartTime,{START}\nStopTime,{STOP}\nStepSize,{STEP}\nRelTol,1e-4\n")
        (folder / "ReadMe.md").write_text(
            f"# {model}\n\nExported by eha-cosim {VERSION} (pythonfmu) as an FMI 2.0 "
            "co-simulation FMU.\nReference: fmpy, fixed communication step "
            f"{STEP} s from {START} to {STOP} s, inputs from `{model}_in.csv` "
            "(linear interpolation, steps as jumps).\n"
            "The FMU needs a Python 3 runtime; non-Python importers see "
            "`python -m fmu_build env`.\n")
        folders.append(folder)
    return folders
