"""train.py's persistent compilation cache: where it goes, how it is turned off, and that a bad
directory only costs a warning."""

import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# Enables the cache as train.py does, compiles one small program, prints the directory.
SCRIPT = """
import jax, jax.numpy as jnp
from sac_jax.run import compile_cache
print(compile_cache.enable())
jax.jit(lambda x: jnp.sin(x) * 2)(jnp.ones(3)).block_until_ready()
"""


def enable(**env_vars):
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_COMPILATION_CACHE")}
    env.update(JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0", PYTHONPATH=ROOT, **env_vars)
    command = [sys.executable, "-c", SCRIPT]
    result = subprocess.run(command, capture_output=True, text=True, env=env, timeout=120)
    assert result.returncode == 0, result.stderr
    return result.stdout.strip().splitlines()[-1], result.stderr


def test_the_default_directory_is_under_the_user_cache_and_gets_the_compiled_program(tmp_path):
    path, _ = enable(XDG_CACHE_HOME=str(tmp_path), SAC_JAX_CACHE_DIR="")
    assert path == str(tmp_path / "sac-jax" / "xla")
    assert os.listdir(path), "the compiled program was not written to the cache"


def test_sac_jax_cache_dir_chooses_the_directory_and_off_disables_it(tmp_path):
    chosen = tmp_path / "mine"
    path, _ = enable(SAC_JAX_CACHE_DIR=str(chosen), XDG_CACHE_HOME=str(tmp_path / "unused"))
    assert path == str(chosen) and os.listdir(chosen)
    path, _ = enable(SAC_JAX_CACHE_DIR="off", XDG_CACHE_HOME=str(tmp_path / "unused"))
    assert path == "None" and not (tmp_path / "unused").exists()


def test_jax_own_variable_wins(tmp_path):
    jax_dir, ours = str(tmp_path / "jax"), str(tmp_path / "ours")
    path, _ = enable(JAX_COMPILATION_CACHE_DIR=jax_dir, SAC_JAX_CACHE_DIR=ours)
    assert path == str(tmp_path / "jax") and not (tmp_path / "ours").exists()


def test_an_unusable_directory_warns_on_one_line_and_the_program_still_runs(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    path, stderr = enable(SAC_JAX_CACHE_DIR=str(blocker / "xla"))
    assert path == "None"
    warnings = [line for line in stderr.splitlines() if line.startswith("warning: compilation cache off")]
    assert len(warnings) == 1 and "SAC_JAX_CACHE_DIR" in warnings[0]
    assert blocker.read_text() == "not a directory"


def test_a_read_only_directory_warns_and_the_program_still_runs(tmp_path):
    if os.geteuid() == 0:
        import pytest

        pytest.skip("root can write to a read-only directory")
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        path, stderr = enable(SAC_JAX_CACHE_DIR=str(locked))
    finally:
        locked.chmod(0o700)
    assert path == "None" and "not writable" in stderr


def test_train_py_keeps_the_warning_back_until_a_run_compiles(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    script = (
        "from sac_jax.run import compile_cache\n"
        "print(compile_cache.enable(defer_warning=True))\n"
        "print(compile_cache.deferred_warning())\n"
        "print(compile_cache.deferred_warning())\n"
    )
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_COMPILATION_CACHE")}
    env.update(PYTHONPATH=ROOT, SAC_JAX_CACHE_DIR=str(blocker / "xla"))
    result = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=120
    )
    assert result.returncode == 0 and "compilation cache" not in result.stderr, result.stderr
    returned, warning, again = result.stdout.strip().splitlines()
    assert returned == "None" and warning.startswith("compilation cache off") and again == "None"
