"""A benchmark variant in a process of its own: its settings (XLA flags, allocator variables) take
effect before JAX starts, and a crash or a hang costs that variant alone.

The child prints each result as one line, `prefix` followed by JSON; `run` collects them.
"""

from __future__ import annotations

import json
import os
import subprocess

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def emit(prefix: str, row: dict) -> None:
    """The child's side: one result row on stdout, flushed so a later hang does not lose it."""
    print(prefix + json.dumps(row), flush=True)


def package_env(env: dict) -> dict:
    """`env` with the repository root first on PYTHONPATH, so that a child started as
    `python -m benchmarks.<script>` imports this tree's packages from any working directory."""
    path = env.get("PYTHONPATH")
    return dict(env, PYTHONPATH=ROOT + (os.pathsep + path if path else ""))


def run(command: list[str], env: dict, timeout_s: float, prefix: str) -> tuple[list[dict], str]:
    """The rows the child printed (those before a failure or a timeout included), and an error line
    where it failed or printed none: its exit status or the timeout, with stderr's last line."""
    try:
        done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=timeout_s)
        output, stderr = done.stdout, done.stderr
        error = "" if done.returncode == 0 else f"exit {done.returncode}"
    except subprocess.TimeoutExpired as stopped:
        output = stopped.stdout.decode() if isinstance(stopped.stdout, bytes) else stopped.stdout or ""
        stderr, error = "", f"stopped after {timeout_s} s"
    rows = [json.loads(line[len(prefix) :]) for line in output.splitlines() if line.startswith(prefix)]
    if not error and not rows:
        error = f"exit {done.returncode}"
    if error and not error.startswith("stopped"):
        error += ": " + (stderr.strip().splitlines() or ["no output"])[-1][:200]
    return rows, error
