import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs import wrappers


def rollout(env, key, actions):
    state = env.reset(key)
    step = jax.jit(env.step)
    states = []
    for a in actions:
        state = step(state, a)
        states.append(state)
    return states


def test_time_limit_truncates_and_keeps_terminations_apart():
    env = wrappers.AutoReset(wrappers.TimeLimit(envs.make("pendulum"), 5))
    states = rollout(env, jax.random.PRNGKey(0), [jnp.zeros(1)] * 12)
    done = [float(s.done) for s in states]
    trunc = [float(s.info["truncation"]) for s in states]
    assert done == [0, 0, 0, 0, 1] * 2 + [0, 0]
    assert trunc == done  # pendulum never terminates: every end is a time-out
    # A true termination is not a truncation.
    probe = wrappers.AutoReset(wrappers.TimeLimit(envs.make("probe-two-step"), 100))
    states = rollout(probe, jax.random.PRNGKey(0), [jnp.zeros(1)] * 4)
    assert [float(s.done) for s in states] == [0, 1, 0, 1]
    assert [float(s.info["truncation"]) for s in states] == [0, 0, 0, 0]


def test_auto_reset_keeps_the_terminal_observation_and_draws_fresh_noise():
    env = wrappers.AutoReset(wrappers.TimeLimit(envs.make("pendulum"), 3))
    state = env.reset(jax.random.PRNGKey(0))
    step = jax.jit(env.step)
    first_obs = []
    for _ in range(3):
        first_obs.append(np.asarray(state.obs))
        for t in range(3):
            prev = state
            state = step(state, jnp.ones(1))
            if t < 2:
                np.testing.assert_array_equal(state.info["terminal_obs"], state.obs)
        # The episode's last observation follows from the physics; obs is the next episode's start.
        expected_last = jax.jit(envs.make("pendulum").step)(prev.replace(info={}), jnp.ones(1)).obs
        np.testing.assert_allclose(state.info["terminal_obs"], expected_last, rtol=1e-6)
        assert not np.allclose(state.info["terminal_obs"], state.obs)
        assert int(state.info["steps"]) == 0
    # Every episode starts from its own random state.
    assert len({tuple(np.round(o, 6)) for o in first_obs}) == 3


def test_action_rescale_maps_unit_box_to_control_range():
    class Recorder(envs.pendulum.Pendulum):
        def step(self, state, action):
            return state.replace(reward=action[0])

    env = wrappers.ActionRescale(Recorder())
    state = env.reset(jax.random.PRNGKey(0))
    for unit, torque in [(-1.0, -2.0), (0.0, 0.0), (0.5, 1.0), (1.0, 2.0)]:
        assert float(env.step(state, jnp.array([unit])).reward) == pytest.approx(torque)


def test_time_feature_appends_the_remaining_fraction():
    env = wrappers.TimeFeature(wrappers.TimeLimit(envs.make("pendulum"), 4), 4)
    assert env.observation_size == 4
    state = env.reset(jax.random.PRNGKey(0))
    fractions = [float(state.obs[-1])]
    for _ in range(3):
        state = env.step(state, jnp.zeros(1))
        fractions.append(float(state.obs[-1]))
    assert fractions == [1.0, 0.75, 0.5, 0.25]


def test_elapsed_steps_shorten_the_first_episode_and_show_in_the_time_feature():
    env = wrappers.AutoReset(wrappers.TimeFeature(wrappers.TimeLimit(envs.make("pendulum"), 4), 4))
    fresh = env.reset(jax.random.PRNGKey(0))
    state = wrappers.with_elapsed_steps(env, fresh, 3)
    np.testing.assert_array_equal(state.obs[:-1], fresh.obs[:-1])  # the physics is untouched
    assert float(state.obs[-1]) == 0.25 and float(state.info["terminal_obs"][-1]) == 0.25
    step = jax.jit(env.step)
    done = []
    for _ in range(5):
        state = step(state, jnp.zeros(1))
        done.append(float(state.done))
    assert done == [1, 0, 0, 0, 1]  # one step left in the first episode, then whole ones
    assert float(state.info["truncation"]) == 1.0


def test_registry_lists_known_names_on_a_typo():
    with pytest.raises(envs.UnknownEnvError) as err:
        envs.make("antt")
    message = str(err.value)
    assert "antt" in message and "ant" in message and "halfcheetah" in message and "\n" not in message
    for name in ("ant", "halfcheetah", "hopper", "walker2d", "humanoid", "inverted_pendulum"):
        assert name in envs.names() and f"brax-{name}" in envs.names()


def test_brax_mjx_environment_steps_with_the_wrappers():
    env = envs.make("brax-inverted_pendulum")
    assert env.backend == "mjx"
    low, high = wrappers.action_bounds(env)
    np.testing.assert_array_equal(low, [-3.0]) and np.testing.assert_array_equal(high, [3.0])
    wrapped = wrappers.AutoReset(wrappers.TimeLimit(wrappers.ActionRescale(env), 10))
    state = jax.jit(jax.vmap(wrapped.reset))(jax.random.split(jax.random.PRNGKey(0), 2))
    step = jax.jit(jax.vmap(wrapped.step))
    for _ in range(3):
        state = step(state, jnp.ones((2, 1)))
    assert state.obs.shape == (2, env.observation_size)
    assert np.all(np.isfinite(state.obs)) and state.info["terminal_obs"].shape == state.obs.shape


def test_brax_observation_size_is_traced_not_run():
    """Brax's own observation_size runs reset op by op (a thousand compiles for its Ant; 20 s on
    a CPU even for its InvertedPendulum, so the expected size is written out: 2 qpos + 2 qvel)."""
    env = envs.make("brax-inverted_pendulum")
    base = env.unwrapped
    expected = 4
    seen = []

    def reset(rng):
        seen.append(isinstance(rng, jax.core.Tracer))
        return type(base).reset(base, rng)

    base.reset = reset
    assert env.observation_size == expected
    assert env.observation_size == expected and seen == [True]  # traced once, then cached


@pytest.mark.parametrize("name", ["brax-inverted_pendulum", "brax-hopper"])
def test_a_step_returns_the_dtypes_of_the_state_it_was_given(name):
    """Brax's envs return some fields as weakly typed floats after a step; a jitted step would
    then compile twice, for the state reset returns and for its own."""
    env = wrappers.AutoReset(wrappers.TimeLimit(wrappers.ActionRescale(envs.make(name)), 10))
    first = jax.eval_shape(env.reset, jax.random.PRNGKey(0))
    action = jax.ShapeDtypeStruct((env.action_size,), jnp.float32)
    assert jax.eval_shape(env.step, first, action) == first
    batch = jax.eval_shape(jax.vmap(env.reset), jax.random.split(jax.random.PRNGKey(0), 3))
    actions = jax.ShapeDtypeStruct((3, env.action_size), jnp.float32)
    assert jax.eval_shape(env.step_batch, batch, actions) == batch


def staggered_batch(env, n, key):
    """n envs whose episodes are at different steps, so that they end at different times."""
    state = jax.vmap(env.reset)(jax.random.split(key, n))
    state.info["steps"] = jnp.arange(n, dtype=jnp.int32)
    return state


def test_batched_step_equals_vmapped_step_with_and_without_ended_episodes():
    env = wrappers.AutoReset(wrappers.TimeLimit(envs.make("pendulum"), 6))
    n = 4
    by_vmap = by_batch = staggered_batch(env, n, jax.random.PRNGKey(0))
    vmapped, batched = jax.jit(jax.vmap(env.step)), jax.jit(env.step_batch)
    ended = []
    for t in range(12):
        action = jnp.sin(jnp.arange(n, dtype=jnp.float32) + t)[:, None]
        by_vmap, by_batch = vmapped(by_vmap, action), batched(by_batch, action)
        jax.tree.map(np.testing.assert_array_equal, by_batch, by_vmap)
        ended.append(bool(jnp.any(by_vmap.done)))
    assert True in ended and False in ended  # both sides of the cond were taken


def test_batched_step_under_a_named_seed_axis_keeps_one_real_cond():
    env = wrappers.AutoReset(wrappers.TimeLimit(envs.make("pendulum"), 3))
    seeds, n = 2, 3
    state = jax.vmap(lambda k: staggered_batch(env, n, k))(jax.random.split(jax.random.PRNGKey(1), seeds))
    action = jnp.zeros((seeds, n, 1))
    step = jax.vmap(lambda s, a: env.step_batch(s, a, axis_names=("seed",)), axis_name="seed")
    jaxpr = str(jax.make_jaxpr(step)(state, action))
    assert "cond[" in jaxpr  # a condition batched over the seeds would have become a select
    for _ in range(4):
        expected = jax.jit(jax.vmap(jax.vmap(env.step)))(state, action)
        state = jax.jit(step)(state, action)
        jax.tree.map(np.testing.assert_array_equal, state, expected)
