"""Probe environments whose value functions are known exactly, for testing the learner.

Each has 1-d actions in [-1, 1] and tiny observations; episodes end by termination, never by time.
- ConstantReward: one step, reward 1: Q(s, a) = 1 for every a.
- RewardIsAction: one step, reward = a: the optimal action is +1, Q(s, a) = a.
- TwoStep: reward 0 then 1, then termination: Q(s0, .) = gamma, Q(s1, .) = 1 (with alpha = 0).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State


class _Probe(Env):
    @property
    def action_size(self) -> int:
        return 1

    @property
    def backend(self) -> str:
        return "jax"


class ConstantReward(_Probe):
    @property
    def observation_size(self) -> int:
        return 1

    def reset(self, rng: jax.Array) -> State:
        zero = jnp.zeros((), jnp.float32)
        return State(pipeline_state=zero, obs=jnp.ones((1,)), reward=zero, done=zero)

    def step(self, state: State, action: jax.Array) -> State:
        one = jnp.ones((), jnp.float32)
        return state.replace(reward=one, done=one)


class RewardIsAction(ConstantReward):
    def step(self, state: State, action: jax.Array) -> State:
        return state.replace(reward=action[0], done=jnp.ones((), jnp.float32))


class TwoStep(_Probe):
    """Observation one-hot of the step index (2,)."""

    @property
    def observation_size(self) -> int:
        return 2

    def reset(self, rng: jax.Array) -> State:
        zero = jnp.zeros((), jnp.float32)
        return State(pipeline_state=zero, obs=jnp.array([1.0, 0.0]), reward=zero, done=zero)

    def step(self, state: State, action: jax.Array) -> State:
        t = state.pipeline_state  # 0 at the first step, 1 at the second
        return state.replace(
            pipeline_state=t + 1.0,
            obs=jnp.array([0.0, 1.0]),
            reward=t,
            done=(t >= 1.0).astype(jnp.float32),
        )
