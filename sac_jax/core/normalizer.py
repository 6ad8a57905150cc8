"""Running mean / standard deviation of observations, kept as a pytree inside the agent's state."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

STD_MIN = 1e-6
STD_MAX = 1e6


class RunningStats(NamedTuple):
    count: jax.Array  # () float32: observations seen
    mean: jax.Array  # (obs,)
    m2: jax.Array  # (obs,) sum of squared deviations from the mean


def init(obs_size: int) -> RunningStats:
    zeros = jnp.zeros((obs_size,), jnp.float32)
    return RunningStats(jnp.zeros((), jnp.float32), zeros, zeros)


def update(stats: RunningStats, batch: jax.Array, axis_name: str | None = None) -> RunningStats:
    """Merges a batch (n, obs) into the statistics (Chan et al.'s parallel variance update).

    With `axis_name`, `batch` is one device's equal share of a batch split over that mapped axis:
    the shards' moments are combined exactly (mean of the means; sum of each shard's squared
    deviations plus its size times its mean's squared offset), so every device merges the same
    global batch and the statistics stay identical across devices.
    """
    batch = batch.reshape(-1, stats.mean.shape[-1])
    n = jnp.asarray(batch.shape[0], jnp.float32)
    batch_mean = jnp.mean(batch, axis=0)
    batch_m2 = jnp.sum((batch - batch_mean) ** 2, axis=0)
    if axis_name is not None:
        shard_mean = batch_mean
        batch_mean = jax.lax.pmean(shard_mean, axis_name)
        batch_m2 = jax.lax.psum(batch_m2 + n * (shard_mean - batch_mean) ** 2, axis_name)
        n = jax.lax.psum(n, axis_name)
    total = stats.count + n
    delta = batch_mean - stats.mean
    mean = stats.mean + delta * (n / total)
    m2 = stats.m2 + batch_m2 + delta**2 * (stats.count * n / total)
    return RunningStats(total, mean, m2)


def std(stats: RunningStats) -> jax.Array:
    var = stats.m2 / jnp.maximum(stats.count, 1.0)
    return jnp.clip(jnp.sqrt(var), STD_MIN, STD_MAX)


def normalize(stats: RunningStats, obs: jax.Array, clip: float | None = None) -> jax.Array:
    """(obs - mean) / std, clipped to [-clip, clip] when `clip` is given; the identity until the
    first observation has been counted."""
    normalized = (obs - stats.mean) / std(stats)
    if clip is not None:
        normalized = jnp.clip(normalized, -clip, clip)
    return jnp.where(stats.count > 0, normalized, obs)
