"""The original SAC's update, with a state-value network (SACConfig.algorithm == 'value'): the
algorithm the report implements."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax

from sac_jax.core import distributions, losses
from sac_jax.core.replay import Transition
from sac_jax.core.update_steps import (
    Metrics,
    UpdateParts,
    alpha_step,
    apply_gradients,
    device_local,
    mean_over_devices,
    normalize,
    td_abs,
)


def value_update(
    parts: UpdateParts, state, batch: Transition, key: jax.Array, weights: jax.Array | None
) -> tuple[object, Metrics, jax.Array]:
    """One step of the original SAC with a value network.

    As in Spinning Up's first SAC: every loss is computed from the parameters before this step
    (Q, V and policy step together). Q_i regress on r + gamma (1 - d) V'(s') with the target V;
    V regresses on min_i Q_i(s, a~) - alpha log pi(a~|s) with a~ freshly sampled from the
    policy; the policy minimises alpha log pi(a~|s) - Q_1(s, a~) plus the optional L2 penalty.
    Alpha (when tuned) and the Polyak update of the target V follow as in the twin-Q update.
    `state.critic_params` holds the Q networks ("q") and V ("v"); only V has a target.
    `weights` weight both the Q and the V losses per sample; the third result is `td_abs` of
    the Q networks.
    """
    config, actor, critic, value = parts.config, parts.actor, parts.critic, parts.value
    obs, next_obs = normalize(parts, state, batch.obs), normalize(parts, state, batch.next_obs)
    alpha = jnp.exp(state.log_alpha)
    q_params = state.critic_params["q"]

    # The policy's loss, and the fresh action a~ it samples, which the V target reuses.
    (actor_loss, log_prob), actor_grads = jax.value_and_grad(losses.actor_loss, has_aux=True)(
        device_local(state.actor_params, parts.axis_name),
        actor.apply,
        q_params,
        critic.apply,
        obs,
        alpha,
        key,
        config.policy_l2,
        True,
        parts.noise,
    )
    loc, log_std = actor.apply(state.actor_params, obs)
    fresh_action, _ = distributions.sample_and_log_prob(loc, log_std, key, parts.noise)  # the same a~
    v_target = losses.value_target(critic.apply(q_params, obs, fresh_action), log_prob, alpha)
    next_v = value.apply(state.target_critic_params, next_obs)
    q_target = jax.lax.stop_gradient(
        config.reward_scale * batch.reward + config.discount * (1.0 - batch.terminal) * next_v
    )

    def q_and_v_losses(params):
        q_loss, q = losses.critic_loss(params["q"], critic.apply, obs, batch.action, q_target, weights)
        v_loss = losses.value_loss(value.apply(params["v"], obs), v_target, weights)
        return q_loss + v_loss, (q_loss, v_loss, q)

    (_, (q_loss, v_loss, q)), critic_grads = jax.value_and_grad(q_and_v_losses, has_aux=True)(
        device_local(state.critic_params, parts.axis_name)
    )
    critic_params, critic_opt_state = apply_gradients(
        parts.critic_opt, state.critic_params, state.critic_opt_state, critic_grads, parts.axis_name
    )
    actor_params, actor_opt_state = apply_gradients(
        parts.actor_opt, state.actor_params, state.actor_opt_state, actor_grads, parts.axis_name
    )
    log_alpha, alpha_opt_state, metrics = alpha_step(parts, state, log_prob)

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
    q_loss, v_loss, actor_loss, entropy, q_mean, target_q_mean = mean_over_devices(
        (q_loss, v_loss, actor_loss, -jnp.mean(log_prob), jnp.mean(q), jnp.mean(q_target)), parts.axis_name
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
