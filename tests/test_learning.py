"""The learner learns: probe environments with known values, and Pendulum solved on a CPU."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

import envs
from sac_jax.config import SACConfig, TrainConfig
from sac_jax.loop.trainer import make_trainer, seed_keys
from sac_jax.presets import preset

PROBE = TrainConfig(
    num_envs=8,
    total_steps=8_000,
    start_steps=1_000,
    learning_starts=512,
    updates_per_step=2,
    eval_every=8_000,
    episode_length=10,
    buffer_size=4_096,
    eval_episodes=2,
    sac=SACConfig(
        hidden_sizes=(32, 32),
        batch_size=64,
        actor_lr=3e-3,
        critic_lr=3e-3,
        autotune_alpha=False,
        alpha=0.0,
        discount=0.9,
    ),
)


def train(config: TrainConfig):
    """Runs the compiled loop of `config` to its end; returns the trainer and the final carry."""
    trainer = make_trainer(config, envs.make(config.env))
    carry = trainer.prefill(trainer.init(seed_keys(config.seed, config.num_seeds)))
    for _ in range(trainer.schedule.num_chunks):
        carry, _ = trainer.train_chunk(carry)
    return trainer, carry


def evaluate_pendulum(total_steps: int, num_seeds: int) -> np.ndarray:
    """Mean deterministic return per seed after training Pendulum's preset for total_steps."""
    return evaluate_pendulum_with(dataclasses.replace(preset("pendulum"), num_seeds=num_seeds), total_steps)


def evaluate_pendulum_with(config: TrainConfig, total_steps: int) -> np.ndarray:
    num_seeds = config.num_seeds
    config = dataclasses.replace(config, total_steps=total_steps)
    trainer, carry = train(config)
    result = trainer.evaluate(carry, jax.random.split(jax.random.PRNGKey(42), num_seeds))
    return np.mean(result.episode_return, axis=1)


def train_probe(env_name, **sac_overrides):
    config = dataclasses.replace(PROBE, env=env_name, sac=dataclasses.replace(PROBE.sac, **sac_overrides))
    trainer, carry = train(config)
    state = jax.tree.map(lambda x: x[0], carry.sac)
    return trainer.agent, state


def q_values(agent, state, obs, actions):
    obs = jnp.tile(jnp.asarray(obs, jnp.float32), (len(actions), 1))
    return np.asarray(agent.critic.apply(state.critic_params, obs, jnp.asarray(actions)[:, None]))


def test_one_step_constant_reward_gives_q_equal_reward():
    agent, state = train_probe("probe-constant")
    q = q_values(agent, state, [1.0], [-1.0, -0.5, 0.0, 0.5, 1.0])
    np.testing.assert_allclose(q, 1.0, atol=0.05)


def test_reward_equal_to_action_picks_the_best_action():
    agent, state = train_probe("probe-action", alpha=0.01)
    action = agent.act_deterministic(state, jnp.ones((1, 1)))
    assert float(action[0, 0]) > 0.9
    q = q_values(agent, state, [1.0], [-1.0, 0.0, 1.0])
    np.testing.assert_allclose(q, np.array([[-1.0] * 2, [0.0] * 2, [1.0] * 2]), atol=0.15)


def test_two_steps_discount_the_second_reward():
    agent, state = train_probe("probe-two-step")
    q_first = q_values(agent, state, [1.0, 0.0], [-0.5, 0.0, 0.5])
    q_second = q_values(agent, state, [0.0, 1.0], [-0.5, 0.0, 0.5])
    np.testing.assert_allclose(q_second, 1.0, atol=0.05)
    np.testing.assert_allclose(q_first, 0.9, atol=0.05)  # gamma * 1


def test_pendulum_is_solved_within_a_cpu_budget():
    """Random play scores about -1,200 on Pendulum; SAC reaches about -150 within 10k steps."""
    mean_return = float(evaluate_pendulum(11_000, num_seeds=1)[0])
    assert mean_return > -300, mean_return


def test_pendulum_three_seeds_all_learn():
    """--num-seeds: three agents in one compiled program each learn on their own."""
    returns = evaluate_pendulum(15_000, num_seeds=3)
    assert np.all(returns > -300), returns
