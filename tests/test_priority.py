"""Prioritised replay: the sum tree's sums and sampling, the importance weights, the weighted update
and a short PER run through the compiled loop."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_agent import ACT, CONFIG, OBS, make_batch
from test_loop import SMALL
from test_losses import linear_twin_critic

import envs
from sac_jax.core import distributions, losses, priority
from sac_jax.core.agent import make_agent
from sac_jax.loop.trainer import make_trainer, seed_keys


def assert_consistent(t: priority.SumTree) -> None:
    """Every internal node is exactly the sum of its two children."""
    tree = np.asarray(t.tree)
    nodes = np.arange(1, priority.num_leaves(t))
    np.testing.assert_array_equal(tree[nodes], tree[2 * nodes] + tree[2 * nodes + 1])


def leaves(t: priority.SumTree) -> np.ndarray:
    return np.asarray(t.tree[priority.num_leaves(t) :])


def test_set_keeps_the_sums_exact_also_for_repeated_rows():
    t = priority.init(10)
    assert priority.num_leaves(t) == 16 and float(priority.total(t)) == 0.0
    rng = np.random.default_rng(0)
    set_ = jax.jit(priority.set)
    largest = 1.0
    for _ in range(50):  # many overwrites: recomputed sums cannot drift
        index, values = rng.integers(0, 10, size=6), rng.uniform(0, 3, size=6).astype(np.float32)
        t = set_(t, jnp.asarray(index), jnp.asarray(values))
        largest = max(largest, values.max())
        assert_consistent(t)
    np.testing.assert_allclose(float(priority.total(t)), leaves(t).sum(), rtol=1e-6)
    assert float(t.max_priority) == largest  # the largest ever set, even once overwritten

    t = set_(t, jnp.array([3, 3, 7]), jnp.array([1.0, 2.0, 4.0]))  # row 3 twice
    assert_consistent(t)
    assert leaves(t)[3] in (1.0, 2.0) and leaves(t)[7] == 4.0
    assert float(t.max_priority) >= 4.0


def test_sampling_frequencies_follow_the_priorities():
    priorities = np.arange(1.0, 9.0, dtype=np.float32)  # 8 rows, P(i) = (i + 1) / 36
    t = priority.set(priority.init(8), jnp.arange(8), jnp.asarray(priorities))
    expected = priorities / priorities.sum()
    keys = jax.random.split(jax.random.PRNGKey(0), 200_000)
    # One draw per key (no stratification), then one stratified batch of 200,000.
    index, probability = jax.jit(jax.vmap(lambda k: priority.sample(t, k, 1)))(keys)
    frequency = np.bincount(np.asarray(index).ravel(), minlength=8) / index.size
    np.testing.assert_allclose(frequency, expected, rtol=0.05)
    np.testing.assert_allclose(
        np.asarray(probability).ravel(), expected[np.asarray(index).ravel()], rtol=1e-6
    )
    index, _ = jax.jit(priority.sample, static_argnums=2)(t, jax.random.PRNGKey(1), 200_000)
    frequency = np.bincount(np.asarray(index), minlength=8) / index.size
    np.testing.assert_allclose(frequency, expected, rtol=1e-3)


@pytest.mark.parametrize(
    "written",
    [
        [0.0, 3.0, 0.0, 0.0, 1e-3, 5.0, 0.0],  # zeros between written rows, rows 7..15 unwritten
        [2e-4],  # a single row with a tiny priority, in a tree of 16 leaves
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 7.0],  # the only mass at the last row
    ],
)
def test_zero_priority_and_unwritten_rows_are_never_sampled(written):
    t = priority.set(priority.init(11), jnp.arange(len(written)), jnp.asarray(written, jnp.float32))
    keys = jax.random.split(jax.random.PRNGKey(2), 2000)
    index, probability = jax.jit(jax.vmap(lambda k: priority.sample(t, k, 64)))(keys)
    sampled = np.unique(np.asarray(index))
    assert set(sampled) <= {i for i, p in enumerate(written) if p > 0}, sampled
    assert np.all(np.asarray(probability) > 0)


def test_importance_weights_are_normalised_powers_of_n_p():
    probability = jnp.array([0.1, 0.2, 0.7])
    w = priority.weights(probability, jnp.asarray(10, jnp.int32), jnp.asarray(0.5))
    raw = (10 * np.array([0.1, 0.2, 0.7])) ** -0.5
    np.testing.assert_allclose(w, raw / raw.max(), rtol=1e-6)
    np.testing.assert_array_equal(priority.weights(probability, 10, 0.0), 1.0)
    np.testing.assert_allclose(priority.weights(jnp.full((4,), 0.25), 4, 1.0), 1.0)  # uniform: no correction


def test_weighted_critic_loss():
    params = {"w": jnp.array([1.0, 2.0]), "b": jnp.array([0.0, 1.0])}
    obs, action, target = jnp.array([[1.0], [2.0]]), jnp.array([[0.5], [-1.0]]), jnp.array([2.0, 0.0])
    loss, _ = losses.critic_loss(params, linear_twin_critic, obs, action, target)
    ones, _ = losses.critic_loss(params, linear_twin_critic, obs, action, target, jnp.ones(2))
    assert float(ones) == float(loss) == 7.125
    # Squared errors are (0.25, 1) and (4, 9) (test_losses); weights (2, 0): 2 * 0.25 / 2 + 2 * 4 / 2.
    weighted, _ = losses.critic_loss(params, linear_twin_critic, obs, action, target, jnp.array([2.0, 0.0]))
    assert float(weighted) == pytest.approx(4.25)


@pytest.mark.parametrize("algorithm", ["twin_q", "value"])
def test_unit_weights_give_the_uniform_update(algorithm, key):
    agent = make_agent(dataclasses.replace(CONFIG, algorithm=algorithm), OBS, ACT)
    state, batch = agent.init(key), make_batch(jax.random.PRNGKey(5))
    update_key = jax.random.PRNGKey(11)
    expected = jax.jit(agent.update)(state, batch, update_key)
    new_state, metrics, td_abs = jax.jit(agent.prioritized_update)(
        state, batch, jnp.ones(len(batch.reward)), update_key
    )
    for a, b in zip(jax.tree.leaves(expected), jax.tree.leaves((new_state, metrics)), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)
    assert td_abs.shape == batch.reward.shape and np.all(np.isfinite(td_abs))
    if algorithm == "twin_q":  # |Q_i(s, a) - y| with the critics before the step, mean over i
        key_next, _ = jax.random.split(update_key)
        loc, log_std = agent.actor.apply(state.actor_params, batch.next_obs)
        next_action, next_log_prob = distributions.sample_and_log_prob(loc, log_std, key_next)
        next_q = agent.critic.apply(state.target_critic_params, batch.next_obs, next_action)
        alpha = jnp.exp(state.log_alpha)
        y = losses.soft_q_target(batch.reward, batch.terminal, next_q, next_log_prob, alpha, CONFIG.discount)
        q = agent.critic.apply(state.critic_params, batch.obs, batch.action)
        np.testing.assert_allclose(td_abs, np.abs(q - y[:, None]).mean(axis=1), rtol=1e-5, atol=1e-6)
        # Other weights scale each sample's squared error in the critic loss.
        w = jax.random.uniform(jax.random.PRNGKey(6), batch.reward.shape)
        _, weighted, _ = jax.jit(agent.prioritized_update)(state, batch, w, update_key)
        loss, _ = losses.critic_loss(state.critic_params, agent.critic.apply, batch.obs, batch.action, y, w)
        np.testing.assert_allclose(weighted["critic_loss"], loss, rtol=1e-5)
        assert abs(float(weighted["critic_loss"]) - float(metrics["critic_loss"])) > 1e-4


def test_a_short_prioritized_run_trains_and_moves_the_priorities():
    config = dataclasses.replace(SMALL, replay_sampling="per", updates_per_step=2, total_steps=700)
    trainer = make_trainer(config, envs.make("pendulum"))
    carry = trainer.prefill(trainer.init(seed_keys(0, 1)))
    tree = jax.tree.map(lambda x: x[0], carry.priorities)
    np.testing.assert_array_equal(leaves(tree)[:400], 1.0)  # new rows start at the largest priority
    np.testing.assert_array_equal(leaves(tree)[400:], 0.0)
    for _ in range(trainer.schedule.num_chunks):
        carry, metrics = trainer.train_chunk(carry)
        assert all(np.all(np.isfinite(np.asarray(v))) for v in metrics.values()), metrics
    tree = jax.tree.map(lambda x: x[0], carry.priorities)
    assert_consistent(tree)
    written = leaves(tree)[: int(carry.buffer.size[0])]
    assert int(carry.buffer.size[0]) == 700 and np.all(written > 0)
    assert np.mean(written != 1.0) > 0.3, "updates should have re-prioritised many of the rows"
    assert np.all(leaves(tree)[700:] == 0.0)
    assert float(tree.max_priority) >= written.max()
