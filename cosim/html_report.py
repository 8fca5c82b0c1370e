"""The HTML reports of a run and of a sweep: one self-contained file each.

``report.html`` of a run (``eha-run``, ``Run.save``) holds, from the top: the outcome
(passed / failed / incomplete / error, or completed for a scenario without checks)
with its reason; each check with its figure and its worst point; the step metrics of
the envelope checks; the signals figures; the scenario (FMUs with their sources,
backends and GUIDs, the parameters that differ from the FMUs' defaults, connections,
signals, events); wall time and phases; the versions needed to reproduce the run.

``report.html`` of a sweep (``eha-sweep``, ``SweepRun.save``): the summary, the worst
runs linked to their own reports where those exist, the sweep's figures, and the table
of runs (sortable: click a column's header).

Both are written from Jinja2 templates (``cosim/templates``) with autoescaping; the
figures are the PNG files of the same folder, embedded as ``data:`` URIs, so a report
opens offline, moved or mailed. The pages load nothing from the network; their one
script sorts tables.
"""
from __future__ import annotations

import base64
import functools
import math
import platform
from pathlib import Path

from .output import atomic_write, display_scale

__all__ = ["OUTCOMES", "outcome", "run_report", "write_run_report", "sweep_report", "write_sweep_report"]

#: The outcome of a run's status: label shown at the top of its report.
OUTCOMES = {"ok": "passed", "check_failed": "failed", "interrupted": "incomplete", "fmu_error": "error"}


@functools.cache
def _template(name: str):
    """A template of ``cosim/templates``, compiled once per process."""
    from jinja2 import Environment, PackageLoader, StrictUndefined

    env = Environment(loader=PackageLoader("cosim", "templates"), autoescape=True, undefined=StrictUndefined,
                      trim_blocks=True, lstrip_blocks=True)
    env.filters["num"] = _num
    return env.get_template(name)


def _num(v, digits: int = 6) -> str:
    """A number for a table cell: ``digits`` significant digits, "-" for None."""
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return f"{v:.{digits}g}" if math.isfinite(v) else str(v)
    return str(v)


def _png(path: Path) -> str | None:
    try:
        data = path.read_bytes()
    except OSError:
        return None
    return "data:image/png;base64," + base64.b64encode(data).decode("ascii")


def _shown(value, unit: str | None, display: dict) -> str:
    """A value with its display unit (``[output] display_units``)."""
    if value is None:
        return "-"
    du, f = display_scale(unit or None, display)
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        value = value * f
    return f"{_num(value)} {du}".strip()


def outcome(summary: dict) -> tuple[str, str]:
    """The outcome of a run and its reason, as the report's first line says them.

    Parameters
    ----------
    summary : dict
        The run's summary (summary.json).

    Returns
    -------
    (str, str)
        The label ("passed", "failed", "incomplete", "error", or "completed" for a
        complete run without checks) and a one-line reason.
    """
    status, checks = summary["status"], summary.get("checks", [])
    display = summary.get("display_units", {})
    if status == "ok":
        if not checks:
            return "completed", "the run reached its stop time; the scenario has no checks"
        return "passed", f"every check passed ({', '.join(c['name'] for c in checks)})"
    if status == "check_failed":
        parts = []
        for c in checks:
            if not c.get("passed"):
                at = c.get("time_of_max_violation")
                parts.append(f"{c['name']}: max violation {_shown(c.get('max_violation'), c.get('unit'), display)} "
                             f"> tolerance {_shown(c.get('tolerance'), c.get('unit'), display)}"
                             + (f" at t = {at:.6g} s" if at is not None else ""))
        return "failed", "; ".join(parts) or "a check failed"
    label = OUTCOMES.get(status, "error")
    reason = summary.get("error") or status
    if label == "incomplete" and checks:
        reason += "; the checks are incomplete"
    return label, reason


def _defaults_differ(cfg) -> list[dict]:
    """Parameters and start values a scenario sets to something else than the FMU's start."""
    starts = {v.name: v.start for v in cfg.model_description.modelVariables}
    rows = []
    for table, values in (("parameters", cfg.parameters), ("start", cfg.start)):
        for name, value in values.items():
            default = starts.get(name)
            var = cfg.variables[name]
            try:
                same = default is not None and float(default) == float(value)
            except (TypeError, ValueError):
                same = str(default) == str(value)
            if not same:
                rows.append({"table": table, "name": name, "value": value, "default": default,
                             "unit": var.unit or ""})
    return rows


def _scenario(sc) -> dict:
    fmus = []
    for name, cfg in sc.fmus.items():
        md = cfg.model_description
        fmus.append({"name": name, "source": cfg.source, "file": cfg.path.name, "backend": cfg.backend or "file",
                     "model": md.modelName, "guid": md.guid, "tool": md.generationTool or "-",
                     "step_multiple": cfg.step_multiple, "changed": _defaults_differ(cfg),
                     "n_set": len(cfg.parameters) + len(cfg.start)})
    connections = [{"src": c.src.key, "src_unit": c.src.unit or "", "dst": c.dst.key, "dst_unit": c.dst.unit or "",
                    "factor": c.factor, "offset": c.offset} for c in sc.connections]
    raw_signals = sc.raw.get("signal", {}) if isinstance(sc.raw, dict) else {}
    signals = [{"name": s.name, "kind": s.kind, "to": ", ".join(v.key for v in s.to) or "-",
                "settings": ", ".join(f"{k} = {v!r}" for k, v in (raw_signals.get(s.name) or {}).items()
                                      if k not in ("kind", "to"))}
               for s in sc.signals.values()]
    events = [{"time": e.time, "set": ", ".join(f"{k} = {v!r}" for k, (_, v) in e.set.items())} for e in sc.events]
    return {"fmus": fmus, "connections": connections, "signals": signals, "events": events}


def _versions(sc) -> list[tuple[str, str]]:
    import fmpy
    import numpy

    rows = [("eha-cosim", _project_version()), ("fmpy", fmpy.__version__), ("numpy", numpy.__version__),
            ("Python", platform.python_version()), ("platform", platform.platform())]
    rows += [(f"{n} ({cfg.path.name})", f"GUID {cfg.model_description.guid}") for n, cfg in sc.fmus.items()]
    return rows


def _checks(summary: dict, outdir: Path, files: list[str]) -> list[dict]:
    display = summary.get("display_units", {})
    out = []
    for i, c in enumerate(summary.get("checks", [])):
        unit = c.get("unit")
        fig = next((f for f in files if f.startswith(f"check_{i + 1}_") and f.endswith(".png")), None)
        worst = "-"
        if c.get("max_violation") == 0:
            worst = f"none: inside the {'envelope' if c['kind'] == 'envelope' else 'bounds'} throughout"
        elif c.get("time_of_max_violation") is not None and c.get("max_violation") is not None:
            worst = (f"{_shown(c['max_violation'], unit, display)} beyond the "
                     f"{'envelope' if c['kind'] == 'envelope' else 'bounds'} at t = {c['time_of_max_violation']:.6g} s")
        rows = [("status", c.get("status")), ("variable", c["variable"]),
                ("tolerance", _shown(c.get("tolerance"), unit, display)),
                ("max violation", _shown(c.get("max_violation"), unit, display)), ("worst point", worst)]
        if c["kind"] == "envelope":
            rows += [("reference", f"signal.{c.get('signal')}"),
                     ("max |error|", _shown(c.get("max_abs_error"), unit, display)),
                     ("final error", _shown(c.get("final_error"), unit, display))]
        else:
            rows += [("min", _shown(c.get("min"), unit, display)), ("max", _shown(c.get("max"), unit, display)),
                     ("checked from", f"t = {c['t_start']:.6g} s" if c.get("t_start") is not None else "the start")]
        steps = [{"time": s["time"], "from": _shown(s["from"], unit, display), "to": _shown(s["to"], unit, display),
                  "overshoot_pct": s.get("overshoot_pct"), "rise_time": s.get("rise_time"),
                  "settling_time": s.get("settling_time"),
                  "steady_state_error": _shown(s.get("steady_state_error"), unit, display)}
                 for s in c.get("steps") or []]
        out.append({"name": c["name"], "kind": c["kind"], "status": c.get("status"), "rows": rows, "steps": steps,
                    "figure": _png(outdir / fig) if fig else None, "figure_name": fig})
    return out


def run_report(sc, summary: dict, outdir) -> str:
    """The HTML report of a run.

    Parameters
    ----------
    sc : cosim.scenario.Scenario
        The scenario run.
    summary : dict
        Its summary (summary.json), ``files`` listing the figures written.
    outdir : str or Path
        The folder holding those figures (they are embedded).

    Returns
    -------
    str
        The page: one self-contained HTML file.
    """
    outdir = Path(outdir)
    files = list(summary.get("files", []))
    label, reason = outcome(summary)
    m = summary.get("metrics", {})
    signals = [{"name": f, "uri": _png(outdir / f)} for f in files if f.startswith("signals") and f.endswith(".png")]
    timing = [("wall time", m.get("wall_time_s"), "s"), ("initialization", m.get("init_time_s"), "s"),
              ("stepping loop", m.get("loop_time_s"), "s"), ("per step", m.get("us_per_step"), "us"),
              ("real-time factor", m.get("real_time_factor"), "")]
    return _template("run_report.html.j2").render(
        title=f"{summary['scenario']}: {label}", summary=summary, label=label, reason=reason,
        experiment=summary["experiment"], checks=_checks(summary, outdir, files),
        signals=[s for s in signals if s["uri"]], scenario=_scenario(sc), timing=timing,
        phases=m.get("phases", {}), versions=_versions(sc),
        plots_off=not sc.output.plot,
    )


def write_run_report(path, sc, summary: dict, outdir) -> None:
    """Write a run's ``report.html`` (atomically; ``run_report``).

    Parameters
    ----------
    path : str or Path
        The file.
    sc : cosim.scenario.Scenario
        The scenario run.
    summary : dict
        Its summary.
    outdir : str or Path
        The folder of its figures.
    """
    text = run_report(sc, summary, outdir)
    atomic_write(Path(path), lambda fh: fh.write(text))


def _sweep_columns(spec, rows: list[dict]) -> list[str]:
    dims = [d.name for d in spec.dimensions]
    named = [c for c in spec.columns if any(c in r for r in rows)]
    return ["index", "run_id", "status", "passed", *dims, *named]


def sweep_report(spec, summary: dict, rows: list[dict], out_dir) -> str:
    """The HTML report of a sweep.

    Parameters
    ----------
    spec : cosim.sweep.spec.SweepSpec
        The sweep.
    summary : dict
        Its summary (summary.json of the sweep).
    rows : list of dict
        The table of runs (``cosim.sweep.report.collect``).
    out_dir : str or Path
        The sweep's results folder (figures, ``runs/<run_id>/report.html``).

    Returns
    -------
    str
        The page: one self-contained HTML file.
    """
    out_dir = Path(out_dir)

    def link(run_id):
        rel = f"runs/{run_id}/report.html"
        return rel if (out_dir / rel).is_file() else None

    if summary["runs"] and summary["passed"] == summary["runs"]:
        label = "passed"
    elif summary.get("interrupted") or summary.get("interrupted_runs") or summary.get("missing"):
        label = "incomplete"
    elif summary["errored"]:
        label = "error"
    else:
        label = "failed"
    reason = (f"{summary['passed']} of {summary['runs']} runs passed, {summary['failed']} failed, "
              f"{summary['errored']} errored, {summary['interrupted_runs']} interrupted, {summary['missing']} missing")
    key = summary.get("worst_by")
    dims = [d.name for d in spec.dimensions]
    worst = [{"run_id": w["run_id"], "status": w["status"], "value": w.get(key), "link": link(w["run_id"]),
              "params": ", ".join(f"{d} = {_num(w.get(d), 4)}" for d in dims)} for w in summary.get("worst", [])]
    columns = _sweep_columns(spec, rows)
    table = [{"cells": [r.get(c) for c in columns], "link": link(r["run_id"]),
              "failed": r.get("passed") != 1} for r in rows]
    figures = [{"name": f, "uri": _png(out_dir / f)} for f in summary.get("figures", [])]
    extremes = [(c, summary["min"].get(c), summary["max"][c]) for c in summary.get("max", {})]
    return _template("sweep_report.html.j2").render(
        title=f"{summary['sweep']}: {label}", summary=summary, spec=spec, label=label, reason=reason,
        worst=worst, worst_by=key, columns=columns, table=table, figures=[f for f in figures if f["uri"]],
        extremes=extremes, errors=summary.get("errors", []),
        versions=[("eha-cosim", _project_version()), ("Python", platform.python_version())],
    )


@functools.cache
def _project_version() -> str:
    from importlib import metadata

    try:
        return metadata.version("eha-cosim")
    except metadata.PackageNotFoundError:
        return "not installed"


def write_sweep_report(path, spec, summary: dict, rows: list[dict], out_dir) -> None:
    """Write a sweep's ``report.html`` (atomically; ``sweep_report``).

    Parameters
    ----------
    path : str or Path
        The file.
    spec : cosim.sweep.spec.SweepSpec
        The sweep.
    summary : dict
        Its summary.
    rows : list of dict
        The table of runs.
    out_dir : str or Path
        The sweep's results folder.
    """
    text = sweep_report(spec, summary, rows, out_dir)
    atomic_write(Path(path), lambda fh: fh.write(text))


# Compiled and looked up on import (about 60 ms with jinja2's import): a sweep's pool
# server imports this module once (cosim.sweep.pool.PRELOAD), and every worker it forks
# writes its reports without importing, compiling or searching the installed packages again.
_template("run_report.html.j2")
_project_version()
