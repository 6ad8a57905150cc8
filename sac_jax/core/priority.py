"""Proportional prioritised experience replay (PER; Schaul et al., 2016): a sum tree on the device.

Transition i is sampled with probability P(i) = p_i / sum_j p_j, where the stored priority p_i is
already raised to alpha: (|delta_i| + eps)^alpha after an update saw it, or the largest priority so
far when it is new, so that every transition is seen at least once soon after it arrives. Its
update is scaled by the importance weight (N P(i))^-beta, normalised by the batch's largest, which
undoes the bias of the non-uniform sampling fully at beta = 1.

The tree is a pytree of fixed shape: node k has children 2k and 2k + 1, the root is node 1 and the
P leaves (P the next power of two >= capacity, so every leaf has the same depth) are nodes
[P, 2P), leaf P + i holding row i of the replay buffer. Rows not written yet keep priority 0 and
are never sampled. Both `set` and `sample` touch O(batch * log P) nodes, never the whole tree.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp


class SumTree(NamedTuple):
    tree: jax.Array  # (2P,) float32: node k holds the sum of its leaves; node 0 is unused
    max_priority: jax.Array  # () float32: the largest priority ever set, given to new rows


def init(capacity: int) -> SumTree:
    """An empty tree over `capacity` rows; the first rows get priority 1, as in the paper."""
    leaves = 1 << max(capacity - 1, 0).bit_length()
    return SumTree(jnp.zeros((2 * leaves,), jnp.float32), jnp.ones((), jnp.float32))


def num_leaves(t: SumTree) -> int:
    return t.tree.shape[-1] // 2


def depth(t: SumTree) -> int:
    """Levels between the root and the leaves."""
    return num_leaves(t).bit_length() - 1


def total(t: SumTree) -> jax.Array:
    return t.tree[1]


def set(t: SumTree, index: jax.Array, priority: jax.Array) -> SumTree:
    """Sets the priorities of rows `index` (int, any shape) and recomputes their ancestors.

    Each ancestor level is recomputed from its two children rather than shifted by the change, so
    sums never drift however long training runs, and a row listed twice leaves the tree consistent
    with whichever of its values the scatter kept.
    """
    index, priority = jnp.ravel(index), jnp.ravel(priority).astype(jnp.float32)
    node = index + num_leaves(t)
    tree = t.tree.at[node].set(priority)
    for _ in range(depth(t)):
        node = node // 2
        tree = tree.at[node].set(tree[2 * node] + tree[2 * node + 1])
    return SumTree(tree, jnp.maximum(t.max_priority, jnp.max(priority)))


def sample(t: SumTree, key: jax.Array, batch_size: int) -> tuple[jax.Array, jax.Array]:
    """Draws `batch_size` rows with probability proportional to priority: (index int32, P(index)).

    Stratified, as in the paper: draw j is uniform in the j-th of batch_size equal segments of the
    total, which spreads a batch over the priority mass. The descent goes right only when the draw
    passes the left sum and the right subtree has mass, so a zero-priority leaf (an unwritten row)
    is never reached, even when rounding puts the draw at or above a subtree's sum. The tree must
    hold some priority (the loop samples only after rows are written).
    """
    mass = total(t)
    segment = mass / batch_size
    u = (jnp.arange(batch_size, dtype=jnp.float32) + jax.random.uniform(key, (batch_size,))) * segment
    u = jnp.minimum(u, jnp.nextafter(mass, 0.0))
    node = jnp.ones((batch_size,), jnp.int32)
    for _ in range(depth(t)):
        left = t.tree[2 * node]
        right_ok = (u >= left) & (t.tree[2 * node + 1] > 0)
        u = jnp.where(right_ok, u - left, u)
        node = 2 * node + right_ok.astype(jnp.int32)
    return node - num_leaves(t), t.tree[node] / mass


def weights(probability: jax.Array, size: jax.Array | int, beta: jax.Array | float) -> jax.Array:
    """Importance weights (size * P(i))^-beta, divided by the batch's largest so that they only
    ever scale updates down (the paper's normalisation, for stability)."""
    w = (jnp.asarray(size, jnp.float32) * probability) ** -beta
    return w / jnp.max(w)
