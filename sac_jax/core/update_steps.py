"""The steps one SAC update is made of: the soft Q target, the critic, actor and alpha steps, and
the twin-Q update that runs them in order. Each network's step is `gradient_step`: its loss and
gradient, the mean over the data-parallel devices, its optimiser's step."""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax

from sac_jax.config import SACConfig
from sac_jax.core import distributions, losses, normalizer
from sac_jax.core.networks import Actor, Critic, Value
from sac_jax.core.replay import Transition

Metrics = dict[str, jax.Array]


class UpdateParts(NamedTuple):
    """What the steps of an update share, built once by `agent.make_agent`."""

    config: SACConfig
    actor: Actor
    critic: Critic
    value: Value
    actor_opt: optax.GradientTransformation
    critic_opt: optax.GradientTransformation
    alpha_opt: optax.GradientTransformation
    target_entropy: float
    noise: distributions.Noise  # how the policy's Gaussian noise is drawn (distributions.sharded_normal)
    axis_name: str | None  # the data-parallel devices' axis, or None on one device


def mean_over_devices(tree, axis_name: str | None):
    """The mean over the data-parallel axis; the identity on one device."""
    return tree if axis_name is None else jax.lax.pmean(tree, axis_name)


def device_local(params, axis_name: str | None):
    """`params` as a per-device value, so that a gradient with respect to it is this device's own.
    Inside shard_map a replicated input differentiated against per-device data gets the *sum* of
    the devices' gradients (the transpose of the implicit broadcast); marked as per-device first,
    each gradient is local and `mean_over_devices` takes the mean. The identity on one device, and
    under shard_map(check_vma=False), as the trainer runs it (sharding.py), where no implicit
    broadcast exists and a gradient is local already."""
    return params if axis_name is None else jax.lax.pcast(params, axis_name, to="varying")


def apply_gradients(opt: optax.GradientTransformation, params, opt_state, grads, axis_name: str | None):
    """(params, opt_state) after the optimiser's step on `grads` averaged over the devices."""
    grads = mean_over_devices(grads, axis_name)
    updates, opt_state = opt.update(grads, opt_state, params)
    return optax.apply_updates(params, updates), opt_state


def gradient_step(
    loss_fn: Callable, opt: optax.GradientTransformation, params, opt_state, axis_name: str | None
):
    """One step of `opt` on `loss_fn(params) -> (loss, aux)`: (params, opt_state, loss, aux), the
    loss being this device's."""
    (loss, aux), grads = jax.value_and_grad(loss_fn, has_aux=True)(device_local(params, axis_name))
    params, opt_state = apply_gradients(opt, params, opt_state, grads, axis_name)
    return params, opt_state, loss, aux


def normalize(parts: UpdateParts, state, obs: jax.Array) -> jax.Array:
    if not parts.config.normalize_observations:
        return obs
    return normalizer.normalize(state.obs_stats, obs, parts.config.obs_clip)


def td_abs(q: jax.Array, target: jax.Array) -> jax.Array:
    """(batch,) mean over the Q networks of |Q_i(s, a) - y|, with the critics before the step: how
    much each sample still has to teach, prioritised replay's priority."""
    return jnp.mean(jnp.abs(q - target[..., None]), axis=-1)


def alpha_step(parts: UpdateParts, state, log_prob: jax.Array):
    """(log_alpha, alpha_opt_state, metrics) after one step on log(alpha) when it is tuned;
    unchanged (and no metric) when alpha is fixed."""
    if not parts.config.autotune_alpha:
        return state.log_alpha, state.alpha_opt_state, {}
    log_alpha, opt_state, loss, _ = gradient_step(
        lambda log_alpha: (losses.alpha_loss(log_alpha, log_prob, parts.target_entropy), None),
        parts.alpha_opt,
        state.log_alpha,
        state.alpha_opt_state,
        parts.axis_name,
    )
    return log_alpha, opt_state, {"alpha_loss": mean_over_devices(loss, parts.axis_name)}


def soft_q_target(parts: UpdateParts, state, batch: Transition, next_obs, next_loc, next_log_std, alpha, key):
    """(batch,) r + gamma (1 - d) (min_i Q'_i(s', a') - alpha log pi(a'|s')), a' ~ pi(.|s') from the
    policy's outputs at s' (`next_loc`, `next_log_std`) and the target critics."""
    config = parts.config
    next_action, next_log_prob = distributions.sample_and_log_prob(next_loc, next_log_std, key, parts.noise)
    next_q = parts.critic.apply(state.target_critic_params, next_obs, next_action)
    return losses.soft_q_target(
        config.reward_scale * batch.reward, batch.terminal, next_q, next_log_prob, alpha, config.discount
    )


def critic_step(parts: UpdateParts, state, obs, action, target, weights):
    """(critic_params, critic_opt_state, loss, q): the critics regress on `target`."""
    return gradient_step(
        lambda params: losses.critic_loss(params, parts.critic.apply, obs, action, target, weights),
        parts.critic_opt,
        state.critic_params,
        state.critic_opt_state,
        parts.axis_name,
    )


def actor_step(parts: UpdateParts, state, critic_params, obs, alpha, key):
    """(actor_params, actor_opt_state, loss, log_prob of a~): the policy against `critic_params`."""
    config = parts.config
    return gradient_step(
        lambda params: losses.actor_loss(
            params,
            parts.actor.apply,
            critic_params,
            parts.critic.apply,
            obs,
            alpha,
            key,
            config.policy_l2,
            noise=parts.noise,
        ),
        parts.actor_opt,
        state.actor_params,
        state.actor_opt_state,
        parts.axis_name,
    )


class JointPolicyPass(NamedTuple):
    """The policy's outputs at s and s' from one forward pass over [s; s'], and its vjp."""

    loc: jax.Array
    log_std: jax.Array
    next_loc: jax.Array
    next_log_std: jax.Array
    vjp: Callable


def joint_policy_pass(parts: UpdateParts, state, obs, next_obs) -> JointPolicyPass:
    """One forward pass over [s; s'] for both the target's a' ~ pi(.|s') and the actor loss at s
    (both use the policy before this step)."""
    rows = obs.shape[0]
    (loc, log_std), vjp = jax.vjp(
        lambda params: parts.actor.apply(params, jnp.concatenate([obs, next_obs])),
        device_local(state.actor_params, parts.axis_name),
    )
    return JointPolicyPass(loc[:rows], log_std[:rows], loc[rows:], log_std[rows:], vjp)


def shared_forward_actor_step(
    parts: UpdateParts, state, joint: JointPolicyPass, critic_params, obs, alpha, key
):
    """`actor_step` from the joint pass: the loss's gradient with respect to the policy's outputs at
    s, pulled back through the pass (the s' half's cotangent being zero)."""
    (loss, log_prob), (loc_grad, log_std_grad) = jax.value_and_grad(
        losses.policy_loss, argnums=(0, 1), has_aux=True
    )(
        joint.loc,
        joint.log_std,
        critic_params,
        parts.critic.apply,
        obs,
        alpha,
        key,
        parts.config.policy_l2,
        noise=parts.noise,
    )
    (grads,) = joint.vjp(
        (
            jnp.concatenate([loc_grad, jnp.zeros_like(joint.next_loc)]),
            jnp.concatenate([log_std_grad, jnp.zeros_like(joint.next_log_std)]),
        )
    )
    params, opt_state = apply_gradients(
        parts.actor_opt, state.actor_params, state.actor_opt_state, grads, parts.axis_name
    )
    return params, opt_state, loss, log_prob


def twin_q_update(
    parts: UpdateParts, state, batch: Transition, key: jax.Array, weights: jax.Array | None
) -> tuple[object, Metrics, jax.Array]:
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
    obs, next_obs = normalize(parts, state, batch.obs), normalize(parts, state, batch.next_obs)
    alpha = jnp.exp(state.log_alpha)
    shared = parts.config.shared_actor_forward

    joint = joint_policy_pass(parts, state, obs, next_obs) if shared else None
    if shared:
        next_loc, next_log_std = joint.next_loc, joint.next_log_std
    else:
        next_loc, next_log_std = parts.actor.apply(state.actor_params, next_obs)
    target = soft_q_target(parts, state, batch, next_obs, next_loc, next_log_std, alpha, key_next)
    critic_params, critic_opt_state, critic_loss, q = critic_step(
        parts, state, obs, batch.action, target, weights
    )
    if shared:
        step = shared_forward_actor_step(parts, state, joint, critic_params, obs, alpha, key_actor)
    else:
        step = actor_step(parts, state, critic_params, obs, alpha, key_actor)
    actor_params, actor_opt_state, actor_loss, log_prob = step
    log_alpha, alpha_opt_state, metrics = alpha_step(parts, state, log_prob)

    new_state = state._replace(
        actor_params=actor_params,
        critic_params=critic_params,
        target_critic_params=optax.incremental_update(
            critic_params, state.target_critic_params, parts.config.tau
        ),
        log_alpha=log_alpha,
        actor_opt_state=actor_opt_state,
        critic_opt_state=critic_opt_state,
        alpha_opt_state=alpha_opt_state,
        step=state.step + 1,
    )
    critic_loss, actor_loss, entropy, q_mean, target_q_mean = mean_over_devices(
        (critic_loss, actor_loss, -jnp.mean(log_prob), jnp.mean(q), jnp.mean(target)), parts.axis_name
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
