"""The benchmarks refuse bad flags before anything compiles or runs: exit 2, argparse's usage and
one error line naming the flag, no traceback, nothing written."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

CASES = [
    ("perf/throughput.py", ["--precisions", "foo"], "argument --precisions: invalid choice: 'foo'"),
    ("perf/throughput.py", ["--brax-steps", "-5"], "--brax-steps is -5; give 1 or more"),
    ("perf/throughput.py", ["--seeds", "2", "0"], "--seeds 2 0: every seed count is 1 or more"),
    ("perf/throughput.py", ["--brax-steps", "2.5e-1"], "--brax-steps: '2.5e-1' is not a whole number"),
    ("perf/throughput.py", ["--guard-env", "nope"], "unknown environment 'nope'"),
    ("perf/env_throughput.py", ["--tasks", "ant", "nope"], "unknown environment 'nope'"),
    ("perf/env_throughput.py", ["--option", "iterations"], "--option 'iterations' is not NAME=VALUE"),
    ("perf/env_throughput.py", ["--batches", "1024", "0"], "--batches 1024 0: give one or more positive"),
    ("perf/variant_cost.py", ["--env", "nope"], "--env: unknown environment 'nope'"),
    ("perf/variant_cost.py", ["--updates", "0"], "--updates is 0; give 1 or more"),
]


@pytest.mark.parametrize("script, argv, message", CASES, ids=[f"{s}:{a[0]}" for s, a, _ in CASES])
def test_a_bad_flag_is_refused_before_anything_runs(script, argv, message, tmp_path):
    out = tmp_path / "results"
    result = subprocess.run(
        [sys.executable, os.path.join(ROOT, "benchmarks", script), *argv, "--out", str(out)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=dict(os.environ, PYTHONPATH=ROOT),
        timeout=300,
    )
    errors = [line for line in result.stderr.splitlines() if ": error: " in line]
    assert result.returncode == 2 and "Traceback" not in result.stderr, result.stderr
    assert len(errors) == 1 and message in errors[0], result.stderr
    assert not out.exists()
