"""Episode statistics of a project task and its Gymnasium v5 original under the same fixed policies.

    python benchmarks/physics/gym_statistics.py ant --episodes 32
    python benchmarks/physics/gym_statistics.py ant --episodes 32 --policy runs/ant-20261213-101500

Where contacts make trajectories diverge step by step (Ant, Humanoid), the distributions must still
agree: this runs full episodes (1,000-step limit) of a uniform random policy and of an open-loop
sinusoidal gait in both engines, from each engine's own reset noise, and prints per policy the mean
and standard error of episode return and length and the fraction of episodes that terminated.
With `--policy RUN_DIR` it also runs the run's trained deterministic policy (its latest checkpoint)
in both engines: the closed-loop test that long, healthy episodes mean the same in each (for users:
`python -m sac_jax.tools.evaluate RUN_DIR`). The episodes themselves run in `sac_jax.tools.engines`.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from envs.originals import GYMNASIUM_IDS as GYM_IDS
from sac_jax.tools.engines import gymnasium_episodes, mjx_episodes, policy_acts

EPISODE_LENGTH = 1000


def gait(t: np.ndarray, action_size: int) -> np.ndarray:
    """An open-loop gait: joint j follows sin(2 pi t / 20 + j pi / 2), in [-1, 1] units."""
    phase = np.arange(action_size) * np.pi / 2
    return np.sin(2 * np.pi * t[..., None] / 20 + phase)


def act_of(task: str, policy, seed: int):
    """The uniform random ("random") or open-loop gait ("gait") policy, or a trained
    `sac_jax.tools.policy.Policy`, as an act of sac_jax.tools.engines, in the task's control range."""
    if not isinstance(policy, str):
        return policy_acts(policy)
    import envs
    from envs import wrappers

    low, high = wrappers.action_bounds(envs.make(task))
    rng = np.random.default_rng(seed)

    def act(obs, t):
        shape = obs.shape[:-1] + low.shape
        if policy == "random":
            unit = rng.uniform(-1, 1, shape)
        else:
            unit = np.broadcast_to(gait(np.array(t), low.size), shape)
        return low + (unit + 1) / 2 * (high - low)

    return act


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("task", choices=sorted(GYM_IDS))
    parser.add_argument("--episodes", type=int, default=32)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--policy", metavar="RUN_DIR", help="also run this run's trained policy")
    parser.add_argument("--only-trained", action="store_true", help="skip the random and gait policies")
    args = parser.parse_args()
    policies: dict = {} if args.only_trained else {"random": "random", "gait": "gait"}
    extra = {}
    if args.policy:
        from sac_jax.tools.policy import load_policy

        policy = load_policy(args.policy)
        if policy.config.env != args.task:
            parser.error(f"--policy {args.policy} trained {policy.config.env!r}; give a run of {args.task!r}")
        policies["trained"] = policy
        extra = dict(policy_run=args.policy, policy_env_steps=policy.env_steps)
    report = {}
    for name, policy in policies.items():
        # An act per engine: each draws its own random actions.
        gymnasium_act, mjx_act = (act_of(args.task, policy, args.seed) for _ in range(2))
        report[name] = dict(
            gymnasium=gymnasium_episodes(args.task, gymnasium_act, args.episodes, args.seed, EPISODE_LENGTH),
            mjx=mjx_episodes(args.task, mjx_act, args.episodes, args.seed, EPISODE_LENGTH),
        )
    print(json.dumps(dict(task=args.task, **extra, **report)))


if __name__ == "__main__":
    main()
