"""Run risky FMI calls in a child interpreter so a crash cannot take the test run down."""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def run_child(code: str, timeout=120, **env_extra) -> tuple[int, dict | None, str]:
    """Run ``code`` (which prints one JSON line last); return (returncode, result, stderr)."""
    import os

    env = dict(os.environ, **env_extra)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=timeout)
    result = None
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    if lines:
        result = json.loads(lines[-1])
    return proc.returncode, result, proc.stderr + proc.stdout
