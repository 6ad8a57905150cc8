"""Helpers for the tests that start, stop and resume whole runs on the cheap Pendulum task."""

from __future__ import annotations

import csv
import dataclasses
import glob
import json
import os
import struct

import jax
import numpy as np

from sac_jax.presets import preset

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# progress.csv columns that measure the machine rather than the computation.
TIMING_COLUMNS = ("wall_time", "env_steps_per_sec")

# 8 chunks of 500 env steps after a 1,000-step warm-up; a checkpoint after every chunk.
FLAGS = dict(total_steps=5000, eval_every=500, checkpoint_every=500, eval_episodes=2, buffer_size=20_000)


def config(output_dir: str, **overrides):
    return dataclasses.replace(preset("pendulum"), output_dir=str(output_dir), **{**FLAGS, **overrides})


def cli_flags(output_dir: str, **overrides) -> list[str]:
    flags = ["--env", "pendulum", "--output-dir", str(output_dir)]
    for name, value in {**FLAGS, **overrides}.items():
        flags += [f"--{name.replace('_', '-')}", str(value)]
    return flags


def snapshot(path) -> dict:
    """Every name under `path` with its size and modification time: what a refused command must
    leave as it was."""
    out = {}
    for root, dirs, files in os.walk(path):
        for name in dirs + files:
            full = os.path.join(root, name)
            stat = os.lstat(full)
            out[os.path.relpath(full, path)] = (stat.st_size, stat.st_mtime_ns)
    return out


def progress_rows(run_dir) -> list[dict]:
    """progress.csv without its timing columns: what must match bit for bit across a resume."""
    with open(os.path.join(run_dir, "progress.csv"), newline="") as f:
        return [{k: v for k, v in row.items() if k not in TIMING_COLUMNS} for row in csv.DictReader(f)]


def assert_trees_equal(a, b) -> None:
    leaves_a, leaves_b = jax.tree.leaves(a), jax.tree.leaves(b)
    assert jax.tree.structure(a) == jax.tree.structure(b)
    for i, (x, y) in enumerate(zip(leaves_a, leaves_b, strict=True)):
        assert np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True), f"leaf {i} differs"


def tensorboard_scalars(run_dir) -> dict[str, list[tuple[int, float]]]:
    """Scalars as TensorBoard shows them: files in creation order, each file's purge step (a
    SessionLog START) hiding the earlier files' events at steps >= it."""
    from tensorboardX.proto.event_pb2 import Event, SessionLog

    scalars: dict[str, list[tuple[int, float]]] = {}
    files = sorted(
        glob.glob(os.path.join(run_dir, "tensorboard", "events.out.tfevents.*")), key=os.path.getmtime
    )
    for path in files:
        for event in _records(path, Event):
            if event.HasField("session_log") and event.session_log.status == SessionLog.START:
                for tag in scalars:
                    scalars[tag] = [(s, v) for s, v in scalars[tag] if s < event.step]
            for value in event.summary.value:
                scalars.setdefault(value.tag, []).append((event.step, value.simple_value))
    return scalars


def _records(path: str, message_type):
    # TFRecord framing: uint64 length, uint32 length CRC, payload, uint32 payload CRC.
    with open(path, "rb") as f:
        data = f.read()
    offset = 0
    while offset + 12 <= len(data):
        (length,) = struct.unpack("<Q", data[offset : offset + 8])
        payload = data[offset + 12 : offset + 12 + length]
        if len(payload) < length:
            break  # a record cut off by a kill
        yield message_type.FromString(payload)
        offset += 12 + length + 4


def inverted_pendulum_config(output_dir: str):
    """A short run of the MJX InvertedPendulum: 2,000 env steps, a checkpoint at the end. Its
    evaluation steps inside the training chunks (fused_eval), so the run compiles two MJX programs,
    not four (still 1 to 4 minutes on a shared 2-core CPU); it normalises observations, so that
    an exported policy carries a normaliser."""
    from sac_jax.config import SACConfig

    sac = SACConfig(hidden_sizes=(32, 32), batch_size=64, normalize_observations=True)
    return dataclasses.replace(
        preset("inverted_pendulum"),
        output_dir=str(output_dir),
        total_steps=2000,
        num_envs=4,
        updates_per_step=1,
        start_steps=500,
        learning_starts=500,
        eval_every=1000,
        checkpoint_every=2000,
        eval_episodes=2,
        episode_length=200,
        buffer_size=4000,
        fused_eval=True,
        sac=sac,
    )


def untrained_run(run_dir, config, env_steps: int = 1000) -> None:
    """A run directory as `sac_jax.run` writes it (config.json, one checkpoint at `env_steps`)
    without compiling or running the training loop, for the tests of the commands that read a run's
    policy: the agents' initial parameters and a normaliser fed 256 random observations of
    per-dimension scales 0.1 to 2. The rest of the loop's state is a placeholder (tracing the MJX
    reset for its true shapes costs half a minute on a CPU), so the run cannot be resumed."""
    import jax.numpy as jnp

    import envs
    from sac_jax import make_agent
    from sac_jax.config import to_dict
    from sac_jax.core import normalizer
    from sac_jax.loop.carry import Carry
    from sac_jax.loop.trainer import agent_keys, wrap_for_training
    from sac_jax.run.checkpoint import CheckpointStore

    env = envs.make(config.env)
    obs_size = wrap_for_training(env, config).observation_size
    agent = make_agent(config.sac, obs_size, env.action_size)
    keys = agent_keys(config)
    agents = jax.jit(jax.vmap(agent.init))(keys)
    scales = jnp.linspace(0.1, 2.0, obs_size)
    obs = 0.3 + scales * jax.random.normal(jax.random.PRNGKey(1), (256, obs_size))
    stats = jax.jit(jax.vmap(lambda s: normalizer.update(s, obs)))(agents.obs_stats)
    placeholder = jnp.zeros((config.num_agents,), jnp.int32)
    carry = Carry(agents._replace(obs_stats=stats), placeholder, placeholder, keys, placeholder)
    os.makedirs(run_dir)
    with open(os.path.join(run_dir, "config.json"), "w") as f:
        json.dump(to_dict(config), f, indent=2)
    store = CheckpointStore(str(run_dir))
    try:
        record = dict(config=to_dict(config), chunk=0, env_steps=env_steps, wall_time=0.0, rows=[])
        store.save(env_steps, carry, record)
    finally:
        store.close()
