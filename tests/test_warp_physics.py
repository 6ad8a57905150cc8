"""The project's MuJoCo tasks on MuJoCo Warp (`envs.make(task, physics="warp")`, envs/warp_physics.py):
the same task as on MJX's JAX implementation, checked against Gymnasium step by step, batched as one
world steps, and refused in one line where it cannot run."""

import importlib.util
import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs.warp_physics import PhysicsState

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
needs_warp = pytest.mark.skipif(importlib.util.find_spec("warp") is None, reason="warp-lang is not installed")

# Synced steps against Gymnasium in float32 (Warp has no float64), 2 starts x 50 steps: the largest
# differences measured were 2.7e-4 / 6e-6 (HalfCheetah) and 7.5e-5 / 1.2e-5 (Ant), against 2.1e-4 /
# 5e-6 and 1.8e-4 / 1.9e-5 for the JAX implementation in float32. Observations reach about 10.
SYNCED_OBS, SYNCED_REWARD = 1e-3, 1e-4


def test_the_physics_state_is_a_pytree_read_like_mjx_data():
    state = PhysicsState({"qpos": jnp.zeros(3), "qvel": jnp.ones(2)})
    assert state.qvel.sum() == 2.0
    doubled = jax.tree.map(lambda x: 2 * x, state)
    assert isinstance(doubled, PhysicsState) and doubled.qvel.sum() == 4.0
    assert state.replace(qpos=jnp.ones(3)).qpos.sum() == 3.0
    with pytest.raises(AttributeError, match="holds \\['qpos', 'qvel'\\], not 'xpos'"):
        _ = state.xpos
    with pytest.raises(ValueError, match="unknown fields"):
        state.replace(xpos=jnp.zeros(3))


@pytest.mark.parametrize("name", ["pendulum", "brax-ant", "probe-constant"])
def test_warp_is_refused_for_tasks_that_are_not_the_projects_mujoco_tasks(name):
    with pytest.raises(envs.UnknownEnvError, match=f"is for the project's MuJoCo tasks .*, not {name}"):
        envs.make(name, physics="warp")
    with pytest.raises(envs.UnknownEnvError, match="unknown physics 'cuda'"):
        envs.make("ant", physics="cuda")


@pytest.mark.skipif(importlib.util.find_spec("warp") is not None, reason="warp-lang is installed here")
def test_without_warp_lang_the_warp_physics_says_what_to_install():
    with pytest.raises(envs.UnknownEnvError, match=r"needs warp-lang.*pip install -e '\.\[warp\]'"):
        envs.make("ant", physics="warp")


@pytest.fixture(scope="module")
def warp_parity():
    """Gymnasium parity reports of the warp physics, both tasks' subprocesses started at once."""
    processes = {
        task: subprocess.Popen(
            [sys.executable, "benchmarks/physics/gym_parity.py", task, "--starts", "2", "--steps", "50",
             "--physics", "warp"],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            env={k: v for k, v in os.environ.items() if k != "JAX_ENABLE_X64"},
        )
        for task in ("halfcheetah", "ant")
    }  # fmt: skip
    reports = {}
    for task, process in processes.items():
        out, err = process.communicate(timeout=900)
        assert process.returncode == 0, err[-2000:]
        reports[task] = json.loads(out.strip().splitlines()[-1])
    return reports


@needs_warp
@pytest.mark.parametrize("task", ["halfcheetah", "ant"])
def test_warp_steps_match_gymnasium_from_its_exact_states(task, warp_parity):
    """Synced steps (each from Gymnasium's own state): physics, observation (Ant's contact forces,
    from the generated rne_postconstraint, included), reward and termination. The free runs are not
    checked: in float32 both implementations drift from C as far as the chaos amplifies rounding."""
    report = warp_parity[task]
    assert report["physics"] == "warp" and not report["x64"]
    for run in report["runs"]:
        assert run["steps"] == 50
        assert max(run["synced_obs_err"]) < SYNCED_OBS, (run["kind"], max(run["synced_obs_err"]))
        assert max(run["synced_reward_err"]) < SYNCED_REWARD, (run["kind"], max(run["synced_reward_err"]))
        assert run["synced_termination_mismatches"] == 0


@needs_warp
def test_warp_worlds_batched_or_nested_step_as_one_world_does():
    """The contact pool is sized for all worlds of a call, whatever vmaps made them."""
    env = envs.make("halfcheetah", physics="warp")
    keys = jax.random.split(jax.random.PRNGKey(0), 4)
    actions = jax.random.uniform(jax.random.PRNGKey(1), (4, env.action_size), minval=-1.0, maxval=1.0)

    def two_steps(key, action):
        state = env.reset(key)
        return env.step(env.step(state, action), -action)

    flat = jax.jit(jax.vmap(two_steps))(keys, actions)
    nested = jax.jit(jax.vmap(jax.vmap(two_steps)))(keys.reshape(2, 2, -1), actions.reshape(2, 2, -1))
    one = jax.jit(two_steps)(keys[3], actions[3])
    np.testing.assert_array_equal(nested.obs.reshape(flat.obs.shape), flat.obs)
    np.testing.assert_allclose(one.obs, flat.obs[3], rtol=0, atol=1e-6)
    assert isinstance(flat.pipeline_state, PhysicsState) and flat.pipeline_state.qpos.shape == (4, 9)


@needs_warp
@pytest.mark.slow
def test_a_warp_run_trains_and_records_its_physics(tmp_path):
    out = tmp_path / "run"
    result = subprocess.run(
        [sys.executable, "train.py", "--env", "inverted_pendulum", "--physics", "warp", "--num-envs", "4",
         "--total-steps", "2000", "--start-steps", "400", "--learning-starts", "400", "--eval-every", "1000",
         "--eval-episodes", "2", "--output-dir", str(out)],
        cwd=ROOT, capture_output=True, text=True, timeout=900,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr[-2000:]
    assert json.loads((out / "config.json").read_text())["physics"] == "warp"
    rows = (out / "progress.csv").read_text().strip().splitlines()[1:]
    assert len(rows) == 3 and all(np.isfinite(float(r.split(",")[3])) for r in rows)
