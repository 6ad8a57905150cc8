import jax.numpy as jnp
import numpy as np

from sac_jax import normalizer


def test_running_stats_match_numpy_over_all_batches():
    rng = np.random.default_rng(0)
    batches = [rng.normal(3.0, 2.0, size=(n, 4)).astype(np.float32) for n in (1, 7, 50, 3)]
    stats = normalizer.init(4)
    for b in batches:
        stats = normalizer.update(stats, jnp.asarray(b))
    data = np.concatenate(batches)
    assert float(stats.count) == len(data)
    np.testing.assert_allclose(stats.mean, data.mean(0), rtol=1e-5)
    np.testing.assert_allclose(normalizer.std(stats), data.std(0), rtol=1e-4)
    normalized = normalizer.normalize(stats, jnp.asarray(data))
    np.testing.assert_allclose(np.mean(normalized, 0), 0, atol=1e-4)
    np.testing.assert_allclose(np.std(normalized, 0), 1, atol=1e-3)


def test_identity_before_any_observation_and_safe_on_constant_features():
    stats = normalizer.init(2)
    obs = jnp.array([[5.0, -1.0]])
    np.testing.assert_array_equal(normalizer.normalize(stats, obs), obs)
    stats = normalizer.update(stats, jnp.array([[1.0, 2.0], [1.0, 4.0]]))
    out = normalizer.normalize(stats, jnp.array([[1.0, 3.0]]))
    assert np.all(np.isfinite(out))
    np.testing.assert_allclose(out, [[0.0, 0.0]])
