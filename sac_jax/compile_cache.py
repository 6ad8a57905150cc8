"""A persistent XLA compilation cache for the CLI, so that running the same program again (a second
run with the same shapes, or `--resume`) loads its compiled code instead of compiling it: for the MJX
Ant on a GPU that compile takes minutes.

Where it lives, first match wins:
  * JAX_COMPILATION_CACHE_DIR (JAX's own variable; JAX has already read it),
  * SAC_JAX_CACHE_DIR (`off` turns the cache off),
  * $XDG_CACHE_HOME/sac-jax/xla, else ~/.cache/sac-jax/xla.

The cache only saves time: a directory that cannot be created prints one warning and the run goes
on without it.
"""

from __future__ import annotations

import os
import sys

import jax

OFF = "off"


def default_dir() -> str:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "sac-jax", "xla")


def enable() -> str | None:
    """Turns the cache on and returns its directory, or None when it is off or unusable."""
    current = jax.config.jax_compilation_cache_dir
    if current:
        return current
    path = os.environ.get("SAC_JAX_CACHE_DIR") or default_dir()
    if path.lower() == OFF:
        return None
    try:
        os.makedirs(path, exist_ok=True)
        problem = None if os.access(path, os.W_OK) else "not writable"
    except OSError as e:
        problem = f"cannot create it: {e.strerror}"
    if problem:
        print(
            f"warning: compilation cache off: {path}: {problem}; "
            f"set SAC_JAX_CACHE_DIR to a writable directory, or to {OFF}",
            file=sys.stderr,
        )
        return None
    jax.config.update("jax_compilation_cache_dir", path)
    if "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS" not in os.environ:
        # Small programs recompile faster than they load; the training chunk is what matters.
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 2.0)
    return path
