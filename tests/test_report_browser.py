"""The HTML reports in a real browser: headless Chromium opens a run's and a sweep's
report.html from file://; no console error or exception, nothing requested but the page
itself and its data: figures, and the screenshot shows the outcome banner in its colour
and figures that are drawn (not blank). Skipped where Chromium is missing, except in CI
(CI=true), where ``.ci/run`` installs it."""
import io
import json
from pathlib import Path

import numpy as np
import pytest

import cosim
from cosim import html_report

from .browser import find_chromium, open_page
from .system import missing

ROOT = Path(__file__).resolve().parent.parent
FIG8 = ROOT / "scenarios" / "fig8_ftc_step.toml"

#: Background colours of the outcome banner (cosim/templates/base.html.j2).
BANNER = {"passed": (0x2E, 0x7D, 0x32), "failed": (0xC6, 0x28, 0x28), "incomplete": (0xE6, 0x51, 0x00),
          "error": (0x6A, 0x1B, 0x9A)}

PROBES = {
    "outcome": "(() => { const r = document.getElementById('outcome').getBoundingClientRect();"
               " return {x: r.x, y: r.y, w: r.width, h: r.height,"
               " text: document.getElementById('outcome').textContent}; })()",
    "figures": "Array.from(document.querySelectorAll('img.figure')).map(i => { const r = i.getBoundingClientRect();"
               " return {x: r.x, y: r.y + window.scrollY, w: r.width, h: r.height,"
               " ok: i.complete && i.naturalWidth > 0, src: i.src.slice(0, 22)}; })",
}


@pytest.fixture(scope="module")
def chromium():
    path = find_chromium()
    if path is None:
        missing("chromium (opens the reports)", "chromium")
    return path


def _image(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)


def _assert_page(page: dict, label: str):
    assert page["errors"] == []
    assert all(u.startswith(("file://", "data:")) for u in page["requests"]), page["requests"]
    img = _image(page["png"])
    o = page["values"]["outcome"]
    assert o["text"].strip().lower().startswith(label)
    assert o["y"] == 0 and o["h"] >= 30 and o["w"] >= 1000
    # the banner region is the outcome's colour, apart from its text
    y0, y1, x1 = int(o["y"]) + 2, int(o["y"] + o["h"]) - 2, int(o["w"])
    banner = img[y0:y1, :x1]
    share = np.mean(np.all(np.abs(banner - np.array(BANNER[label])) <= 3, axis=-1))
    assert share > 0.6, f"banner {label}: only {share:.0%} of its pixels have its colour"
    figs = page["values"]["figures"]
    assert figs and all(f["ok"] and f["src"].startswith("data:image/png") for f in figs)
    for f in figs[:2]:
        region = img[int(f["y"]) + 2:int(f["y"] + f["h"]) - 2, int(f["x"]) + 2:int(f["x"] + f["w"]) - 2]
        assert region.shape[0] > 100 and region.shape[1] > 300
        ink = np.mean(np.any(region < 200, axis=-1))  # lines, text, the envelope's grey
        assert 0.01 < ink < 0.9, f"figure region with {ink:.1%} ink"
        assert len(np.unique(region.reshape(-1, 3), axis=0)) > 20


def test_run_reports_in_chromium(chromium, tmp_path):
    passed = cosim.simulate(FIG8, stop_time=4.0).save(tmp_path / "passed")
    bound = {"kind": "bounds", "name": "stroke", "variable": "plant.x_p", "max": 0.02}
    failed = cosim.simulate(cosim.load(FIG8).replace(check=bound), stop_time=4.0)
    assert failed.status == "check_failed"
    failed_dir = failed.save(tmp_path / "failed")
    for folder, label in ((passed, "passed"), (failed_dir, "failed")):
        page = open_page((folder / "report.html").resolve().as_uri(), PROBES, binary=chromium)
        _assert_page(page, label)
    text = (failed_dir / "report.html").read_text()
    assert "stroke: max violation" in text and "beyond the bounds at t =" in text
    assert "<th>checked from</th><td>t = 0 s</td>" in text


def test_sweep_report_in_chromium(chromium, tmp_path):
    sweep = {"name": "browser", "base": str(FIG8), "set": {"experiment.stop_time": 1.0},
             "dimension": {"m_L": {"target": "fmu.plant.parameters.m_L", "values": [0.0, 150.0, 300.0]}},
             "columns": {"x_final_mm": "metrics/plant.x_p/final"},
             "figure": {"worst": "x_final_mm", "panel": [{"variable": "plant.x_p", "envelope": "tracking"}]}}
    sw = cosim.sweep(sweep, workers=1, output=tmp_path / "sweep")
    assert sw.summary["passed"] == 3
    probes = dict(PROBES)
    # sorting: a click on the header of m_L sorts ascending, a second click descending
    probes["sorted"] = ("(() => { const t = document.getElementById('runs');"
                        " const col = Array.from(t.tHead.rows[0].cells).findIndex(c => c.textContent === 'm_L');"
                        " const read = () => Array.from(t.tBodies[0].rows).map(r => r.cells[col].textContent);"
                        " t.tHead.rows[0].cells[col].click(); const up = read();"
                        " t.tHead.rows[0].cells[col].click(); return [up, read()]; })()")
    probes["links"] = "Array.from(document.querySelectorAll('a')).map(a => a.getAttribute('href'))"
    page = open_page((tmp_path / "sweep" / "report.html").resolve().as_uri(), probes, binary=chromium)
    _assert_page(page, "passed")
    assert page["values"]["sorted"] == [["0", "150", "300"], ["300", "150", "0"]]
    worst = [f"runs/{w['run_id']}/report.html" for w in sw.summary["worst"]]
    assert worst and set(worst) <= set(page["values"]["links"])
    for link in worst:
        assert (tmp_path / "sweep" / link).is_file()


@pytest.mark.parametrize("status, label", [("ok", "passed"), ("check_failed", "failed"),
                                           ("interrupted", "incomplete"), ("fmu_error", "error")])
def test_outcome_line(status, label):
    summary = {"status": status, "error": None if status in ("ok", "check_failed") else "plant.doStep failed",
               "display_units": {"m": ["mm", 1000.0]},
               "checks": [{"name": "tracking", "kind": "envelope", "unit": "m", "tolerance": 1e-3,
                           "passed": status == "ok", "max_violation": 0.0 if status == "ok" else 0.0218,
                           "time_of_max_violation": None if status == "ok" else 99.5}]}
    got, reason = html_report.outcome(json.loads(json.dumps(summary)))
    assert got == label
    if label == "failed":
        assert reason == "tracking: max violation 21.8 mm > tolerance 1 mm at t = 99.5 s"
    elif label in ("error", "incomplete"):
        assert reason.startswith("plant.doStep failed")
    summary["checks"] = []
    if status == "ok":
        assert html_report.outcome(summary)[0] == "completed"


@pytest.mark.parametrize("status", ["interrupted", "fmu_error"])
def test_reports_of_runs_that_stopped(status, tmp_path):
    """A run that stopped early has a report: its outcome, the error and the FMU's log."""
    run = cosim.simulate(FIG8, stop_time=0.5)
    summary = json.loads(json.dumps(run.summary))
    summary.update(status=status, error="plant: fmi2DoStep returned fmi2Discard at t = 0.25 s")
    if status == "fmu_error":
        summary["fmu_log"] = ["plant [logStatusDiscard]: input u = nan is not finite"]
    for c in summary["checks"]:
        c.update(status="incomplete", passed=False)
    html = html_report.run_report(run.scenario, summary, tmp_path)
    label = {"interrupted": "incomplete", "fmu_error": "error"}[status]
    assert f'class="outcome {label}"><span class="label">{label}</span>plant: fmi2DoStep returned' in html
    assert ("input u = nan is not finite" in html) == (status == "fmu_error")
    assert "No figures" in html
