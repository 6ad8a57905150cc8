"""benchmarks/perf/update_levers.py: each variant's process gets the caller's settings plus its own."""

import argparse
import json
import os
import subprocess
import sys

import pytest

from benchmarks.perf.update_levers import VARIANTS, child_env, parse_shape

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BENCHMARKS = os.path.join(ROOT, "benchmarks", "perf")
# Run by path, the script finds the benchmarks package (and this tree's sac_jax) through PYTHONPATH.
ENV = dict(os.environ, PYTHONPATH=ROOT)


def test_a_variants_xla_flag_comes_after_the_callers_so_that_it_wins(monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "--xla_gpu_autotune_level=0")
    monkeypatch.setenv("JAX_DEFAULT_MATMUL_PRECISION", "highest")
    env = child_env(VARIANTS["no-graphs"].env)
    assert env["XLA_FLAGS"] == "--xla_gpu_autotune_level=0 --xla_gpu_enable_command_buffer="
    assert env["JAX_DEFAULT_MATMUL_PRECISION"] == "highest"
    assert child_env(VARIANTS["tf32"].env)["JAX_DEFAULT_MATMUL_PRECISION"] == "tensorfloat32"
    monkeypatch.delenv("XLA_FLAGS")
    assert child_env(VARIANTS["no-graphs"].env)["XLA_FLAGS"] == "--xla_gpu_enable_command_buffer="
    assert "XLA_FLAGS" not in child_env(VARIANTS["baseline"].env)


def test_shapes_are_read_as_batch_x_seeds_and_bad_ones_are_named():
    assert parse_shape("512x8") == (512, 8)
    for bad in ("512", "512x", "ax8", "0x1", "256x0"):
        with pytest.raises(argparse.ArgumentTypeError, match=bad):
            parse_shape(bad)


def test_a_quick_run_measures_only_the_shapes_asked_for(tmp_path):
    script = os.path.join(BENCHMARKS, "update_levers.py")
    done = subprocess.run(
        [sys.executable, script, "--quick", "--variants", "baseline", "--shapes", "32x1"]
        + ["--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=600,
        env=ENV,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    (path,) = tmp_path.glob("update_levers-*.json")
    rows = json.loads(path.read_text())["rows"]
    assert [(row["batch_size"], row["seeds"]) for row in rows] == [(32, 1)]
    assert rows[0]["us_per_update"] > 0
