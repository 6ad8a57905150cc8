"""The tanh-squashed Gaussian policy distribution, as pure functions of (loc, log_std, key).

Actions live in [-1, 1]^A; scaling to an environment's limits happens outside the network
(report section 3.8), in the training loop.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import jax
import jax.numpy as jnp

LOG_STD_MIN = -20.0
LOG_STD_MAX = 2.0
_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)

# (key, shape, dtype) -> eps ~ N(0, I) of that shape: how the policy's noise is drawn.
Noise = Callable[[jax.Array, tuple[int, ...], jnp.dtype], jax.Array]


def sharded_normal(shards: int = 1, axis_name: str | None = None) -> Noise:
    """The noise of a batch split into `shards` equal row blocks, block i drawn from fold_in(key, i).

    A data-parallel update over a mesh axis (`axis_name`) holds one block per device and draws it
    from fold_in(key, axis_index); `shards=N` on one device draws the whole batch the same way, so
    the one-device update on the global batch is, by construction, the N-device update. One shard
    and no axis is plain `jax.random.normal(key, ...)`, the arithmetic of single-device training.
    """
    if axis_name is not None:
        return lambda key, shape, dtype: jax.random.normal(
            jax.random.fold_in(key, jax.lax.axis_index(axis_name)), shape, dtype
        )
    if shards == 1:
        return jax.random.normal

    def blocks(key: jax.Array, shape: tuple[int, ...], dtype) -> jax.Array:
        if shape[0] % shards:
            raise ValueError(f"a batch of {shape[0]} rows does not split into {shards} noise shards")
        block = (shape[0] // shards, *shape[1:])
        return jnp.concatenate(
            [jax.random.normal(jax.random.fold_in(key, i), block, dtype) for i in range(shards)]
        )

    return blocks


def bound_log_std(
    raw: jax.Array,
    mode: str = "clip",
    low: float = LOG_STD_MIN,
    high: float = LOG_STD_MAX,
) -> jax.Array:
    """Keeps the network's log-std output inside [low, high] (report section 3.4).

    "clip" is the official SAC code's choice; "tanh" rescales smoothly, as OpenAI's TensorFlow
    SAC does, so the gradient never vanishes at the bounds.
    """
    if mode == "clip":
        return jnp.clip(raw, low, high)
    if mode == "tanh":
        return low + 0.5 * (high - low) * (jnp.tanh(raw) + 1.0)
    raise ValueError(f"unknown log_std mode {mode!r}; use 'clip' or 'tanh'")


def _tanh_log_det_jacobian(u: jax.Array) -> jax.Array:
    # log(1 - tanh(u)^2) = 2 * (log 2 - u - softplus(-2u)), finite for any |u|, unlike the naive form,
    # which becomes log(0) once tanh(u) rounds to 1.
    return 2.0 * (math.log(2.0) - u - jax.nn.softplus(-2.0 * u))


def sample_and_log_prob(
    loc: jax.Array, log_std: jax.Array, key: jax.Array, noise: Noise = jax.random.normal
) -> tuple[jax.Array, jax.Array]:
    """Reparameterised sample a = tanh(loc + std * eps) and its log-density under the squashed law.

    Gradients flow from the action and the log-prob back to loc and log_std (report section 3.7).

    Args:
      loc: (..., A) pre-tanh mean.
      log_std: (..., A) bounded log standard deviation.
      key: PRNG key for eps ~ N(0, I).
      noise: how eps is drawn from the key (see `sharded_normal`); plain normal by default.

    Returns:
      action (..., A) in (-1, 1) and log_prob (...,) summed over action dimensions.
    """
    eps = noise(key, loc.shape, loc.dtype)
    u = loc + jnp.exp(log_std) * eps
    gaussian_log_prob = -0.5 * eps**2 - log_std - _HALF_LOG_2PI
    log_prob = jnp.sum(gaussian_log_prob - _tanh_log_det_jacobian(u), axis=-1)
    return jnp.tanh(u), log_prob


def log_prob(loc: jax.Array, log_std: jax.Array, pre_tanh: jax.Array) -> jax.Array:
    """Log-density of tanh(pre_tanh) under the squashed Gaussian, summed over action dims."""
    z = (pre_tanh - loc) * jnp.exp(-log_std)
    gaussian_log_prob = -0.5 * z**2 - log_std - _HALF_LOG_2PI
    return jnp.sum(gaussian_log_prob - _tanh_log_det_jacobian(pre_tanh), axis=-1)


def mode(loc: jax.Array) -> jax.Array:
    """The deterministic action used for evaluation: tanh(mean)."""
    return jnp.tanh(loc)
