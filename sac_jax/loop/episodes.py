"""Batched evaluation episodes: returns and lengths of a policy's episodes, in one `lax.scan`."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State


class EvalResult(NamedTuple):
    episode_return: jax.Array  # (num_agents, eval_episodes)
    episode_length: jax.Array  # (num_agents, eval_episodes)


def run_episodes(
    env: Env,
    policy: Callable[[jax.Array], jax.Array],
    key: jax.Array,
    episodes: int,
    steps: int,
    record: Callable[[State], Any] | None = None,
) -> tuple[EvalResult, Any]:
    """`episodes` episodes of `env` from resets drawn from `key`, each action `policy(obs)` of the
    whole batch, for `steps` steps; an episode's return and length stop counting where it ends.

    With `record`, also (record(reset state), record(state after each step) stacked over the
    steps), e.g. what a video needs; None without it."""
    state = jax.vmap(env.reset)(jax.random.split(key, episodes))

    def step(c, _):
        state, alive, total, length = c
        state = jax.vmap(env.step)(state, policy(state.obs))
        total = total + jnp.where(alive, state.reward, 0.0)
        length = length + alive.astype(jnp.int32)
        alive = alive & (state.done == 0)
        return (state, alive, total, length), record(state) if record else None

    alive = jnp.ones((episodes,), bool)
    zeros = jnp.zeros((episodes,), jnp.float32)
    init = (state, alive, zeros, zeros.astype(jnp.int32))
    (_, _, total, length), recorded = jax.lax.scan(step, init, None, length=steps)
    return EvalResult(total, length), (record(state), recorded) if record else None
