"""Which replay rows an update sees: uniform (SAC's default) or emphasising recent experience.

Emphasising Recent Experience (ERE; Wang and Ross, 2019) samples update k of a burst of K updates
uniformly from the c_k most recent transitions, c_k = max(N * eta^(k * 1000 / K), c_min), N the
filled size, so early updates of a burst see the whole buffer and late ones mostly recent data; eta
is annealed linearly to 1 (uniform) over training. The paper runs K updates after each episode;
here updates follow every batched env step, so the burst is the last `horizon` updates (k = update
counter mod horizon, horizon = the episode length), which gives the same schedule of windows.
Prioritised replay (replay_sampling 'per') samples by priority instead, from sac_jax/core/priority.py.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def annealed_eta(eta0: float, env_steps: jax.Array, total_steps: int) -> jax.Array:
    """eta0 at the start, 1 at total_steps (the paper's linear annealing)."""
    progress = jnp.clip(env_steps / total_steps, 0.0, 1.0)
    return eta0 + (1.0 - eta0) * progress


def ere_windows(
    size: jax.Array, update_index: jax.Array, eta: jax.Array, min_window: int, horizon: int
) -> jax.Array:
    """c_k for each update index: max(size * eta^((k mod horizon) * 1000 / horizon), min_window),
    at most size; int32 with the shape of update_index."""
    k = (update_index % horizon).astype(jnp.float32)
    c = size.astype(jnp.float32) * eta ** (k * 1000.0 / horizon)
    c = jnp.maximum(c, float(min_window))
    return jnp.minimum(c, size.astype(jnp.float32)).astype(jnp.int32)
