"""A policy file (POLICY.npz, as `export` and `benchmarks/perf/time_to_return.py` write one) where a
tool takes a run directory: how the tools tell the two apart, and the file read or refused on one
line. NumPy only, so a tool can ask before it imports JAX or MuJoCo."""

from __future__ import annotations

import os
import zipfile

from sac_jax.errors import ConfigError
from sac_jax.tools.numpy_policy import NumpyPolicy


def is_policy_file(source: str) -> bool:
    """Whether a tool's RUN_DIR argument names a policy file rather than a run directory."""
    return source.endswith(".npz")


def beside(path: str, folder: str, extension: str) -> str:
    """Where a tool writes what it makes of the policy file `path` (an evaluation, a video):
    FOLDER/<the file's name><extension>, in the file's own directory."""
    stem = os.path.basename(path).removesuffix(".npz")
    return os.path.join(os.path.dirname(os.path.abspath(path)), folder, stem + extension)


class PolicyFile:
    """The file's forward pass (`policy`, NumPy) and what it says of its training."""

    def __init__(self, path: str):
        try:
            self.policy = NumpyPolicy(path)
            params = self.policy.params
            self.env, self.env_steps, self.seed = (
                str(params["env"]),
                int(params["env_steps"]),
                int(params["seed"]),
            )
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as e:
            reason = e.strerror if isinstance(e, OSError) and e.strerror else str(e).split(". ")[0]
            raise ConfigError(
                f"{path} cannot be read as a policy ({reason}); pass a file that export wrote"
            ) from None
        # The episode length the time feature counts down over; 0 for a policy trained without it.
        self.time_feature_horizon = self.policy.time_feature_horizon


def refuse_run_flags(path: str, **flags) -> None:
    """A run directory's choices (a checkpoint, a seed) given with a policy file: ConfigError."""
    for flag, value in flags.items():
        if value is not None:
            name = "--" + flag.replace("_", "-")
            raise ConfigError(f"{name} picks from a run directory; {path} is one policy already")
