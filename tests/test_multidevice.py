"""Data parallelism over several devices: the update, the trainer, the CLI and checkpoints.

The cases that need several devices run in a fresh process with XLA_FLAGS giving it 4 CPU devices
(tests/multidevice_cases.py); the device count of this process is fixed when JAX starts.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys

import numpy as np
import pytest
import run_helpers as runs

from sac_jax import validation
from sac_jax.config import SACConfig, TrainConfig

CASES = os.path.join(runs.ROOT, "tests", "multidevice_cases.py")


def run_case(case: str, *args: str, devices: int = 4, env: dict | None = None, timeout: int = 300) -> dict:
    """Runs one case in a process with `devices` CPU devices; returns what it printed."""
    env = {
        **os.environ,
        "XLA_FLAGS": f"--xla_force_host_platform_device_count={devices}",
        "PYTHONPATH": runs.ROOT,
        **(env or {}),
    }
    done = subprocess.run(
        [sys.executable, CASES, case, *args], capture_output=True, text=True, env=env, timeout=timeout
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])[case]


def test_update_on_four_devices_is_the_update_of_the_global_batch():
    """Both algorithms (twin-Q also with one policy pass over [s; s']), three updates: every
    parameter, Adam moment and metric within rtol 1e-5."""
    losses = run_case("update")
    assert set(losses) == {"twin_q", "value", "twin_q-shared"}


@pytest.mark.parametrize("mode, sampling", [("data", "uniform"), ("data", "ere"), ("seeds", "uniform")])
def test_a_short_pendulum_run_on_four_devices(mode, sampling):
    """Data mode: finite metrics and the same agents on every device (checked in the case)."""
    result = run_case("trainer", mode, sampling)
    assert result["critic_loss"] > 0


def test_an_mjx_task_with_a_constraint_solver_runs_data_parallel():
    """mujoco-mjx's solver failed JAX's varying-axes checks under shard_map (sharding.py)."""
    assert run_case("mjx_env", "inverted_double_pendulum", devices=2)["rows"] == 100


def test_staggered_starts_on_four_devices_cut_the_envs_the_one_device_run_cuts():
    steps = run_case("staggered")["steps"]
    assert all(0 <= k < 50 for row in steps for k in row)


@pytest.mark.parametrize("mode", ["data", "seeds"])
def test_a_fused_evaluation_on_four_devices_is_the_separate_one(mode):
    assert np.isfinite(run_case("fused", mode)["return"])


FOUR = TrainConfig(env="pendulum", num_envs=8, buffer_size=1000, sac=SACConfig(batch_size=64))


@pytest.mark.parametrize(
    "changes, fragments",
    [
        (dict(num_envs=6), ["--num-envs 6 does not split across 4 devices", "multiple of 4"]),
        (dict(buffer_size=1001), ["--buffer-size 1001"]),
        (dict(sac=SACConfig(batch_size=66)), ["--batch-size 66"]),
        (dict(replay_sampling="per"), ["--replay-sampling per runs on one device", "--devices 1"]),
        (dict(device_mode="seeds", num_seeds=3), ["--num-seeds 3", "--device-mode seeds"]),
        (dict(device_mode="model"), ["--device-mode 'model' is unknown", "data or seeds"]),
        (dict(devices=0), ["--devices must be a positive integer"]),
        (dict(devices=5), ["--devices 5 exceeds the 4 device(s)"]),
    ],
)
def test_sizes_that_do_not_split_across_the_devices_are_one_line_errors(changes, fragments, monkeypatch):
    monkeypatch.setattr(validation.jax, "device_count", lambda: 4)
    validation.validate(FOUR)  # the unchanged config is fine on 4 devices
    with pytest.raises(validation.ConfigError) as error:
        validation.validate(dataclasses.replace(FOUR, **changes))
    message = str(error.value)
    assert "\n" not in message and all(f in message for f in fragments), message


@pytest.mark.slow  # about 65 s on a 2-core CPU: a 4-device run, then loads on 2 and 1 devices
def test_a_checkpoint_of_four_devices_resumes_on_two_and_loads_on_one(tmp_path):
    """Agents, keys and env states are kept exactly; the replay keeps every stored transition."""
    result = run_case("checkpoint", str(tmp_path / "run"))
    assert len(result["returns"]) == 3


def _free_port() -> int:
    import socket

    with socket.socket() as sock:
        sock.bind(("localhost", 0))
        return sock.getsockname()[1]


@pytest.mark.slow  # three full runs, each compiling the loop, on a 2-core CPU
def test_two_processes_of_two_devices_train_as_one_process_of_four(tmp_path):
    """jax.distributed over localhost (CPU collectives through Gloo): the same run, within float
    rounding; only process 0 writes the run directory."""
    import concurrent.futures

    coordinator = f"localhost:{_free_port()}"
    with concurrent.futures.ThreadPoolExecutor(2) as pool:
        futures = [
            pool.submit(run_case, "distributed", str(tmp_path / "two"), coordinator, "2", str(i), devices=2)
            for i in range(2)
        ]
        two = [f.result() for f in futures]
    one = run_case("distributed", str(tmp_path / "one"), "", "1", "0", devices=4)
    for result in two:
        np.testing.assert_allclose(result["params"], one["params"], rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose(result["returns"], one["returns"], rtol=1e-3)
    assert sorted(os.listdir(tmp_path)) == ["one", "two"]
    assert (tmp_path / "two" / "checkpoints").is_dir()
