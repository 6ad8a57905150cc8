"""A run directory's config.json read back, and compared with the config its checkpoints hold.

Used by a resume (session.py) and by reading a trained policy (tools/policy.py), which needs none
of the chunk driver, logger or progress bar."""

from __future__ import annotations

import dataclasses
import json
import os
import types
import typing

from sac_jax.config import TrainConfig, from_dict, to_dict
from sac_jax.validation import ConfigError

# Fields that a resumed run may change: they set where the run ends, or on how many devices it
# runs (a checkpoint is stored in its device-independent form; see `run.load_run`).
RESUMABLE_CHANGES = ("total_steps", "devices")


def load_config(run_dir: str, source: str | None = None) -> TrainConfig:
    """The config.json of a run directory, with one-line errors for a missing or damaged one;
    `source` names the run directory in them (default: `--resume RUN_DIR`)."""
    source = source or f"--resume {run_dir}"
    if not os.path.isdir(run_dir):
        raise ConfigError(f"{source}: no such directory; pass the directory of an earlier run")
    path = os.path.join(run_dir, "config.json")
    try:
        with open(path) as f:
            data = json.load(f)
    except FileNotFoundError:
        raise ConfigError(f"{source}: no config.json there; it is not a sac-jax run directory") from None
    except OSError as e:
        raise ConfigError(f"{source}: config.json cannot be read ({e.strerror}); restore it") from None
    except (json.JSONDecodeError, UnicodeDecodeError):
        raise ConfigError(f"{source}: config.json is not valid JSON; restore it from a backup") from None
    problem = type_problem(data)
    if problem:
        raise ConfigError(f"{source}: config.json's {problem}; correct it or restore it from a backup")
    try:
        return from_dict(data)
    except (TypeError, AttributeError) as e:
        raise ConfigError(f"{source}: config.json does not match this sac-jax ({e})") from None


def type_problem(data, cls: type = TrainConfig, prefix: str = "") -> str | None:
    """What in a config's JSON form has the wrong type for `cls`'s fields, or None. Fields it does
    not know are left to `from_dict`, which names them."""
    if not isinstance(data, dict):
        return f"{prefix.rstrip('.') or 'content'} is {_json_kind(data)}, not an object of fields"
    hints = typing.get_type_hints(cls)
    for field in dataclasses.fields(cls):
        if field.name not in data:
            continue
        value, hint = data[field.name], hints[field.name]
        if dataclasses.is_dataclass(hint):
            nested = type_problem(value, hint, f"{prefix}{field.name}.")
            if nested:
                return nested
        elif not _fits(value, hint):
            return f"{prefix}{field.name} is {json.dumps(value)}, not {_expected(hint)}"
    return None


def _fits(value, hint) -> bool:
    if typing.get_origin(hint) is typing.Literal:  # its value is validation's to check, by name
        return isinstance(value, str)
    if typing.get_origin(hint) in (types.UnionType, typing.Union):
        return any(_fits(value, option) for option in typing.get_args(hint))
    if typing.get_origin(hint) is tuple:
        return isinstance(value, list) and all(_fits(v, typing.get_args(hint)[0]) for v in value)
    if hint is type(None):
        return value is None
    if hint is float:  # JSON writes a whole float such as 1.0 back as 1
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    return isinstance(value, hint)


def _expected(hint) -> str:
    if typing.get_origin(hint) is typing.Literal:
        return "a string"
    if typing.get_origin(hint) in (types.UnionType, typing.Union):
        return " or ".join(_expected(option) for option in typing.get_args(hint))
    if typing.get_origin(hint) is tuple:
        return f"a list of {_expected(typing.get_args(hint)[0]).removeprefix('a ').removeprefix('an ')}s"
    return {int: "an integer", float: "a number", str: "a string", bool: "true or false"}.get(
        hint, "null" if hint is type(None) else hint.__name__
    )


def _json_kind(value) -> str:
    if isinstance(value, list):
        return "a list"
    return "null" if value is None else f"{_expected(type(value))}"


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
