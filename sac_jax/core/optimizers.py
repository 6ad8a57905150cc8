"""Adam or AMSGrad chosen per agent, so that the report's optimizer study runs in one program.

`adam_or_amsgrad(lr)` keeps AMSGrad's state (count, first and second moments and the running
maximum of the bias-corrected second moment) plus a flag, and divides by the running maximum
where the flag is set (AMSGrad, as optax.amsgrad) and by the bias-corrected second moment where
it is not (Adam, as optax.adam): optax's own arithmetic, the same bit for bit
(tests/test_optimizers.py). The flag is an array of the state: vmapped agents each carry their
own, set by `use_amsgrad` after `init`.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax


class AdamOrAmsgradState(NamedTuple):
    count: jax.Array  # () int32
    mu: optax.Params
    nu: optax.Params
    nu_max: optax.Params  # kept by Adam agents too (unused), so that every agent has one shape
    amsgrad: jax.Array  # () bool


def scale_by_adam_or_amsgrad(
    b1: float = 0.9, b2: float = 0.999, eps: float = 1e-8, eps_root: float = 0.0
) -> optax.GradientTransformation:
    def init(params) -> AdamOrAmsgradState:
        zeros = optax.tree.zeros_like(params)
        return AdamOrAmsgradState(jnp.zeros([], jnp.int32), zeros, zeros, zeros, jnp.zeros([], bool))

    def update(updates, state: AdamOrAmsgradState, params=None):
        del params
        mu = optax.tree.update_moment(updates, state.mu, b1, 1)
        nu = optax.tree.update_moment_per_elem_norm(updates, state.nu, b2, 2)
        count = optax.safe_increment(state.count)
        mu_hat = optax.tree.bias_correction(mu, b1, count)
        nu_hat = optax.tree.bias_correction(nu, b2, count)
        nu_max = jax.tree.map(jnp.maximum, state.nu_max, nu_hat)
        denominator = jax.tree.map(lambda a, b: jnp.where(state.amsgrad, a, b), nu_max, nu_hat)
        updates = jax.tree.map(lambda m, v: m / (jnp.sqrt(v + eps_root) + eps), mu_hat, denominator)
        return updates, AdamOrAmsgradState(count, mu, nu, nu_max, state.amsgrad)

    return optax.GradientTransformation(init, update)


def adam_or_amsgrad(learning_rate: float) -> optax.GradientTransformation:
    """optax.adam(learning_rate) or optax.amsgrad(learning_rate), by the flag in its state."""
    return optax.chain(scale_by_adam_or_amsgrad(), optax.scale_by_learning_rate(learning_rate))


def use_amsgrad(tree, amsgrad: jax.Array | bool):
    """`tree` (an agent state, say) with the flag of every adam_or_amsgrad state in it set."""
    flag = jnp.asarray(amsgrad, bool)
    return jax.tree.map(
        lambda s: s._replace(amsgrad=flag) if isinstance(s, AdamOrAmsgradState) else s,
        tree,
        is_leaf=lambda s: isinstance(s, AdamOrAmsgradState),
    )
