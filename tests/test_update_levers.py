"""benchmarks/update_levers.py: each variant's process gets the caller's settings plus its own."""

import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "benchmarks"))

from update_levers import VARIANTS, child_env  # noqa: E402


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
