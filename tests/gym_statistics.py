"""Episode statistics of a project task and its Gymnasium v5 original under the same fixed policies.

    python tests/gym_statistics.py ant --episodes 32

Where contacts make trajectories diverge step by step (Ant, Humanoid), the distributions must still
agree: this runs full episodes (1,000-step limit) of a uniform random policy and of an open-loop
sinusoidal gait in both engines, from each engine's own reset noise, and prints per policy the mean
and standard error of episode return and length and the fraction of episodes that terminated.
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


def gymnasium_episodes(task: str, policy: str, episodes: int, seed: int) -> dict:
    import gymnasium as gym

    env = gym.make(GYM_IDS[task]).unwrapped
    low, high = env.action_space.low, env.action_space.high
    rng = np.random.default_rng(seed)
    returns, lengths, terminated = [], [], []
    for episode in range(episodes):
        env.reset(seed=seed + episode)
        total, done = 0.0, False
        for t in range(EPISODE_LENGTH):
            unit = rng.uniform(-1, 1, low.shape) if policy == "random" else gait(np.array(t), low.size)
            _, reward, done, _, _ = env.step(low + (unit + 1) / 2 * (high - low))
            total += reward
            if done:
                break
        returns.append(total)
        lengths.append(t + 1)
        terminated.append(done)
    return summarize(returns, lengths, terminated)


def mjx_episodes(task: str, policy: str, episodes: int, seed: int) -> dict:
    import jax
    import jax.numpy as jnp

    import envs
    from envs import wrappers

    env = wrappers.TimeLimit(wrappers.ActionRescale(envs.make(task)), EPISODE_LENGTH)

    @jax.jit
    def run(key):
        key_reset, key_actions = jax.random.split(key)
        state = jax.vmap(env.reset)(jax.random.split(key_reset, episodes))

        def body(carry, xs):
            state, alive, total, length = carry
            t, key = xs
            if policy == "random":
                unit = jax.random.uniform(key, (episodes, env.action_size), minval=-1.0, maxval=1.0)
            else:
                phase = jnp.arange(env.action_size) * jnp.pi / 2
                unit = jnp.broadcast_to(jnp.sin(2 * jnp.pi * t / 20 + phase), (episodes, env.action_size))
            state = jax.vmap(env.step)(state, unit)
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
    args = parser.parse_args()
    report = {
        policy: dict(
            gymnasium=gymnasium_episodes(args.task, policy, args.episodes, args.seed),
            mjx=mjx_episodes(args.task, policy, args.episodes, args.seed),
        )
        for policy in ("random", "gait")
    }
    print(json.dumps(dict(task=args.task, **report)))


if __name__ == "__main__":
    main()
