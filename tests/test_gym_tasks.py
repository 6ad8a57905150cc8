"""The project's MJX tasks: sizes, the Env interface, batching, episodes."""

import os

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs import wrappers
from envs.originals import make_gymnasium, termination_cause

# Gymnasium's observation and action sizes with default options (v5; Ant also v4).
SIZES = {
    "ant": (105, 8),
    "ant-v4": (27, 8),
    "halfcheetah": (17, 6),
    "hopper": (11, 3),
    "walker2d": (17, 6),
    "humanoid": (348, 17),
    "inverted_pendulum": (4, 1),
    "inverted_double_pendulum": (9, 1),
}


@pytest.mark.parametrize("task", sorted(SIZES))
def test_sizes_and_control_range_match_gymnasium_v5(task):
    env = envs.make(task)
    assert (env.observation_size, env.action_size) == SIZES[task]
    assert env.backend == "mjx"
    low, high = wrappers.action_bounds(env)
    space = make_gymnasium(task).action_space
    np.testing.assert_allclose(low, space.low, rtol=1e-7)
    np.testing.assert_allclose(high, space.high, rtol=1e-7)
    assert make_gymnasium(task).observation_space.shape == (env.observation_size,)


@pytest.mark.parametrize("task", sorted(SIZES))
def test_the_model_is_gymnasiums_to_the_bit_loaded_without_a_warning(task, tmp_path, monkeypatch, capfd):
    import mujoco

    from envs.mjx_env import gymnasium_asset, load_gymnasium_model

    xml_file = envs.make(task).xml_file
    monkeypatch.chdir(tmp_path)  # where MuJoCo would write its MUJOCO_LOG.TXT
    capfd.readouterr()
    ours = load_gymnasium_model(xml_file)
    assert capfd.readouterr() == ("", "") and not os.listdir(tmp_path)
    gymnasiums = mujoco.MjModel.from_xml_path(gymnasium_asset(xml_file))
    compared = 0
    for name in dir(gymnasiums):
        value = getattr(gymnasiums, name, None)
        if isinstance(value, np.ndarray) and value.dtype.kind in "fiub":
            np.testing.assert_array_equal(getattr(ours, name), value, err_msg=name)
            compared += 1
    assert compared > 100
    assert ours.opt.timestep == gymnasiums.opt.timestep and ours.nbody == gymnasiums.nbody


def test_ant_without_hip_contacts_drops_the_hip_capsules_floor_contacts_only():
    from mujoco import mjx

    full, filtered = envs.make("ant"), envs.make("ant", hip_contacts=False)
    candidates = [mjx.make_data(env.sys)._impl.contact.dist.shape[0] for env in (full, filtered)]
    assert candidates == [25, 17]  # a capsule against the floor gives two candidate contacts
    changed = [
        full.mj_model.geom(i).name
        for i in range(full.mj_model.ngeom)
        if (full.mj_model.geom_contype[i], full.mj_model.geom_conaffinity[i])
        != (filtered.mj_model.geom_contype[i], filtered.mj_model.geom_conaffinity[i])
    ]
    assert changed == list(full.HIP_GEOMS)
    assert filtered.observation_size == full.observation_size
    assert full.hip_contacts  # Gymnasium's model is the default


def test_gymnasiums_ant_v4_is_ant_v5_without_the_contact_forces_but_pays_the_last_step():
    """What envs.locomotion.AntV4 relies on: Gymnasium's Ant-v4 is Ant-v5 with the contact forces
    neither observed nor charged, to the bit, step for step, except that on the step that
    terminates an episode v4 still pays the healthy reward (1.0) and v5 does not."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Gymnasium: Ant-v4 is out of date
        v4 = gym.make("Ant-v4").unwrapped
    v5 = gym.make("Ant-v5", include_cfrc_ext_in_observation=False, contact_cost_weight=0.0).unwrapped
    obs4, _ = v4.reset(seed=3)
    obs5, _ = v5.reset(seed=3)
    np.testing.assert_array_equal(obs4, obs5)
    rng = np.random.default_rng(0)
    for _ in range(100):
        action = rng.uniform(-1.0, 1.0, 8)
        step4, step5 = v4.step(action), v5.step(action)
        np.testing.assert_array_equal(step4[0], step5[0])
        assert step4[1:4] == step5[1:4] and not step4[2]  # reward, terminated, truncated
    # The torso thrown above the healthy range's top (1.0): both terminate, v4 pays 1.0 more.
    qpos, qvel = v4.data.qpos.copy(), v4.data.qvel.copy()
    qpos[2] = 1.5
    for env in (v4, v5):
        env.set_state(qpos, qvel)
    action = np.zeros(8)
    (obs4, reward4, terminated4, *_), (obs5, reward5, terminated5, *_) = v4.step(action), v5.step(action)
    np.testing.assert_array_equal(obs4, obs5)
    assert terminated4 and terminated5 and reward4 - reward5 == 1.0


@pytest.mark.slow  # an Ant step's compile: about 40 s of a 2-core CPU, as for Ant's own parity
def test_ant_v4_steps_as_gymnasiums_ant_v4_from_the_same_state():
    """Two steps in float32 from a state of Gymnasium's Ant-v4 (the float64 comparison over 50
    steps from several states is tests/test_gym_parity.py's)."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Gymnasium: Ant-v4 is out of date
        theirs = gym.make("Ant-v4").unwrapped
    theirs.reset(seed=1)
    ours = envs.make("ant-v4")
    state = jax.jit(ours.reset_to)(theirs.data.qpos.copy(), theirs.data.qvel.copy())
    step = jax.jit(ours.step)
    for action in (np.full(8, 0.5), np.linspace(-1.0, 1.0, 8)):
        obs, reward, terminated, _, info = theirs.step(action)
        state = step(state, jnp.asarray(action, jnp.float32))
        np.testing.assert_allclose(state.obs, obs, atol=1e-3)
        np.testing.assert_allclose(state.reward, reward, rtol=1e-4, atol=1e-4)
        assert bool(state.done) == terminated and float(state.metrics["reward_contact"]) == 0.0


def test_batched_stepping_equals_unbatched():
    env = envs.make("inverted_pendulum")
    keys = jax.random.split(jax.random.PRNGKey(0), 3)
    actions = jax.random.uniform(jax.random.PRNGKey(1), (3, 1), minval=-1, maxval=1)
    batched = jax.jit(jax.vmap(env.step))(jax.jit(jax.vmap(env.reset))(keys), actions)
    reset, step = jax.jit(env.reset), jax.jit(env.step)
    for i in range(3):
        single = step(reset(keys[i]), actions[i])
        np.testing.assert_allclose(batched.obs[i], single.obs, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(batched.reward[i], single.reward, rtol=1e-5, atol=1e-6)
        assert float(batched.done[i]) == float(single.done)


def test_reset_to_sets_the_state_exactly_and_reset_draws_noise():
    env = envs.make("hopper")
    qpos = env.init_qpos + 0.01
    qvel = env.init_qvel - 0.02
    state = jax.jit(env.reset_to)(qpos, qvel)
    np.testing.assert_allclose(state.pipeline_state.qpos, qpos, rtol=1e-6)
    np.testing.assert_allclose(state.obs[:5], qpos[1:], rtol=1e-6)
    a, b = jax.jit(env.reset)(jax.random.PRNGKey(0)), jax.jit(env.reset)(jax.random.PRNGKey(1))
    assert not np.allclose(a.obs, b.obs)
    assert np.max(np.abs(a.pipeline_state.qpos - env.init_qpos)) <= 5e-3 + 1e-7


def test_inverted_pendulum_terminates_when_the_pole_falls():
    env = wrappers.TimeLimit(envs.make("inverted_pendulum"), 1000)
    state = jax.jit(env.reset)(jax.random.PRNGKey(0))
    step = jax.jit(env.step)
    done_at = None
    for t in range(100):
        state = step(state, jnp.array([3.0]))  # full push: the pole tips over
        if float(state.done):
            done_at = t
            break
    assert done_at is not None and float(state.info["truncation"]) == 0.0
    assert abs(float(state.obs[1])) > 0.2 and float(state.reward) == 0.0


def _playground_installed() -> bool:
    import importlib.util

    return importlib.util.find_spec("mujoco_playground") is not None


@pytest.mark.skipif(_playground_installed(), reason="checks the message shown without the extra")
@pytest.mark.parametrize(
    "task, index, value, cause",
    [
        ("ant", 2, 1.2, "height above 1.0"),
        ("hopper", 1, 0.6, "height below 0.7"),
        ("hopper", 2, 0.5, "angle outside (-0.2, 0.2)"),
        ("walker2d", 1, 2.5, "height outside (0.8, 2.0)"),
        ("walker2d", 2, 1.5, "angle outside (-1, 1)"),
        ("humanoid", 2, 0.9, "height outside (1.0, 2.0)"),
        ("inverted_pendulum", 1, 0.5, "angle outside [-0.2, 0.2]"),
    ],
)
def test_termination_cause_names_the_bound_gymnasium_terminated_on(task, index, value, cause):
    """From a state with qpos[index] = value past one bound, one step of Gymnasium's own task
    terminates, and its terminal observation tells which bound."""
    env = make_gymnasium(task)
    healthy, _ = env.reset(seed=0)
    assert termination_cause(task, healthy) == "unknown"
    qpos = env.unwrapped.init_qpos.copy()
    qpos[index] = value
    env.unwrapped.set_state(qpos, env.unwrapped.init_qvel)
    obs, _, terminated, _, _ = env.step(np.zeros(env.action_space.shape))
    assert terminated and termination_cause(task, obs) == cause
    env.close()


def test_termination_cause_of_bounds_no_single_step_reaches():
    # An Ant's torso below 0.2 is inside the floor, which pushes it out within a step.
    ant = np.zeros(105)
    assert termination_cause("ant", np.concatenate([[0.1], ant[1:]])) == "height below 0.2"
    assert termination_cause("ant", np.concatenate([[np.nan], ant[1:]])) == "not finite"
    assert termination_cause("hopper", np.array([1.2, 0.0, 150.0, 0, 0] + [0.0] * 6)) == (
        "state outside (-100, 100)"
    )
    assert termination_cause("inverted_double_pendulum", np.zeros(9)) == "tip at or below 1.0"
    assert termination_cause("halfcheetah", np.zeros(17)) == "unknown"


def test_playground_tasks_say_how_to_install_the_extra():
    with pytest.raises(envs.UnknownEnvError, match=r"pip install -e '\.\[playground\]'"):
        envs.make("playground-CheetahRun")


@pytest.mark.skipif(not _playground_installed(), reason="needs the playground extra")
def test_playground_task_runs_through_the_wrappers():
    env = envs.make("playground-CartpoleBalance")
    wrapped = wrappers.AutoReset(wrappers.TimeLimit(wrappers.ActionRescale(env), 5))
    state = jax.jit(jax.vmap(wrapped.reset))(jax.random.split(jax.random.PRNGKey(0), 2))
    step = jax.jit(jax.vmap(wrapped.step))
    for _ in range(6):
        state = step(state, jnp.zeros((2, env.action_size)))
    assert state.obs.shape == (2, env.observation_size)
    np.testing.assert_array_equal(state.info["steps"], 1)  # reset after the 5-step limit
