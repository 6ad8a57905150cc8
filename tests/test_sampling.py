"""Emphasising recent experience: the windows follow the ERE schedule, and samples stay in them."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from test_learning import evaluate_pendulum_with

from sac_jax.core import replay, sampling
from sac_jax.presets import preset


def filled_buffer(capacity: int, rows: int) -> replay.ReplayState:
    example = replay.transition_spec(1, 1)
    state = replay.init(capacity, example)
    for start in range(0, rows, 10):
        n = min(10, rows - start)
        values = jnp.arange(start, start + n, dtype=jnp.float32)[:, None]
        batch = replay.Transition(values, values, values[:, 0], values, jnp.zeros(n))
        state = replay.insert(state, batch)
    return state


def test_recent_samples_come_from_the_newest_rows_across_the_wrap():
    state = filled_buffer(capacity=100, rows=250)  # rows 150..249 remain, newest 249 at index 49
    sample = replay.sample_recent(
        state, jax.random.PRNGKey(0), (4, 500), jnp.array([[1], [10], [100], [1000]])
    )
    values = np.asarray(sample.obs[..., 0])
    assert np.all(values[0] == 249)
    assert values[1].min() >= 240 and values[1].max() == 249
    assert values[2].min() == 150 and values[2].max() == 249
    assert values[3].min() >= 150  # clipped to the filled rows


def test_windows_follow_the_ere_schedule():
    size = jnp.asarray(1_000_000)
    k = jnp.arange(1000)
    windows = np.asarray(sampling.ere_windows(size, k, jnp.asarray(0.996), 5000, horizon=1000))
    assert windows[0] == 1_000_000 and np.all(np.diff(windows) <= 0)
    np.testing.assert_allclose(windows[500], 1_000_000 * 0.996**500, rtol=1e-4)
    np.testing.assert_allclose(windows[-1], 1_000_000 * 0.996**999, rtol=1e-4)  # about 18,000
    small = np.asarray(sampling.ere_windows(jnp.asarray(10_000), k, jnp.asarray(0.996), 5000, horizon=1000))
    assert small[0] == 10_000 and small[-1] == 5000 and small[200] == 5000  # the c_min floor
    wrapped = sampling.ere_windows(size, jnp.asarray([999, 1000]), jnp.asarray(0.996), 5000, horizon=1000)
    assert int(wrapped[0]) < int(wrapped[1]) == 1_000_000  # a new burst starts over
    eta_end = sampling.annealed_eta(0.996, jnp.asarray(1_000_000), 1_000_000)
    assert (
        float(eta_end) == 1.0
        and int(sampling.ere_windows(size, jnp.asarray(999), eta_end, 5000, 1000)) == 1_000_000
    )


def test_pendulum_learns_with_ere_sampling():
    config = dataclasses.replace(preset("pendulum"), replay_sampling="ere", ere_min_window=2000)
    mean_return = float(evaluate_pendulum_with(config, 11_000)[0])
    assert mean_return > -300, mean_return
