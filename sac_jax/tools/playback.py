"""Deterministic episodes of a policy, and what a video or Brax's viewer of the first one needs."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import envs
from envs import wrappers
from sac_jax.loop import study
from sac_jax.loop.episodes import run_episodes as batched_episodes
from sac_jax.tools import render
from sac_jax.tools.policy import Policy


class Episodes(NamedTuple):
    returns: np.ndarray  # (episodes,)
    lengths: np.ndarray  # (episodes,)
    first_qpos: np.ndarray | None  # (1 + length of episode 0, nq), for the video
    first_states: list | None  # pipeline states of episode 0, for the HTML viewer


def run_episodes(policy: Policy, episodes: int, key: jax.Array, video: bool, html: bool) -> Episodes:
    config = policy.config
    env = envs.make(config.env)
    episode_env = wrappers.TimeLimit(env, config.episode_length)
    if study.program_time_feature(config):  # the observation the agents were trained on
        episode_env = wrappers.TimeFeature(episode_env, config.episode_length)
    qpos_of = render.scene(env)[1] if video else (lambda state: jnp.zeros(()))

    def first(state):
        return jax.tree.map(lambda x: x[0], state.pipeline_state)

    def record(state):  # episode 0's frame of the video and state of the HTML viewer
        return qpos_of(first(state)), first(state) if html else None

    @jax.jit
    def rollout(key):
        result, ((qpos0, state0), (qpos, states)) = batched_episodes(
            episode_env, policy.act, key, episodes, config.episode_length, record
        )
        return result.episode_return, result.episode_length, qpos0, qpos, state0, states

    total, length, qpos0, qpos, state0, states = jax.device_get(rollout(key))
    n = int(length[0])
    first_qpos = np.concatenate([qpos0[None], qpos[:n]]) if video else None
    first_states = None
    if html:
        first_states = [state0] + [jax.tree.map(lambda x, t=t: x[t], states) for t in range(n)]
    return Episodes(np.asarray(total), np.asarray(length), first_qpos, first_states)
