"""A run's evaluations on the host side: two strategies behind the same hooks of the chunk driver.

`SeparateEvaluation` evaluates the agents after each chunk, in a program of its own, and logs the
chunk's row at once. `FusedEvaluation` (config.fused_eval) lets the evaluation episodes ride in
the training chunks: a chunk's row waits (`FusedRows`) until its episodes are over, some chunks
later, and the run's end steps the evaluations still under way to their end. They mirror the
device side's `AgentSteps` and `FusedEvalSteps` (sac_jax/loop/).

The hooks, in the order the driver calls them:
  logged_through(record)   a resumed run's last progress row that stands (later ones are redone)
  first_row()              a new run's first row (or its start), after the warm-up
  resumed_row(record)      a resumed run's row that its checkpoint left to log, if any
  chunk_inputs_ahead(chunk) inputs of the shapes `chunk_inputs` will give, beginning nothing
                           (for the chunk's compile ahead, which may start before the warm-up)
  chunk_inputs(chunk)      what `trainer.train_chunk` takes beside the carry
  undo_chunk()             the chunk's compile failed: forget what `chunk_inputs` began
  chunk_done(...)          the chunk's row (or its evaluation's start); the return to show
  finish(...)              after the last chunk: the rows still waiting
  record()                 what a checkpoint's record keeps of them
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

import jax

from sac_jax.run.fused_rows import FusedRows, chunk_control, json_metrics, metrics_from_json


class ChunkDriver(Protocol):
    """What a strategy uses of the chunk driver (sac_jax/run/driver.py), which owns it; a protocol
    rather than an import, so the two modules do not import each other."""

    config: Any
    trainer: Any
    schedule: Any
    console: Any
    logger: Any
    carry: Any
    chunk: int

    def env_steps_after(self, chunk: int) -> int: ...
    def elapsed(self) -> float: ...
    def eval_keys(self, chunk: int) -> jax.Array: ...
    def log_row(self, chunk, wall_time, returns, lengths, metrics, steps_per_sec) -> float: ...
    def report(self, chunk: int, last_return: float, metrics: dict, rate: float) -> None: ...
    def save(self, chunk: int, pending: dict | None = None) -> None: ...
    def compile_chunk_ahead(self, carry=None) -> None: ...


class SeparateEvaluation:
    # The last chunk's checkpoint is written when it ends, like any other.
    last_checkpoint_waits = False

    def __init__(self, driver: ChunkDriver):
        self.driver = driver

    def logged_through(self, record: dict) -> int:
        return record["env_steps"]

    def evaluate(self, chunk: int, metrics: dict, rate: float) -> float:
        d = self.driver
        result = jax.device_get(d.trainer.evaluate(d.carry, d.eval_keys(chunk)))
        return d.log_row(chunk, d.elapsed(), result.episode_return, result.episode_length, metrics, rate)

    def first_row(self) -> float:
        d = self.driver
        last_return = self.evaluate(0, {}, 0.0)
        d.console.print(
            f"warm-up of {d.env_steps_after(0):,} steps and compile: {d.elapsed():.1f} s; "
            f"return {last_return:.1f}"
        )
        return last_return

    def resumed_row(self, record: dict) -> float:
        """The row of the chunk that a stop checkpointed before its evaluation, if any."""
        if "pending_row" not in record:
            return float("nan")
        self.driver.compile_chunk_ahead()
        pending = record["pending_row"]
        return self.evaluate(self.driver.chunk, metrics_from_json(pending["metrics"]), pending["rate"])

    def chunk_inputs_ahead(self, chunk: int) -> tuple:
        return ()

    def chunk_inputs(self, chunk: int) -> tuple:
        return ()

    def undo_chunk(self) -> None:
        pass

    def chunk_done(self, chunk: int, metrics: dict, rate: float, stopping: bool, last_return: float) -> float:
        d = self.driver
        if stopping and chunk < d.schedule.num_chunks:
            # Stopping (a preemption's grace period is often 30 s): the chunk is made safe before
            # its evaluation, which can take as long as the chunk. (The last chunk ends the run as
            # usual: a complete run has no row to redo.)
            d.save(chunk, pending=dict(metrics=json_metrics(metrics), rate=rate))
        last_return = self.evaluate(chunk, metrics, rate)
        d.report(chunk, last_return, metrics, rate)
        return last_return

    def finish(self, ending: bool, may_go_on: Callable[[], bool], last_return: float, show) -> float:
        return last_return

    def record(self) -> dict:
        return {}


class FusedEvaluation:
    # A fused run has no warm-up or evaluation before its first chunk: that chunk collects the
    # warm-up and evaluates the untrained agent, so its compile overlaps the initial state's alone.
    # The last checkpoint waits for the last evaluations (`finish`).
    last_checkpoint_waits = True

    def __init__(self, driver: ChunkDriver, recorded: list[dict]):
        self.driver = driver
        self.rows = FusedRows(driver.trainer.eval_slots, recorded)
        self._rows_before: list[dict] | None = None

    def logged_through(self, record: dict) -> int:
        """Rows still waiting for their evaluation are logged again from the earliest one on."""
        waiting = [self.driver.env_steps_after(r["chunk"]) - 1 for r in record.get("fused_rows", [])]
        return min([*waiting, record["env_steps"]])

    def first_row(self) -> float:
        d = self.driver
        self.rows.add(0, {}, 0.0, d.elapsed())
        d.console.print(
            f"set-up: {d.elapsed():.1f} s; the first chunk collects the warm-up of "
            f"{d.config.learning_starts:,} steps and compiles; evaluations run alongside training"
        )
        return float("nan")

    def resumed_row(self, record: dict) -> float:
        return float("nan")  # its waiting rows are logged as their evaluations end

    def chunk_inputs_ahead(self, chunk: int) -> tuple:
        d = self.driver
        return (chunk_control(d.eval_keys(chunk), -1, True, d.env_steps_after(chunk)),)

    def chunk_inputs(self, chunk: int) -> tuple:
        d = self.driver
        self._rows_before = [dict(row) for row in self.rows.rows]
        return (self.rows.control(chunk, d.eval_keys(chunk), True, d.env_steps_after(chunk)),)

    def undo_chunk(self) -> None:
        # The evaluation that the chunk's control began is not under way either.
        self.rows.rows = self._rows_before

    def log_finished(self, last_return: float) -> float:
        """Logs the evaluations that are over; the return of the newest, `last_return` if none was."""
        d = self.driver
        for row, returns, lengths in self.rows.take_finished(d.carry):
            metrics = row["metrics"]
            last_return = d.log_row(row["chunk"], row["wall_time"], returns, lengths, metrics, row["rate"])
            d.report(row["chunk"], last_return, metrics, row["rate"])
        return last_return

    def chunk_done(self, chunk: int, metrics: dict, rate: float, stopping: bool, last_return: float) -> float:
        d = self.driver
        self.rows.add(chunk, metrics, rate, d.elapsed())
        rows_before = d.logger.rows
        last_return = self.log_finished(last_return)
        if d.logger.rows == rows_before and not d.console.is_terminal:
            # No bar in a log file: without this line a fused run says nothing until its first
            # evaluation is over, which can be many chunks in.
            d.console.print(
                f"steps {d.env_steps_after(chunk):>10,}  evaluations under way  {rate:,.0f} steps/s"
            )
        return last_return

    def finish(self, ending: bool, may_go_on: Callable[[], bool], last_return: float, show) -> float:
        """At the run's end (or a `should_stop`), steps the evaluations under way to their end
        without training; a stop signal leaves them to the resumed run."""
        d = self.driver
        while ending and self.rows.rows and may_go_on():
            control = self.rows.control(d.chunk, d.eval_keys(d.chunk), False, d.env_steps_after(d.chunk))
            d.carry, _ = d.trainer.train_chunk(d.carry, control)
            last_return = self.log_finished(last_return)
            show(last_return)
        return last_return

    def record(self) -> dict:
        return dict(fused_rows=self.rows.record())


def strategy(driver: ChunkDriver, recorded_rows: list[dict]) -> SeparateEvaluation | FusedEvaluation:
    """The run's evaluation strategy; `recorded_rows`: a resumed fused run's waiting rows."""
    if driver.config.fused_eval:
        return FusedEvaluation(driver, recorded_rows)
    return SeparateEvaluation(driver)
