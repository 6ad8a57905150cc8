"""The tanh-squashed Gaussian policy distribution, as pure functions of (loc, log_std, key).

Actions live in [-1, 1]^A; scaling to an environment's limits happens outside the network
(report section 3.8), in the training loop.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

LOG_STD_MIN = -20.0
LOG_STD_MAX = 2.0
_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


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


def sample_and_log_prob(loc: jax.Array, log_std: jax.Array, key: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Reparameterised sample a = tanh(loc + std * eps) and its log-density under the squashed law.

    Gradients flow from the action and the log-prob back to loc and log_std (report section 3.7).

    Args:
      loc: (..., A) pre-tanh mean.
      log_std: (..., A) bounded log standard deviation.
      key: PRNG key for eps ~ N(0, I).

    Returns:
      action (..., A) in (-1, 1) and log_prob (...,) summed over action dimensions.
    """
    eps = jax.random.normal(key, loc.shape, loc.dtype)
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
