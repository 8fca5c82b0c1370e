"""The scripts of ``examples/`` run as a user runs them (``python examples/NAME.py DIR``
from another working directory) and give what they print and write."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _run(name: str, tmp_path: Path) -> tuple[str, Path]:
    out = tmp_path / "out"
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, str(ROOT / "examples" / f"{name}.py"), str(out)], cwd=tmp_path,
                          capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout, out


def test_fig10_changed_load(tmp_path):
    stdout, out = _run("fig10_changed_load", tmp_path)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "ok"
    assert summary["experiment"]["stop_time"] == 100.0 and summary["fmus"]["plant"]["source"] == "EHA"
    assert {"results.csv", "report.html", "signals.png", "check_1_envelope.png"} <= {p.name for p in out.iterdir()}
    assert "tracking: passed" in stdout
    assert "max leakage" in stdout


def test_custom_sweep(tmp_path):
    pytest.importorskip("pandas")
    stdout, out = _run("custom_sweep", tmp_path)
    assert "mean max violation by leakage" in stdout
    assert "2 of 4 runs did not pass: leakage [2.4e-11]" in stdout  # G_N leaves the envelope with the leak
    summary = json.loads((out / "summary.json").read_text())
    assert summary["runs"] == 4 and summary["passed"] == 2
    assert (out / "report.html").is_file() and (out / "runs.csv").is_file()


def test_scenario_in_code(tmp_path):
    stdout, out = _run("scenario_in_code", tmp_path)
    assert "backends: ctrl native, plant native" in stdout
    summary = json.loads((out / "summary.json").read_text())
    assert [c["name"] for c in summary["checks"]] == ["tracking", "pressure"]
    assert {f["backend"] for f in summary["fmus"].values()} == {"native"}
    assert summary["scenario"] == "step_native"
