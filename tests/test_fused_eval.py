"""Evaluation stepped inside the training chunks (config.fused_eval): the same episodes and returns
as the separate evaluation, every row logged once and in order, and exact resumes with evaluations
under way."""

from __future__ import annotations

import dataclasses
import io
import os
import signal

import jax
import numpy as np
import pytest
import run_helpers as runs
from rich.console import Console

import envs
from sac_jax import run
from sac_jax.config import SACConfig, TrainConfig
from sac_jax.loop.trainer import ChunkControl, make_trainer, seed_keys
from sac_jax.run import checkpoint, session, terminal

QUIET = Console(stderr=True, quiet=True)

# Chunks of 20 batched steps against 50-step episodes: three evaluations in flight at once.
SMALL = TrainConfig(
    env="pendulum",
    num_seeds=2,
    num_envs=2,
    total_steps=600,
    start_steps=400,
    learning_starts=400,
    eval_every=40,
    episode_length=50,
    buffer_size=1000,
    eval_episodes=3,
    sac=SACConfig(hidden_sizes=(8,), batch_size=16, normalize_observations=True),
)


def control(keys, slot: int, train: bool, env_steps: int) -> ChunkControl:
    return ChunkControl(keys, np.int32(slot), np.bool_(train), np.int32(env_steps))


def training_state(carry):
    return carry.sac, carry.env_state, carry.buffer, carry.key, carry.env_steps


def test_a_fused_evaluation_is_the_separate_evaluation_of_the_same_agent():
    env = envs.make("pendulum")
    separate = make_trainer(SMALL, env)
    fused = make_trainer(dataclasses.replace(SMALL, fused_eval=True), env)
    assert fused.eval_slots == 3 and fused.schedule.prefill_steps == 0
    keys = jax.random.split(jax.random.PRNGKey(5), 2)
    carry = fused.init(seed_keys(0, 2))
    for chunk in range(11):  # chunk i collects env steps 40 i + 1 ... 40 (i + 1)
        carry, metrics = fused.train_chunk(carry, control(keys, -1, True, 40 * chunk))
        assert np.isnan(metrics["critic_loss"]).all() == (chunk < 9)
    # Updates begin once 400 transitions are stored: the last step of chunk 9, then all 20 of chunk 10.
    assert int(carry.sac.step[0]) == 21 and not np.asarray(carry.evals.steps_left).any()
    expected = jax.device_get(separate.evaluate(carry._replace(evals=None), keys))
    agent = jax.device_get(carry.sac)
    carry, _ = fused.train_chunk(carry, control(keys, 1, True, 440))  # begins in slot 1, then trains
    assert np.asarray(carry.evals.steps_left)[:, 1].tolist() == [30, 30]
    for _ in range(2):  # evaluation only: 20 + 20 more steps end the 50-step episodes
        before = jax.device_get(training_state(carry))
        carry, _ = fused.train_chunk(carry, control(keys, -1, False, 480))
        runs.assert_trees_equal(training_state(carry), before)
    assert not np.asarray(carry.evals.steps_left).any()
    np.testing.assert_array_equal(np.asarray(carry.evals.total)[:, 1], expected.episode_return)
    np.testing.assert_array_equal(np.asarray(carry.evals.length)[:, 1], expected.episode_length)
    # The slot kept the agent it began with, though training went on after.
    runs.assert_trees_equal(jax.tree.map(lambda x: x[:, 1], carry.evals.actor_params), agent.actor_params)
    params, before = carry.sac.actor_params, agent.actor_params
    moved = jax.tree.map(lambda a, b: float(np.max(np.abs(a - b))), params, before)
    assert max(jax.tree.leaves(moved)) > 0


@pytest.fixture(scope="module")
def reference_and_output(tmp_path_factory):
    """runs.FLAGS on Pendulum, fused: 10 chunks of 125 batched steps, 200-step episodes, two slots;
    and what it printed to a console that is not a terminal (a log file)."""
    config = runs.config(tmp_path_factory.mktemp("fused") / "run", fused_eval=True)
    log_file = io.StringIO()
    result = run.start(config, console=Console(file=log_file, width=200))
    assert result.stopped_by is None
    return result, log_file.getvalue()


@pytest.fixture(scope="module")
def reference(reference_and_output):
    return reference_and_output[0]


def test_a_fused_run_logs_every_evaluation_once_in_order(reference):
    assert reference.env_steps == list(range(0, 5001, 500))  # no prefill: the first row is at 0
    rows = runs.progress_rows(reference.run_dir)
    assert all(float(row["eval_length_mean"]) == 200 for row in rows)  # whole episodes, every one
    assert float(rows[-1]["eval_return_mean"]) > float(rows[0]["eval_return_mean"])
    with open(os.path.join(reference.run_dir, "progress.csv")) as f:
        wall = [float(line.split(",")[1]) for line in f.readlines()[1:]]
    assert wall == sorted(wall)
    assert not np.asarray(reference.carry.evals.steps_left).any()
    store = checkpoint.CheckpointStore(reference.run_dir, create=False)
    assert store.read_record(5000)["fused_rows"] == []  # the last checkpoint waited for them


def test_a_fused_run_in_a_log_file_says_something_after_every_chunk(reference_and_output):
    # Each 200-step evaluation spans two chunks of 125 steps: the first chunk ends with no finished
    # evaluation to log, so it prints a line of its own instead of leaving the log silent.
    _, output = reference_and_output
    lines = [line for line in output.splitlines() if line.startswith("steps ")]
    assert "evaluations under way" in lines[0] and lines[0].split()[1] == "500"
    rows = [int(line.split()[1].replace(",", "")) for line in lines if " return " in line]
    assert rows == list(range(500, 5001, 500))  # and every row once, in order


def sigterm_when(predicate):
    """A make_trainer whose train_chunk sends this process SIGTERM as it starts a chunk whose
    control satisfies `predicate`: the stop request arrives while that chunk runs."""

    def make(config, env, **kwargs):
        trainer = make_trainer(config, env, **kwargs)

        def train_chunk(carry, chunk_control):
            if predicate(chunk_control):
                os.kill(os.getpid(), signal.SIGTERM)
            return trainer.train_chunk(carry, chunk_control)

        return trainer._replace(train_chunk=train_chunk)

    return make


def test_a_fused_run_stopped_with_evaluations_under_way_is_the_uninterrupted_run(
    reference, tmp_path, monkeypatch
):
    run_dir = tmp_path / "run"
    with monkeypatch.context() as patch:  # SIGTERM during chunk 3 (env steps 1,000 to 1,500)
        patch.setattr(session, "make_trainer", sigterm_when(lambda c: int(c.env_steps) == 1000))
        first = run.start(runs.config(run_dir, fused_eval=True), console=QUIET)
    assert first.stopped_by == "SIGTERM"
    record = checkpoint.CheckpointStore(run_dir, create=False).read_record(1500)
    # The rows of chunks 2 (its evaluation half done) and 3 (not begun) wait in the checkpoint.
    assert [(row["chunk"], row["begun"]) for row in record["fused_rows"]] == [(2, True), (3, False)]
    assert len(runs.progress_rows(run_dir)) == 2
    second = run.resume(str(run_dir), console=QUIET)
    runs.assert_trees_equal(second.carry, reference.carry)
    assert runs.progress_rows(run_dir) == runs.progress_rows(reference.run_dir)
    tag = "seed_0/eval_return_mean"
    assert runs.tensorboard_scalars(run_dir)[tag] == runs.tensorboard_scalars(reference.run_dir)[tag]


def test_a_fused_run_ended_early_finishes_its_evaluations_and_resumes_exactly(reference, tmp_path):
    run_dir = tmp_path / "run"
    first = run.start(runs.config(run_dir, fused_eval=True), console=QUIET, should_stop=lambda c: c == 3)
    assert first.stopped_by == "request" and first.env_steps == [0, 500, 1000, 1500]
    second = run.resume(str(run_dir), console=QUIET)
    runs.assert_trees_equal(second.carry, reference.carry)
    assert runs.progress_rows(run_dir) == runs.progress_rows(reference.run_dir)


def test_a_stop_while_the_last_evaluations_finish_resumes_to_log_them(reference, tmp_path, monkeypatch):
    run_dir = tmp_path / "run"
    with monkeypatch.context() as patch:  # SIGTERM in the first chunk that only evaluates
        patch.setattr(session, "make_trainer", sigterm_when(lambda c: not c.train))
        first = run.start(runs.config(run_dir, fused_eval=True), console=QUIET)
    assert first.stopped_by == "SIGTERM"
    record = checkpoint.CheckpointStore(run_dir, create=False).read_record(5000)
    assert [row["chunk"] for row in record["fused_rows"]] == [10]
    second = run.resume(str(run_dir), console=QUIET)
    assert second.stopped_by is None
    assert runs.progress_rows(run_dir) == runs.progress_rows(reference.run_dir)
    runs.assert_trees_equal(second.carry, reference.carry)


def test_the_progress_bar_shows_a_dash_until_the_first_evaluation_is_over():
    # A fused run's first row comes chunks after its start; until then the bar showed "return nan".
    assert terminal.return_text(float("nan")) == "-"
    assert terminal.return_text(-12.345) == "-12.3"
