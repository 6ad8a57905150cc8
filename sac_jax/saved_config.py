"""A run directory's config.json read back, and compared with the config its checkpoints hold.

Used by a resume (run.py) and by reading a trained policy (policy.py), which needs none of run.py's
driver, logger or progress bar."""

from __future__ import annotations

import json
import os

from sac_jax.config import TrainConfig, from_dict, to_dict
from sac_jax.validation import ConfigError

# Fields that a resumed run may change: they set where the run ends, or on how many devices it
# runs (a checkpoint is stored in its device-independent form; see `run.load_run`).
RESUMABLE_CHANGES = ("total_steps", "devices")


def load_config(run_dir: str, label: str = "--resume") -> TrainConfig:
    """The config.json of a run directory, with one-line errors for a missing or damaged one, each
    beginning with `label` and the directory (the flag or argument that named it)."""
    if not os.path.isdir(run_dir):
        raise ConfigError(f"{label} {run_dir}: no such directory; pass the directory of an earlier run")
    path = os.path.join(run_dir, "config.json")
    try:
        with open(path) as f:
            data = json.load(f)
        return from_dict(data)
    except FileNotFoundError:
        raise ConfigError(
            f"{label} {run_dir}: no config.json there; it is not a sac-jax run directory"
        ) from None
    except (json.JSONDecodeError, UnicodeDecodeError):
        raise ConfigError(
            f"{label} {run_dir}: config.json is not valid JSON; restore it from a backup"
        ) from None
    except (TypeError, AttributeError) as e:
        raise ConfigError(f"{label} {run_dir}: config.json does not match this sac-jax ({e})") from None


def with_defaults(saved: dict) -> dict:
    """A checkpoint's config with fields added to sac-jax since it was written set to their
    defaults (each new field's default is the behaviour from before it existed)."""
    try:
        return json.loads(json.dumps(to_dict(from_dict(saved))))
    except TypeError:  # a field this version does not know: leave it to be reported as a difference
        return saved


def config_differences(saved: dict, current: dict, prefix: str = "") -> list[str]:
    """What differs between a checkpoint's config and config.json, one line per field, leaving
    out the fields a resumed run may change."""
    out = []
    for name in sorted(set(saved) | set(current)):
        a, b = saved.get(name), current.get(name)
        if isinstance(a, dict) and isinstance(b, dict):
            out += config_differences(a, b, prefix + name + ".")
        elif a != b and name not in RESUMABLE_CHANGES and name != "output_dir":
            out.append(f"{prefix}{name} is {a!r} in the checkpoint, {b!r} in config.json")
    return out
