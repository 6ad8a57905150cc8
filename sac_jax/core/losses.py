"""The SAC losses, each a pure function of the parameters it differentiates.

Equation and line references are to Spinning Up's SAC page and pseudocode, which the report follows.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp

from sac_jax.core import distributions

ActorApply = Callable[[object, jax.Array], tuple[jax.Array, jax.Array]]
CriticApply = Callable[[object, jax.Array, jax.Array], jax.Array]


def soft_q_target(
    reward: jax.Array,
    terminal: jax.Array,
    next_q: jax.Array,
    next_log_prob: jax.Array,
    alpha: jax.Array,
    discount: float,
) -> jax.Array:
    """Clipped double-Q soft target y = r + gamma (1 - d) (min_i Q'_i(s', a') - alpha log pi(a'|s')).

    Spinning Up pseudocode line 12 (twin-Q form). `terminal` is 1 for true terminations, so
    time-limit truncations bootstrap; TrainConfig.timeout_terminal stores them as terminal too.
    """
    soft_value = jnp.min(next_q, axis=-1) - alpha * next_log_prob  # (batch,)
    return jax.lax.stop_gradient(reward + discount * (1.0 - terminal) * soft_value)


def critic_loss(
    critic_params,
    critic_apply: CriticApply,
    obs: jax.Array,
    action: jax.Array,
    target: jax.Array,
    weights: jax.Array | None = None,
) -> tuple[jax.Array, jax.Array]:
    """sum_i mean_B (Q_i(s, a) - y)^2, Spinning Up's loss_q (pseudocode line 13). Returns (loss, q).

    `weights` (batch,) scale each sample's squared errors: prioritised replay's importance weights,
    which undo the bias of sampling by priority. None is the unweighted loss, computed as before.
    """
    q = critic_apply(critic_params, obs, action)  # (batch, n_critics)
    squared = (q - target[..., None]) ** 2
    if weights is not None:
        squared = weights[..., None] * squared
    loss = jnp.sum(jnp.mean(squared, axis=0))
    return loss, q


def value_loss(v: jax.Array, target: jax.Array, weights: jax.Array | None = None) -> jax.Array:
    """mean_B (V(s) - y_v(s))^2, the value variant's V regression; `weights` as in `critic_loss`."""
    squared = (v - target) ** 2
    if weights is not None:
        squared = weights * squared
    return jnp.mean(squared)


def actor_loss(
    actor_params,
    actor_apply: ActorApply,
    critic_params,
    critic_apply: CriticApply,
    obs: jax.Array,
    alpha: jax.Array,
    key: jax.Array,
    l2: float = 0.0,
    first_q_only: bool = False,
    noise: distributions.Noise = jax.random.normal,
) -> tuple[jax.Array, jax.Array]:
    """mean_B (alpha log pi(a~|s) - min_i Q_i(s, a~)), a~ reparameterised (pseudocode line 14),
    plus `policy_l2(l2)`. `first_q_only` uses Q_1 instead of the minimum, as Spinning Up's first
    (V-network) SAC does. `noise` draws a~'s Gaussian noise from `key` (distributions.sharded_normal).

    Only the policy is differentiated: the critic parameters are held under stop_gradient.
    Returns (loss, log_prob of a~).
    """
    loc, log_std = actor_apply(actor_params, obs)
    return policy_loss(loc, log_std, critic_params, critic_apply, obs, alpha, key, l2, first_q_only, noise)


def policy_loss(
    loc: jax.Array,
    log_std: jax.Array,
    critic_params,
    critic_apply: CriticApply,
    obs: jax.Array,
    alpha: jax.Array,
    key: jax.Array,
    l2: float = 0.0,
    first_q_only: bool = False,
    noise: distributions.Noise = jax.random.normal,
) -> tuple[jax.Array, jax.Array]:
    """`actor_loss` as a function of the policy's outputs at `obs` (pre-tanh mean and log-std), for
    an update that runs the policy's forward pass itself and pulls the gradient back through it."""
    action, log_prob = distributions.sample_and_log_prob(loc, log_std, key, noise)
    q = critic_apply(jax.lax.stop_gradient(critic_params), obs, action)
    q_pi = q[..., 0] if first_q_only else jnp.min(q, axis=-1)
    loss = jnp.mean(alpha * log_prob - q_pi)
    if l2:
        loss = loss + policy_l2(loc, log_std, l2)
    return loss, log_prob


def alpha_loss(log_alpha: jax.Array, log_prob: jax.Array, target_entropy: float) -> jax.Array:
    """mean_B -alpha (log pi(a~|s) + target_entropy), SAC paper (v2) eq. 18, alpha = exp(log_alpha)."""
    return -jnp.mean(jnp.exp(log_alpha) * jax.lax.stop_gradient(log_prob + target_entropy))


def policy_l2(loc: jax.Array, log_std: jax.Array, coefficient: float) -> jax.Array:
    """coefficient * (mean(mu^2) + mean(log_std^2)): the penalty on the pre-tanh mean and log-std
    of the report's code (coefficient 1e-3 on each term; no factor 1/2)."""
    return coefficient * (jnp.mean(loc**2) + jnp.mean(log_std**2))


def value_target(q_fresh: jax.Array, log_prob: jax.Array, alpha: jax.Array) -> jax.Array:
    """y_v(s) = min_i Q_i(s, a~) - alpha log pi(a~|s), a~ ~ pi(.|s) freshly sampled (the report's
    equation; Spinning Up's first SAC pseudocode, line 12). No gradient flows through it."""
    return jax.lax.stop_gradient(jnp.min(q_fresh, axis=-1) - alpha * log_prob)
