"""The SAC agent: its state pytree, its initialisation, its policy and its pure update."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax

from sac_jax import distributions, losses, normalizer
from sac_jax.config import SACConfig
from sac_jax.networks import Actor, Critic, Value
from sac_jax.optimizers import adam_or_amsgrad
from sac_jax.replay import Transition

# SACConfig.matmul_precision's choices (each a name jax.default_matmul_precision takes).
MATMUL_PRECISIONS = ("highest", "tensorfloat32", "bfloat16", "default")
OPTIMIZERS: dict[str, Callable[[float], optax.GradientTransformation]] = {
    "adam": optax.adam,
    "amsgrad": optax.amsgrad,
}

Metrics = dict[str, jax.Array]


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
    (sac_jax.optimizers; set with `optimizers.use_amsgrad`, default Adam), so that vmapped agents
    of both share one program; config.optimizer is then unused.

    `per_agent`: the networks hold per-agent constants in their params (a SELU flag and an input
    mask, networks.MLP), so that vmapped agents of both activations and of observations with or
    without the time column share one program (sac_jax/study.py sets them).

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

    actor_opt = make_opt(config.actor_lr)
    critic_opt = make_opt(config.critic_lr)
    alpha_opt = make_opt(config.alpha_lr)
    target_entropy = (
        default_target_entropy(action_size) if config.target_entropy is None else float(config.target_entropy)
    )
    noise = distributions.sharded_normal(noise_shards, axis_name)

    def across(tree):
        """The mean over the data-parallel axis; the identity on one device."""
        return tree if axis_name is None else jax.lax.pmean(tree, axis_name)

    def local(params):
        """`params` as a per-device value, so that a gradient with respect to it is this device's
        own. Inside shard_map a replicated input differentiated against per-device data gets the
        *sum* of the devices' gradients (the transpose of the implicit broadcast); marked as
        per-device first, each gradient is local and `across` takes the mean. The identity on one
        device, and under shard_map(check_vma=False), as the trainer runs it (sharding.py), where
        no implicit broadcast exists and a gradient is local already."""
        return params if axis_name is None else jax.lax.pcast(params, axis_name, to="varying")

    def td_abs(q: jax.Array, target: jax.Array) -> jax.Array:
        """(batch,) mean over the Q networks of |Q_i(s, a) - y|, with the critics before the step:
        how much each sample still has to teach, prioritised replay's priority."""
        return jnp.mean(jnp.abs(q - target[..., None]), axis=-1)

    def normalize(state: SACState, obs: jax.Array) -> jax.Array:
        if not config.normalize_observations:
            return obs
        return normalizer.normalize(state.obs_stats, obs, config.obs_clip)

    value = Value(config.hidden_sizes, config.activation, config.init, config.critic_layer_norm, per_agent)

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

    def alpha_step(state: SACState, log_prob: jax.Array):
        """(log_alpha, alpha_opt_state, metrics) after one step on log(alpha) when it is tuned;
        unchanged (and no metric) when alpha is fixed."""
        if not config.autotune_alpha:
            return state.log_alpha, state.alpha_opt_state, {}
        alpha_loss, alpha_grad = jax.value_and_grad(losses.alpha_loss)(
            local(state.log_alpha), log_prob, target_entropy
        )
        alpha_loss, alpha_grad = across((alpha_loss, alpha_grad))
        alpha_update, alpha_opt_state = alpha_opt.update(alpha_grad, state.alpha_opt_state, state.log_alpha)
        return optax.apply_updates(state.log_alpha, alpha_update), alpha_opt_state, {"alpha_loss": alpha_loss}

    def twin_q_update(
        state: SACState, batch: Transition, key: jax.Array, weights: jax.Array | None
    ) -> tuple[SACState, Metrics, jax.Array]:
        """One SAC gradient step on a batch; pure, jit-able, vmap-able over seeds.

        The three updates run in sequence, as in Spinning Up's pseudocode:
          1. critic: the target uses the target critics and a' ~ pi(.|s') from the actor *before*
             this step, with the current alpha; only the critic parameters are differentiated.
          2. actor: the loss sees the critics *already updated* in step 1 (held constant) and the
             current alpha; only the actor parameters are differentiated.
          3. alpha (when tuned): uses the log-probs of the actions sampled in step 2, i.e. of the
             actor before its update; only log(alpha) is differentiated.
        Then the target critics move toward the updated critics by Polyak averaging with tau.
        Observations are normalised with the statistics in `state.obs_stats` when enabled; the
        statistics themselves are updated by the data collector, not here. `weights` (batch,)
        weight the critic loss per sample (None: all alike); the third result is `td_abs`.
        """
        key_next, key_actor = jax.random.split(key)
        obs = normalize(state, batch.obs)
        next_obs = normalize(state, batch.next_obs)
        alpha = jnp.exp(state.log_alpha)

        # 1. Critic.
        if config.shared_actor_forward:
            # One forward pass over [s; s'] serves the target here and the actor loss in step 2
            # (both use the policy before this step); its vjp gives the actor's gradient from the
            # s half, the s' half's cotangent being zero.
            rows = obs.shape[0]
            (loc, log_std), actor_vjp = jax.vjp(
                lambda params: actor.apply(params, jnp.concatenate([obs, next_obs])),
                local(state.actor_params),
            )
            loc, next_loc = loc[:rows], loc[rows:]
            log_std, next_log_std = log_std[:rows], log_std[rows:]
        else:
            next_loc, next_log_std = actor.apply(state.actor_params, next_obs)
        next_action, next_log_prob = distributions.sample_and_log_prob(
            next_loc, next_log_std, key_next, noise
        )
        next_q = critic.apply(state.target_critic_params, next_obs, next_action)
        target = losses.soft_q_target(
            config.reward_scale * batch.reward,
            batch.terminal,
            next_q,
            next_log_prob,
            alpha,
            config.discount,
        )
        (critic_loss, q), critic_grads = jax.value_and_grad(losses.critic_loss, has_aux=True)(
            local(state.critic_params), critic.apply, obs, batch.action, target, weights
        )
        critic_grads = across(critic_grads)
        critic_updates, critic_opt_state = critic_opt.update(
            critic_grads, state.critic_opt_state, state.critic_params
        )
        critic_params = optax.apply_updates(state.critic_params, critic_updates)

        # 2. Actor, against the updated critics.
        if config.shared_actor_forward:
            (actor_loss, log_prob), (loc_grad, log_std_grad) = jax.value_and_grad(
                losses.policy_loss, argnums=(0, 1), has_aux=True
            )(loc, log_std, critic_params, critic.apply, obs, alpha, key_actor, config.policy_l2, noise=noise)
            (actor_grads,) = actor_vjp(
                (
                    jnp.concatenate([loc_grad, jnp.zeros_like(next_loc)]),
                    jnp.concatenate([log_std_grad, jnp.zeros_like(next_log_std)]),
                )
            )
        else:
            (actor_loss, log_prob), actor_grads = jax.value_and_grad(losses.actor_loss, has_aux=True)(
                local(state.actor_params),
                actor.apply,
                critic_params,
                critic.apply,
                obs,
                alpha,
                key_actor,
                config.policy_l2,
                noise=noise,
            )
        actor_grads = across(actor_grads)
        actor_updates, actor_opt_state = actor_opt.update(
            actor_grads, state.actor_opt_state, state.actor_params
        )
        actor_params = optax.apply_updates(state.actor_params, actor_updates)

        # 3. Alpha.
        log_alpha, alpha_opt_state, metrics = alpha_step(state, log_prob)

        target_critic_params = optax.incremental_update(critic_params, state.target_critic_params, config.tau)
        new_state = SACState(
            actor_params=actor_params,
            critic_params=critic_params,
            target_critic_params=target_critic_params,
            log_alpha=log_alpha,
            actor_opt_state=actor_opt_state,
            critic_opt_state=critic_opt_state,
            alpha_opt_state=alpha_opt_state,
            obs_stats=state.obs_stats,
            step=state.step + 1,
        )
        critic_loss, actor_loss, entropy, q_mean, target_q_mean = across(
            (critic_loss, actor_loss, -jnp.mean(log_prob), jnp.mean(q), jnp.mean(target))
        )
        metrics.update(
            critic_loss=critic_loss,
            actor_loss=actor_loss,
            alpha=alpha,
            entropy=entropy,
            q_mean=q_mean,
            target_q_mean=target_q_mean,
        )
        return new_state, metrics, td_abs(q, target)

    def value_update(
        state: SACState, batch: Transition, key: jax.Array, weights: jax.Array | None
    ) -> tuple[SACState, Metrics, jax.Array]:
        """One step of the original SAC with a value network (config.algorithm == 'value').

        As in Spinning Up's first SAC: every loss is computed from the parameters before this step
        (Q, V and policy step together). Q_i regress on r + gamma (1 - d) V'(s') with the target V;
        V regresses on min_i Q_i(s, a~) - alpha log pi(a~|s) with a~ freshly sampled from the
        policy; the policy minimises alpha log pi(a~|s) - Q_1(s, a~) plus the optional L2 penalty.
        Alpha (when tuned) and the Polyak update of the target V follow as in the twin-Q update.
        `weights` weight both the Q and the V losses per sample; the third result is `td_abs` of
        the Q networks.
        """
        obs = normalize(state, batch.obs)
        next_obs = normalize(state, batch.next_obs)
        alpha = jnp.exp(state.log_alpha)
        q_params = state.critic_params["q"]

        # The policy step, and the fresh action a~ it samples, which the V target reuses.
        (actor_loss, log_prob), actor_grads = jax.value_and_grad(losses.actor_loss, has_aux=True)(
            local(state.actor_params),
            actor.apply,
            q_params,
            critic.apply,
            obs,
            alpha,
            key,
            config.policy_l2,
            True,
            noise,
        )
        loc, log_std = actor.apply(state.actor_params, obs)
        fresh_action, _ = distributions.sample_and_log_prob(loc, log_std, key, noise)  # the same a~
        v_target = losses.value_target(critic.apply(q_params, obs, fresh_action), log_prob, alpha)
        next_v = value.apply(state.target_critic_params, next_obs)
        q_target = jax.lax.stop_gradient(
            config.reward_scale * batch.reward + config.discount * (1.0 - batch.terminal) * next_v
        )

        def value_losses(params):
            q_loss, q = losses.critic_loss(params["q"], critic.apply, obs, batch.action, q_target, weights)
            v_loss = losses.value_loss(value.apply(params["v"], obs), v_target, weights)
            return q_loss + v_loss, (q_loss, v_loss, q)

        (_, (q_loss, v_loss, q)), critic_grads = jax.value_and_grad(value_losses, has_aux=True)(
            local(state.critic_params)
        )
        critic_grads, actor_grads = across((critic_grads, actor_grads))
        critic_updates, critic_opt_state = critic_opt.update(
            critic_grads, state.critic_opt_state, state.critic_params
        )
        critic_params = optax.apply_updates(state.critic_params, critic_updates)
        actor_updates, actor_opt_state = actor_opt.update(
            actor_grads, state.actor_opt_state, state.actor_params
        )
        actor_params = optax.apply_updates(state.actor_params, actor_updates)

        log_alpha, alpha_opt_state, metrics = alpha_step(state, log_prob)
        new_state = state._replace(
            actor_params=actor_params,
            critic_params=critic_params,
            target_critic_params=optax.incremental_update(
                critic_params["v"], state.target_critic_params, config.tau
            ),
            log_alpha=log_alpha,
            actor_opt_state=actor_opt_state,
            critic_opt_state=critic_opt_state,
            alpha_opt_state=alpha_opt_state,
            step=state.step + 1,
        )
        q_loss, v_loss, actor_loss, entropy, q_mean, target_q_mean = across(
            (q_loss, v_loss, actor_loss, -jnp.mean(log_prob), jnp.mean(q), jnp.mean(q_target))
        )
        metrics.update(
            critic_loss=q_loss,
            value_loss=v_loss,
            actor_loss=actor_loss,
            alpha=alpha,
            entropy=entropy,
            q_mean=q_mean,
            target_q_mean=target_q_mean,
        )
        return new_state, metrics, td_abs(q, q_target)

    def act(state: SACState, obs: jax.Array, key: jax.Array) -> jax.Array:
        """A stochastic action in [-1, 1]^A for exploration."""
        loc, log_std = actor.apply(state.actor_params, normalize(state, obs))
        action, _ = distributions.sample_and_log_prob(loc, log_std, key)
        return action

    def act_deterministic(state: SACState, obs: jax.Array) -> jax.Array:
        """tanh(mean), in [-1, 1]^A, for evaluation."""
        loc, _ = actor.apply(state.actor_params, normalize(state, obs))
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
    chosen_update = at_precision(value_update if config.algorithm == "value" else twin_q_update)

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
