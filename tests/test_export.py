"""`sac_jax.export_policy` and `sac_jax/tools/numpy_policy.py`: a run's policy without JAX."""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import run_helpers as runs
from run_helpers import snapshot

from sac_jax import SACConfig, SACState, export_policy, load_policy, make_agent
from sac_jax.core import normalizer
from sac_jax.core.networks import ACTIVATIONS
from sac_jax.tools import export

NUMPY_POLICY = os.path.join(runs.ROOT, "sac_jax", "tools", "numpy_policy.py")


def copied_numpy_policy():
    """numpy_policy.py imported from its file alone, as a user who copied it would."""
    spec = importlib.util.spec_from_file_location("copied_numpy_policy", NUMPY_POLICY)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def random_obs(size: int, n: int = 512, seed: int = 3) -> np.ndarray:
    # Wide enough that some normalised observations reach the clip.
    return np.asarray(3.0 * jax.random.normal(jax.random.PRNGKey(seed), (n, size)), np.float32)


def test_the_numpy_forward_equals_load_policy(inverted_pendulum_run, tmp_path):
    path = export_policy(str(inverted_pendulum_run), str(tmp_path / "policy.npz"))
    policy = copied_numpy_policy().NumpyPolicy(path)
    assert not np.allclose(policy.params["obs_std"], 1.0)  # the run's normaliser came along
    jitted = load_policy(str(inverted_pendulum_run))
    obs = random_obs(4)
    ours, reference = policy(obs), np.asarray(jitted(obs))
    assert ours.dtype == np.float32 and ours.shape == reference.shape == (512, 1)
    np.testing.assert_allclose(ours, reference, rtol=1e-5, atol=1e-6)  # float32 rounding
    np.testing.assert_allclose(policy(obs[0]), reference[0], rtol=1e-5, atol=1e-6)  # one observation
    assert str(policy.params["env"]) == "inverted_pendulum" and int(policy.params["env_steps"]) == 1000


@pytest.mark.parametrize("activation", sorted(ACTIVATIONS))
def test_every_activation_and_the_time_feature(activation, tmp_path):
    """policy_arrays of a fresh agent with a clipping normaliser against the agent's own
    deterministic action, through a file, with three hidden layers of unequal widths."""
    sac = SACConfig(hidden_sizes=(16, 8, 12), activation=activation, normalize_observations=True)
    sac = dataclasses.replace(sac, obs_clip=2.0)
    obs_size, action_size = 6, 3
    agent = make_agent(sac, obs_size, action_size)
    # The actor and the normaliser are all a policy reads of the agent's state.
    actor_params = jax.jit(agent.actor.init)(jax.random.PRNGKey(0), jnp.zeros((1, obs_size)))
    seen = jnp.asarray(random_obs(obs_size, seed=1)) * 0.5 + 1.0
    stats = jax.jit(normalizer.update)(normalizer.init(obs_size), seen)
    state = SACState(actor_params, None, None, None, None, None, None, stats, None)
    low, high = np.array([-1.0, -0.5, 0.0], np.float32), np.array([1.0, 2.0, 0.4], np.float32)
    arrays = export.policy_arrays(state, sac, low, high)
    path = tmp_path / "p.npz"
    np.savez(path, time_feature_horizon=np.array(50), **arrays)
    numpy_policy = copied_numpy_policy()
    policy = numpy_policy.NumpyPolicy(str(path))
    obs = random_obs(obs_size)
    center, half = (high + low) / 2, (high - low) / 2
    expected = center + half * np.asarray(jax.jit(agent.act_deterministic)(state, obs))
    np.testing.assert_allclose(policy(obs), expected, rtol=1e-5, atol=1e-6)
    # A run trained with the time feature: the policy appends 1 - t / horizon itself.
    with_time = np.concatenate([obs[:, :-1], np.full((len(obs), 1), 1 - 7 / 50, np.float32)], axis=1)
    np.testing.assert_allclose(policy(obs[:, :-1], t=7), policy(with_time), rtol=1e-6, atol=1e-7)
    with pytest.raises(ValueError, match=r"policy\(obs, t\)"):
        policy(obs[:, :-1])
    with pytest.raises(ValueError, match="this policy takes 6"):
        policy(obs[:, :3])


# The episode runs in a process of its own in which importing JAX fails.
EPISODE = """
import json, sys
sys.modules["jax"] = None
import dataclasses
import importlib.util
import gymnasium as gym
spec = importlib.util.spec_from_file_location("numpy_policy", sys.argv[1])
numpy_policy = importlib.util.module_from_spec(spec)
spec.loader.exec_module(numpy_policy)
policy = numpy_policy.NumpyPolicy(sys.argv[2])
env = gym.make("InvertedPendulum-v5")
obs, _ = env.reset(seed=0)
seen, total, done = [], 0.0, False
while not done:
    seen.append(obs.tolist())
    obs, reward, terminated, truncated, _ = env.step(policy(obs))
    total, done = total + reward, terminated or truncated
jax_loaded = sys.modules.get("jax") is not None
print(json.dumps(dict(seen=seen, total=total, terminated=terminated, jax=jax_loaded)))
"""


def test_the_exported_policy_drives_a_gymnasium_episode_without_jax(inverted_pendulum_run, tmp_path):
    path = export_policy(str(inverted_pendulum_run), str(tmp_path / "policy.npz"))
    result = subprocess.run(
        [sys.executable, "-c", EPISODE, NUMPY_POLICY, path], capture_output=True, text=True, timeout=300
    )
    assert result.returncode == 0, result.stderr[-2000:]
    episode = json.loads(result.stdout.strip().splitlines()[-1])
    assert not episode["jax"] and len(episode["seen"]) >= 2
    assert episode["total"] == len(episode["seen"]) - episode["terminated"]
    # The actions it took along its trajectory are load_policy's.
    seen = np.asarray(episode["seen"], np.float32)
    ours = copied_numpy_policy().NumpyPolicy(path)(seen)
    reference = np.asarray(load_policy(str(inverted_pendulum_run))(seen))
    np.testing.assert_allclose(ours, reference, rtol=1e-5, atol=1e-6)


def test_export_as_a_command_and_its_bad_input(inverted_pendulum_run, tmp_path, capsys):
    run_dir = str(inverted_pendulum_run)
    path = tmp_path / "out" / "policy.npz"
    export.main([run_dir, str(path)])
    assert f"policy written: {path}" in capsys.readouterr().out and path.exists()
    written = path.read_bytes()
    (tmp_path / "file").write_text("")
    cases = [
        ([run_dir, str(path)], "already exists"),
        ([run_dir, str(tmp_path / "policy.pt")], "give a path ending in .npz"),
        ([str(tmp_path / "missing"), str(tmp_path / "a.npz")], "no such directory"),
        ([run_dir, str(tmp_path / "b.npz"), "--checkpoint", "5"], "--checkpoint 5 is not in"),
        ([run_dir, str(tmp_path / "c.npz"), "--seed-index", "1"], "--seed-index 1 is out of range"),
        ([run_dir, str(tmp_path / "file" / "d.npz")], "cannot write"),
    ]
    before = snapshot(run_dir), snapshot(tmp_path)
    for argv, fragment in cases:
        with pytest.raises(SystemExit) as exit_info:
            export.main(argv)
        err = capsys.readouterr().err.strip()
        assert exit_info.value.code == 2 and len(err.splitlines()) == 1 and fragment in err, err
    assert (snapshot(run_dir), snapshot(tmp_path)) == before and path.read_bytes() == written


@pytest.mark.slow  # trains the short run: 1 to 4 minutes on a shared 2-core CPU
def test_a_trained_policy_exported(trained_inverted_pendulum_run, tmp_path):
    run_dir = str(trained_inverted_pendulum_run)
    path = export_policy(run_dir, str(tmp_path / "policy.npz"))
    obs = random_obs(4)
    ours = copied_numpy_policy().NumpyPolicy(path)(obs)
    np.testing.assert_allclose(ours, np.asarray(load_policy(run_dir)(obs)), rtol=1e-5, atol=1e-6)
    assert int(np.load(path)["env_steps"]) == 2000
