"""The compiled collect-and-update loop.

`make_trainer(config, env)` returns jitted, seed-vmapped functions; Python calls them between
chunks only (for logging, evaluation and checkpoints). One chunk is a `lax.scan` over batched
environment steps, each followed by `updates_per_step` gradient updates, with no host sync inside.
Every array of the carry has a leading axis of size `config.num_agents`: num_seeds agents, or
num_seeds of each variant that shares the program (`config.buffer_sizes`: each agent's ring wraps
at its own capacity, see replay.py; `config.optimizers`: Adam or AMSGrad, see optimizers.py;
`config.variant_specs`: widths, activations, observations, capacities and optimisers, study.py).

One agent's steps are sac_jax/loop/agent_steps.py (with the evaluations inside the chunks,
fused_eval.py); how the programs and the carry lie on several devices, sharding.py.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import Env
from jax.sharding import Mesh

from envs import wrappers
from sac_jax.config import Schedule, TrainConfig, make_schedule
from sac_jax.core.agent import Agent, make_agent
from sac_jax.loop import study
from sac_jax.loop.agent_steps import AGENTS, AgentSteps, agent_init_key
from sac_jax.loop.carry import Carry, ChunkControl, strongly_typed
from sac_jax.loop.episodes import EvalResult
from sac_jax.loop.fused_eval import FusedEvalSteps
from sac_jax.loop.sharding import AXIS, compile_programs
from sac_jax.validation import device_count


def wrap_for_training(env: Env, config: TrainConfig) -> Env:
    env = wrappers.TimeLimit(wrappers.ActionRescale(env), config.episode_length)
    if study.program_time_feature(config):
        env = wrappers.TimeFeature(env, config.episode_length)
    return env


class Trainer(NamedTuple):
    agent: Agent
    schedule: Schedule
    init: Callable[[jax.Array], Carry]  # (num_agents, 2) keys -> carry
    prefill: Callable[[Carry], Carry]
    # Metrics averaged over the chunk, plus guard.FIRST_NONFINITE_* entries (see sac_jax.loop.guard).
    # With config.fused_eval it takes a ChunkControl too; carry.evals then holds the evaluations.
    train_chunk: Callable[..., tuple[Carry, dict]]
    evaluate: Callable[[Carry, jax.Array], EvalResult]  # (num_agents, 2) keys
    obs_size: int
    action_size: int
    # The devices' mesh, None on one device; data_shards: the replay shards of a data-parallel
    # run (1 otherwise), how the carry's replay rows are laid out (see `reshard_replay`).
    mesh: Mesh | None = None
    data_shards: int = 1
    # With config.fused_eval: how many evaluations run at once. The one that begins with chunk c + 1
    # (evaluating the agent after chunk c) takes slot c % eval_slots and is over after chunk
    # c + eval_slots, so the slot is free again for the next chunk's.
    eval_slots: int = 0


def eval_slots(config: TrainConfig, schedule: Schedule) -> int:
    """Evaluations in flight at once with config.fused_eval (0 without): one per chunk that an
    evaluation's episode_length steps span."""
    return math.ceil(config.episode_length / schedule.chunk_steps) if config.fused_eval else 0


def make_trainer(
    config: TrainConfig, env: Env, check_finite: bool = True, devices: list | None = None
) -> Trainer:
    """Builds the compiled pieces of a run of `config` on the unbatched environment `env`.

    `check_finite=False` drops the divergence guard (sac_jax.loop.guard), to measure what it costs.
    `devices`: the devices to train on; default the first config.devices of jax.devices() (all of
    them when None). One device is the single-device program, unchanged.
    """
    if devices is None:
        devices = jax.devices()[: device_count(config)]
    shards = len(devices) if config.device_mode == "data" else 1
    axis = AXIS if shards > 1 else None
    episode_env = wrap_for_training(env, config)
    obs_size, action_size = episode_env.observation_size, env.action_size
    agent = make_agent(config.sac, obs_size, action_size, axis_name=axis, **study.agent_options(config))
    schedule = make_schedule(config)
    slots = eval_slots(config, schedule)
    parts = (config, episode_env, agent, schedule, shards, axis, check_finite)
    steps = FusedEvalSteps(*parts, slots=slots) if config.fused_eval else AgentSteps(*parts)
    # Each agent's ring length, optimizer or replay sampling, when variants of several share the
    # program.
    ring_lengths = amsgrad = samplers = None
    if config.variant_specs:
        ring_lengths, amsgrad = study.ring_lengths(config), study.amsgrad_flags(config)
        samplers = study.samplers(config)
    elif config.variants:
        field, values = config.agent_variants()
        if field == "buffer_size":
            ring_lengths = np.asarray(values, np.int32)
        else:
            amsgrad = np.asarray([v == "amsgrad" for v in values])

    def init(keys: jax.Array) -> Carry:
        sac_states = None
        if config.variant_specs:  # each agent starts where its variant alone would
            agent_init_keys = jax.vmap(agent_init_key)(keys)
            sac_states = study.initial_states(config, agent, obs_size, action_size, agent_init_keys)
        carry = jax.vmap(steps.init_one)(keys, ring_lengths, amsgrad, sac_states, samplers)
        return strongly_typed(carry, carry)  # an env's reset may leave weak types too

    prefill = jax.vmap(steps.prefill_one, axis_name=AGENTS)
    evaluate = jax.vmap(steps.evaluate_one)
    if config.fused_eval:  # the control's slot and train flag are the same for every seed
        train_chunk = jax.vmap(
            steps.fused_chunk_one, in_axes=(0, ChunkControl(0, None, None, None)), axis_name=AGENTS
        )
    else:
        train_chunk = jax.vmap(steps.train_chunk_one, axis_name=AGENTS)
    return Trainer(
        **compile_programs(config, devices, init, prefill, train_chunk, evaluate),
        agent=agent,
        schedule=schedule,
        obs_size=obs_size,
        action_size=action_size,
        eval_slots=slots,
    )


def agent_keys(config: TrainConfig) -> jax.Array:
    """(num_agents, 2) keys: each variant's agents seeded as `seed_keys(config.seed, num_seeds)`."""
    return jnp.tile(seed_keys(config.seed, config.num_seeds), (config.num_variants, 1))


def seed_keys(seed: int, num_seeds: int) -> jax.Array:
    """(num_seeds, 2) keys: agent i is seeded with seed + i, so any agent can be rerun alone.

    Equal to stacking PRNGKey(seed + i) for seeds below 2**31 (validation keeps them there).
    """
    return jax.vmap(jax.random.PRNGKey)(seed + jnp.arange(num_seeds, dtype=jnp.int32))
