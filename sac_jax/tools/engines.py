"""Episodes of one policy on Gymnasium's original task (MuJoCo C) and on the project's MJX port.

Each engine starts its episodes from its own reset noise (the same distribution) and runs them to a
termination or the time limit, through Gymnasium's interface on both sides: `gymnasium.make` of the
`<Task>-v5` (or Ant-v4) one episode at a time, and the MJX task as a vector env (`envs.as_gymnasium`)
stepping every episode at once. `summarize` reduces either side's episodes to the same statistics.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable

import numpy as np

# Observations (..., obs_size) float32 and the episodes' step index t -> actions (..., action_size)
# in the control range: one observation for Gymnasium, a batch of every episode for MJX.
Act = Callable[[np.ndarray, int], np.ndarray]

ENGINES = {"gymnasium": "Gymnasium (MuJoCo C)", "mjx": "project (MJX)"}


def summarize(returns, lengths, terminated, causes=None) -> dict:
    """Mean, standard error (None for one episode), min and max of the returns and lengths, the
    fraction of episodes that terminated (rather than reaching the time limit), how many ended by
    each cause (`causes`: per episode, envs.originals.termination_cause's label where it
    terminated), and the episodes."""
    returns, lengths = np.asarray(returns, np.float64), np.asarray(lengths, np.int64)
    terminated = np.asarray(terminated, bool)
    n = len(returns)
    ended_by = Counter(c or "unknown" for c, t in zip(causes or [None] * n, terminated, strict=True) if t)

    def se(x):
        return float(x.std(ddof=1) / np.sqrt(n)) if n > 1 else None

    return dict(
        episodes=n,
        return_mean=float(returns.mean()),
        return_se=se(returns),
        return_min=float(returns.min()),
        return_max=float(returns.max()),
        length_mean=float(lengths.mean()),
        length_se=se(lengths.astype(np.float64)),
        length_min=int(lengths.min()),
        length_max=int(lengths.max()),
        terminated_fraction=float(terminated.mean()),
        terminations=dict(sorted(ended_by.items(), key=lambda item: (-item[1], item[0]))),
        returns=returns.tolist(),
        lengths=lengths.tolist(),
        terminated=terminated.tolist(),
    )


def gymnasium_episodes(task: str, act: Act, episodes: int, seed: int, episode_length: int) -> dict:
    """`episodes` episodes of Gymnasium's original of `task`, as `gymnasium.make` builds it (its
    TimeLimit set to `episode_length`), episode i reset with seed `seed + i`."""
    from envs.originals import make_gymnasium, termination_cause

    env = make_gymnasium(task, max_episode_steps=episode_length)
    returns, lengths, terminated, causes = [], [], [], []
    try:
        for episode in range(episodes):
            obs, _ = env.reset(seed=seed + episode)
            total, t, ended = 0.0, 0, False
            while not ended:
                action = np.asarray(act(np.asarray(obs, np.float32), t), np.float64)
                obs, reward, term, trunc, _ = env.step(action)
                total, t, ended = total + float(reward), t + 1, term or trunc
            returns.append(total)
            lengths.append(t)
            terminated.append(bool(term))
            causes.append(termination_cause(task, obs) if term else None)
    finally:
        env.close()
    return summarize(returns, lengths, terminated, causes)


def mjx_episodes(task: str, act: Act, episodes: int, seed: int, episode_length: int) -> dict:
    """`episodes` episodes of the project's MJX task `task`, stepped together as one vector env
    until every one has ended, reset noise drawn from `jax.random.PRNGKey(seed)`."""
    import envs
    from envs.originals import termination_cause

    vector = envs.as_gymnasium(task, episodes, episode_length=episode_length)
    causes: list[str | None] = [None] * episodes
    obs, _ = vector.reset(seed=seed)
    alive = np.ones(episodes, bool)
    returns, lengths, terminated = np.zeros(episodes), np.zeros(episodes, np.int64), np.zeros(episodes, bool)
    t = 0
    while alive.any():
        obs, reward, term, trunc, _ = vector.step(act(obs, t))
        returns += np.where(alive, reward, 0.0)
        lengths += alive
        for i in np.flatnonzero(alive & term):  # NextStep: obs is still the terminal observation
            causes[i] = termination_cause(task, obs[i])
        terminated |= alive & term  # as Gymnasium's TimeLimit: terminating at the limit terminates
        alive &= ~(term | trunc)  # an ended env restarts (NextStep); its new episode is not counted
        t += 1
    vector.close()
    return summarize(returns, lengths, terminated, causes)


def policy_acts(policy) -> Act:
    """A trained `sac_jax.tools.policy.Policy` as an Act. A run trained with the time feature sees
    1 - t / episode_length appended to each observation, as in training."""
    horizon = policy.config.episode_length if policy.config.time_feature else None

    def act(obs, t):
        obs = np.asarray(obs, np.float32)
        if horizon is not None:
            # in float32, as wrappers.TimeFeature computes it
            remaining = np.float32(1.0) - np.float32(t) / np.float32(horizon)
            remaining = np.full(obs.shape[:-1] + (1,), remaining, np.float32)
            obs = np.concatenate([obs, remaining], axis=-1)
        return np.asarray(policy(obs))

    return act
