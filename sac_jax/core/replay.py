"""A fixed-capacity ring buffer that lives on the device as a pytree.

Insertion writes the new rows at a wrapping index (O(rows inserted), never a copy of the whole buffer
when the buffer is donated through `jit`), and sampling draws uniformly from the filled part only
(prioritised sampling keeps its priorities beside the buffer, in sac_jax/core/priority.py).

A buffer may hold fewer rows than its arrays have (`limit`): agents of different replay capacities
then share one program (their arrays stacked at the largest capacity), each ring wrapping at its
own limit. Insertion and sampling then touch exactly the rows that a buffer of `limit` rows would.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp


class Transition(NamedTuple):
    obs: jax.Array  # (..., obs)
    action: jax.Array  # (..., act) in the policy's [-1, 1] space
    reward: jax.Array  # (...,)
    next_obs: jax.Array  # (..., obs) the true next observation, also at an episode's end
    terminal: jax.Array  # (...,) 1.0 where the episode truly terminated (no bootstrap), 0.0 otherwise


class ReplayState(NamedTuple):
    data: Transition  # each leaf (capacity, ...)
    insert_pos: jax.Array  # () int32: next row to write
    size: jax.Array  # () int32: rows filled so far, at most the ring's length
    # () int32: the ring's length when it is shorter than the arrays (see the module's docstring);
    # None for a ring as long as its arrays, which adds no array, so checkpoints keep their layout.
    limit: jax.Array | None = None


def transition_spec(obs_size: int, action_size: int) -> Transition:
    """One transition's zero-filled example, from which the buffer's shapes are built."""
    return Transition(
        obs=jnp.zeros((obs_size,), jnp.float32),
        action=jnp.zeros((action_size,), jnp.float32),
        reward=jnp.zeros((), jnp.float32),
        next_obs=jnp.zeros((obs_size,), jnp.float32),
        terminal=jnp.zeros((), jnp.float32),
    )


def random_transitions(
    key: jax.Array, shape: tuple[int, ...], obs_size: int, action_size: int, terminal_rate: float = 0.0
) -> Transition:
    """Transitions of random values with leading dimensions `shape`, to time or test the update
    without an environment: observations and rewards standard normal, actions uniform in [-1, 1],
    each transition terminal with probability `terminal_rate`."""
    k = jax.random.split(key, 5)
    return Transition(
        obs=jax.random.normal(k[0], (*shape, obs_size)),
        action=jax.random.uniform(k[1], (*shape, action_size), minval=-1, maxval=1),
        reward=jax.random.normal(k[2], shape),
        next_obs=jax.random.normal(k[3], (*shape, obs_size)),
        terminal=(jax.random.uniform(k[4], shape) < terminal_rate).astype(jnp.float32),
    )


def init(capacity: int, example: Transition, limit: jax.Array | int | None = None) -> ReplayState:
    """An empty buffer of `capacity` rows, of which only the first `limit` are used (all when None)."""
    data = jax.tree.map(lambda x: jnp.zeros((capacity, *x.shape), x.dtype), example)
    limit = None if limit is None else jnp.asarray(limit, jnp.int32)
    return ReplayState(data, jnp.zeros((), jnp.int32), jnp.zeros((), jnp.int32), limit)


def capacity(state: ReplayState) -> int:
    """Rows of the buffer's arrays."""
    return jax.tree.leaves(state.data)[0].shape[0]


def ring_length(state: ReplayState) -> jax.Array | int:
    """Rows the ring wraps at: its limit if it has one, else every row of its arrays."""
    return capacity(state) if state.limit is None else state.limit


def nbytes(capacity: int, example: Transition) -> int:
    """Device memory the buffer's arrays take, in bytes."""
    return sum(capacity * x.size * x.dtype.itemsize for x in jax.tree.leaves(example))


def write_index(state: ReplayState, n: int) -> jax.Array:
    """(n,) int32: the rows that the next `insert` of n rows writes (prioritised replay gives the
    same rows their first priority)."""
    return (state.insert_pos + jnp.arange(n, dtype=jnp.int32)) % ring_length(state)


def insert(state: ReplayState, rows: Transition) -> ReplayState:
    """Writes rows (n, ...) at the write index, wrapping around and overwriting the oldest rows.
    With a limit, n must not exceed it (validation checks every agent's replay against num_envs)."""
    cap = capacity(state)
    n = jax.tree.leaves(rows)[0].shape[0]
    if n > cap:
        raise ValueError(f"cannot insert {n} rows into a buffer of capacity {cap}")
    index = write_index(state, n)
    data = jax.tree.map(lambda buf, x: buf.at[index].set(x.astype(buf.dtype)), state.data, rows)
    length = ring_length(state)
    return state._replace(
        data=data,
        insert_pos=((state.insert_pos + n) % length).astype(jnp.int32),
        size=jnp.minimum(state.size + n, length).astype(jnp.int32),
    )


def take(state: ReplayState, index: jax.Array) -> Transition:
    """The rows at `index` (int, any shape); leaves are (*index.shape, ...)."""
    return jax.tree.map(lambda buf: buf[index], state.data)


def uniform_index(state: ReplayState, key: jax.Array, shape: int | tuple[int, ...]) -> jax.Array:
    """Rows drawn uniformly with replacement from the filled ones: int32 of `shape`."""
    shape = (shape,) if isinstance(shape, int) else tuple(shape)
    return jax.random.randint(key, shape, 0, jnp.maximum(state.size, 1))


def recent_index(state: ReplayState, key: jax.Array, shape: tuple[int, ...], window: jax.Array) -> jax.Array:
    """Rows drawn uniformly from the `window` most recently written (window broadcasts to `shape`;
    it is clipped to [1, size]); the write index wraps, so "recent" follows it around the ring."""
    window = jnp.clip(window, 1, jnp.maximum(state.size, 1))
    back = jax.random.randint(key, shape, 0, window)  # 0 = the newest row
    return (state.insert_pos - 1 - back) % ring_length(state)


def sample(state: ReplayState, key: jax.Array, shape: int | tuple[int, ...]) -> Transition:
    """Uniform sample with replacement from the filled rows; leaves are (*shape, ...)."""
    return take(state, uniform_index(state, key, shape))


def sample_recent(
    state: ReplayState, key: jax.Array, shape: tuple[int, ...], window: jax.Array
) -> Transition:
    """Uniform sample from the `window` most recently written rows (`recent_index`)."""
    return take(state, recent_index(state, key, shape, window))
