"""Export a trained policy for NumPy alone: `python -m sac_jax.tools.export RUN_DIR POLICY.npz`.

`export_policy(run_dir, path)` writes one seed's actor (the layers that give the Gaussian's mean)
and observation normaliser, the action range and the time-feature horizon as a `.npz`;
`sac_jax/tools/numpy_policy.py`, which imports only NumPy, runs it in any Gymnasium loop.
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

from sac_jax.tools.numpy_policy import FORMAT
from sac_jax.validation import ConfigError


def policy_arrays(state, sac, action_low, action_high) -> dict[str, np.ndarray]:
    """The arrays of the file: `state` a SACState of one agent, `sac` its SACConfig."""
    from sac_jax.core import normalizer

    dense = state.actor_params["params"]["MLP_0"]
    layers = [dense[f"Dense_{i}"] for i in range(len(dense))]
    action_size = np.asarray(action_low).shape[-1]
    arrays = {}
    for i, layer in enumerate(layers):
        kernel, bias = np.asarray(layer["kernel"], np.float32), np.asarray(layer["bias"], np.float32)
        if i == len(layers) - 1:  # the actor's head gives (mean, log_std); the mean alone acts
            kernel, bias = kernel[:, :action_size], bias[:action_size]
        arrays[f"kernel_{i}"], arrays[f"bias_{i}"] = kernel, bias
    stats = state.obs_stats
    input_size = layers[0]["kernel"].shape[0]
    if sac.normalize_observations and float(stats.count) > 0:
        mean, std = np.asarray(stats.mean, np.float32), np.asarray(normalizer.std(stats), np.float32)
        clip = np.inf if sac.obs_clip is None else sac.obs_clip
    else:  # the identity: agent.normalize passes observations through
        mean, std, clip = np.zeros(input_size, np.float32), np.ones(input_size, np.float32), np.inf
    return dict(
        arrays,
        format=np.array(FORMAT),
        activation=np.array(sac.activation),
        layers=np.array(len(layers)),
        obs_mean=mean,
        obs_std=std,
        obs_clip=np.array(clip, np.float32),
        action_low=np.asarray(action_low, np.float32),
        action_high=np.asarray(action_high, np.float32),
    )


def check_new_policy_path(path: str) -> None:
    """ConfigError unless `path` names a new .npz file."""
    if not path.endswith(".npz"):
        raise ConfigError(f"{path}: the exported policy is a .npz file; give a path ending in .npz")
    if os.path.exists(path):
        raise ConfigError(f"{path} already exists; choose a new path")


def write_policy(path: str, state, config, env_steps: int, seed: int) -> str:
    """Writes `state` (a SACState of one agent of a run of `config`, trained for `env_steps` env
    steps from `seed`) to `path`, a new `.npz` file (ConfigError if it exists); returns `path`."""
    import envs
    from envs import wrappers

    check_new_policy_path(path)
    low, high = wrappers.action_bounds(envs.make(config.env))
    arrays = policy_arrays(state, config.sac, low, high)
    arrays.update(
        time_feature_horizon=np.array(config.episode_length if config.time_feature else 0),
        env=np.array(config.env),
        env_steps=np.array(env_steps),
        seed=np.array(seed),
    )
    directory = os.path.dirname(os.path.abspath(path))
    try:
        os.makedirs(directory, exist_ok=True)
        f = open(path, "xb")  # exclusive: a file that appeared meanwhile is kept
    except OSError as e:
        raise ConfigError(f"cannot write {path} ({e.strerror}); choose another path") from None
    try:
        with f:
            np.savez(f, **arrays)
    except BaseException:
        os.remove(path)  # no half-written policy left behind
        raise
    return path


def export_policy(run_dir: str, path: str, seed_index: int = 0, checkpoint: int | None = None) -> str:
    """Writes the policy of seed `seed_index` at checkpoint `checkpoint` (env steps; default the
    latest) to `path`, a new `.npz` file (ConfigError if it exists); returns `path`."""
    from sac_jax.tools.policy import load_policy

    check_new_policy_path(path)
    policy = load_policy(run_dir, seed_index, checkpoint)
    return write_policy(path, policy.state, policy.config, policy.env_steps, policy.seed)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m sac_jax.tools.export", description=__doc__)
    parser.add_argument("run_dir")
    parser.add_argument("path", help="the .npz file to write (must not exist)")
    parser.add_argument("--checkpoint", type=int, help="env steps of the checkpoint (default: latest)")
    parser.add_argument("--seed-index", type=int, default=0, help="which of the run's seeds")
    args = parser.parse_args(argv)
    try:
        path = export_policy(args.run_dir, args.path, args.seed_index, args.checkpoint)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
    print(f"policy written: {path}; run it with NumPy alone: sac_jax/tools/numpy_policy.py")


if __name__ == "__main__":
    main()
