"""Cases of tests/test_multidevice.py that need several devices, run as `python
tests/multidevice_cases.py CASE [ARGS...]` in a fresh process whose XLA_FLAGS give it several CPU
devices (the rest of the suite runs in one process with a single CPU device, and the device count
is fixed when JAX starts). Each case raises on failure and prints one JSON line on success.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import sys

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh
from jax.sharding import PartitionSpec as P

OBS, ACT, BATCH = 5, 2, 32


def _batch(key, batch=BATCH):
    from sac_jax.core.replay import random_transitions

    return random_transitions(key, (batch,), OBS, ACT, terminal_rate=0.2)


def _assert_close(a, b, rtol=1e-5, atol=1e-6) -> None:
    assert jax.tree.structure(a) == jax.tree.structure(b)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=rtol, atol=atol)


def update() -> dict:
    """Three updates on len(devices) devices (shard_map, each device batch/N rows) against the
    one-device update on the global batch whose noise is drawn in the same N blocks; under
    shard_map's varying-axes checks (a caller's default) and without them (the trainer's)."""
    from sac_jax.config import SACConfig
    from sac_jax.core.agent import make_agent

    n = jax.device_count()
    mesh = Mesh(np.array(jax.devices()), ("data",))
    out = {}
    cases = {"twin_q": ("twin_q", False), "value": ("value", False), "twin_q-shared": ("twin_q", True)}
    for (name, (algorithm, shared)), check_vma in itertools.product(cases.items(), (True, False)):
        config = SACConfig(
            hidden_sizes=(16, 16),
            batch_size=BATCH,
            algorithm=algorithm,
            normalize_observations=True,
            shared_actor_forward=shared,
        )
        sharded = make_agent(config, OBS, ACT, axis_name="data")
        reference = make_agent(config, OBS, ACT, noise_shards=n)
        step = jax.jit(
            jax.shard_map(
                sharded.update,
                mesh=mesh,
                in_specs=(P(), P("data"), P()),
                out_specs=(P(), P()),
                check_vma=check_vma,
            )
        )
        state_n = state_1 = reference.init(jax.random.PRNGKey(0))
        for i in range(3):
            batch, key = _batch(jax.random.PRNGKey(10 + i)), jax.random.PRNGKey(100 + i)
            state_n, metrics_n = step(state_n, batch, key)
            state_1, metrics_1 = jax.jit(reference.update)(state_1, batch, key)
            _assert_close(metrics_n, metrics_1)
            _assert_close(state_n, state_1)  # parameters and Adam's moments of every network
        # The updates did move the parameters (by far more than the tolerance).
        start = reference.init(jax.random.PRNGKey(0)).actor_params
        moved = jax.tree.map(lambda a, b: float(jnp.max(jnp.abs(a - b))), state_1.actor_params, start)
        assert max(jax.tree.leaves(moved)) > 1e-4, moved
        out[name] = float(metrics_n["critic_loss"])
    return out


SMALL = dict(
    env="pendulum",
    num_envs=4,
    total_steps=600,
    start_steps=300,
    learning_starts=200,
    eval_every=200,
    episode_length=50,
    buffer_size=1000,
    eval_episodes=2,
)


def _replicas_equal(tree) -> None:
    """Every device's copy of every array of `tree` is bit-for-bit the same."""
    for leaf in jax.tree.leaves(tree):
        first = np.asarray(leaf.addressable_shards[0].data)
        for shard in leaf.addressable_shards[1:]:
            np.testing.assert_array_equal(np.asarray(shard.data), first)


def trainer(mode: str = "data", sampling: str = "uniform") -> dict:
    """Two chunks of a 2-seed pendulum run on every device: the resets behind a cond, finite
    metrics, and in data mode the agents (parameters, optimiser states, normaliser) the same on
    every device."""
    import envs
    from sac_jax.config import SACConfig, TrainConfig
    from sac_jax.loop.trainer import make_trainer, seed_keys

    sac = SACConfig(hidden_sizes=(8,), batch_size=16, normalize_observations=True)
    seeds = 2 if mode == "data" else jax.device_count()
    config = TrainConfig(**SMALL, num_seeds=seeds, device_mode=mode, replay_sampling=sampling, sac=sac)
    t = make_trainer(config, envs.make("pendulum"))
    carry = t.init(seed_keys(0, seeds))
    # The resets sit behind one real cond per step; a condition that varied over the agents'
    # vmap axis would have turned it into a select computing them at every step.
    assert "cond[" in str(jax.make_jaxpr(t.prefill)(carry)), "the batched step's resets lost their cond"
    carry = t.prefill(carry)
    for _ in range(t.schedule.num_chunks):
        carry, metrics = t.train_chunk(carry)
        for name, value in metrics.items():
            assert np.all(np.isfinite(np.asarray(value))), name
    result = t.evaluate(carry, jax.random.split(jax.random.PRNGKey(1), seeds))
    assert np.all(np.isfinite(np.asarray(result.episode_return)))
    assert carry.env_state.obs.shape == (seeds, 4, 3) and carry.buffer.data.obs.shape == (seeds, 1000, 3)
    if mode == "data":
        _replicas_equal(carry.sac)
        assert carry.env_state.obs.sharding.spec[1] == "devices"
        assert int(np.asarray(carry.buffer.size)[0]) == 600 // jax.device_count()  # rows per shard
        counts = np.asarray(carry.sac.obs_stats.count)
        assert counts[0] == 600, counts  # the normaliser saw every device's observations
    else:
        assert carry.sac.log_alpha.sharding.spec[0] == "devices"  # one seed per device
        assert len(carry.sac.log_alpha.sharding.device_set) == jax.device_count()
    return {"critic_loss": float(np.mean(metrics["critic_loss"]))}


def mjx_env(name: str) -> dict:
    """A data-parallel run's first programs (init and the warm-up's steps) on an MJX task whose
    constraint solver runs: they trace and run on every device."""
    import envs
    from sac_jax.config import SACConfig, TrainConfig
    from sac_jax.loop.trainer import make_trainer, seed_keys

    config = TrainConfig(**dict(SMALL, env=name), sac=SACConfig(hidden_sizes=(8,), batch_size=16))
    t = make_trainer(config, envs.make(name))
    carry = t.prefill(t.init(seed_keys(0, 2)))
    assert carry.env_state.obs.sharding.spec[1] == "devices"
    # The warm-up's transitions, split over the devices' replay shards.
    assert int(np.asarray(carry.buffer.size)[0]) == config.learning_starts // jax.device_count()
    assert np.all(np.isfinite(np.asarray(carry.buffer.data.next_obs)))
    return {"rows": int(np.asarray(carry.buffer.size)[0])}


def fused(mode: str) -> dict:
    """A fused evaluation on every device equals the separate evaluation of the same agents on the
    same devices: in data mode each device steps the (replicated) episodes beside its own envs.
    Also: `placed_shapes` gives the shardings `place` lays the carry out with."""
    import envs
    from sac_jax.config import SACConfig, TrainConfig
    from sac_jax.loop.sharding import place, placed_shapes
    from sac_jax.loop.trainer import ChunkControl, make_trainer, seed_keys
    from sac_jax.run.compile_ahead import abstract

    sac = SACConfig(hidden_sizes=(8,), batch_size=16, normalize_observations=True)
    seeds = 2 if mode == "data" else jax.device_count()
    config = TrainConfig(**SMALL, num_seeds=seeds, device_mode=mode, sac=sac, fused_eval=True)
    separate = make_trainer(dataclasses.replace(config, fused_eval=False), envs.make("pendulum"))
    t = make_trainer(config, envs.make("pendulum"))
    keys = jax.random.split(jax.random.PRNGKey(1), seeds)

    def control(slot, train, chunk):
        return ChunkControl(keys, np.int32(slot), np.bool_(train), np.int32(chunk * 200))

    carry = t.init(seed_keys(0, seeds))
    # What a run compiles its first chunk ahead for is what the placed carry hands it.
    placed = abstract(place(carry, t.mesh, t.data_shards))
    shapes = placed_shapes(jax.eval_shape(t.init, seed_keys(0, seeds)), t.mesh, t.data_shards)
    assert jax.tree.leaves(shapes) == jax.tree.leaves(placed), "placed_shapes differs from place"
    for chunk in range(2):  # 400 env steps: updates from step 200 on
        carry, metrics = t.train_chunk(carry, control(-1, True, chunk))
    assert np.all(np.isfinite(np.asarray(metrics["critic_loss"])))
    expected = jax.device_get(separate.evaluate(carry._replace(evals=None), keys))
    carry, _ = t.train_chunk(carry, control(0, True, 2))  # 50 steps: the episodes end in this chunk
    assert not np.asarray(carry.evals.steps_left).any()
    np.testing.assert_array_equal(np.asarray(carry.evals.total)[:, 0], expected.episode_return)
    if mode == "data":
        _replicas_equal((carry.sac, carry.evals))
    return {"return": float(np.mean(expected.episode_return))}


def staggered() -> dict:
    """Staggered episode starts on every device cut each env's first episode where the one-device
    run cuts it: the cuts are drawn for all envs, and each device keeps its own block."""
    import envs
    from sac_jax.config import SACConfig, TrainConfig
    from sac_jax.loop.trainer import make_trainer, seed_keys

    config = TrainConfig(
        **SMALL,
        num_seeds=2,
        device_mode="data",
        stagger_episode_starts=True,
        sac=SACConfig(hidden_sizes=(8,)),
    )
    states = [
        jax.device_get(make_trainer(c, envs.make("pendulum")).init(seed_keys(0, 2)).env_state)
        for c in (config, dataclasses.replace(config, devices=1))
    ]
    spread, one = (np.asarray(state.info["steps"]) for state in states)
    np.testing.assert_array_equal(spread, one)
    np.testing.assert_array_equal(np.asarray(states[0].obs), np.asarray(states[1].obs))
    assert one.shape == (2, 4) and len(np.unique(one)) > 1, one
    return {"steps": one.tolist()}


def _rows(buffer) -> np.ndarray:
    """The filled replay rows of seed 0, sorted: the stored transitions regardless of which shard
    and ring row holds them (an unfilled row is all zeros; no pendulum transition is)."""
    data = jax.device_get(buffer.data)
    table = np.concatenate([np.asarray(x[0]).reshape(x.shape[1], -1) for x in jax.tree.leaves(data)], axis=1)
    table = table[np.any(table != 0, axis=1)]
    return table[np.lexsort(table.T[::-1])]


def checkpoint(run_dir: str) -> dict:
    """A data-parallel run on 4 devices, stopped after one chunk, is loaded on 4, 2 and 1 devices
    and resumed on 2: agents, keys and env states are kept exactly; the replay keeps every stored
    transition, re-split across the shards."""
    from rich.console import Console

    from sac_jax import run
    from tests import run_helpers as runs

    quiet = Console(stderr=True, quiet=True)
    run.start(runs.config(run_dir, total_steps=2000), console=quiet, should_stop=lambda chunk: chunk == 1)
    saved = run.load_run(run_dir, console=quiet)
    assert saved.trainer.data_shards == 4 and saved.record["data_shards"] == 4
    out = {}
    for devices in (2, 1):
        loaded = run.load_run(run_dir, console=quiet, devices=devices)
        assert loaded.trainer.data_shards == (devices if devices > 1 else 1)
        for name in ("sac", "env_state", "key", "env_steps"):
            _assert_close(getattr(loaded.carry, name), getattr(saved.carry, name), rtol=0, atol=0)
        assert np.array_equal(_rows(loaded.carry.buffer), _rows(saved.carry.buffer))
        assert int(np.asarray(loaded.carry.buffer.size)[0]) == 1500 // devices
    result = run.resume(run_dir, console=quiet, devices=2)
    assert result.stopped_by is None and result.env_steps[-1] == 2000
    assert np.all(np.isfinite(result.eval_returns))
    out["returns"] = result.eval_returns[:, 0].tolist()
    return out


def distributed(run_dir: str, coordinator: str, processes: str, process_id: str) -> dict:
    """A 2-chunk data-parallel pendulum run over every device of `processes` processes (one
    process: no jax.distributed); returns its evaluation returns and actor parameters."""
    from jax._src import monitoring
    from rich.console import Console

    from sac_jax import run
    from tests import run_helpers as runs

    if int(processes) > 1:
        jax.distributed.initialize(coordinator, int(processes), int(process_id))
    compiles = []

    def listen(event, duration, **kwargs):
        if event == "/jax/core/compile/backend_compile_duration" and "chunk" in str(kwargs.get("fun_name")):
            compiles.append(kwargs.get("fun_name"))

    monitoring.register_event_duration_secs_listener(listen)
    result = run.start(runs.config(run_dir, total_steps=2000), console=Console(stderr=True, quiet=True))
    monitoring.unregister_event_duration_listener(listen)
    # Compiled ahead from the placed carry's shapes (sharding.placed_shapes), then called: once.
    assert len(compiles) == 1, compiles
    _replicas_equal(result.carry.sac)
    leaves = jax.tree.leaves(result.carry.sac.actor_params)
    params = np.concatenate([np.asarray(x.addressable_shards[0].data).ravel() for x in leaves])
    return {"returns": result.eval_returns.ravel().tolist(), "params": params.tolist()}


if __name__ == "__main__":
    case, *args = sys.argv[1:]
    print(json.dumps({case: globals()[case](*args)}))
