"""The SAC agent: its state pytree, its initialisation, its policy and its pure update (whose steps
are sac_jax/core/update_steps.py, and for the value-network algorithm sac_jax/core/value_update.py)."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax

from sac_jax.config import MatmulPrecision, SACConfig, choices
from sac_jax.core import distributions, normalizer, update_steps
from sac_jax.core.networks import Actor, Critic, Value
from sac_jax.core.optimizers import adam_or_amsgrad
from sac_jax.core.replay import Transition
from sac_jax.core.update_steps import Metrics, UpdateParts
from sac_jax.core.value_update import value_update

# SACConfig.matmul_precision's choices (each a name jax.default_matmul_precision takes).
MATMUL_PRECISIONS = choices(MatmulPrecision)
OPTIMIZERS: dict[str, Callable[[float], optax.GradientTransformation]] = {
    "adam": optax.adam,
    "amsgrad": optax.amsgrad,
}


class SACState(NamedTuple):
    """Every array of the agent that changes during training."""

    actor_params: dict
    critic_params: dict
    target_critic_params: dict
    log_alpha: jax.Array  # ()
    actor_opt_state: optax.OptState
    critic_opt_state: optax.OptState
    alpha_opt_state: optax.OptState
    obs_stats: normalizer.RunningStats
    step: jax.Array  # () int32: updates applied


class Agent(NamedTuple):
    """Pure functions over SACState, built once by `make_agent`."""

    init: Callable[[jax.Array], SACState]
    update: Callable[[SACState, Transition, jax.Array], tuple[SACState, Metrics]]
    # (state, batch, importance weights (batch,), key) -> (state, metrics, |TD error| (batch,))
    prioritized_update: Callable[
        [SACState, Transition, jax.Array, jax.Array], tuple[SACState, Metrics, jax.Array]
    ]
    act: Callable[[SACState, jax.Array, jax.Array], jax.Array]
    act_deterministic: Callable[[SACState, jax.Array], jax.Array]
    actor: Actor
    critic: Critic


def default_target_entropy(action_size: int) -> float:
    return -float(action_size)


def make_agent(
    config: SACConfig,
    obs_size: int,
    action_size: int,
    axis_name: str | None = None,
    noise_shards: int = 1,
    optimizer_per_agent: bool = False,
    per_agent: bool = False,
) -> Agent:
    """The agent's pure functions for `config`.

    `optimizer_per_agent`: every optimiser is Adam or AMSGrad by a flag in its state
    (sac_jax.core.optimizers; set with `optimizers.use_amsgrad`, default Adam), so that vmapped agents
    of both share one program; config.optimizer is then unused.

    `per_agent`: the networks hold per-agent constants in their params (a SELU flag and an input
    mask, networks.MLP), so that vmapped agents of both activations and of observations with or
    without the time column share one program (sac_jax/loop/study.py sets them).

    `axis_name`: the update runs data-parallel over that mapped axis (shard_map or pmap), each
    device holding an equal share of the batch. Every gradient is averaged over the axis
    (jax.lax.pmean) before its optimiser, and so are the loss and Q metrics: the mean of equal
    shards' batch means is the global batch mean, so all devices apply the update of the global
    batch and keep identical states. Each device draws the policy noise of its own rows from
    fold_in(key, axis_index) (distributions.sharded_normal); `noise_shards=N` without an axis draws
    a global batch's noise in the same N blocks, which makes the one-device update on the global
    batch equal to the N-device one. Neither set: the single-device arithmetic, unchanged.
    """
    if config.shared_actor_forward and config.algorithm != "twin_q":
        raise ValueError("shared_actor_forward applies to the twin_q algorithm only")
    actor = Actor(
        action_size, config.hidden_sizes, config.activation, config.init, config.log_std_mode, per_agent
    )
    critic = Critic(
        config.n_critics,
        config.hidden_sizes,
        config.activation,
        config.init,
        config.critic_layer_norm,
        per_agent,
    )

    def make_opt(learning_rate: float) -> optax.GradientTransformation:
        opt = (adam_or_amsgrad if optimizer_per_agent else OPTIMIZERS[config.optimizer])(learning_rate)
        return optax.flatten(opt) if config.flatten_optimizer else opt

    value = Value(config.hidden_sizes, config.activation, config.init, config.critic_layer_norm, per_agent)
    actor_opt, critic_opt, alpha_opt = (
        make_opt(lr) for lr in (config.actor_lr, config.critic_lr, config.alpha_lr)
    )
    target_entropy = (
        default_target_entropy(action_size) if config.target_entropy is None else float(config.target_entropy)
    )
    parts = UpdateParts(
        config,
        actor,
        critic,
        value,
        actor_opt,
        critic_opt,
        alpha_opt,
        target_entropy,
        distributions.sharded_normal(noise_shards, axis_name),
        axis_name,
    )

    def init(key: jax.Array) -> SACState:
        key_actor, key_critic, key_value = jax.random.split(key, 3)
        obs = jnp.zeros((1, obs_size), jnp.float32)
        action = jnp.zeros((1, action_size), jnp.float32)
        actor_params = actor.init(key_actor, obs)
        critic_params = critic.init(key_critic, obs, action)
        target_params = critic_params
        if config.algorithm == "value":  # Q networks and V together; only V has a target
            critic_params = {"q": critic_params, "v": value.init(key_value, obs)}
            target_params = critic_params["v"]
        log_alpha = jnp.log(jnp.asarray(config.alpha, jnp.float32))
        return SACState(
            actor_params=actor_params,
            critic_params=critic_params,
            target_critic_params=target_params,
            log_alpha=log_alpha,
            actor_opt_state=actor_opt.init(actor_params),
            critic_opt_state=critic_opt.init(critic_params),
            alpha_opt_state=alpha_opt.init(log_alpha),
            obs_stats=normalizer.init(obs_size),
            step=jnp.zeros((), jnp.int32),
        )

    def normalized(state: SACState, obs: jax.Array) -> jax.Array:
        return update_steps.normalize(parts, state, obs)

    def act(state: SACState, obs: jax.Array, key: jax.Array) -> jax.Array:
        """A stochastic action in [-1, 1]^A for exploration."""
        loc, log_std = actor.apply(state.actor_params, normalized(state, obs))
        action, _ = distributions.sample_and_log_prob(loc, log_std, key)
        return action

    def act_deterministic(state: SACState, obs: jax.Array) -> jax.Array:
        """tanh(mean), in [-1, 1]^A, for evaluation."""
        loc, _ = actor.apply(state.actor_params, normalized(state, obs))
        return distributions.mode(loc)

    def at_precision(fn):
        """`fn` traced at config.matmul_precision: every matmul of the networks in it, forward and
        backward, takes that precision (a trace-time setting, so it holds under jit and vmap)."""
        if config.matmul_precision is None:
            return fn

        @functools.wraps(fn)
        def traced_at_precision(*args):
            with jax.default_matmul_precision(config.matmul_precision):
                return fn(*args)

        return traced_at_precision

    act, act_deterministic = at_precision(act), at_precision(act_deterministic)
    algorithm = value_update if config.algorithm == "value" else update_steps.twin_q_update
    chosen_update = at_precision(functools.partial(algorithm, parts))

    def update(state: SACState, batch: Transition, key: jax.Array) -> tuple[SACState, Metrics]:
        """One gradient step of the configured algorithm, every sample weighted alike."""
        new_state, metrics, _ = chosen_update(state, batch, key, None)
        return new_state, metrics

    def prioritized_update(
        state: SACState, batch: Transition, weights: jax.Array, key: jax.Array
    ) -> tuple[SACState, Metrics, jax.Array]:
        """The same step with the critic (and V) losses weighted per sample by `weights` (batch,),
        prioritised replay's importance weights; also returns the batch's |TD errors|, from which
        the sampled rows get their new priorities."""
        return chosen_update(state, batch, key, weights)

    return Agent(init, update, prioritized_update, act, act_deterministic, actor, critic)


def make_update(config: SACConfig, obs_size: int, action_size: int):
    """Returns `update(state, batch, key) -> (state, metrics)`; see `make_agent` for its contract."""
    return make_agent(config, obs_size, action_size).update
