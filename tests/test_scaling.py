"""benchmarks/perf/scaling.py on CPU devices: the rows' sizes follow each mode's rule, and bad counts
are one-line errors. (CPU devices share the host's cores, so the efficiencies mean nothing here.)"""

import json
import os
import subprocess
import sys

import run_helpers as runs

SCRIPT = os.path.join(runs.ROOT, "benchmarks", "perf", "scaling.py")


def scaling(*args: str, devices: int = 2, timeout: int = 300) -> subprocess.CompletedProcess:
    # Run by path, the script finds the benchmarks package (and this tree's sac_jax) through PYTHONPATH.
    env = {
        **os.environ,
        "XLA_FLAGS": f"--xla_force_host_platform_device_count={devices}",
        "PYTHONPATH": runs.ROOT,
    }
    return subprocess.run(
        [sys.executable, SCRIPT, *args], capture_output=True, text=True, env=env, timeout=timeout
    )


def test_weak_rows_scale_the_work_per_device_and_strong_rows_keep_the_global_work(tmp_path):
    done = scaling("--quick", "--counts", "1", "2", "--chunks", "2", "--out", str(tmp_path))
    assert done.returncode == 0, done.stderr[-3000:]
    with open(tmp_path / "scaling-cpu-quick.json") as f:
        result = json.load(f)
    rows = {(r["mode"], r["devices"]): r for r in result["rows"]}
    assert list(rows) == [("weak", 1), ("weak", 2), ("strong", 1), ("strong", 2)]
    per_device = result["meta"]["per_device"]
    for n in (1, 2):
        assert rows["weak", n]["num_envs"] == per_device["num_envs"] * n
        assert rows["weak", n]["batch_size"] == per_device["batch_size"] * n
        assert rows["strong", n]["num_envs"] == per_device["num_envs"] * 2  # the largest count's
        assert rows["strong", n]["batch_size"] == per_device["batch_size"] * 2
    # The strong row of the largest count is the weak row's program, measured once.
    assert rows["strong", 2]["same_program_as"] == "weak"
    assert rows["strong", 2]["env_steps_per_s"] == rows["weak", 2]["env_steps_per_s"]
    for (mode, n), r in rows.items():
        assert r["env_steps_per_s"] > 0 and r["updates_per_s"] > 0
        one = rows[mode, 1]["env_steps_per_s"]
        assert r["efficiency"] == round(r["env_steps_per_s"] / (n * one), 4)
    assert rows["weak", 1]["efficiency"] == 1.0
    assert "interconnect" in result["meta"]
    assert done.stdout.strip().splitlines()[-1].startswith("written to ")


def test_more_devices_than_visible_is_a_one_line_error(tmp_path):
    done = scaling("--quick", "--counts", "1", "4", "--out", str(tmp_path), devices=2, timeout=120)
    assert done.returncode == 2
    assert done.stderr.strip() == "error: --counts 4 exceeds the 2 device(s) JAX sees; pass at most 2"
    assert not os.listdir(tmp_path)
