import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import integrate

from sac_jax.core import distributions


def _reference_log_prob(loc, log_std, action):
    """float64 change of variables: log N(atanh(a); loc, std) - log(1 - a^2), summed over dims."""
    loc, log_std, action = (np.asarray(x, np.float64) for x in (loc, log_std, action))
    u = np.arctanh(action)
    std = np.exp(log_std)
    gauss = -0.5 * ((u - loc) / std) ** 2 - np.log(std) - 0.5 * np.log(2 * np.pi)
    return np.sum(gauss - np.log1p(-(action**2)), axis=-1)


def test_sample_log_prob_matches_float64_change_of_variables():
    keys = jax.random.split(jax.random.PRNGKey(1), 3)
    loc = jax.random.normal(keys[0], (64, 3))
    log_std = jax.random.uniform(keys[1], (64, 3), minval=-2.0, maxval=0.5)
    action, log_prob = distributions.sample_and_log_prob(loc, log_std, keys[2])
    assert action.shape == (64, 3) and log_prob.shape == (64,)
    assert np.all(np.abs(action) < 1)
    # Compare where float32 can still represent atanh(action) accurately.
    ok = np.all(np.abs(np.asarray(action)) < 0.999, axis=-1)
    assert ok.sum() > 40
    ref = _reference_log_prob(loc, log_std, action)
    np.testing.assert_allclose(np.asarray(log_prob)[ok], ref[ok], rtol=1e-4, atol=1e-3)


def test_log_prob_is_a_density_on_minus_one_one():
    # One-dimensional density integrates to 1 over (-1, 1).
    loc, log_std = 0.7, np.log(0.8)
    density = lambda a: np.exp(_reference_log_prob([loc], [log_std], [a]))
    total, _ = integrate.quad(density, -1 + 1e-12, 1 - 1e-12, limit=200)
    assert total == pytest.approx(1.0, abs=1e-6)
    # And the JAX formula agrees with the reference at interior points (via pre-tanh values).
    u = jnp.linspace(-3, 3, 13)[:, None]
    ours = distributions.log_prob(jnp.full_like(u, loc), jnp.full_like(u, log_std), u)
    ref = _reference_log_prob(
        np.full(u.shape, loc), np.full(u.shape, log_std), np.tanh(np.asarray(u, np.float64))
    )
    np.testing.assert_allclose(ours, ref, rtol=1e-5, atol=1e-4)


def test_log_prob_is_finite_far_in_the_tails():
    # The naive log(1 - tanh(u)^2) is -inf here in float32; the stable form is not.
    u = jnp.array([[30.0], [-30.0]])
    lp = distributions.log_prob(jnp.zeros_like(u), jnp.zeros_like(u), u)
    assert np.all(np.isfinite(lp))
    expected = -0.5 * 30.0**2 - 0.5 * np.log(2 * np.pi) - 2 * (np.log(2) - 30.0)
    np.testing.assert_allclose(lp, [expected, expected], rtol=1e-5)


def test_reparameterised_gradient_flows_to_loc_and_log_std():
    def f(loc, log_std):
        action, log_prob = distributions.sample_and_log_prob(loc, log_std, jax.random.PRNGKey(3))
        return jnp.sum(action) + jnp.sum(log_prob)

    g_loc, g_std = jax.grad(f, argnums=(0, 1))(jnp.zeros((4, 2)), jnp.zeros((4, 2)))
    assert np.all(np.abs(g_loc) > 0) and np.all(np.abs(g_std) > 0)


def test_mode_is_tanh_of_mean():
    loc = jnp.array([[-2.0, 0.0, 0.5]])
    np.testing.assert_allclose(distributions.mode(loc), np.tanh(loc))


@pytest.mark.parametrize("mode", ["clip", "tanh"])
def test_log_std_bounds(mode):
    raw = jnp.array([-1e3, -25.0, -3.0, 0.0, 1.0, 5.0, 1e3])
    bounded = distributions.bound_log_std(raw, mode)
    assert np.all(bounded >= -20.0) and np.all(bounded <= 2.0)
    if mode == "clip":
        np.testing.assert_array_equal(bounded, np.clip(raw, -20, 2))
    else:
        assert np.all(np.diff(np.asarray(bounded)) >= 0)
        np.testing.assert_allclose(bounded[3], -9.0)  # the midpoint of [-20, 2] at raw = 0


def test_unknown_log_std_mode_is_an_error():
    with pytest.raises(ValueError, match="clip"):
        distributions.bound_log_std(jnp.zeros(2), "sigmoid")
