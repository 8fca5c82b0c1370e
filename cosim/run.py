"""Command line: ``python -m cosim.run scenario.toml [--output DIR] [--quiet] [--set KEY=VALUE ...]``.

Exit codes: 0 ok, 1 a check failed, 2 bad scenario (one line on stderr, no
traceback), 3 an FMU failed (results up to the last good step are written and the
error is in summary.json).

``run_file`` is the same as a function returning the summary dict.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from . import checks as _checks
from . import output as _output
from .master import simulate
from .scenario import ScenarioError, load, parse_override

EXIT = {"ok": 0, "check_failed": 1, "fmu_error": 3}


def _progress(total: int):
    from tqdm import tqdm

    bar = tqdm(total=total, unit="step", unit_scale=True, leave=False, file=sys.stderr)
    state = {"done": 0}

    def update(done, _total):
        bar.update(done - state["done"])
        state["done"] = done
        if done >= _total:
            bar.close()

    return update, bar


def evaluate_checks(sc, res) -> tuple[list[dict], dict]:
    """Evaluate the scenario's checks on a result; returns (check dicts, envelopes for plots)."""
    out, envelopes = [], {}
    h = sc.experiment.step_size
    for chk in sc.checks:
        x = res[chk.variable]
        unit = sc.variable(chk.variable).unit
        d = {"name": chk.name, "kind": chk.kind, "variable": chk.variable, "tolerance": chk.tolerance,
             "unit": unit or ""}
        if chk.kind == "envelope":
            d["signal"] = chk.signal
            r = np.asarray(sc.signals[chk.signal].signal.values(res.time), float)
            if len(x) == 0:
                d.update(passed=False, max_violation=None)
            else:
                c = _checks.check_envelope(res.time, x, r, h, chk.lower, chk.upper, chk.tolerance)
                lo, hi = c.pop("_bounds")
                envelopes[chk.name] = (lo, hi, r, x)
                d.update(c)
        else:
            d.update(min=chk.min, max=chk.max, t_start=chk.t_start if np.isfinite(chk.t_start) else None)
            d.update(_checks.check_bounds(res.time, x, chk.min, chk.max, chk.t_start, chk.tolerance)
                     if len(x) else {"passed": False, "max_violation": None})
        if d.get("max_violation") is not None and (unit == "m" or (not unit and chk.kind == "envelope")):
            # a position in m (an envelope variable without a unit is taken as SI metres)
            d["max_violation_mm"] = d["max_violation"] * 1e3
            for k in ("final_error", "max_abs_error"):
                if d.get(k) is not None:
                    d[k + "_mm"] = d[k] * 1e3
        out.append(d)
    return out, envelopes


def run_file(path, output=None, quiet: bool = True, overrides: dict | None = None) -> dict:
    """Run a scenario file and write its results; returns the summary dict.

    ``output`` overrides ``[output] directory`` (default ``results/<scenario stem>``
    under the working directory); ``overrides`` maps dotted keys of the raw TOML to
    values (``cosim.scenario.apply_override``). Raises ``ScenarioError``.
    """
    path = Path(path)
    sc = load(path, overrides)
    outdir = Path(output) if output is not None else (sc.output.directory or Path("results") / path.stem)
    try:
        outdir.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ScenarioError(f"{path.name}: [output] directory: cannot create {outdir} ({e.strerror})") from None

    bar = None
    progress = None
    if not quiet and sys.stderr.isatty():
        progress, bar = _progress(sc.experiment.n_steps)
    t_wall = time.perf_counter()
    try:
        res = simulate(sc, progress)
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - t_wall

    checks, envelopes = evaluate_checks(sc, res) if len(res.time) else ([], {})
    if res.status != "ok":
        status = "fmu_error"
    elif all(c["passed"] for c in checks):
        status = "ok"
    else:
        status = "check_failed"
    ex = sc.experiment
    sim_time = (res.time[-1] - ex.start_time) if len(res.time) else 0.0
    metrics = _output.metrics(res)
    metrics.update({
        "wall_time_s": wall,
        "init_time_s": res.init_time,
        "loop_time_s": res.loop_time,
        "real_time_factor": sim_time / wall if wall > 0 else None,  # simulated s per wall s
        "us_per_step": 1e6 * res.loop_time / res.steps if res.steps else None,
    })
    summary = {
        "scenario": path.name,
        "status": status,
        "error": res.error,
        "experiment": {
            "start_time": ex.start_time, "stop_time": ex.stop_time, "step_size": ex.step_size,
            "algorithm": ex.algorithm, "order": res.order, "steps": ex.n_steps, "steps_done": res.steps,
            "time_reached": float(res.time[-1]) if len(res.time) else None,
        },
        "fmus": {n: {"source": f.source, "file": f.path.name, "step_multiple": f.step_multiple}
                 for n, f in sc.fmus.items()},
        "checks": checks,
        "metrics": metrics,
        "files": [],
    }
    if res.status != "ok" and res.messages:
        summary["fmu_log"] = res.messages[-20:]
    files = []
    try:
        if sc.output.csv:
            _output.write_csv(outdir / "results.csv", res)
            files.append("results.csv")
        if sc.output.plot and len(res.time) > 1:
            files += _output.plot(outdir, res, checks, envelopes)
        summary["files"] = files + ["summary.json"]
        _output.write_summary(outdir / "summary.json", summary)
    except OSError as e:
        raise ScenarioError(f"{path.name}: [output] directory: cannot write to {outdir} ({e.strerror})") from None
    summary["output_directory"] = str(outdir)
    return summary


def main(argv: list[str] | None = None) -> int:
    """The CLI; returns the exit code."""
    parser = argparse.ArgumentParser(
        prog="python -m cosim.run",
        description="Run an FMI 2.0 co-simulation scenario (TOML).",
        epilog="exit codes: 0 ok, 1 a check failed, 2 bad scenario, 3 FMU failure",
    )
    parser.add_argument("scenario", help="scenario file (.toml)")
    parser.add_argument("-o", "--output", metavar="DIR", help="output directory (overrides [output] directory)")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress bar, no summary line")
    parser.add_argument("--set", dest="sets", metavar="KEY=VALUE", action="append", default=[],
                        help="override a dotted key of the scenario, VALUE in TOML syntax "
                             "(e.g. fmu.plant.parameters.m_L=150)")
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:
        return int(e.code or 0)
    try:
        overrides = dict(parse_override(s) for s in args.sets)
        summary = run_file(args.scenario, output=args.output, quiet=args.quiet, overrides=overrides)
    except ScenarioError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    code = EXIT[summary["status"]]
    if not args.quiet:
        m = summary["metrics"]
        line = [f"{summary['scenario']}: {summary['status']}"]
        for c in summary["checks"]:
            v = c.get("max_violation_mm")
            viol = f"{v:.3f} mm" if v is not None else f"{c.get('max_violation')}"
            line.append(f"{c['name']} {'passed' if c['passed'] else 'FAILED'} (max violation {viol})")
        line.append(f"{m['wall_time_s']:.2f} s wall, real-time factor {m['real_time_factor']:.1f}"
                    if m["real_time_factor"] else f"{m['wall_time_s']:.2f} s wall")
        print("; ".join(line))
        print(f"results in {summary['output_directory']}")
    if summary["error"]:  # an error is not chatter: also under --quiet
        print(f"FMU error: {summary['error']}", file=sys.stderr)
    return code


if __name__ == "__main__":
    sys.exit(main())
