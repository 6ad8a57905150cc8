"""The compiled loop: what it stores, how it bootstraps, and that seeds vmap exactly."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs.pendulum import Pendulum
from sac_jax.config import SACConfig, TrainConfig
from sac_jax.loop.trainer import ChunkControl, agent_keys, make_schedule, make_trainer, seed_keys

SMALL = TrainConfig(
    env="pendulum",
    num_envs=2,
    total_steps=600,
    start_steps=400,
    learning_starts=400,
    updates_per_step=1,
    eval_every=100,
    episode_length=50,
    buffer_size=1000,
    eval_episodes=2,
    sac=SACConfig(hidden_sizes=(8,), batch_size=16),
)


def test_schedule_counts_env_steps():
    schedule = make_schedule(SMALL)
    assert schedule.prefill_steps == 200 and schedule.chunk_steps == 50 and schedule.num_chunks == 2
    assert schedule.env_steps_after(2, SMALL.num_envs) == 600


def test_buffer_bootstraps_through_time_outs_only():
    trainer = make_trainer(SMALL, envs.make("pendulum"))
    carry = trainer.prefill(trainer.init(seed_keys(0, 1)))
    data = jax.tree.map(lambda x: np.asarray(x[0, :400]), carry.buffer.data)
    assert int(carry.buffer.size[0]) == 400 and int(carry.env_steps[0]) == 400
    # Rows are written step by step, 2 envs per step: row 2 t + e holds env e's step t.
    obs, next_obs = data.obs.reshape(200, 2, 3), data.next_obs.reshape(200, 2, 3)
    terminal = data.terminal.reshape(200, 2)
    np.testing.assert_array_equal(terminal, 0.0)  # pendulum only ever times out
    ends = np.arange(49, 200, 50)  # the last step of each 50-step episode
    inside = np.setdiff1d(np.arange(199), ends)
    np.testing.assert_array_equal(next_obs[inside], obs[inside + 1])
    # At a time-out next_obs is the episode's true last observation, not the next episode's first.
    assert not np.allclose(next_obs[ends[:-1]], obs[ends[:-1] + 1])
    np.testing.assert_allclose(np.linalg.norm(next_obs[ends, :, :2], axis=-1), 1.0, rtol=1e-5)


def test_timeout_terminal_stores_time_outs_as_terminations():
    config = dataclasses.replace(SMALL, timeout_terminal=True, time_feature=True)
    trainer = make_trainer(config, envs.make("pendulum"))
    carry = trainer.prefill(trainer.init(seed_keys(0, 1)))
    data = jax.tree.map(lambda x: np.asarray(x[0, :400]), carry.buffer.data)
    terminal = data.terminal.reshape(200, 2)
    ends = np.arange(49, 200, 50)
    expected = np.zeros((200, 2))
    expected[ends] = 1.0
    np.testing.assert_array_equal(terminal, expected)
    # The time feature (last entry) reads a remaining fraction of 0 exactly at those time-outs.
    np.testing.assert_allclose(data.next_obs.reshape(200, 2, 4)[ends, :, -1], 0.0, atol=1e-6)


def test_staggered_starts_cut_each_first_episode_at_its_own_step_and_only_the_first():
    config = dataclasses.replace(
        SMALL, num_envs=4, timeout_terminal=True, time_feature=True, stagger_episode_starts=True
    )
    trainer = make_trainer(config, envs.make("pendulum"))
    carry = trainer.prefill(trainer.init(seed_keys(0, 1)))
    data = jax.tree.map(lambda x: np.asarray(x[0, :400]), carry.buffer.data)
    obs, terminal = data.obs.reshape(100, 4, 4), data.terminal.reshape(100, 4)
    # The time feature of each env's first row tells how far its first episode was cut.
    elapsed = np.rint((1.0 - obs[0, :, -1]) * 50).astype(int)
    assert np.all((0 <= elapsed) & (elapsed < 50)) and len(set(elapsed)) > 1
    expected = np.zeros((100, 4))
    for env, k in enumerate(elapsed):
        expected[np.arange(49 - k, 100, 50), env] = 1.0  # the cut first episode, then whole ones
    np.testing.assert_array_equal(terminal, expected)
    # The physics starts where the unstaggered run's does: only the clock differs.
    plain = make_trainer(dataclasses.replace(config, stagger_episode_starts=False), envs.make("pendulum"))
    plain_obs = np.asarray(plain.prefill(plain.init(seed_keys(0, 1))).buffer.data.obs[0, :4])
    np.testing.assert_array_equal(obs[0, :, :-1], plain_obs[:, :-1])
    np.testing.assert_array_equal(plain_obs[:, -1], 1.0)


def test_true_terminations_are_stored_as_terminal():
    config = dataclasses.replace(SMALL, env="probe-two-step", learning_starts=20, total_steps=40)
    trainer = make_trainer(config, envs.make("probe-two-step"))
    carry = trainer.prefill(trainer.init(seed_keys(0, 1)))
    terminal = np.asarray(carry.buffer.data.terminal[0, :20]).reshape(10, 2)
    np.testing.assert_array_equal(terminal[:, 0], [0, 1] * 5)


def test_seeds_vmapped_equal_separate_runs():
    two = dataclasses.replace(SMALL, num_seeds=2, seed=3)
    results = {}
    for name, config, keys in [
        ("both", two, seed_keys(3, 2)),
        ("first", SMALL, seed_keys(3, 1)),
        ("second", SMALL, seed_keys(4, 1)),
    ]:
        trainer = make_trainer(config, envs.make("pendulum"))
        carry = trainer.prefill(trainer.init(keys))
        carry, metrics = trainer.train_chunk(carry)
        results[name] = (carry.sac.actor_params, metrics["critic_loss"])
    for i, name in enumerate(["first", "second"]):
        for a, b in zip(jax.tree.leaves(results[name]), jax.tree.leaves(results["both"]), strict=True):
            np.testing.assert_allclose(a[0], b[i], rtol=1e-4, atol=1e-6)
    # And the two agents really differ.
    a0 = jax.tree.leaves(results["both"][0])[0]
    assert not np.allclose(a0[0], a0[1])


def _assert_each_variant_equals_its_own_run(carry, metrics, alone_configs):
    """Agents are variant-major: agent v * num_seeds + s is variant v's seed s, and learns as a
    run of that variant alone does (to the tolerance of vmapped seeds, above)."""
    for v, alone in enumerate(alone_configs):
        t = make_trainer(alone, envs.make("pendulum"))
        c, m = t.train_chunk(t.prefill(t.init(seed_keys(alone.seed, alone.num_seeds))))
        for x, y in zip(
            jax.tree.leaves((c.sac.actor_params, m["critic_loss"])),
            jax.tree.leaves((carry.sac.actor_params, metrics["critic_loss"])),
            strict=True,
        ):
            np.testing.assert_allclose(x, y[2 * v : 2 * v + 2], rtol=1e-4, atol=1e-6)


def test_variants_of_several_buffer_sizes_in_one_program_equal_runs_of_their_own():
    # The report's buffer study in one program: each agent keeps only its variant's newest rows.
    stacked = dataclasses.replace(SMALL, num_seeds=2, seed=3, buffer_sizes=(1000, 300))
    trainer = make_trainer(stacked, envs.make("pendulum"))
    carry = trainer.prefill(trainer.init(agent_keys(stacked)))
    carry, metrics = trainer.train_chunk(carry)  # 500 transitions per agent by now
    np.testing.assert_array_equal(carry.buffer.size, [500, 500, 300, 300])
    np.testing.assert_array_equal(carry.buffer.insert_pos, [500, 500, 200, 200])
    assert not np.any(carry.buffer.data.obs[2:, 300:])  # the small variant's rows past its capacity
    alone = [dataclasses.replace(SMALL, num_seeds=2, seed=3, buffer_size=b) for b in (1000, 300)]
    _assert_each_variant_equals_its_own_run(carry, metrics, alone)
    # The capacity matters: the two variants' agents of one seed have learnt differently.
    loss = np.asarray(metrics["critic_loss"])
    assert loss[0] != loss[2]


def test_adam_and_amsgrad_variants_in_one_program_equal_runs_of_their_own():
    stacked = dataclasses.replace(SMALL, num_seeds=2, seed=3, optimizers=("adam", "amsgrad"))
    trainer = make_trainer(stacked, envs.make("pendulum"))
    carry, metrics = trainer.train_chunk(trainer.prefill(trainer.init(agent_keys(stacked))))
    np.testing.assert_array_equal(carry.sac.critic_opt_state[0].amsgrad, [False, False, True, True])
    alone = [
        dataclasses.replace(SMALL, num_seeds=2, seed=3, sac=dataclasses.replace(SMALL.sac, optimizer=name))
        for name in ("adam", "amsgrad")
    ]
    _assert_each_variant_equals_its_own_run(carry, metrics, alone)
    loss = np.asarray(metrics["critic_loss"])
    assert loss[0] != loss[2]  # the optimizer matters


def test_evaluation_reports_one_return_per_episode_and_seed():
    config = dataclasses.replace(SMALL, num_seeds=2, eval_episodes=3)
    trainer = make_trainer(config, envs.make("pendulum"))
    carry = trainer.init(seed_keys(0, 2))
    result = trainer.evaluate(carry, jax.random.split(jax.random.PRNGKey(0), 2))
    assert result.episode_return.shape == (2, 3)
    np.testing.assert_array_equal(result.episode_length, 50)
    assert np.all(result.episode_return < 0)


class WeakMetricPendulum(Pendulum):
    """Pendulum whose step sets a metric from a Python float, as Brax's Ant does for its survival
    reward: a weakly typed array in the state after the first step."""

    def reset(self, rng):
        state = super().reset(rng)
        return state.replace(metrics={"bonus": jnp.zeros((), jnp.float32)})

    def step(self, state, action):
        stepped = super().step(state, action)
        return stepped.replace(metrics={"bonus": jnp.broadcast_to(1.0, stepped.reward.shape)})


@pytest.mark.parametrize("fused_eval", [False, True])
def test_a_chunk_hands_back_the_types_it_took_so_it_compiles_once(fused_eval):
    config = dataclasses.replace(SMALL, fused_eval=fused_eval)
    trainer = make_trainer(config, WeakMetricPendulum())
    carry = trainer.init(seed_keys(0, 1))
    if not fused_eval:
        carry = trainer.prefill(carry)
    keys = jax.random.split(jax.random.PRNGKey(1), 1)

    def types(tree):
        return jax.tree.map(lambda x: (x.dtype, x.weak_type), tree)

    for chunk in range(2):
        before = types(carry)
        if fused_eval:  # an evaluation begins in the first chunk and runs on in the second
            control = ChunkControl(
                keys, np.int32(0 if chunk == 0 else -1), np.bool_(True), np.int32(100 * chunk)
            )
            carry, _ = trainer.train_chunk(carry, control)
        else:
            carry, _ = trainer.train_chunk(carry)
        assert types(carry) == before
    assert trainer.train_chunk._cache_size() == 1
