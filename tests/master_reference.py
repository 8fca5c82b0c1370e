"""Reference trajectories of the co-simulation master, to hold its results bit-identical.

``CASES`` are small runs (the Fig 9/10 loops over a few seconds, the generic test FMUs
with Jacobi, multi-rate stepping, events, several instances and failures). The stored
reference ``tests/data/master_reference.json`` holds per case the SHA-256 of the exact
bytes of the recorded time and values, the column names and types, status, error,
steps and stepping order, and every k-th row as ``float.hex`` (exact, readable in a
failing test's diff). It is recorded with:

    python -m tests.master_reference     # rewrites the file: only on purpose

``tests/test_master_reference.py`` runs every case with the master and compares.
"""
from __future__ import annotations

import hashlib
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

__all__ = ["CASES", "REFERENCE", "digest", "load_case"]

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = Path(__file__).resolve().parent / "data" / "master_reference.json"

#: rows kept readable per case (the digest covers all of them)
N_SAMPLES = 25

_LAG = """
[experiment]
stop_time = 1.0
step_size = 0.01
loops = "delay"
{experiment}

[fmu.g]
source = {{gain}}
parameters = {{ k = 2.0 }}
{g}

[fmu.lag]
source = {{lag}}
parameters = {{ {lag_params} }}
{lag}

[fmu.b]
source = {{lag}}
parameters = {{ T = 0.3, K = 3.0, y0 = 0.25, label = "second" }}

[[connection]]
from = "g.y"
to = "lag.u"

[[connection]]
from = "lag.y"
to = "b.u"

[[connection]]
from = "b.y"
to = "g.offset"

[signal.ref]
kind = "sine"
amplitude = 1.0
frequency = 2.0
to = ["g.u"]

[[event]]
time = 0.5
set = {{ "g.k" = 1.0 }}

[[event]]
time = 0.7049
set = {{ "lag.K" = -1.5 }}

[output]
plot = false
"""


def _lag(experiment="", g="", lag="", lag_params="T = 0.5"):
    return _LAG.format(experiment=experiment, g=g, lag=lag, lag_params=lag_params)


#: name -> ("fig" scenario file in scenarios/, overrides) or ("lag", scenario text)
CASES = {
    "fig10_gauss_seidel": ("fig", "fig10_ftc_leak.toml", {
        "experiment.stop_time": 21.0,
        "event.0.time": 1.5, "event.0.set.plant.F_ext": 2000.0,
        "output.variables": ["plant.x_p", "ctrl.u", "ctrl.e", "plant.Q_l_lpm", "plant.p_L", "plant.quadrant",
                             "plant.cavitation", "plant.v_p", "signal.ref", "signal.leak"],
    }),
    "fig10_jacobi": ("fig", "fig10_ftc_leak.toml", {"experiment.stop_time": 1.0, "experiment.algorithm": "jacobi"}),
    "fig9_plant_every_2": ("fig", "fig9_normal_leak.toml", {"experiment.stop_time": 2.0,
                                                             "fmu.plant.step_multiple": 2}),
    "lag_gauss_seidel_multirate": ("lag", _lag(lag="step_multiple = 3")),
    "lag_jacobi_multirate": ("lag", _lag(experiment='algorithm = "jacobi"', g="step_multiple = 2")),
    "lag_order_given": ("lag", _lag(experiment='order = ["b", "lag", "g"]')),
    "lag_discard": ("lag", _lag(lag_params="T = 0.5, fail_time = 0.5")),
    "lag_fatal": ("lag", _lag(lag_params="T = 0.5, fail_time = 0.5, fail_fatal = true")),
}


def load_case(name: str, fmus: dict, directory: Path):
    """The validated Scenario of case ``name``; ``fmus`` maps "lag"/"gain" to the
    test FMU files, ``directory`` receives a lag case's scenario file."""
    from cosim.scenario import load
    from tests.cosim_fmus.build import write_scenario

    kind, *spec = CASES[name]
    if kind == "fig":
        return load(ROOT / "scenarios" / spec[0], spec[1])
    return load(write_scenario(Path(directory) / name, spec[0], **fmus))


def digest(res) -> dict:
    """The comparable content of a master Result (see the module docstring)."""
    values = np.ascontiguousarray(res.values, dtype=float)
    time = np.ascontiguousarray(res.time, dtype=float)
    n = len(time)
    step = max(1, n // N_SAMPLES)
    rows = sorted(set(range(0, n, step)) | ({n - 1} if n else set()))
    return {
        "names": list(res.names), "types": list(res.types), "units": list(res.units),
        "status": res.status, "error": res.error, "steps": res.steps, "order": list(res.order),
        "shape": list(values.shape),
        "sha256_time": hashlib.sha256(time.tobytes()).hexdigest(),
        "sha256_values": hashlib.sha256(values.tobytes()).hexdigest(),
        "rows": {str(i): [float(time[i]).hex()] + [float(v).hex() for v in values[i]] for i in rows},
    }


def _record() -> dict:
    from cosim.master import simulate
    from tests.cosim_fmus.build import build_all

    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        fmus = build_all(Path(tmp) / "fmus")
        for name in CASES:
            out[name] = digest(simulate(load_case(name, fmus, Path(tmp))))
            print(name, out[name]["status"], out[name]["shape"], file=sys.stderr)
    return out


if __name__ == "__main__":
    import os

    REFERENCE.parent.mkdir(exist_ok=True)
    REFERENCE.write_text(json.dumps(_record(), indent=1) + "\n")
    sys.stdout.flush()
    os._exit(0)  # pythonfmu FMUs can abort at interpreter exit (see cosim/run.py)
