"""Data parallelism over several devices: the update, the trainer, the CLI and checkpoints.

The cases that need several devices run in a fresh process with XLA_FLAGS giving it 4 CPU devices
(tests/multidevice_cases.py); the device count of this process is fixed when JAX starts.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import runs

CASES = os.path.join(runs.ROOT, "tests", "multidevice_cases.py")


def run_case(case: str, *args: str, devices: int = 4, env: dict | None = None, timeout: int = 300) -> dict:
    """Runs one case in a process with `devices` CPU devices; returns what it printed."""
    env = {
        **os.environ,
        "XLA_FLAGS": f"--xla_force_host_platform_device_count={devices}",
        "PYTHONPATH": runs.ROOT,
        **(env or {}),
    }
    done = subprocess.run(
        [sys.executable, CASES, case, *args], capture_output=True, text=True, env=env, timeout=timeout
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])[case]


def test_update_on_four_devices_is_the_update_of_the_global_batch():
    """Both algorithms, three updates: every parameter, Adam moment and metric within rtol 1e-5."""
    losses = run_case("update")
    assert set(losses) == {"twin_q", "value"}
