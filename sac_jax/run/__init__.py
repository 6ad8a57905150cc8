"""The host side of a run: its session (start, resume, load_run: sac_jax/run/session.py), the
chunk driver between compiled chunks (driver.py) with its two evaluation strategies
(evaluation.py), and what they write: logs, checkpoints, config.json, plots.

    from sac_jax import run
    result = run.start(config)            # a new run directory
    result = run.resume("runs/ant-...")   # from its last complete checkpoint

The session's names are loaded on first use, so that importing one of the driver's helpers
(checkpoint, logger, plotting, ...) does not import the environments.
"""

from __future__ import annotations

import importlib

_NAMES = {
    "start": "session",
    "resume": "session",
    "load_run": "session",
    "LoadedRun": "session",
    "default_run_dir": "session",
    "RunResult": "driver",
    "DivergedError": "driver",
    "Interrupted": "driver",
    "resume_command": "driver",
}

__all__ = sorted(_NAMES)


def __getattr__(name: str):
    if name in _NAMES:
        value = globals()[name] = getattr(importlib.import_module(f"sac_jax.run.{_NAMES[name]}"), name)
        return value
    raise AttributeError(f"module 'sac_jax.run' has no attribute {name!r}")
