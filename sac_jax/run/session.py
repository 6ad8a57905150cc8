"""A run's session: start one in a new directory, or take one up again from its last checkpoint.

`start(config)` validates the config, makes the run directory and hands the job to the chunk
driver (sac_jax/run/driver.py); `resume(run_dir)` and `load_run(run_dir)` read a run directory
back (config.json, the newest checkpoint that reads back) and check one against the other before
anything is changed. A run directory holds config.json, progress.csv, system.csv, TensorBoard
events, curve.png and checkpoints/ (see sac_jax/run/checkpoint.py).
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import os
import time
from collections.abc import Callable
from typing import NamedTuple

import jax
from rich.console import Console
from rich.markup import escape

import envs
from sac_jax.config import TrainConfig, to_dict
from sac_jax.core import replay
from sac_jax.loop.sharding import place, reshard_replay
from sac_jax.loop.trainer import Carry, Trainer, agent_keys, make_trainer
from sac_jax.run import resources, terminal
from sac_jax.run.checkpoint import DIRNAME, CheckpointError, CheckpointStore, UnreadableCheckpoint, move_aside
from sac_jax.run.driver import Job, RunResult, train
from sac_jax.run.logger import resume_problem
from sac_jax.run.saved_config import config_differences, load_config, with_defaults
from sac_jax.validation import ConfigError, check_new_dir, validate


def default_run_dir(config: TrainConfig) -> str:
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    return os.path.join("runs", f"{config.env}-{stamp}")


def _build(config: TrainConfig) -> Job:
    """Environment and compiled-function builders, and the memory check; compiles nothing."""
    t0 = time.perf_counter()
    env = envs.make(config.env, physics=config.physics)
    trainer = make_trainer(config, env)
    shapes = jax.eval_shape(trainer.init, agent_keys(config))
    example = replay.transition_spec(trainer.obs_size, trainer.action_size)
    resources.check_fits(config, shapes, replay.nbytes(1, example))
    return Job(config, trainer, shapes, time.perf_counter() - t0)


def _write_json_atomically(path: str, data: dict) -> None:
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        json.dump(data, f, indent=2)
    os.replace(tmp, path)


def _check_stop_by(stop_by: float | None) -> None:
    if stop_by is not None and jax.process_count() > 1:
        # Each process would judge the time alone, and one stopping without the others hangs them.
        raise ConfigError("--stop-after: not for a run of several processes; stop it with a signal instead")


def start(
    config: TrainConfig,
    console: Console | None = None,
    should_stop: Callable[[int], bool] | None = None,
    stop_by: float | None = None,
    checkpoints: bool = True,
) -> RunResult:
    """Trains `config` from scratch in a new run directory.

    `should_stop(chunk)`, asked before each chunk (for tests and wall-clock budgets), ends the run
    early like a stop signal, except that a fused run first finishes the evaluations under way.
    `stop_by`, a time.perf_counter() instant: the run stops as a signal stops it, checkpoint
    written, before a chunk that would not end by then with its checkpoint (ChunkDriver).
    `checkpoints=False` writes none, not even at a stop: for a benchmark, which keeps none."""
    console = console or terminal.stderr_console()
    _check_stop_by(stop_by)
    primary = jax.process_index() == 0  # under jax.distributed only process 0 writes the run dir
    validate(config if primary else dataclasses.replace(config, output_dir=None))
    run_dir = config.output_dir or default_run_dir(config)
    if primary:
        check_new_dir(run_dir)
    job = _build(config)
    if primary:
        try:
            os.makedirs(run_dir)
        except OSError as e:
            raise ConfigError(
                f"--output-dir {run_dir} cannot be created ({e.strerror}); choose a writable path"
            ) from None
        _write_json_atomically(os.path.join(run_dir, "config.json"), to_dict(config))
    return train(job, run_dir, None, console, should_stop, stop_by, checkpoints)


class LoadedRun(NamedTuple):
    config: TrainConfig
    trainer: Trainer
    carry: Carry  # every array of the loop state, each with a leading seed axis
    record: dict  # the checkpoint's record: env_steps, chunk, wall_time, config, ...
    unreadable: tuple[int, ...] = ()  # newer checkpoints that did not read back (`resume` moves them)


def load_run(
    run_dir: str,
    total_steps: int | None = None,
    console: Console | None = None,
    devices: int | None = None,
) -> LoadedRun:
    """The last complete checkpoint of a run directory that reads back, checked against its
    config.json, laid out on this run's devices (`devices`: another device count than
    config.json's). Reads the run directory and changes nothing in it.

    A checkpoint holds the carry's global arrays, which have the same shapes on any number of
    devices: agent states, keys and counters are kept exactly, and so are the env states (device
    d of N steps envs [d n/N, (d+1) n/N), the single-device order). Only the replay is laid out by
    device count, one ring per data-parallel device; on another count it is re-split
    (`sharding.reshard_replay`), and the continuation draws other random numbers than the original
    device count would have."""
    del console  # kept for callers; loading prints nothing
    config = _resumed_config(run_dir, total_steps, devices)
    store = CheckpointStore(run_dir, keep=config.keep_checkpoints, create=False)
    try:
        steps = store.steps()
        if not steps:
            raise CheckpointError(f"--resume {run_dir}: no complete checkpoint yet; start a new run instead")
        job = _build(config)
        carry, record, unreadable = _restore_latest(store, steps, job.carry_shapes, run_dir)
    finally:
        store.close()
    saved_shards = record.get("data_shards", 1)
    if saved_shards != job.trainer.data_shards:
        buffer = reshard_replay(jax.device_get(carry.buffer), saved_shards, job.trainer.data_shards)
        carry = carry._replace(buffer=buffer)
    carry = place(carry, job.trainer.mesh, job.trainer.data_shards)
    # Compared as JSON sees them: tuples come back from a checkpoint record as lists.
    differences = config_differences(
        with_defaults(record.get("config", {})), json.loads(json.dumps(to_dict(config)))
    )
    if differences:
        raise CheckpointError(f"--resume {run_dir}: {'; '.join(differences[:3])}; restore config.json")
    return LoadedRun(config, job.trainer, carry, record, unreadable)


def _resumed_config(run_dir: str, total_steps: int | None, devices: int | None) -> TrainConfig:
    """config.json with the changes a resumed run may make, validated. A mistake that config.json
    makes without those changes is config.json's, and named so."""
    saved = load_config(run_dir)
    config = saved
    if total_steps is not None:
        config = dataclasses.replace(config, total_steps=total_steps)
    if devices is not None:
        config = dataclasses.replace(config, devices=devices)
    try:
        validate(dataclasses.replace(config, output_dir=None))
    except ConfigError as error:
        if _fails_alike(saved, error):
            raise ConfigError(
                f"--resume {run_dir}: config.json: {error}; correct it or restore it from a backup"
            ) from None
        raise
    return config


def _fails_alike(config: TrainConfig, error: ConfigError) -> bool:
    try:
        validate(dataclasses.replace(config, output_dir=None))
    except ConfigError as own:
        return str(own) == str(error)
    return False


def resume(
    run_dir: str,
    total_steps: int | None = None,
    console: Console | None = None,
    should_stop: Callable[[int], bool] | None = None,
    devices: int | None = None,
    stop_by: float | None = None,
) -> RunResult:
    """Continues the run in `run_dir` from its last complete checkpoint (optionally for longer, or
    on another number of devices). A refusal leaves the run directory as it was."""
    console = console or terminal.stderr_console()
    _check_stop_by(stop_by)
    loaded = load_run(run_dir, total_steps, console, devices)
    config, record = loaded.config, loaded.record
    # A fused run stopped before its last evaluations were over still has rows to log.
    if record["chunk"] >= loaded.trainer.schedule.num_chunks and not record.get("fused_rows"):
        raise ConfigError(
            f"--resume {run_dir}: the run is complete at {record['env_steps']:,} env steps; "
            f"pass --total-steps above {record['env_steps']:,} to train longer"
        )
    if jax.process_index() == 0:
        _take_up(run_dir, loaded, total_steps is not None or devices is not None, console)
    job = Job(config, loaded.trainer, jax.eval_shape(lambda: loaded.carry))
    return train(job, run_dir, (loaded.carry, record), console, should_stop, stop_by)


def _take_up(run_dir: str, loaded: LoadedRun, config_changed: bool, console: Console) -> None:
    """The last refusals of a resume, then its first changes to the run directory."""
    problem = resume_problem(run_dir, loaded.record["rows"])
    if problem:
        raise ConfigError(f"--resume {run_dir}: {problem}")
    for step in loaded.unreadable:  # out of the way of the checkpoint that will replace it
        aside = move_aside(run_dir, step)
        console.print(
            f"[yellow]warning:[/] checkpoint {step} does not read back; moved to {escape(aside)}, "
            "resuming from the one before"
        )
    if config_changed:
        _write_json_atomically(os.path.join(run_dir, "config.json"), to_dict(loaded.config))


def _restore_latest(store: CheckpointStore, steps: list[int], shapes: Carry, run_dir: str):
    """The newest checkpoint that reads back, its record, and the newer ones that did not. Other
    problems of a checkpoint (another format, another shape) stand."""
    unreadable: list[UnreadableCheckpoint] = []
    for step in reversed(steps):
        try:
            carry, record = store.restore(step, shapes)
        except UnreadableCheckpoint as e:
            unreadable.append(e)
            continue
        return carry, record, tuple(steps[len(steps) - len(unreadable) :])
    found = ", ".join(f"{DIRNAME}/{os.path.basename(e.path)} ({e.reason})" for e in unreadable)
    raise CheckpointError(
        f"--resume {run_dir}: no checkpoint reads back: {found}; nothing was changed; start a new run"
    )
