"""benchmarks/memory/checkpoint_memory.py: host memory over repeated checkpoint saves, one
process a variant."""

import json
import os
import subprocess
import sys

from benchmarks.memory.checkpoint_memory import summary

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# Run by path, the script finds the benchmarks package (and this tree's sac_jax) through PYTHONPATH.
ENV = dict(os.environ, PYTHONPATH=ROOT)


def test_the_first_save_step_is_apart_from_the_change_and_spread_after_it():
    row = dict(rss_before_mb=100.0, rss_after_save_mb=[600.0, 700.0, 650.0], save_s=[1.0, 3.0, 2.0])
    assert summary(row) == dict(
        first_save_step_mb=500.0, change_after_first_mb=50.0, spread_after_first_mb=100.0, median_save_s=2.0
    )


def test_a_quick_run_saves_real_checkpoints_and_writes_its_rows(tmp_path):
    script = os.path.join(ROOT, "benchmarks", "memory", "checkpoint_memory.py")
    done = subprocess.run(
        [sys.executable, script, "--quick", "--variants", "library", "device-get", "--out", str(tmp_path)],
        cwd=ROOT,
        env=ENV,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    (path,) = tmp_path.glob("checkpoint_memory-*-quick.json")
    rows = json.loads(path.read_text())["rows"]
    assert [row["variant"] for row in rows] == ["library", "device-get"]
    for row in rows:
        assert len(row["rss_after_save_mb"]) == row["saves"] == 3
        assert row["carry_mb"] > 20  # the quick carry: 20,000 rows of 64 floats and the agent's 25 MB
    # Writing checkpoints takes time; copying to the host and dropping takes next to none on a CPU.
    assert rows[0]["median_save_s"] > rows[1]["median_save_s"]


def test_bad_sizes_are_refused_in_one_line():
    script = os.path.join(ROOT, "benchmarks", "memory", "checkpoint_memory.py")
    done = subprocess.run([sys.executable, script, "--saves", "1"], capture_output=True, text=True, env=ENV)
    assert done.returncode == 2
    assert "--saves 2 or more" in done.stderr and "Traceback" not in done.stderr
