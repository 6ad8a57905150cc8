"""A persistent XLA compilation cache for the CLI, so that running the same program again (a second
run with the same shapes, or `--resume`) loads its compiled code instead of compiling it: for the MJX
Ant on a GPU that compile takes minutes.

Where it lives, first match wins:
  * JAX_COMPILATION_CACHE_DIR (JAX's own variable; JAX has already read it),
  * SAC_JAX_CACHE_DIR (`off` turns the cache off),
  * $XDG_CACHE_HOME/sac-jax/xla, else ~/.cache/sac-jax/xla.

The cache only saves time: a directory that cannot be created prints one warning and the run goes
on without it. train.py defers that warning until a run is about to compile (`deferred_warning`),
so that a command refused for a mistake says that mistake alone.
"""

from __future__ import annotations

import os
import sys

import jax

OFF = "off"


def default_dir() -> str:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "sac-jax", "xla")


_deferred: list[str] = []


def deferred_warning() -> str | None:
    """The warning `enable(defer_warning=True)` kept back, once; None if there is none."""
    return _deferred.pop() if _deferred else None


def _unusable(path: str) -> str | None:
    """Why JAX could not write its cache at `path`, or None. JAX makes the directory itself when it
    first writes there, so that a command that compiles nothing leaves none behind."""
    existing = os.path.abspath(path)
    while not os.path.lexists(existing):
        existing = os.path.dirname(existing)
    if not os.path.isdir(existing):
        return f"cannot create it: {existing} is not a directory"
    if not os.access(existing, os.W_OK | os.X_OK):
        return f"{existing} is not writable"
    return None


def enable(defer_warning: bool = False) -> str | None:
    """Turns the cache on and returns its directory, or None when it is off or unusable."""
    current = jax.config.jax_compilation_cache_dir
    if current:
        return current
    path = os.environ.get("SAC_JAX_CACHE_DIR") or default_dir()
    if path.lower() == OFF:
        return None
    problem = _unusable(path)
    if problem:
        message = (
            f"compilation cache off: {path}: {problem}; "
            f"set SAC_JAX_CACHE_DIR to a writable directory, or to {OFF}"
        )
        if defer_warning:
            _deferred[:] = [message]
        else:
            print(f"warning: {message}", file=sys.stderr)
        return None
    jax.config.update("jax_compilation_cache_dir", path)
    if "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS" not in os.environ:
        # Small programs recompile faster than they load; the training chunk is what matters.
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 2.0)
    return path
