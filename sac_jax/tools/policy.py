"""A trained policy as a plain function: `load_policy(run_dir)(obs) -> action`.

The function is jitted and closes over one seed's actor parameters and observation normaliser; its
actions are the deterministic tanh(mean), in the environment's own control range (as the
environment receives them, after the training-time rescaling from [-1, 1]). Observations are what
the agent saw: with `--time-feature`, the remaining fraction of the episode comes last.
"""

from __future__ import annotations

import dataclasses
import functools
import os
from typing import NamedTuple

import jax
import jax.numpy as jnp

import envs
from envs import wrappers
from sac_jax.config import TrainConfig
from sac_jax.core.agent import SACState, make_agent
from sac_jax.loop import study
from sac_jax.loop.trainer import agent_keys, wrap_for_training
from sac_jax.presets import preset
from sac_jax.run.checkpoint import CheckpointError, CheckpointStore, UnreadableCheckpoint
from sac_jax.run.saved_config import load_config
from sac_jax.tools import numpy_policy, policy_file
from sac_jax.validation import ConfigError, validate


class Policy(NamedTuple):
    act: jax.stages.Wrapped  # obs (..., obs_size) -> action (..., action_size)
    state: SACState | None  # one seed's agent state (None from a policy file)
    config: TrainConfig
    env_steps: int  # env steps of training behind this checkpoint
    seed: int

    def __call__(self, obs: jax.Array) -> jax.Array:
        return self.act(obs)


def load_policy(run_dir: str, seed_index: int = 0, checkpoint: int | None = None) -> Policy:
    """The policy of seed `seed_index` at checkpoint `checkpoint` (env steps; default the latest).
    A run of several variants in one program (config.buffer_sizes, config.optimizers) counts its
    agents variant-major: index v * num_seeds + s.

    Reads only the agent state, never the replay buffer."""
    config = load_config(run_dir, source=run_dir)
    try:  # on one device: a policy acts anywhere, whatever the run trained on
        validate(dataclasses.replace(config, output_dir=None, devices=1))
    except ConfigError as e:
        raise ConfigError(f"{run_dir}: config.json: {e}; correct it or restore it from a backup") from None
    if not 0 <= seed_index < config.num_agents:
        trained = f"{config.num_seeds} seed(s)"
        if config.variants:
            trained = f"{config.num_agents} agents ({config.num_variants} variants x {trained})"
        raise CheckpointError(f"--seed-index {seed_index} is out of range: the run trained {trained}")
    env = envs.make(config.env)
    obs_size = wrap_for_training(env, config).observation_size
    agent = make_agent(config.sac, obs_size, env.action_size, **study.agent_options(config))
    store = CheckpointStore(run_dir, create=False)
    try:
        steps = store.steps()
        if not steps:
            raise CheckpointError(f"{run_dir} has no complete checkpoint yet")
        step = steps[-1] if checkpoint is None else checkpoint
        if step not in steps:
            raise CheckpointError(
                f"--checkpoint {step} is not in {os.path.join(run_dir, 'checkpoints')}; "
                f"available: {', '.join(map(str, steps))}"
            )
        like = jax.eval_shape(jax.vmap(agent.init), agent_keys(config))
        try:
            states, record = store.restore_agent(step, like)
        except UnreadableCheckpoint as e:
            others = [s for s in steps if s != step]
            if not others:
                raise
            raise CheckpointError(
                f"{e}; --checkpoint can pick another: {', '.join(map(str, others))}"
            ) from None
    finally:
        store.close()
    state = jax.tree.map(lambda x: x[seed_index], states)
    low, high = wrappers.action_bounds(env)
    center, half_range = jnp.asarray((high + low) / 2), jnp.asarray((high - low) / 2)

    @jax.jit
    def act(state: SACState, obs: jax.Array) -> jax.Array:
        # agent's [-1, 1] action, mapped to the control range exactly as wrappers.ActionRescale does
        return center + half_range * agent.act_deterministic(state, obs)

    return Policy(
        act=jax.tree_util.Partial(act, state),
        state=state,
        config=config,
        env_steps=int(record["env_steps"]),
        seed=config.agent_seeds()[seed_index],
    )


def load_policy_file(path: str) -> Policy:
    """The policy in a file `export_policy` wrote (POLICY.npz), as `load_policy`'s jitted function:
    numpy_policy's forward pass under jit, so that it runs batched episodes on the project's MJX
    task. Its config holds what the file says of training (the task, and the time feature's
    horizon as the episode length); the rest is the env's preset. ConfigError, on one line, for a
    file that is not such a policy."""
    read = policy_file.PolicyFile(path)
    try:
        envs.check_name(read.env)
    except envs.UnknownEnvError as e:
        raise ConfigError(f"{path}: {e}") from None
    params = read.policy.params
    # numpy_policy's own forward pass, traced with jax.numpy: one definition of what a file does.
    act = jax.jit(functools.partial(numpy_policy.act, params, xp=jnp))

    horizon = read.time_feature_horizon
    # The file does not record the episode length unless the time feature counted it down: the
    # env's preset gives the usual one (200 for Pendulum, 1000 for the MuJoCo tasks).
    config = dataclasses.replace(preset(read.env), time_feature=bool(horizon))
    if horizon:
        config = dataclasses.replace(config, episode_length=horizon)
    return Policy(act=act, state=None, config=config, env_steps=read.env_steps, seed=read.seed)
