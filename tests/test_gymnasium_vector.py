"""`envs.as_gymnasium`: the MJX InvertedPendulum as a `gymnasium.vector.VectorEnv`."""

from __future__ import annotations

import gymnasium
import jax
import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence
from gymnasium.utils.passive_env_checker import check_action_space, check_obs, check_observation_space
from gymnasium.vector import AutoresetMode
from gymnasium.wrappers.vector import RecordEpisodeStatistics

import envs

# As many envs as test_evaluate's episodes: every vector env of this size shares one set of programs.
NUM_ENVS = 4
LIMIT = 6  # short enough that some random-action episodes reach it, long enough that others fall


def fresh(obs: np.ndarray) -> bool:
    """A first observation of InvertedPendulum: qpos and qvel within the reset noise of 0.01."""
    return bool(np.all(np.abs(obs) <= 0.01 + 1e-6))


def test_spaces_and_data_pass_gymnasiums_checks():
    vector = envs.as_gymnasium("inverted_pendulum", NUM_ENVS, episode_length=LIMIT)
    assert isinstance(vector, gymnasium.vector.VectorEnv) and vector.num_envs == NUM_ENVS
    assert vector.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    original = gymnasium.make("InvertedPendulum-v5")
    assert vector.single_action_space == original.action_space  # the control range, float32
    assert vector.single_observation_space.shape == original.observation_space.shape
    check_action_space(vector.single_action_space)
    check_observation_space(vector.single_observation_space)
    assert vector.action_space == gymnasium.vector.utils.batch_space(vector.single_action_space, NUM_ENVS)

    obs, info = vector.reset(seed=123)
    again, _ = vector.reset(seed=123)
    assert data_equivalence(obs, again, exact=True) and info == {}  # Gymnasium's determinism check
    assert not np.allclose(vector.reset(seed=124)[0], obs)
    for row in obs:
        check_obs(row, vector.single_observation_space, "reset")
    assert obs in vector.observation_space and all(fresh(row) for row in obs)

    vector.action_space.seed(5)
    actions = [vector.action_space.sample() for _ in range(8)]
    runs = []
    for _ in range(2):
        first, _ = vector.reset(seed=123)
        kept = first.copy()
        steps = [vector.step(a) for a in actions]
        assert np.array_equal(first, kept)  # a step leaves the arrays it returned before alone
        runs.append(steps)
    assert data_equivalence(runs[0], runs[1], exact=True)
    for obs, rewards, terminations, truncations, infos in runs[0]:
        check_obs(obs[0], vector.single_observation_space, "step")
        assert rewards.shape == terminations.shape == truncations.shape == (NUM_ENVS,)
        assert terminations.dtype == truncations.dtype == np.bool_
        assert set(infos) <= {"reward_survive", "_reward_survive"}  # Gymnasium's info name
        assert obs.flags.writeable and rewards.flags.writeable and terminations.flags.writeable
    with pytest.raises(ValueError, match="actions of shape"):
        vector.step(np.zeros((NUM_ENVS + 1, 1)))


def sb3_style_loop(mode: str, steps: int):
    """Random actions through Gymnasium's RecordEpisodeStatistics, storing transitions as SB3 and
    CleanRL do: with SameStep the transition's next observation is infos["final_obs"] where an
    episode ended; with NextStep the step after an end starts the next episode and is not stored."""
    vector = envs.as_gymnasium("inverted_pendulum", NUM_ENVS, episode_length=LIMIT, autoreset_mode=mode)
    recorded = RecordEpisodeStatistics(vector)
    obs, _ = recorded.reset(seed=0)
    recorded.action_space.seed(0)
    stored, episodes, starts = [], [], []
    ended = np.zeros(NUM_ENVS, bool)
    returns, lengths = np.zeros(NUM_ENVS), np.zeros(NUM_ENVS, int)
    for _ in range(steps):
        actions = recorded.action_space.sample()
        next_obs, rewards, terminations, truncations, infos = recorded.step(actions)
        real_next_obs = next_obs.copy()
        for i in range(NUM_ENVS):
            if mode == "NextStep" and ended[i]:  # the autoreset step: a new episode begins
                assert rewards[i] == 0 and not terminations[i] and not truncations[i]
                starts.append(next_obs[i])
                continue
            if mode == "SameStep" and (terminations[i] or truncations[i]):
                assert infos["_final_obs"][i]
                real_next_obs[i] = infos["final_obs"][i]
                starts.append(next_obs[i])
            stored.append((obs[i], actions[i], rewards[i], real_next_obs[i], terminations[i], truncations[i]))
            returns[i] += rewards[i]
            lengths[i] += 1
        ended = terminations | truncations
        if ended.any():
            assert np.array_equal(infos["_episode"], ended)
            for i in np.flatnonzero(ended):
                assert infos["episode"]["r"][i] == returns[i] and infos["episode"]["l"][i] == lengths[i]
                episodes.append((lengths[i], bool(terminations[i]), bool(truncations[i])))
                returns[i], lengths[i] = 0, 0
        obs = next_obs
    # No step, reset or autoreset compiled a second program.
    assert vector._jitted.advance._cache_size() == 1 and vector._jitted.reset._cache_size() == 1
    return stored, episodes, starts


@pytest.mark.parametrize("autoreset_mode", ["SameStep", "NextStep"])
def test_an_sb3_style_loop_of_random_actions(autoreset_mode):
    stored, episodes, starts = sb3_style_loop(autoreset_mode, steps=30)
    assert len(stored) >= 20 and len(episodes) >= NUM_ENVS and starts
    assert all(fresh(obs) for obs in starts)
    for _, action, reward, next_obs, terminated, _ in stored:
        # InvertedPendulum-v5: the pole past 0.2 rad ends the episode, and that step pays nothing.
        assert terminated == (abs(next_obs[1]) > 0.2) and reward == (0.0 if terminated else 1.0)
        assert -3 <= action[0] <= 3
    assert all(length <= LIMIT for length, _, _ in episodes)
    assert all(truncated == (length == LIMIT) for length, _, truncated in episodes)
    kinds = {(terminated, truncated) for _, terminated, truncated in episodes}
    assert (True, False) in kinds and (False, True) in kinds  # both ends occur


def test_the_same_states_and_rewards_as_the_brax_interface_env():
    """Each env's first episode step by step against the unwrapped task stepped alone (the
    program test_gym_tasks compiles too), then the autoreset that follows it."""
    vector = envs.as_gymnasium("inverted_pendulum", NUM_ENVS, episode_length=LIMIT)
    task = envs.make("inverted_pendulum")
    step = jax.jit(task.step)
    vector.reset(seed=3)
    states = [jax.tree.map(lambda x, i=i: x[i], vector.state.replace(info={})) for i in range(NUM_ENVS)]
    rng = np.random.default_rng(0)
    ended = np.zeros(NUM_ENVS, bool)
    restarted = np.zeros(NUM_ENVS, bool)
    t = 0
    while not restarted.all():
        actions = rng.uniform(-3, 3, (NUM_ENVS, 1)).astype(np.float32)
        obs, rewards, terminations, truncations, _ = vector.step(actions)
        qpos = np.asarray(vector.state.pipeline_state.qpos)
        for i in range(NUM_ENVS):
            if ended[i] and not restarted[i]:  # NextStep: this step starts the next episode
                assert rewards[i] == 0 and fresh(obs[i]) and int(vector.state.info["steps"][i]) == 0
                restarted[i] = True
            elif not ended[i]:
                states[i] = step(states[i], actions[i])
                np.testing.assert_allclose(obs[i], states[i].obs, rtol=1e-5, atol=1e-6)
                np.testing.assert_allclose(qpos[i], states[i].pipeline_state.qpos, rtol=1e-5, atol=1e-6)
                assert rewards[i] == float(states[i].reward)
                assert terminations[i] == bool(states[i].done) and truncations[i] == (t + 1 == LIMIT)
                ended[i] = terminations[i] or truncations[i]
        t += 1
    assert t <= LIMIT + 1


def test_disabled_autoreset_restarts_only_the_masked_envs():
    vector = envs.as_gymnasium("inverted_pendulum", NUM_ENVS, episode_length=2, autoreset_mode="Disabled")
    vector.reset(seed=0)
    push = np.full((NUM_ENVS, 1), 3.0, np.float32)  # the cart moves off its start at once
    vector.step(push)
    assert vector.step(push)[3].all()  # truncated: the limit of 2 steps
    with pytest.raises(RuntimeError, match="reset_mask"):
        vector.step(push)
    mask = np.array([True, False] + [True] * (NUM_ENVS - 2))
    before = np.asarray(vector.state.obs)
    obs, _ = vector.reset(options={"reset_mask": mask})
    assert all(fresh(obs[i]) for i in np.flatnonzero(mask))
    assert np.array_equal(obs[1], before[1]) and not fresh(obs[1])
    with pytest.raises(RuntimeError, match=r"envs \[1\]"):
        vector.step(push)
    for bad in (np.zeros(NUM_ENVS, bool), np.ones(NUM_ENVS), np.ones(NUM_ENVS + 1, bool)):
        with pytest.raises(ValueError, match="reset_mask"):
            vector.reset(options={"reset_mask": bad})
    with pytest.raises(ValueError, match="num_envs must be a positive integer"):
        envs.as_gymnasium("inverted_pendulum", 0)
