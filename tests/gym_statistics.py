"""Episode statistics of a project task and its Gymnasium v5 original under the same fixed policies.

    python tests/gym_statistics.py ant --episodes 32
    python tests/gym_statistics.py ant --episodes 32 --policy runs/ant-20261213-101500

Where contacts make trajectories diverge step by step (Ant, Humanoid), the distributions must still
agree: this runs full episodes (1,000-step limit) of a uniform random policy and of an open-loop
sinusoidal gait in both engines, from each engine's own reset noise, and prints per policy the mean
and standard error of episode return and length and the fraction of episodes that terminated.
With `--policy RUN_DIR` it also runs the run's trained deterministic policy (its latest checkpoint)
in both engines: the closed-loop test that long, healthy episodes mean the same in each.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from gym_parity import GYM_IDS  # noqa: E402

EPISODE_LENGTH = 1000


def gait(t: np.ndarray, action_size: int) -> np.ndarray:
    """An open-loop gait: joint j follows sin(2 pi t / 20 + j pi / 2), in [-1, 1] units."""
    phase = np.arange(action_size) * np.pi / 2
    return np.sin(2 * np.pi * t[..., None] / 20 + phase)


def summarize(returns, lengths, terminated) -> dict:
    returns, lengths = np.asarray(returns, float), np.asarray(lengths, float)
    n = len(returns)
    return dict(
        episodes=n,
        return_mean=float(returns.mean()),
        return_se=float(returns.std(ddof=1) / np.sqrt(n)),
        length_mean=float(lengths.mean()),
        length_se=float(lengths.std(ddof=1) / np.sqrt(n)),
        terminated_fraction=float(np.mean(terminated)),
    )


def gymnasium_episodes(task: str, policy, episodes: int, seed: int) -> dict:
    """`policy` is "random", "gait" or a trained `sac_jax.policy.Policy` (actions in the control range)."""
    import gymnasium as gym

    env = gym.make(GYM_IDS[task]).unwrapped
    low, high = env.action_space.low, env.action_space.high
    rng = np.random.default_rng(seed)
    returns, lengths, terminated = [], [], []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        total, done = 0.0, False
        for t in range(EPISODE_LENGTH):
            if not isinstance(policy, str):
                action = np.asarray(policy(np.asarray(obs, np.float32)), np.float64)
            else:
                unit = rng.uniform(-1, 1, low.shape) if policy == "random" else gait(np.array(t), low.size)
                action = low + (unit + 1) / 2 * (high - low)
            obs, reward, done, _, _ = env.step(action)
            total += reward
            if done:
                break
        returns.append(total)
        lengths.append(t + 1)
        terminated.append(done)
    return summarize(returns, lengths, terminated)


def mjx_episodes(task: str, policy, episodes: int, seed: int) -> dict:
    import jax
    import jax.numpy as jnp

    import envs
    from envs import wrappers

    trained = not isinstance(policy, str)
    # A trained policy already acts in the control range; the fixed policies act in [-1, 1].
    base = envs.make(task) if trained else wrappers.ActionRescale(envs.make(task))
    env = wrappers.TimeLimit(base, EPISODE_LENGTH)

    @jax.jit
    def run(key):
        key_reset, key_actions = jax.random.split(key)
        state = jax.vmap(env.reset)(jax.random.split(key_reset, episodes))

        def body(carry, xs):
            state, alive, total, length = carry
            t, key = xs
            if trained:
                action = policy(state.obs)
            elif policy == "random":
                action = jax.random.uniform(key, (episodes, env.action_size), minval=-1.0, maxval=1.0)
            else:
                phase = jnp.arange(env.action_size) * jnp.pi / 2
                action = jnp.broadcast_to(jnp.sin(2 * jnp.pi * t / 20 + phase), (episodes, env.action_size))
            state = jax.vmap(env.step)(state, action)
            total = total + jnp.where(alive, state.reward, 0.0)
            length = length + alive
            terminated = alive & (state.done > 0) & (state.info["truncation"] == 0)
            alive = alive & (state.done == 0)
            return (state, alive, total, length), terminated

        init = (state, jnp.ones(episodes, bool), jnp.zeros(episodes), jnp.zeros(episodes, jnp.int32))
        xs = (jnp.arange(EPISODE_LENGTH, dtype=jnp.float32), jax.random.split(key_actions, EPISODE_LENGTH))
        (_, _, total, length), terminated = jax.lax.scan(body, init, xs)
        return total, length, jnp.any(terminated, axis=0)

    total, length, terminated = jax.device_get(run(jax.random.PRNGKey(seed)))
    return summarize(total, length, terminated)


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
        from sac_jax.policy import load_policy

        trained = load_policy(args.policy)
        if trained.config.env != args.task or trained.config.time_feature:
            parser.error(
                f"--policy {args.policy} was trained on {trained.config.env!r}"
                f"{' with the time feature' if trained.config.time_feature else ''}; "
                f"give a run of {args.task!r} without --time-feature"
            )
        policies["trained"] = trained
        extra = dict(policy_run=args.policy, policy_env_steps=trained.env_steps)
    report = {
        name: dict(
            gymnasium=gymnasium_episodes(args.task, policy, args.episodes, args.seed),
            mjx=mjx_episodes(args.task, policy, args.episodes, args.seed),
        )
        for name, policy in policies.items()
    }
    print(json.dumps(dict(task=args.task, **extra, **report)))


if __name__ == "__main__":
    main()
