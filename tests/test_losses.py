"""Loss values checked against arithmetic written out by hand on tiny linear 'networks'."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sac_jax.core import losses


def linear_twin_critic(params, obs, action):
    # Q_i(s, a) = w_i * (s + a) + b_i for two critics: (batch, 2)
    return (obs[:, 0] + action[:, 0])[:, None] * params["w"] + params["b"]


def test_soft_q_target_by_hand():
    # sample 0: min(3, 5) - 0.2 * (-1) = 3.2; y = 1 + 0.9 * 3.2 = 3.88
    # sample 1: terminal, so y = r = 2 (no bootstrap)
    y = losses.soft_q_target(
        reward=jnp.array([1.0, 2.0]),
        terminal=jnp.array([0.0, 1.0]),
        next_q=jnp.array([[3.0, 5.0], [4.0, 1.0]]),
        next_log_prob=jnp.array([-1.0, 0.5]),
        alpha=jnp.asarray(0.2),
        discount=0.9,
    )
    np.testing.assert_allclose(y, [3.88, 2.0], rtol=1e-6)


def test_critic_loss_by_hand():
    params = {"w": jnp.array([1.0, 2.0]), "b": jnp.array([0.0, 1.0])}
    obs, action = jnp.array([[1.0], [2.0]]), jnp.array([[0.5], [-1.0]])
    # s + a = [1.5, 1.0]; Q_1 = [1.5, 1.0]; Q_2 = [4.0, 3.0]; y = [2, 0]
    # critic 1: ((1.5 - 2)^2 + (1 - 0)^2) / 2 = 0.625; critic 2: ((4 - 2)^2 + (3 - 0)^2) / 2 = 6.5
    loss, q = losses.critic_loss(params, linear_twin_critic, obs, action, jnp.array([2.0, 0.0]))
    assert float(loss) == pytest.approx(7.125)
    np.testing.assert_allclose(q, [[1.5, 4.0], [1.0, 3.0]])
    # d loss / d b_1 = mean(2 (Q_1 - y)) = (2 * -0.5 + 2 * 1) / 2 = 0.5; d / d b_2 = (4 + 6) / 2 = 5
    grads = jax.grad(
        lambda p: losses.critic_loss(p, linear_twin_critic, obs, action, jnp.array([2.0, 0.0]))[0]
    )(params)
    np.testing.assert_allclose(grads["b"], [0.5, 5.0], rtol=1e-6)


def test_actor_loss_by_hand():
    key = jax.random.PRNGKey(7)
    obs = jnp.array([[1.0], [2.0]])
    critic_params = {"w": jnp.array([1.0, 2.0]), "b": jnp.array([0.0, 1.0])}
    actor_params = {"m": jnp.asarray(0.3)}
    log_std = np.log(0.5)

    def actor_apply(p, obs):
        loc = jnp.full((obs.shape[0], 1), p["m"])
        return loc, jnp.full_like(loc, log_std)

    loss, log_prob = losses.actor_loss(
        actor_params, actor_apply, critic_params, linear_twin_critic, obs, jnp.asarray(0.2), key
    )
    # The sample is a = tanh(m + std * eps) with eps = normal(key, (2, 1)).
    eps = np.asarray(jax.random.normal(key, (2, 1)), np.float64)[:, 0]
    u = 0.3 + 0.5 * eps
    a = np.tanh(u)
    expected_log_prob = -0.5 * eps**2 - log_std - 0.5 * np.log(2 * np.pi) - np.log(1 - a**2)
    s = np.array([1.0, 2.0])
    q1, q2 = 1.0 * (s + a) + 0.0, 2.0 * (s + a) + 1.0
    expected = np.mean(0.2 * expected_log_prob - np.minimum(q1, q2))
    np.testing.assert_allclose(log_prob, expected_log_prob, rtol=1e-5)
    assert float(loss) == pytest.approx(expected, rel=1e-5)


def test_actor_loss_does_not_differentiate_the_critic():
    obs = jnp.ones((3, 1))
    critic_params = {"w": jnp.array([1.0, 2.0]), "b": jnp.array([0.0, 1.0])}
    actor_apply = lambda p, o: (jnp.full((o.shape[0], 1), p["m"]), jnp.full((o.shape[0], 1), -1.0))
    g = jax.grad(
        lambda c: losses.actor_loss(
            {"m": jnp.asarray(0.1)},
            actor_apply,
            c,
            linear_twin_critic,
            obs,
            jnp.asarray(0.2),
            jax.random.PRNGKey(0),
        )[0]
    )(critic_params)
    np.testing.assert_array_equal(g["w"], 0.0)
    np.testing.assert_array_equal(g["b"], 0.0)


def test_alpha_loss_by_hand():
    # alpha = 0.5; log pi = [-1, -3]; target entropy -1
    # loss = -mean(0.5 * (log pi + target)) = -0.5 * ((-2) + (-4)) / 2 = 1.5
    log_alpha = jnp.log(0.5)
    log_prob = jnp.array([-1.0, -3.0])
    assert float(losses.alpha_loss(log_alpha, log_prob, -1.0)) == pytest.approx(1.5)
    # d/d log_alpha is the same expression (d alpha / d log_alpha = alpha): positive, so gradient
    # descent lowers alpha while the policy's entropy (2 here) exceeds the target (1).
    grad = jax.grad(losses.alpha_loss)(log_alpha, log_prob, -1.0)
    assert float(grad) == pytest.approx(1.5)
