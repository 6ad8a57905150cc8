import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sac_jax.core import replay


def rows(start, n, obs_size=2, act_size=1):
    ids = jnp.arange(start, start + n, dtype=jnp.float32)
    return replay.Transition(
        obs=jnp.tile(ids[:, None], (1, obs_size)),
        action=jnp.tile(ids[:, None], (1, act_size)),
        reward=ids,
        next_obs=jnp.tile(ids[:, None] + 0.5, (1, obs_size)),
        terminal=jnp.zeros((n,)),
    )


def test_insert_wraps_around_and_overwrites_the_oldest():
    state = replay.init(5, replay.transition_spec(2, 1))
    insert = jax.jit(replay.insert, donate_argnums=0)
    state = insert(state, rows(0, 3))
    assert int(state.size) == 3 and int(state.insert_pos) == 3
    state = insert(state, rows(3, 3))  # rows 3, 4 fill the end; row 5 wraps to slot 0
    assert int(state.size) == 5 and int(state.insert_pos) == 1
    np.testing.assert_array_equal(state.data.reward, [5, 1, 2, 3, 4])
    np.testing.assert_array_equal(state.data.next_obs[:, 0], [5.5, 1.5, 2.5, 3.5, 4.5])
    state = insert(state, rows(6, 5))  # a whole capacity at once
    np.testing.assert_array_equal(state.data.reward, [10, 6, 7, 8, 9])
    assert int(state.insert_pos) == 1 and int(state.size) == 5


def test_capacity_is_fixed_and_independent_of_what_is_inserted():
    state = replay.init(7, replay.transition_spec(3, 2))
    shapes = jax.tree.map(lambda x: x.shape, state.data)
    for i in range(4):
        state = replay.insert(state, rows(3 * i, 3, 3, 2))
    assert jax.tree.map(lambda x: x.shape, state.data) == shapes


def test_sampling_draws_only_filled_rows():
    state = replay.init(1000, replay.transition_spec(2, 1))
    state = replay.insert(state, rows(100, 10))  # rewards 100..109 in slots 0..9
    batch = jax.jit(replay.sample, static_argnums=2)(state, jax.random.PRNGKey(0), (4, 500))
    assert batch.reward.shape == (4, 500) and batch.obs.shape == (4, 500, 2)
    values = np.unique(np.asarray(batch.reward))
    np.testing.assert_array_equal(values, np.arange(100, 110))  # all filled rows, nothing else
    # Rows stay intact: obs, action and next_obs of one sample belong to the same transition.
    np.testing.assert_array_equal(batch.obs[..., 0], batch.reward)
    np.testing.assert_array_equal(batch.next_obs[..., 0], batch.reward + 0.5)


def test_sampling_is_roughly_uniform():
    state = replay.insert(replay.init(8, replay.transition_spec(1, 1)), rows(0, 8, 1, 1))
    batch = replay.sample(state, jax.random.PRNGKey(1), 80_000)
    counts = np.bincount(np.asarray(batch.reward, int), minlength=8)
    np.testing.assert_allclose(counts / 80_000, 1 / 8, atol=0.01)


def _buffer_copies(hlo: str) -> list[str]:
    return [line for line in hlo.splitlines() if re.search(r"= f32\[100000[,\]]\S* copy\(", line)]


def test_donated_insert_writes_in_place():
    """With the buffer donated, the compiled insert scatters into it: no buffer-sized copy."""
    state = replay.init(100_000, replay.transition_spec(4, 2))
    new_rows = rows(0, 8, 4, 2)
    donated = jax.jit(replay.insert, donate_argnums=0).lower(state, new_rows).compile().as_text()
    assert "scatter" in donated and _buffer_copies(donated) == []
    # Without donation XLA must copy every leaf first, which the same check sees.
    kept = jax.jit(replay.insert).lower(state, new_rows).compile().as_text()
    assert len(_buffer_copies(kept)) == 5


def test_memory_estimate():
    spec = replay.transition_spec(27, 8)
    # obs + next_obs + action + reward + terminal = (27 + 27 + 8 + 1 + 1) float32 = 256 bytes
    assert replay.nbytes(1_000_000, spec) == 256 * 1_000_000
    state = replay.init(1000, spec)
    assert sum(x.nbytes for x in jax.tree.leaves(state.data)) == replay.nbytes(1000, spec)


def test_inserting_more_than_capacity_is_an_error():
    with pytest.raises(ValueError, match="capacity"):
        replay.insert(replay.init(2, replay.transition_spec(2, 1)), rows(0, 3))


def test_a_ring_shorter_than_its_arrays_behaves_as_a_buffer_of_that_capacity():
    # Variants of several capacities share one program with arrays of the largest (config.buffer_sizes).
    example = replay.transition_spec(2, 1)
    short, limited = replay.init(4, example), replay.init(10, example, limit=4)
    insert = jax.jit(replay.insert)
    for start, n in [(0, 3), (3, 3), (6, 4), (10, 1)]:
        short, limited = insert(short, rows(start, n)), insert(limited, rows(start, n))
        assert int(limited.insert_pos) == int(short.insert_pos) and int(limited.size) == int(short.size)
        np.testing.assert_array_equal(replay.write_index(limited, 3), replay.write_index(short, 3))
        for a, b in zip(jax.tree.leaves(limited.data), jax.tree.leaves(short.data), strict=True):
            np.testing.assert_array_equal(a[:4], b)
            np.testing.assert_array_equal(a[4:], 0)  # the rows past the limit are never written
    key = jax.random.PRNGKey(0)
    for draw in (
        lambda s: replay.sample(s, key, (3, 8)),
        lambda s: replay.sample_recent(s, key, (3, 8), jnp.array([1, 2, 4])[:, None]),
    ):
        for a, b in zip(jax.tree.leaves(draw(limited)), jax.tree.leaves(draw(short)), strict=True):
            np.testing.assert_array_equal(a, b)
    # Under vmap the limit is each agent's own: one program, two capacities.
    both = jax.vmap(lambda limit: replay.init(10, example, limit))(jnp.array([10, 4]))
    both = jax.vmap(insert, in_axes=(0, None))(both, rows(0, 7))
    np.testing.assert_array_equal(both.size, [7, 4])
    np.testing.assert_array_equal(both.data.reward[1, :4], [4, 5, 6, 3])
