"""The chunk driver: the Python side of a run between its compiled chunks.

`train(job, run_dir, restored, ...)` runs the chunks of a job that sac_jax/run/session.py built
(a new run, or one restored from its checkpoint) under a progress bar: after each chunk it checks
the guard's metrics, logs the row through the run's evaluation strategy (sac_jax/run/evaluation.py:
separate or fused) and writes a checkpoint when one is due. The continuation of a restored run is
the same computation as the uninterrupted run.

SIGINT and SIGTERM (sac_jax/run/stop_signals.py) let the current chunk finish, write a checkpoint
and return; a second one stops at once, keeping the last complete checkpoint. A signal that
arrives while a chunk compiles can also kill XLA's compiler processes (ptxas on a GPU; a
terminal's Ctrl-C and `timeout` signal the whole process group), so that compile fails: the chunk
never ran, and the previous chunk's state is checkpointed instead. Non-finite training values
stop the run without checkpointing the bad state (sac_jax/loop/guard.py).
"""

from __future__ import annotations

import contextlib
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

from sac_jax.config import TrainConfig, checkpoint_chunks, to_dict
from sac_jax.loop import guard
from sac_jax.loop.sharding import place, placed_shapes
from sac_jax.loop.trainer import Carry, Trainer, agent_keys
from sac_jax.run import compile_ahead, compile_cache, evaluation, resources, stop_signals, terminal
from sac_jax.run.checkpoint import CheckpointStore
from sac_jax.run.host_memory import release_free_memory
from sac_jax.run.logger import RunLogger
from sac_jax.run.plotting import plot_curves, read_curve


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


# What `stop_by` allows for a checkpoint: orbax wrote 103-141 MiB/s of a carry on the development
# machine's 2 cores, empty rows as slowly as full ones; a measured write replaces the estimate.
WRITE_BYTES_PER_S = 100 * 2**20
SAVE_OVERHEAD_S = 10.0
TIME_LIMIT = "time limit"


def resume_command(run_dir: str) -> str:
    return f"python train.py --resume {run_dir}"


class _ChunkNotRun(Exception):
    """A stop signal made the chunk's compile fail (see the module's docstring); it never ran."""


def _devices(config: TrainConfig, trainer: Trainer) -> str:
    platform = jax.devices()[0].platform
    if trainer.mesh is None:
        return platform
    return f"{trainer.mesh.size} {platform} devices ({config.device_mode} mode)"


class Job(NamedTuple):
    """What a run trains: its config, its trainer and the shapes of its carry."""

    config: TrainConfig
    trainer: Trainer
    carry_shapes: Carry
    build_s: float = 0.0  # the environment, trainer and memory check, before any compile


class ChunkDriver:
    """One run's state between its compiled chunks: the loop carry, the logs and the checkpoints.

    `begin` initialises (or takes up a restored carry), `train` runs the chunks under a progress
    bar, `save` writes a checkpoint of the chunk reached. What is evaluated when, and how its rows
    are logged, is the evaluation strategy's (`self.evaluation`)."""

    def __init__(
        self,
        job: Job,
        run_dir: str,
        restored: tuple[Carry, dict] | None,
        console: Console,
        stop_by: float | None = None,
        checkpoints: bool = True,
    ):
        config, trainer = job.config, job.trainer
        self.config, self.trainer, self.schedule, self.console = config, trainer, trainer.schedule, console
        self.carry_shapes = job.carry_shapes
        self.run_dir = run_dir
        self.seeds, self.variants = config.agent_seeds(), config.agent_variants()
        self.eval_key = jax.random.PRNGKey(config.seed + 1_000_003)
        self.chunk_env_steps = self.schedule.chunk_steps * config.num_envs
        self.checkpoint_chunks = checkpoint_chunks(config.checkpoint_every, self.chunk_env_steps)
        # Processes other than 0 (under jax.distributed) log into a scratch directory of their own.
        primary = jax.process_index() == 0
        self.log_dir = run_dir if primary else tempfile.mkdtemp(prefix="sac-jax-process-")
        self.restored = restored is not None
        if restored is None:
            self.carry, self.record = None, {}
            first_chunk, self.wall_offset = 0, 0.0
            self.evaluation = evaluation.strategy(self, [])
            self.logger = RunLogger(self.log_dir, self.seeds, variants=self.variants)
        else:
            self.carry, self.record = restored
            first_chunk, self.wall_offset = self.record["chunk"], self.record["wall_time"]
            self.evaluation = evaluation.strategy(self, self.record.get("fused_rows", []))
            resume = (*self.record["rows"], self.evaluation.logged_through(self.record))
            self.logger = RunLogger(self.log_dir, self.seeds, resume=resume, variants=self.variants)
            console.print(f"resuming from the checkpoint at {self.record['env_steps']:,} env steps")
        self.start_time = time.perf_counter()
        # checkpoints=False (a benchmark that keeps none): no checkpoint is written, not even at a stop.
        self.checkpoints = checkpoints
        self.store = (
            CheckpointStore(run_dir, keep=config.keep_checkpoints) if primary and checkpoints else None
        )
        self.chunk = first_chunk
        self.saved_chunk = first_chunk if restored is not None else None
        self.progress: Progress | None = None
        # The first chunk's compile under way beside what comes before the chunk (begin).
        self.chunk_compile: compile_ahead.CompileAhead | None = None
        # `stop_by` (a time.perf_counter() instant): no chunk begins that, with the checkpoint
        # written after it, would end later. A checkpoint holds the whole carry, the replay's
        # unfilled rows included, and takes about as long whatever they hold.
        self.stop_by = stop_by
        # A chunk's time without its program's compile, which only the first chunk of a process
        # waits for: on an H200 the fast preset's first Ant chunk took 164 s, the next 38 s.
        self.last_chunk_s: float | None = None
        self.chunk_compiled = False
        self.chunk_compile_s = 0.0
        self.save_s = resources.tree_bytes(job.carry_shapes) / WRITE_BYTES_PER_S + SAVE_OVERHEAD_S
        if not checkpoints:
            self.save_s = 0.0
        self.measured_save_s: float | None = None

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

    def save(self, chunk: int, pending: dict | None = None) -> None:
        """`pending`: the chunk's metrics and rate when its evaluation row is not logged yet (a stop
        writes the checkpoint first); resuming evaluates and logs that row."""
        self.logger.flush()
        if not self.checkpoints:
            self.saved_chunk = chunk
            return
        record = dict(
            config=to_dict(self.config),
            chunk=chunk,
            env_steps=self.env_steps_after(chunk),
            wall_time=self.elapsed(),
            rows=list(self.logger.rows),
            data_shards=self.trainer.data_shards,
            **self.evaluation.record(),
        )
        if pending is not None:
            record["pending_row"] = pending
        started = time.perf_counter()
        # Several processes: every one takes part in gathering the global arrays; process 0 writes.
        carry = self.carry
        whole = multihost_utils.process_allgather(carry, tiled=True) if jax.process_count() > 1 else carry
        if self.store is not None:
            self.store.save(self.env_steps_after(chunk), whole, record)
            release_free_memory()  # the carry's host copy, just freed (sac_jax/run/host_memory.py)
        self.saved_chunk = chunk
        self.measured_save_s = time.perf_counter() - started
        self.save_s = self.measured_save_s

    def begin(self) -> float:
        """A new run's initial state, warm-up and first row, or a resumed run's unlogged row; the
        return to show first (NaN where none is known yet)."""
        if self.restored:
            return self.evaluation.resumed_row(self.record)
        mesh, shards = self.trainer.mesh, self.trainer.data_shards
        # The chunk needs only the placed carry's shapes, so its compile (on an H200, 175 s for the
        # Ant study's 16 agents) begins before the initial state's program compiles and runs (92 s).
        self.compile_chunk_ahead(placed_shapes(self.carry_shapes, mesh, shards))
        # Laid out as a resumed run's carry is, so that both compile one program (sharding.place).
        self.carry = place(self.trainer.init(agent_keys(self.config)), mesh, shards)
        if self.schedule.prefill_steps:  # none in a fused run: its first chunk collects the warm-up
            self.carry = self.trainer.prefill(self.carry)
        return self.evaluation.first_row()

    def train(
        self,
        stop_request: stop_signals.StopRequest,
        should_stop: Callable[[int], bool] | None,
        last_return: float,
    ) -> None:
        """Runs chunks until the run is over or a stop is asked for; then the evaluation strategy
        finishes what is under way (a fused run's evaluations, unless a stop signal came)."""
        schedule = self.schedule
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
                if self.next_chunk_overruns():
                    # Stopped as a signal stops it, the evaluations under way waiting in the
                    # checkpoint; a run that writes none finishes them, as a request does.
                    stop_request.signal_name = TIME_LIMIT if self.checkpoints else "request"
                    break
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
            ending = self.chunk == schedule.num_chunks or stop_request.signal_name == "request"
            self.evaluation.finish(
                ending,
                lambda: stop_request.signal_name in (None, "request"),
                last_return,
                lambda shown: progress.update(task, last=terminal.return_text(shown)),
            )

    def next_chunk_overruns(self) -> bool:
        """Whether the next chunk and a checkpoint after it (and the evaluations under way, where
        they finish after it: after the last chunk, or at any stop of a run that writes no
        checkpoint) would end past `stop_by`, from the last chunk's time without its compile
        (the first chunk always runs)."""
        if self.stop_by is None or self.last_chunk_s is None:
            return False
        after = self.last_chunk_s + self.save_s
        if self.chunk + 1 == self.schedule.num_chunks or not self.checkpoints:
            # The evaluations under way finish stepping without training: less than a chunk's
            # time on the GPU (HalfCheetah's three after the study's last chunk: 30 s, a chunk 42 s).
            after += self.last_chunk_s
        return time.perf_counter() + after > self.stop_by

    def _run_chunk(self, stop_request: stop_signals.StopRequest) -> tuple[Carry, dict]:
        """The next chunk's carry and metrics; `_ChunkNotRun` where a stop signal failed its
        compile, leaving the run as it was before the chunk."""
        inputs = self.evaluation.chunk_inputs(self.chunk)
        started = time.perf_counter()
        self.wait_for_chunk_compile()
        try:
            if not self.chunk_compiled:
                self._compile_chunk(inputs)
            self.chunk_compile_s = time.perf_counter() - started
            return self.trainer.train_chunk(self.carry, *inputs)
        except jax.errors.JaxRuntimeError:
            # A failure of the chunk's run, not its compile, may have consumed the donated carry:
            # then there is nothing to checkpoint, and the error stands.
            leaves = jax.tree.leaves(self.carry)
            carry_intact = not any(isinstance(x, jax.Array) and x.is_deleted() for x in leaves)
            if not (carry_intact and stop_signals.stopped_compile(stop_request)):
                raise
            # The compile failed, so nothing ran: self.carry is the previous chunk's.
            self.evaluation.undo_chunk()
            raise _ChunkNotRun from None

    def _compile_chunk(self, inputs: tuple) -> None:
        """Compiles the chunk's program before its first call, which then finds it compiled (as
        after `compile_chunk_ahead`), so that the compile can be timed apart from the run."""
        lower = getattr(self.trainer.train_chunk, "lower", None)
        if lower is not None:
            lower(self.carry, *inputs).compile()
        self.chunk_compiled = True

    def compile_chunk_ahead(self, carry=None) -> None:
        """Starts the next chunk's compile on a thread of its own, beside what comes before the
        chunk: for `carry` (abstract values will do; default the run's carry) and the chunk's
        other inputs as the evaluation strategy will hand them."""
        carry = self.carry if carry is None else carry
        inputs = self.evaluation.chunk_inputs_ahead(self.chunk)
        self.chunk_compile = compile_ahead.start(self.trainer.train_chunk, carry, *inputs)
        # Waiting for it is then the first chunk's compile (where it failed, the chunk's call
        # compiles, and that time counts as the chunk's: the estimate errs long).
        self.chunk_compiled = self.chunk_compile is not None

    def wait_for_chunk_compile(self) -> None:
        """Until the first chunk's compile ahead (if any) has ended: calling the chunk while it runs
        would compile the same program a second time."""
        if self.chunk_compile is not None:
            self.chunk_compile.wait()
            self.chunk_compile = None

    def _train_chunk(self, stop_request: stop_signals.StopRequest, last_return: float) -> tuple[float, float]:
        """One chunk, its row (or its fused evaluation's start) and its checkpoint when one is due;
        the return to show and the chunk's env steps/s."""
        t0 = time.perf_counter()
        new_carry, metrics = self._run_chunk(stop_request)
        metrics = jax.device_get(metrics)
        self.carry = new_carry
        guard.check(metrics, self.seeds, self.variants)
        chunk = self.chunk = self.chunk + 1
        rate = self.chunk_env_steps / (time.perf_counter() - t0)
        stopping = bool(stop_request.signal_name)
        last_return = self.evaluation.chunk_done(chunk, metrics, rate, stopping, last_return)
        last = chunk == self.schedule.num_chunks
        due = chunk % self.checkpoint_chunks == 0 or last
        if due and self.saved_chunk != chunk and not (last and self.evaluation.last_checkpoint_waits):
            self.save(chunk)
        self.last_chunk_s = time.perf_counter() - t0 - self.chunk_compile_s
        return last_return, rate


def train(
    job: Job,
    run_dir: str,
    restored: tuple[Carry, dict] | None,
    console: Console,
    should_stop: Callable[[int], bool] | None,
    stop_by: float | None = None,
    checkpoints: bool = True,
) -> RunResult:
    console.print(_describe(job, run_dir))
    rounding = _rounding_note(job)
    if rounding:
        console.print(rounding)
    cache_warning = compile_cache.deferred_warning()
    if cache_warning:
        console.print(f"[yellow]warning:[/] {escape(cache_warning)}")
    run = ChunkDriver(job, run_dir, restored, console, stop_by, checkpoints)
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
            raise Interrupted(
                f"interrupted again before the first checkpoint; nothing to resume: remove {run_dir} "
                "and start the run again"
            ) from None
        raise Interrupted(
            f"interrupted again; the last complete checkpoint is kept; resume with: {resume_command(run_dir)}"
        ) from None

    steps_done = run.env_steps_after(run.chunk)
    if stop_request.signal_name and not checkpoints:
        console.print(
            f"stopped ({stop_request.signal_name}) at {steps_done:,} env steps; this run writes no checkpoint"
        )
    elif stop_request.signal_name:
        took = "" if run.measured_save_s is None else f" in {run.measured_save_s:.1f} s"
        console.print(
            f"stopped ({stop_request.signal_name}) at {steps_done:,} env steps; checkpoint written{took}. "
            f"Resume with: {resume_command(run_dir)}"
        )
    else:
        console.print(f"done: {steps_done:,} env steps in {run.elapsed():.1f} s; results in {run_dir}")
    history_steps, returns = read_curve(os.path.join(run.log_dir, "progress.csv"))
    return RunResult(run_dir, [int(s) for s in history_steps], returns.T, run.carry, stop_request.signal_name)


def _describe(job: Job, run_dir: str) -> str:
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


def _rounding_note(job: Job) -> str | None:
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
