import dataclasses

import jax.numpy as jnp
import numpy as np

from sac_jax.core import normalizer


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


def test_a_feature_constant_through_the_warm_up_is_clipped_not_scaled_by_a_million():
    # A contact force that never fired in the warm-up has std STD_MIN; its first value of 0.5
    # would reach the networks as 5e5 (the fast preset's critic loss jumped to 1.7e5 from this).
    stats = normalizer.update(normalizer.init(2), jnp.array([[0.0, 1.0], [0.0, 3.0]]))
    obs = jnp.array([[0.5, 2.0], [-0.5, 30.0]])
    np.testing.assert_allclose(normalizer.normalize(stats, obs), [[5e5, 0.0], [-5e5, 28.0]], rtol=1e-5)
    np.testing.assert_allclose(normalizer.normalize(stats, obs, clip=10.0), [[10.0, 0.0], [-10.0, 10.0]])


def test_the_agent_acts_on_clipped_observations_and_old_runs_keep_no_clip(key):
    from sac_jax.config import SACConfig, TrainConfig, from_dict, to_dict
    from sac_jax.core.agent import make_agent

    sac = SACConfig(hidden_sizes=(8,), normalize_observations=True, obs_clip=3.0)
    agent = make_agent(sac, 2, 1)
    state = agent.init(key)
    state = state._replace(obs_stats=normalizer.update(state.obs_stats, jnp.array([[0.0, 1.0], [0.0, 3.0]])))
    far, past_the_clip = jnp.array([[7.0, 2.0]]), jnp.array([[5e-6, 2.0]])  # 7e6 and 5 std from the mean
    act = agent.act_deterministic
    np.testing.assert_array_equal(act(state, far), act(state, past_the_clip))
    unclipped = make_agent(dataclasses.replace(sac, obs_clip=None), 2, 1).act_deterministic
    assert not np.array_equal(unclipped(state, far), unclipped(state, past_the_clip))

    assert from_dict(to_dict(TrainConfig())).sac.obs_clip == 10.0
    saved = to_dict(TrainConfig())
    del saved["sac"]["obs_clip"]  # a config.json written before the field existed
    assert from_dict(saved).sac.obs_clip is None
