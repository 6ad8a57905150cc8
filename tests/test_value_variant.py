"""The original SAC with a value network (--algorithm value, the report's implementation) and the
policy L2 penalty: structure, the losses it minimises, and that it learns."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_learning import PROBE, evaluate_pendulum_with, train

from sac_jax.config import SACConfig
from sac_jax.core import losses
from sac_jax.core.agent import make_agent
from sac_jax.core.replay import Transition
from sac_jax.presets import named, preset

VALUE = SACConfig(algorithm="value", hidden_sizes=(16, 16), batch_size=8, autotune_alpha=False, alpha=0.2)


def batch(key, obs_size=3, action_size=2, n=8):
    k = jax.random.split(key, 4)
    return Transition(
        obs=jax.random.normal(k[0], (n, obs_size)),
        action=jax.random.uniform(k[1], (n, action_size), minval=-1, maxval=1),
        reward=jax.random.normal(k[2], (n,)),
        next_obs=jax.random.normal(k[3], (n, obs_size)),
        terminal=jnp.array([0.0, 1.0] * (n // 2)),
    )


def test_state_holds_q_networks_a_value_network_and_only_a_value_target():
    agent = make_agent(VALUE, 3, 2)
    state = agent.init(jax.random.PRNGKey(0))
    assert set(state.critic_params) == {"q", "v"}
    assert jax.tree.structure(state.target_critic_params) == jax.tree.structure(state.critic_params["v"])
    new_state, metrics = jax.jit(agent.update)(state, batch(jax.random.PRNGKey(1)), jax.random.PRNGKey(2))
    assert {"critic_loss", "value_loss", "actor_loss", "q_mean"} <= set(metrics)
    assert all(np.isfinite(float(v)) for v in metrics.values())
    # The target V moved by tau toward the updated V, and nothing else was touched by Polyak.
    tau = VALUE.tau
    expected = jax.tree.map(
        lambda online, old: tau * online + (1 - tau) * old,
        new_state.critic_params["v"],
        state.target_critic_params,
    )
    for a, b in zip(jax.tree.leaves(expected), jax.tree.leaves(new_state.target_critic_params), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)


def test_losses_match_the_original_sac_definitions():
    """Recomputes the update's three losses from the pre-update parameters, by hand."""
    agent = make_agent(VALUE, 3, 2)
    state = agent.init(jax.random.PRNGKey(0))
    data, key = batch(jax.random.PRNGKey(1)), jax.random.PRNGKey(2)
    _, metrics = agent.update(state, data, key)
    from sac_jax.core import distributions
    from sac_jax.core.networks import Value

    value = Value(VALUE.hidden_sizes, VALUE.activation, VALUE.init)
    loc, log_std = agent.actor.apply(state.actor_params, data.obs)
    a_fresh, log_prob = distributions.sample_and_log_prob(loc, log_std, key)
    q_fresh = agent.critic.apply(state.critic_params["q"], data.obs, a_fresh)
    alpha = VALUE.alpha
    y_v = jnp.min(q_fresh, axis=-1) - alpha * log_prob
    v = value.apply(state.critic_params["v"], data.obs)
    y_q = data.reward + VALUE.discount * (1 - data.terminal) * value.apply(
        state.target_critic_params, data.next_obs
    )
    q = agent.critic.apply(state.critic_params["q"], data.obs, data.action)
    np.testing.assert_allclose(metrics["value_loss"], jnp.mean((v - y_v) ** 2), rtol=1e-5)
    np.testing.assert_allclose(
        metrics["critic_loss"], jnp.sum(jnp.mean((q - y_q[:, None]) ** 2, axis=0)), rtol=1e-5
    )
    np.testing.assert_allclose(metrics["actor_loss"], jnp.mean(alpha * log_prob - q_fresh[:, 0]), rtol=1e-5)


def test_policy_l2_adds_the_penalty_on_mean_and_log_std():
    loc = jnp.array([[1.0, -2.0]])
    log_std = jnp.array([[0.5, -1.0]])
    # The report's code: 1e-3 * mean(mu^2) + 1e-3 * mean(log_std^2), mu^2 = (1, 4), log_std^2 = (0.25, 1).
    assert float(losses.policy_l2(loc, log_std, 1e-3)) == pytest.approx(1e-3 * 2.5 + 1e-3 * 0.625)
    # LeCun-normal init: the report's init makes the policy's outputs too small to see a penalty.
    agent = make_agent(SACConfig(hidden_sizes=(16, 16), init="flax"), 3, 2)
    state = agent.init(jax.random.PRNGKey(0))
    obs, key = 3.0 * jax.random.normal(jax.random.PRNGKey(1), (8, 3)), jax.random.PRNGKey(2)
    args = (state.actor_params, agent.actor.apply, state.critic_params, agent.critic.apply, obs, 0.2, key)
    plain, _ = losses.actor_loss(*args)
    penalised, _ = losses.actor_loss(*args, 1e-3)
    loc, log_std = agent.actor.apply(state.actor_params, obs)
    assert float(penalised - plain) == pytest.approx(float(losses.policy_l2(loc, log_std, 1e-3)), rel=1e-3)


def test_value_variant_learns_a_one_step_constant_reward():
    config = dataclasses.replace(
        PROBE, env="probe-constant", sac=dataclasses.replace(PROBE.sac, algorithm="value", policy_l2=1e-3)
    )
    trainer, carry = train(config)
    state = jax.tree.map(lambda x: x[0], carry.sac)
    obs = jnp.ones((5, 1))
    q = trainer.agent.critic.apply(state.critic_params["q"], obs, jnp.linspace(-1, 1, 5)[:, None])
    np.testing.assert_allclose(q, 1.0, atol=0.05)


def test_the_report_preset_sets_the_original_sac_and_it_solves_pendulum():
    report = named("report", "pendulum")
    assert report.sac.algorithm == "value" and report.sac.policy_l2 == 1e-3 and not report.sac.autotune_alpha
    assert report.sac.init == "report"
    assert (report.sac.alpha, report.sac.tau, report.sac.batch_size, report.start_steps) == (
        0.2,
        0.005,
        256,
        10_000,
    )
    # The report's algorithm with Pendulum's sizes and schedule (a CPU budget).
    pendulum = preset("pendulum")
    sac = dataclasses.replace(
        pendulum.sac, algorithm="value", autotune_alpha=False, alpha=0.2, policy_l2=1e-3, tau=0.005
    )
    mean_return = float(evaluate_pendulum_with(dataclasses.replace(pendulum, sac=sac), 11_000)[0])
    assert mean_return > -300, mean_return
