"""The project's MuJoCo tasks on MuJoCo Warp (`envs.make(task, physics="warp")`, envs/warp_physics.py):
the same task as on MJX's JAX implementation, checked against Gymnasium step by step, batched as one
world steps, and refused in one line where it cannot run."""

import importlib.util
import json
import os
import subprocess
import sys
import tempfile

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs.warp_physics import PhysicsState

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
needs_warp = pytest.mark.skipif(importlib.util.find_spec("warp") is None, reason="warp-lang is not installed")

# Synced steps against Gymnasium in float32 (Warp has no float64), 2 starts x 50 steps, largest
# observation / reward differences measured on a CPU, warp against the JAX implementation in float32:
# HalfCheetah 2.7e-4 / 6e-6 against 2.1e-4 / 5e-6; Ant 7.5e-5 / 1.2e-5 against 1.8e-4 / 1.9e-5;
# Hopper 2.1e-6 / 4.1e-6 against 6.4e-6 / 4.1e-6; Walker2d 1.2e-4 / 5.4e-6 against 5.6e-5 / 3.3e-6;
# InvertedPendulum 1.3e-6 / 0; InvertedDoublePendulum 2.0e-4 / 1.3e-5. Humanoid (both with Newton in
# place of its PGS), whose observation holds contact forces of hundreds of newtons: 7.0e-3 / 1.3e-5
# against 5.4e-2 / 2.9e-5, the JAX implementation's foot-pelvis contact difference
# (envs/locomotion.py) absent on Warp.
SYNCED = {
    "halfcheetah": (1e-3, 1e-4),
    "ant": (1e-3, 1e-4),
    "hopper": (1e-4, 1e-4),
    "walker2d": (1e-3, 1e-4),
    "inverted_pendulum": (1e-4, 1e-4),
    "inverted_double_pendulum": (1e-3, 1e-4),
    "humanoid": (5e-2, 1e-4),
}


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


def _parity_process(task: str):
    """(process, stdout file, stderr file): files, not pipes, so that a process waited on after
    another never blocks on a full pipe."""
    flags = ["--project-solver"] if task == "humanoid" else []
    out, err = tempfile.TemporaryFile("w+"), tempfile.TemporaryFile("w+")
    process = subprocess.Popen(
        [sys.executable, "benchmarks/physics/gym_parity.py", task, "--starts", "2", "--steps", "50",
         "--physics", "warp", *flags],
        cwd=ROOT, text=True, env={k: v for k, v in os.environ.items() if k != "JAX_ENABLE_X64"},
        stdout=out, stderr=err,
    )  # fmt: skip
    return process, out, err


@pytest.fixture(scope="module")
def warp_parity():
    """Gymnasium parity reports of the warp physics by task, two subprocesses at a time (each
    spends most of its time compiling on one core)."""
    waiting, running, reports = list(SYNCED), [], {}
    while waiting or running:
        while waiting and len(running) < 2:
            task = waiting.pop(0)
            running.append((task, _parity_process(task)))
        task, (process, out, err) = running.pop(0)
        process.wait(timeout=900)
        out.seek(0), err.seek(0)
        assert process.returncode == 0, err.read()[-2000:]
        reports[task] = json.loads(out.read().strip().splitlines()[-1])
    return reports


@needs_warp
@pytest.mark.parametrize("task", list(SYNCED))
def test_warp_steps_match_gymnasium_from_its_exact_states(task, warp_parity):
    """Synced steps (each from Gymnasium's own state): physics, observation (Ant's contact forces,
    from the generated rne_postconstraint, included), reward and termination. The free runs are not
    checked: in float32 both implementations drift from C as far as the chaos amplifies rounding."""
    report = warp_parity[task]
    obs_tol, reward_tol = SYNCED[task]
    assert report["physics"] == "warp" and not report["x64"]
    for run in report["runs"]:
        assert run["steps"] == 50
        assert max(run["synced_obs_err"]) < obs_tol, (run["kind"], max(run["synced_obs_err"]))
        assert max(run["synced_reward_err"]) < reward_tol, (run["kind"], max(run["synced_reward_err"]))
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


def _random_rollout(env, worlds: int, steps: int):
    def step(state, key):
        action = jax.random.uniform(key, (worlds, env.action_size), minval=-1.0, maxval=1.0)
        return jax.vmap(env.step)(state, action), None

    state = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(0), worlds))
    keys = jax.random.split(jax.random.PRNGKey(1), steps)
    return jax.block_until_ready(jax.jit(lambda s: jax.lax.scan(step, s, keys)[0])(state))


@needs_warp
def test_iteration_caps_step_quietly_and_an_overflowing_contact_budget_warns(capfd, monkeypatch):
    """HalfCheetah under random controls reaches the line search's cap (4 iterations, as on the JAX
    implementation) within 800 world-steps, which Warp would announce from its kernels; a world
    over its contact budget still says so."""
    import ctypes

    def printed() -> str:
        ctypes.CDLL(None).fflush(None)  # Warp's kernels print through C's buffered stdout
        return capfd.readouterr().out

    printed()
    _random_rollout(envs.make("halfcheetah", physics="warp"), worlds=8, steps=100)
    assert "limit reached" not in printed()
    from envs import warp_physics

    monkeypatch.setattr(warp_physics, "CONTACTS_PER_WORLD", 2)
    _random_rollout(envs.make("humanoid", physics="warp"), worlds=1, steps=30)
    assert "overflow - please increase" in printed()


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
