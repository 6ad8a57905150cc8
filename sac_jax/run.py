"""Runs a whole training job: the Python side between compiled chunks.

`start(config)` begins a run in a new directory; `resume(run_dir)` continues one from its last
complete checkpoint, and the continuation is the same computation as the uninterrupted run. A run
directory holds config.json, progress.csv, system.csv, TensorBoard events, curve.png and
checkpoints/ (see sac_jax.checkpoint).

SIGINT and SIGTERM (sac_jax.stop_signals) let the current chunk finish, write a checkpoint and
return; a second one stops at once, keeping the last complete checkpoint. A signal that arrives
while a chunk compiles can also kill XLA's compiler processes (ptxas on a GPU; a terminal's Ctrl-C
and `timeout` signal the whole process group), so that compile fails: the chunk never ran, and the
previous chunk's state is checkpointed instead. Non-finite training values stop the run without
checkpointing the bad state (sac_jax.loop.guard).
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import json
import os
import tempfile
import time
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import multihost_utils
from rich.console import Console
from rich.markup import escape
from rich.progress import Progress

import envs
from sac_jax import compile_ahead, compile_cache, resources, stop_signals, terminal
from sac_jax.checkpoint import DIRNAME, CheckpointError, CheckpointStore, UnreadableCheckpoint, move_aside
from sac_jax.config import TrainConfig, checkpoint_chunks, to_dict
from sac_jax.core import replay
from sac_jax.fused_rows import FusedRows, json_metrics, metrics_from_json
from sac_jax.host_memory import release_free_memory
from sac_jax.logger import RunLogger, resume_problem
from sac_jax.loop import guard
from sac_jax.loop.sharding import place, reshard_replay
from sac_jax.loop.trainer import Carry, Trainer, agent_keys, make_trainer
from sac_jax.plotting import plot_curves, read_curve
from sac_jax.saved_config import config_differences, load_config, with_defaults
from sac_jax.validation import ConfigError, check_new_dir, validate


class RunResult(NamedTuple):
    run_dir: str
    env_steps: list[int]
    eval_returns: np.ndarray  # (evaluations, num_agents) mean return per agent (seed)
    carry: Carry
    stopped_by: str | None  # name of the signal that interrupted the run, None if it completed


class DivergedError(guard.DivergenceError):
    """Raised by start/resume after the guard fired; the message says what to do next."""


class Interrupted(KeyboardInterrupt):
    """A second SIGINT/SIGTERM stopped the run at once; the message says what is kept."""


def default_run_dir(config: TrainConfig) -> str:
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    return os.path.join("runs", f"{config.env}-{stamp}")


def resume_command(run_dir: str) -> str:
    return f"python train.py --resume {run_dir}"


class _ChunkNotRun(Exception):
    """A stop signal made the chunk's compile fail (see the module's docstring); it never ran."""


def _devices(config: TrainConfig, trainer: Trainer) -> str:
    platform = jax.devices()[0].platform
    if trainer.mesh is None:
        return platform
    return f"{trainer.mesh.size} {platform} devices ({config.device_mode} mode)"


class _Job(NamedTuple):
    config: TrainConfig
    trainer: Trainer
    carry_shapes: Carry
    build_s: float = 0.0  # the environment, trainer and memory check, before any compile


def _build(config: TrainConfig) -> _Job:
    """Environment and compiled-function builders, and the memory check; compiles nothing."""
    t0 = time.perf_counter()
    env = envs.make(config.env)
    trainer = make_trainer(config, env)
    shapes = jax.eval_shape(trainer.init, agent_keys(config))
    example = replay.transition_spec(trainer.obs_size, trainer.action_size)
    resources.check_fits(config, shapes, replay.nbytes(1, example))
    return _Job(config, trainer, shapes, time.perf_counter() - t0)


def _write_json_atomically(path: str, data: dict) -> None:
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        json.dump(data, f, indent=2)
    os.replace(tmp, path)


def start(
    config: TrainConfig, console: Console | None = None, should_stop: Callable[[int], bool] | None = None
) -> RunResult:
    """Trains `config` from scratch in a new run directory.

    `should_stop(chunk)`, asked before each chunk (for tests and wall-clock budgets), ends the run
    early like a stop signal, except that a fused run first finishes the evaluations under way."""
    console = console or terminal.stderr_console()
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
    return _train(job, run_dir, None, console, should_stop)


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
) -> RunResult:
    """Continues the run in `run_dir` from its last complete checkpoint (optionally for longer, or
    on another number of devices). A refusal leaves the run directory as it was."""
    console = console or terminal.stderr_console()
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
    job = _Job(config, loaded.trainer, jax.eval_shape(lambda: loaded.carry))
    return _train(job, run_dir, (loaded.carry, record), console, should_stop)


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


class _Training:
    """One run's state between its compiled chunks: the loop carry, the logs and the checkpoints.

    `begin` initialises (or takes up a restored carry), `train` runs the chunks under a progress
    bar, `save` writes a checkpoint of the chunk reached."""

    def __init__(self, job: _Job, run_dir: str, restored: tuple[Carry, dict] | None, console: Console):
        config, trainer = job.config, job.trainer
        self.config, self.trainer, self.schedule, self.console = config, trainer, trainer.schedule, console
        self.run_dir = run_dir
        self.seeds, self.variants = config.agent_seeds(), config.agent_variants()
        self.eval_key = jax.random.PRNGKey(config.seed + 1_000_003)
        self.chunk_env_steps = self.schedule.chunk_steps * config.num_envs
        self.checkpoint_chunks = checkpoint_chunks(config.checkpoint_every, self.chunk_env_steps)
        # Processes other than 0 (under jax.distributed) log into a scratch directory of their own.
        primary = jax.process_index() == 0
        self.log_dir = run_dir if primary else tempfile.mkdtemp(prefix="sac-jax-process-")
        self.fused = None
        self.restored = restored is not None
        if restored is None:
            self.carry, self.record = None, {}
            first_chunk, self.wall_offset = 0, 0.0
            self.logger = RunLogger(self.log_dir, self.seeds, variants=self.variants)
            if config.fused_eval:
                self.fused = FusedRows(trainer.eval_slots, [])
        else:
            self.carry, self.record = restored
            first_chunk, self.wall_offset = self.record["chunk"], self.record["wall_time"]
            # Rows still waiting for their evaluation are logged again from the earliest one on.
            waiting = self.record.get("fused_rows", [])
            logged_through = min(
                [self.env_steps_after(r["chunk"]) - 1 for r in waiting] + [self.record["env_steps"]]
            )
            resume = (*self.record["rows"], logged_through)
            self.logger = RunLogger(self.log_dir, self.seeds, resume=resume, variants=self.variants)
            if config.fused_eval:
                self.fused = FusedRows(trainer.eval_slots, waiting)
            console.print(f"resuming from the checkpoint at {self.record['env_steps']:,} env steps")
        self.start_time = time.perf_counter()
        self.store = CheckpointStore(run_dir, keep=config.keep_checkpoints) if primary else None
        self.chunk = first_chunk
        self.saved_chunk = first_chunk if restored is not None else None
        self.progress: Progress | None = None
        # The first chunk's compile under way beside the warm-up and first evaluation (begin).
        self.chunk_compile: compile_ahead.CompileAhead | None = None

    def env_steps_after(self, chunk: int) -> int:
        return self.schedule.env_steps_after(chunk, self.config.num_envs)

    def elapsed(self) -> float:
        return self.wall_offset + time.perf_counter() - self.start_time

    def eval_keys(self, chunk: int) -> jax.Array:
        # Each variant's agents evaluate as the seeds of a run of their own would.
        keys = jax.random.split(jax.random.fold_in(self.eval_key, chunk), self.config.num_seeds)
        return jnp.tile(keys, (self.config.num_variants, 1))

    def log_row(self, chunk, wall_time, returns, lengths, metrics, steps_per_sec) -> float:
        """`wall_time`: when the agent of the row was trained up to its env step; system.csv's row
        gets the time of its measurement, now (later for a fused evaluation)."""
        env_steps = self.env_steps_after(chunk)
        self.logger.log(env_steps, wall_time, returns, lengths, metrics, steps_per_sec)
        self.logger.log_system(env_steps, self.elapsed(), resources.usage())
        return float(np.mean(returns))

    def evaluate(self, chunk: int, metrics: dict, steps_per_sec: float) -> float:
        result = jax.device_get(self.trainer.evaluate(self.carry, self.eval_keys(chunk)))
        return self.log_row(
            chunk, self.elapsed(), result.episode_return, result.episode_length, metrics, steps_per_sec
        )

    def report(self, chunk: int, last_return: float, metrics: dict, rate: float) -> None:
        if rate == 0:  # the warm-up's row
            return
        losses = "".join(
            f"  {label} {float(np.mean(metrics[name])):.3g}"
            for label, name in (("critic", "critic_loss"), ("alpha", "alpha"))
            if name in metrics
        )
        steps = self.env_steps_after(chunk)
        self.progress.console.print(
            f"steps {steps:>10,}  return {last_return:10.1f}{losses}  {rate:,.0f} steps/s"
        )

    def log_finished(self, last: float) -> float:
        """Logs the fused evaluations that are over; the return of the newest, `last` if none was."""
        for row, returns, lengths in self.fused.take_finished(self.carry):
            metrics = metrics_from_json(row["metrics"])
            last = self.log_row(row["chunk"], row["wall_time"], returns, lengths, metrics, row["rate"])
            self.report(row["chunk"], last, metrics, row["rate"])
        return last

    def save(self, chunk: int, pending: dict | None = None) -> None:
        """`pending`: the chunk's metrics and rate when its evaluation row is not logged yet (a stop
        writes the checkpoint first); resuming evaluates and logs that row."""
        self.logger.flush()
        record = dict(
            config=to_dict(self.config),
            chunk=chunk,
            env_steps=self.env_steps_after(chunk),
            wall_time=self.elapsed(),
            rows=list(self.logger.rows),
            data_shards=self.trainer.data_shards,
        )
        if pending is not None:
            record["pending_row"] = pending
        if self.fused is not None:
            record["fused_rows"] = [dict(row) for row in self.fused.rows]
        # Several processes: every one takes part in gathering the global arrays; process 0 writes.
        carry = self.carry
        whole = multihost_utils.process_allgather(carry, tiled=True) if jax.process_count() > 1 else carry
        if self.store is not None:
            self.store.save(self.env_steps_after(chunk), whole, record)
            release_free_memory()  # the carry's host copy, just freed (sac_jax/host_memory.py)
        self.saved_chunk = chunk

    def begin(self) -> float:
        """A new run's initial state, warm-up and first evaluation, or a resumed run's unlogged
        row; the return to show first (NaN where none is known yet)."""
        config, trainer, fused = self.config, self.trainer, self.fused
        if not self.restored:
            self.carry = trainer.init(agent_keys(config))
            self.compile_chunk_ahead()
            if self.schedule.prefill_steps:  # none in a fused run: its first chunk collects the warm-up
                self.carry = trainer.prefill(self.carry)
            if fused is None:
                last_return = self.evaluate(0, {}, 0.0)
                self.console.print(
                    f"warm-up of {self.env_steps_after(0):,} steps and compile: {self.elapsed():.1f} s; "
                    f"return {last_return:.1f}"
                )
                return last_return
            # The first chunk collects the warm-up and evaluates the untrained agent.
            fused.add(0, {}, 0.0, self.elapsed())
            self.console.print(
                f"set-up: {self.elapsed():.1f} s; the first chunk collects the warm-up of "
                f"{config.learning_starts:,} steps and compiles; evaluations run alongside training"
            )
        elif "pending_row" in self.record:  # the row of the chunk a stop checkpointed unevaluated
            pending = self.record["pending_row"]
            self.compile_chunk_ahead()
            metrics = metrics_from_json(pending["metrics"])
            return self.evaluate(self.chunk, metrics, pending["rate"])
        return float("nan")

    def train(
        self,
        stop_request: stop_signals.StopRequest,
        should_stop: Callable[[int], bool] | None,
        last_return: float,
    ) -> None:
        """Runs chunks until the run is over or a stop is asked for; a fused run that ends (or a
        `should_stop`) then steps its evaluations under way to their end."""
        schedule, trainer, fused = self.schedule, self.trainer, self.fused
        with terminal.progress_bar(self.console) as progress:
            self.progress = progress
            task = progress.add_task(
                self.config.env,
                total=self.env_steps_after(schedule.num_chunks),
                completed=self.env_steps_after(self.chunk),
                rate=0.0,
                last=terminal.return_text(last_return),
            )
            while self.chunk < schedule.num_chunks and not stop_request.signal_name:
                if should_stop is not None and should_stop(self.chunk):
                    stop_request.signal_name = "request"
                    break
                try:
                    last_return, rate = self._train_chunk(stop_request, last_return)
                except _ChunkNotRun:
                    break
                progress.update(
                    task,
                    completed=self.env_steps_after(self.chunk),
                    rate=rate,
                    last=terminal.return_text(last_return),
                )
            # A stop signal leaves the evaluations under way to the resumed run.
            ending = self.chunk == schedule.num_chunks or stop_request.signal_name == "request"
            finishing = fused is not None and ending
            while finishing and fused.rows and stop_request.signal_name in (None, "request"):
                control = fused.control(
                    self.chunk, self.eval_keys(self.chunk), False, self.env_steps_after(self.chunk)
                )
                self.carry, _ = trainer.train_chunk(self.carry, control)
                last_return = self.log_finished(last_return)
                progress.update(task, last=terminal.return_text(last_return))

    def _run_chunk(self, stop_request: stop_signals.StopRequest) -> tuple[Carry, dict]:
        """The next chunk's carry and metrics; `_ChunkNotRun` where a stop signal failed its
        compile, leaving the run as it was before the chunk."""
        fused, chunk = self.fused, self.chunk
        rows_before = None if fused is None else [dict(row) for row in fused.rows]
        self.wait_for_chunk_compile()
        try:
            if fused is None:
                return self.trainer.train_chunk(self.carry)
            control = fused.control(chunk, self.eval_keys(chunk), True, self.env_steps_after(chunk))
            return self.trainer.train_chunk(self.carry, control)
        except jax.errors.JaxRuntimeError:
            # A failure of the chunk's run, not its compile, may have consumed the donated carry:
            # then there is nothing to checkpoint, and the error stands.
            leaves = jax.tree.leaves(self.carry)
            carry_intact = not any(isinstance(x, jax.Array) and x.is_deleted() for x in leaves)
            if not (carry_intact and stop_signals.stopped_compile(stop_request)):
                raise
            # The compile failed, so nothing ran: self.carry is the previous chunk's, and the
            # evaluation that the control began is not under way either.
            if fused is not None:
                fused.rows = rows_before
            raise _ChunkNotRun from None

    def compile_chunk_ahead(self) -> None:
        """Starts the first chunk's compile beside the warm-up and evaluation that come before it.
        A fused run has neither before its first chunk, so it compiles that chunk alone."""
        if self.fused is None:
            self.chunk_compile = compile_ahead.start(self.trainer.train_chunk, self.carry)

    def wait_for_chunk_compile(self) -> None:
        """Until the first chunk's compile ahead (if any) has ended: calling the chunk while it runs
        would compile the same program a second time."""
        if self.chunk_compile is not None:
            self.chunk_compile.wait()
            self.chunk_compile = None

    def _train_chunk(self, stop_request: stop_signals.StopRequest, last_return: float) -> tuple[float, float]:
        """One chunk, its row (or its fused evaluation's start) and its checkpoint when one is due;
        the return to show and the chunk's env steps/s."""
        schedule, fused, chunk = self.schedule, self.fused, self.chunk
        t0 = time.perf_counter()
        new_carry, metrics = self._run_chunk(stop_request)
        metrics = jax.device_get(metrics)
        self.carry = new_carry
        guard.check(metrics, self.seeds, self.variants)
        chunk = self.chunk = chunk + 1
        rate = self.chunk_env_steps / (time.perf_counter() - t0)
        if fused is not None:
            fused.add(chunk, metrics, rate, self.elapsed())
            rows_before = self.logger.rows
            last_return = self.log_finished(last_return)
            if self.logger.rows == rows_before and not self.console.is_terminal:
                # No bar in a log file: without this line a fused run says nothing until its first
                # evaluation is over, which can be many chunks in.
                self.console.print(
                    f"steps {self.env_steps_after(chunk):>10,}  evaluations under way  {rate:,.0f} steps/s"
                )
        else:
            if stop_request.signal_name and chunk < schedule.num_chunks:
                # Stopping (a preemption's grace period is often 30 s): the chunk is made safe before
                # its evaluation, which can take as long as the chunk. (The last chunk ends the run
                # as usual: a complete run has no row to redo.)
                self.save(chunk, pending=dict(metrics=json_metrics(metrics), rate=rate))
            last_return = self.evaluate(chunk, metrics, rate)
            self.report(chunk, last_return, metrics, rate)
        # A fused run's last checkpoint waits for its last evaluations (`train`).
        due = chunk % self.checkpoint_chunks == 0 or chunk == schedule.num_chunks
        final_fused = fused is not None and chunk == schedule.num_chunks
        if due and self.saved_chunk != chunk and not final_fused:
            self.save(chunk)
        return last_return, rate


def _train(
    job: _Job,
    run_dir: str,
    restored: tuple[Carry, dict] | None,
    console: Console,
    should_stop: Callable[[int], bool] | None,
) -> RunResult:
    console.print(_describe(job, run_dir))
    rounding = _rounding_note(job)
    if rounding:
        console.print(rounding)
    cache_warning = compile_cache.deferred_warning()
    if cache_warning:
        console.print(f"[yellow]warning:[/] {escape(cache_warning)}")
    run = _Training(job, run_dir, restored, console)
    try:
        with stop_signals.stop_on_signals() as stop_request, contextlib.ExitStack() as cleanup:
            if run.store is not None:
                cleanup.callback(run.store.close)
            cleanup.callback(run.logger.close)
            # Never leave with XLA compiling on another thread: the interpreter's exit would pull
            # the backend out from under it.
            cleanup.callback(run.wait_for_chunk_compile)
            try:
                last_return = run.begin()
            except jax.errors.JaxRuntimeError:
                if not stop_signals.stopped_compile(stop_request):
                    raise
                kept = (
                    f"nothing to resume: remove {run_dir} and start the run again"
                    if run.saved_chunk is None
                    else f"the last complete checkpoint is kept; resume with: {resume_command(run_dir)}"
                )
                raise Interrupted(
                    f"stopped ({stop_request.signal_name}) while compiling, before a chunk ran; {kept}"
                ) from None
            try:
                run.train(stop_request, should_stop, last_return)
                if run.saved_chunk != run.chunk:
                    run.save(run.chunk)
            except guard.DivergenceError as e:
                saved_steps = None if run.saved_chunk is None else run.env_steps_after(run.saved_chunk)
                raise _diverged(e, saved_steps, run_dir) from None
            finally:
                run.logger.flush()
                _plot(job.config, run.log_dir)

    except Interrupted:
        raise
    except KeyboardInterrupt:
        if run.saved_chunk is None:
            raise Interrupted("interrupted again before the first checkpoint; nothing to resume") from None
        raise Interrupted(
            f"interrupted again; the last complete checkpoint is kept; resume with: {resume_command(run_dir)}"
        ) from None

    steps_done = run.env_steps_after(run.chunk)
    if stop_request.signal_name:
        console.print(
            f"stopped ({stop_request.signal_name}) at {steps_done:,} env steps; checkpoint written. "
            f"Resume with: {resume_command(run_dir)}"
        )
    else:
        console.print(f"done: {steps_done:,} env steps in {run.elapsed():.1f} s; results in {run_dir}")
    history_steps, returns = read_curve(os.path.join(run.log_dir, "progress.csv"))
    return RunResult(run_dir, [int(s) for s in history_steps], returns.T, run.carry, stop_request.signal_name)


def _describe(job: _Job, run_dir: str) -> str:
    """The run's first line: the task, the agents, the replay's size and where it all runs."""
    config, trainer = job.config, job.trainer
    buffer_gib = resources.tree_bytes(job.carry_shapes.buffer) / 2**30
    agents = f"{config.num_seeds} seed(s)"
    replay_rows = f"{config.buffer_size:,}"
    if config.variants:
        field, values = config.variants
        agents = f"{config.num_variants} variants ({field} {' / '.join(map(str, values))}) x {agents}"
    if config.buffer_sizes:
        replay_rows = f"{' / '.join(f'{b:,}' for b in config.buffer_sizes)} (arrays of {replay_rows})"
    return (
        f"[bold]{config.env}[/]: obs {trainer.obs_size}, actions {trainer.action_size}, "
        f"{agents} x {config.num_envs} envs, replay {replay_rows} "
        f"transitions = {buffer_gib:.3f} GiB on {_devices(config, trainer)}; run dir {run_dir}"
        + (f"; built in {job.build_s:.1f} s" if job.build_s else "")
    )


def _rounding_note(job: _Job) -> str | None:
    """Where the run's whole chunks take it past --total-steps, by how much and why."""
    config, schedule = job.config, job.trainer.schedule
    end = schedule.end(config.num_envs)
    if end == config.total_steps:
        return None
    warm_up = schedule.prefill_steps * config.num_envs
    parts = f"the warm-up ({warm_up:,}), then " if warm_up else ""
    return (
        f"note: --total-steps {config.total_steps:,} rounds up to {end:,} env steps: {parts}whole "
        f"chunks of {schedule.chunk_steps * config.num_envs:,} (--eval-every) until it is reached"
    )


def _diverged(error: guard.DivergenceError, saved_steps: int | None, run_dir: str) -> DivergedError:
    """The divergence guard's finding, with what was kept and what to try next."""
    if saved_steps is None:
        kept = "no checkpoint had been written yet"
    else:
        kept = f"the last good checkpoint ({saved_steps:,} env steps) is kept"
    return DivergedError(
        f"{error}; the run stopped and {kept} in {run_dir}; lower the learning rates or "
        "--reward-scale, or start again with another seed"
    )


def _plot(config: TrainConfig, log_dir: str) -> None:
    """curve.png from progress.csv: one curve, or one per variant."""
    progress_csv = os.path.join(log_dir, "progress.csv")
    curves = [(config.env, progress_csv)]
    if config.variants:
        field, values = config.variants
        curves = [(f"{field} {v}", progress_csv, (field, v)) for v in values]
    plot_curves(curves, os.path.join(log_dir, "curve.png"), title=config.env)
