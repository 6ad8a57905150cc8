"""Adam or AMSGrad by a flag in the state: each the same arithmetic as optax's own."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from sac_jax.core import optimizers


def _steps(opt, state, params, n=20):
    grads = jax.random.normal(jax.random.PRNGKey(1), (n, *params["w"].shape))
    for i, g in enumerate(grads):
        # Gradients that shrink make AMSGrad's running maximum differ from Adam's current moment.
        updates, state = opt.update({"w": g * (n - i)}, state, params)
        params = optax.apply_updates(params, updates)
    return params


@pytest.mark.parametrize("name", ["adam", "amsgrad"])
def test_the_flag_picks_optax_adam_or_amsgrad(name):
    params = {"w": jnp.linspace(-1.0, 1.0, 12).reshape(3, 4)}
    reference = getattr(optax, name)(3e-2)
    shared = optimizers.adam_or_amsgrad(3e-2)
    state = optimizers.use_amsgrad(shared.init(params), name == "amsgrad")
    expected = _steps(reference, reference.init(params), params)
    got = _steps(shared, state, params)
    np.testing.assert_array_equal(got["w"], expected["w"])


def test_vmapped_agents_each_follow_their_own_flag():
    params = {"w": jnp.ones((2, 3))}
    shared = optimizers.adam_or_amsgrad(1e-1)
    states = jax.vmap(lambda flag: optimizers.use_amsgrad(shared.init(params), flag))(
        jnp.array([False, True])
    )
    grads = {"w": jnp.stack([jnp.full((2, 3), 4.0), jnp.full((2, 3), 4.0)])}
    small = {"w": jnp.stack([jnp.full((2, 3), 0.1), jnp.full((2, 3), 0.1)])}
    update = jax.vmap(shared.update, in_axes=(0, 0, None))
    _, states = update(grads, states, params)
    steps, _ = update(small, states, params)
    # After a large gradient then a small one, AMSGrad's step is the smaller (its denominator keeps
    # the large moment); each agent's equals its optimizer's own.
    for i, name in enumerate(["adam", "amsgrad"]):
        opt = getattr(optax, name)(1e-1)
        s = opt.init(params)
        _, s = opt.update({"w": grads["w"][i]}, s, params)
        expected, _ = opt.update({"w": small["w"][i]}, s, params)
        np.testing.assert_array_equal(steps["w"][i], expected["w"])
    assert abs(float(steps["w"][1, 0, 0])) < abs(float(steps["w"][0, 0, 0]))
