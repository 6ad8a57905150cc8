"""Nothing lost: a run split by a stop, SIGTERM or kill -9 and resumed is the uninterrupted run.

All on Pendulum (pure JAX, cheap to compile): 8 chunks of 500 env steps, a checkpoint after each.
The reference run is computed once per module, in this process; the interrupted runs are compared
with it bit for bit (final loop state: parameters, optimiser states, replay, env states, keys; and
every progress.csv row except its two timing columns).
"""

from __future__ import annotations

import dataclasses
import os
import random
import shutil
import signal
import subprocess
import sys
import time

import jax
import pytest
import run_helpers as runs
from rich.console import Console

from sac_jax import run
from sac_jax.errors import ConfigError
from sac_jax.run import checkpoint, driver, session

QUIET = Console(stderr=True, quiet=True)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    result = run.start(runs.config(tmp_path_factory.mktemp("reference") / "run"), console=QUIET)
    assert result.stopped_by is None
    return result


def test_a_run_split_in_two_is_the_uninterrupted_run(reference, tmp_path):
    first = run.start(runs.config(tmp_path / "run"), console=QUIET, should_stop=lambda chunk: chunk == 3)
    assert first.stopped_by == "request" and first.env_steps[-1] == 2500
    assert checkpoint.CheckpointStore(tmp_path / "run", create=False).steps()[-1] == 2500
    second = run.resume(str(tmp_path / "run"), console=QUIET)
    runs.assert_trees_equal(second.carry, reference.carry)
    assert runs.progress_rows(tmp_path / "run") == runs.progress_rows(reference.run_dir)
    assert second.env_steps == reference.env_steps


def test_a_prioritized_run_split_in_two_is_the_uninterrupted_run(tmp_path):
    """The sum tree is part of the checkpoint (and only of a PER run's); 2 chunks after the warm-up."""
    short = dict(replay_sampling="per", total_steps=2000)
    whole = run.start(runs.config(tmp_path / "whole", **short), console=QUIET)
    first = run.start(runs.config(tmp_path / "run", **short), console=QUIET, should_stop=lambda c: c == 1)
    assert first.stopped_by == "request" and first.env_steps[-1] == 1500
    record = checkpoint.CheckpointStore(tmp_path / "run", create=False).read_record(1500)
    assert any(".priorities" in spec["path"] for spec in record["specs"]["loop"])
    second = run.resume(str(tmp_path / "run"), console=QUIET)
    runs.assert_trees_equal(second.carry, whole.carry)
    assert runs.progress_rows(tmp_path / "run") == runs.progress_rows(whole.run_dir)


@pytest.mark.parametrize(
    "variants, column, values",
    [
        (dict(buffer_sizes=(20_000, 1_200)), "buffer_size", ["20000", "1200"]),
        (dict(optimizers=("adam", "amsgrad")), "optimizer", ["adam", "amsgrad"]),
    ],
)
def test_a_run_of_several_variants_split_in_two_is_the_uninterrupted_run(tmp_path, variants, column, values):
    """Each agent's ring length or optimizer flag is part of the checkpoint; the small ring wraps
    before the stop."""
    short = dict(total_steps=2000, **variants)
    whole = run.start(runs.config(tmp_path / "whole", **short), console=QUIET)
    first = run.start(runs.config(tmp_path / "run", **short), console=QUIET, should_stop=lambda c: c == 1)
    assert first.stopped_by == "request" and first.env_steps[-1] == 1500
    second = run.resume(str(tmp_path / "run"), console=QUIET)
    runs.assert_trees_equal(second.carry, whole.carry)
    if "buffer_sizes" in variants:
        assert list(second.carry.buffer.limit) == [20_000, 1_200]
        assert list(second.carry.buffer.size) == [2000, 1200]  # the small ring is full and has wrapped
    rows = runs.progress_rows(tmp_path / "run")
    assert rows == runs.progress_rows(whole.run_dir)
    assert [r[column] for r in rows[:2]] == values


def test_a_uniform_checkpoint_holds_no_priorities(reference):
    store = checkpoint.CheckpointStore(reference.run_dir, create=False)
    specs = store.read_record(store.steps()[-1])["specs"]["loop"]
    assert reference.carry.priorities is None and not any("priorities" in s["path"] for s in specs)


def test_rows_written_after_the_last_checkpoint_are_replaced_not_repeated(reference, tmp_path):
    run_dir = tmp_path / "run"
    run.start(runs.config(run_dir), console=QUIET, should_stop=lambda chunk: chunk == 4)
    # As if killed after logging chunk 4 but before its checkpoint was complete.
    shutil.rmtree(run_dir / "checkpoints" / "3000")
    assert len(runs.progress_rows(run_dir)) == 5
    run.resume(str(run_dir), console=QUIET)
    assert runs.progress_rows(run_dir) == runs.progress_rows(reference.run_dir)
    scalars = runs.tensorboard_scalars(run_dir)
    expected = runs.tensorboard_scalars(reference.run_dir)
    tag = "seed_0/eval_return_mean"
    assert [s for s, _ in scalars[tag]] == list(range(1000, 5001, 500))  # no gap, no repeat
    assert scalars[tag] == expected[tag]
    assert [s for s, _ in scalars["system/host_rss_bytes"]] == list(range(1000, 5001, 500))


def test_resume_can_extend_a_finished_run(reference, tmp_path):
    short = run.start(runs.config(tmp_path / "run", total_steps=3000), console=QUIET)
    assert short.env_steps[-1] == 3000
    longer = run.resume(str(tmp_path / "run"), total_steps=5000, console=QUIET)
    runs.assert_trees_equal(longer.carry, reference.carry)
    assert runs.progress_rows(tmp_path / "run") == runs.progress_rows(reference.run_dir)


def test_a_checkpoint_cut_off_mid_write_is_never_read(reference, tmp_path):
    run_dir = tmp_path / "run"
    run.start(runs.config(run_dir), console=QUIET, should_stop=lambda chunk: chunk == 3)
    # What an interrupted orbax write leaves: a temporary directory, here with truncated files.
    partial = run_dir / "checkpoints" / "3000.orbax-checkpoint-tmp-1765650000000000"
    shutil.copytree(run_dir / "checkpoints" / "2500", partial)
    for root, _, files in os.walk(partial):
        for name in files:
            with open(os.path.join(root, name), "r+b") as f:
                f.truncate(os.path.getsize(os.path.join(root, name)) // 2)
    assert checkpoint.CheckpointStore(run_dir, create=False).steps()[-1] == 2500
    resumed = run.resume(str(run_dir), console=QUIET)
    runs.assert_trees_equal(resumed.carry, reference.carry)


def test_an_unreadable_latest_checkpoint_falls_back_to_the_previous_one(reference, tmp_path):
    run_dir = tmp_path / "run"
    run.start(runs.config(run_dir), console=QUIET, should_stop=lambda chunk: chunk == 3)
    arrays = run_dir / "checkpoints" / "2500" / "loop"
    for root, _, files in os.walk(arrays):
        for name in files:
            if not name.startswith("_"):
                os.remove(os.path.join(root, name))
    resumed = run.resume(str(run_dir), console=QUIET)
    runs.assert_trees_equal(resumed.carry, reference.carry)
    assert runs.progress_rows(run_dir) == runs.progress_rows(reference.run_dir)


def test_a_checkpoint_of_another_config_is_refused_naming_the_difference(tmp_path, monkeypatch):
    run_dir = tmp_path / "run"
    run.start(runs.config(run_dir), console=QUIET, should_stop=lambda chunk: chunk == 1)
    config_json = run_dir / "config.json"
    config_json.write_text(config_json.read_text().replace('"batch_size": 128', '"batch_size": 64'))
    with pytest.raises(ConfigError, match=r"sac.batch_size is 128 in the checkpoint, 64 in config.json"):
        run.resume(str(run_dir), console=QUIET)

    config_json.write_text(config_json.read_text().replace('"batch_size": 64', '"batch_size": 128'))
    written = checkpoint.FORMAT_VERSION
    monkeypatch.setattr(checkpoint, "FORMAT_VERSION", written + 1)
    with pytest.raises(ConfigError, match=f"format version {written}, this sac-jax reads {written + 1}"):
        run.resume(str(run_dir), console=QUIET)


def test_a_checkpoint_that_does_not_fit_the_networks_names_the_leaf(tmp_path):
    import jax

    import envs
    from sac_jax.loop.trainer import make_trainer, seed_keys

    run_dir = tmp_path / "run"
    run.start(runs.config(run_dir), console=QUIET, should_stop=lambda chunk: chunk == 1)
    other = runs.config(run_dir)
    other = dataclasses.replace(other, sac=dataclasses.replace(other.sac, hidden_sizes=(32, 32)))
    trainer = make_trainer(other, envs.make("pendulum"))
    like = jax.eval_shape(trainer.init, seed_keys(0, 1))
    store = checkpoint.CheckpointStore(run_dir, create=False)
    with pytest.raises(
        checkpoint.CheckpointError,
        match=r"actor_params.*float32\[1, 64\] in the checkpoint, float32\[1, 32\] now",
    ):
        store.restore(store.steps()[-1], like)


def _train_process(*args):
    return subprocess.Popen(
        [sys.executable, os.path.join(runs.ROOT, "train.py"), *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def _wait_for_checkpoint(run_dir, process, after=0, timeout=300):
    """Waits until the run has a complete checkpoint beyond env step `after`."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        if os.path.isdir(run_dir / "checkpoints") and checkpoint_steps(run_dir)[-1:] > [after]:
            return
        if process.poll() is not None:
            raise AssertionError(f"train.py ended early: {process.stdout.read()}")
        time.sleep(0.05)
    raise AssertionError("no checkpoint appeared")


def checkpoint_steps(run_dir) -> list[int]:
    return sorted(int(name) for name in os.listdir(run_dir / "checkpoints") if name.isdigit())


def test_sigterm_finishes_the_chunk_checkpoints_and_prints_the_resume_command(reference, tmp_path):
    run_dir = tmp_path / "run"
    process = _train_process(*runs.cli_flags(run_dir))
    _wait_for_checkpoint(run_dir, process)
    process.send_signal(signal.SIGTERM)
    output, _ = process.communicate(timeout=300)
    assert process.returncode == 0, output
    # One line, whole: a log file's reader copies the command from it.
    command = f"Resume with: python train.py --resume {run_dir}"
    assert any(line.endswith(command) for line in output.splitlines()), output
    stopped_at = checkpoint_steps(run_dir)[-1]
    assert len(runs.progress_rows(run_dir)) == 1 + (stopped_at - 1000) // 500
    if stopped_at == 5000:
        pytest.skip("the run finished before the signal arrived")
    resumed = subprocess.run(
        [sys.executable, os.path.join(runs.ROOT, "train.py"), "--resume", str(run_dir)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert resumed.returncode == 0, resumed.stderr
    assert runs.progress_rows(run_dir) == runs.progress_rows(reference.run_dir)
    loaded = run.load_run(str(run_dir), console=QUIET)
    runs.assert_trees_equal(loaded.carry, reference.carry)


def test_a_stop_during_a_chunk_checkpoints_before_its_evaluation(reference, tmp_path, monkeypatch):
    """SIGTERM arriving while chunk 3 trains: its checkpoint is written before its evaluation (which
    can take as long as a chunk), the row is still logged before exit, and the resumed run logs that
    row again from the checkpoint's record: the uninterrupted run's rows and parameters."""
    make_trainer, chunks = session.make_trainer, []

    def signalling_trainer(*args, **kwargs):
        trainer = make_trainer(*args, **kwargs)

        def train_chunk(carry):
            chunks.append(len(chunks) + 1)
            if len(chunks) == 3:
                os.kill(os.getpid(), signal.SIGTERM)
            return trainer.train_chunk(carry)

        return trainer._replace(train_chunk=train_chunk)

    monkeypatch.setattr(session, "make_trainer", signalling_trainer)
    first = run.start(runs.config(tmp_path / "run"), console=QUIET)
    monkeypatch.undo()
    assert first.stopped_by == "SIGTERM" and chunks == [1, 2, 3] and first.env_steps[-1] == 2500
    store = checkpoint.CheckpointStore(tmp_path / "run", create=False)
    assert store.steps()[-1] == 2500
    record = store.read_record(2500)
    store.close()
    assert record["rows"][0] == 3 and "critic_loss" in record["pending_row"]["metrics"]
    assert len(runs.progress_rows(tmp_path / "run")) == 4  # the evaluation ran after the write
    second = run.resume(str(tmp_path / "run"), console=QUIET)
    assert runs.progress_rows(tmp_path / "run") == runs.progress_rows(reference.run_dir)
    runs.assert_trees_equal(second.carry, reference.carry)


def _compile_failing_trainer(chunks: list, at_chunk: int, signum: int | None, consumed: bool = False):
    """make_trainer whose chunk `at_chunk` fails to compile as a GPU's does when a signal reaches
    ptxas too: the signal (if any) is delivered, then XLA's error comes back and nothing runs.
    `consumed`: the chunk fails while running instead, its donated carry already deleted."""
    make_trainer = session.make_trainer

    def trainer_factory(*args, **kwargs):
        trainer = make_trainer(*args, **kwargs)

        def train_chunk(carry, *control):
            chunks.append(len(chunks) + 1)
            if len(chunks) == at_chunk:
                if consumed:
                    for leaf in jax.tree.leaves(carry):
                        leaf.delete()
                if signum is not None:
                    os.kill(os.getpid(), signum)
                raise jax.errors.JaxRuntimeError("INTERNAL: ptxas exited with non-zero error code 2")
            return trainer.train_chunk(carry, *control)

        return trainer._replace(train_chunk=train_chunk)

    return trainer_factory


@pytest.mark.parametrize("fused_eval", [False, True])
def test_a_signal_that_fails_a_chunks_compile_checkpoints_the_chunk_before(tmp_path, monkeypatch, fused_eval):
    """Ctrl-C in a terminal (or `timeout`'s signal) reaches the whole process group, XLA's ptxas
    processes too, so the chunk under compilation fails instead of finishing. The run stops as if
    the signal had come between chunks: the previous chunk's checkpoint, exit without a traceback,
    and the resumed run is the uninterrupted one (with a fused evaluation, the one the failed chunk
    was to begin starts again)."""
    # A checkpoint every other chunk, so the stop writes one of its own, after the failed chunk
    # had begun (and must forget) its fused evaluation.
    short = dict(total_steps=3000, checkpoint_every=1000, fused_eval=fused_eval)
    whole = run.start(runs.config(tmp_path / "whole", **short), console=QUIET)
    chunks = []
    monkeypatch.setattr(session, "make_trainer", _compile_failing_trainer(chunks, 4, signal.SIGINT))
    first = run.start(runs.config(tmp_path / "run", **short), console=QUIET)
    monkeypatch.undo()
    assert first.stopped_by == "SIGINT" and chunks == [1, 2, 3, 4]
    # Three chunks of 500 env steps ran: after the 1,000-step warm-up, or (fused: no prefill) from 0.
    after_three_chunks = 1500 if fused_eval else 2500
    assert checkpoint.CheckpointStore(tmp_path / "run", create=False).steps()[-1] == after_three_chunks
    second = run.resume(str(tmp_path / "run"), console=QUIET)
    runs.assert_trees_equal(second.carry, whole.carry)
    assert runs.progress_rows(tmp_path / "run") == runs.progress_rows(whole.run_dir)


@pytest.mark.parametrize("signum, consumed", [(None, False), (signal.SIGINT, True)])
def test_an_error_is_not_taken_for_a_stop_without_a_signal_or_with_the_carry_gone(
    tmp_path, monkeypatch, signum, consumed
):
    monkeypatch.setattr(session, "make_trainer", _compile_failing_trainer([], 2, signum, consumed))
    with pytest.raises(jax.errors.JaxRuntimeError, match="ptxas"):
        run.start(runs.config(tmp_path / "run", total_steps=2000), console=QUIET)


def test_a_signal_that_fails_the_first_compile_says_there_is_nothing_to_resume(tmp_path, monkeypatch):
    def failing_begin(self):
        os.kill(os.getpid(), signal.SIGTERM)
        raise jax.errors.JaxRuntimeError("INTERNAL: ptxas exited with non-zero error code 2")

    monkeypatch.setattr(driver.ChunkDriver, "begin", failing_begin)
    with pytest.raises(run.Interrupted, match=r"stopped \(SIGTERM\) while compiling.*nothing to resume"):
        run.start(runs.config(tmp_path / "run"), console=QUIET)


def _wait_for_write_in_progress(run_dir, process, timeout=300) -> bool:
    """Polls for orbax's temporary directory of a checkpoint being written; False if the run ends."""
    deadline = time.time() + timeout
    while time.time() < deadline and process.poll() is None:
        if any(".orbax-checkpoint-tmp" in name for name in os.listdir(run_dir / "checkpoints")):
            return True
        time.sleep(0.002)
    return False


def test_kill_9_at_random_moments_and_mid_write_loses_nothing_but_time(reference, tmp_path):
    """Kills train.py three times: in the middle of a checkpoint write (its temporary directory seen
    on disk), then twice at a random moment up to half a second after a new checkpoint (about one
    chunk on a CPU, so the run cannot finish first). Each resume starts from the last complete
    checkpoint; the end result is the uninterrupted run's."""
    rng = random.Random(1234)
    run_dir = tmp_path / "run"
    process = _train_process(*runs.cli_flags(run_dir))
    kills, cut_writes, after = 0, 0, 0
    while kills < 3 and after < 5000:
        _wait_for_checkpoint(run_dir, process, after)
        if kills == 0:
            if not _wait_for_write_in_progress(run_dir, process):
                break
        else:
            time.sleep(rng.uniform(0.0, 0.5))
        if process.poll() is not None:
            break  # finished before this kill
        process.kill()
        process.wait()
        kills += 1
        cut_writes += any(".orbax-checkpoint-tmp" in name for name in os.listdir(run_dir / "checkpoints"))
        assert checkpoint_steps(run_dir), "a complete checkpoint must survive the kill"
        after = checkpoint_steps(run_dir)[-1]
        process = _train_process("--resume", str(run_dir))
    output, _ = process.communicate(timeout=300)
    if not (process.returncode == 2 and "the run is complete" in output):  # else killed after the end
        assert process.returncode == 0, output
    assert kills == 3 and cut_writes >= 1, (kills, cut_writes)
    assert runs.progress_rows(run_dir) == runs.progress_rows(reference.run_dir)
    loaded = run.load_run(str(run_dir), console=QUIET)
    runs.assert_trees_equal(loaded.carry, reference.carry)


def test_a_checkpoint_written_before_a_field_existed_resumes_with_its_default(tmp_path):
    """Fields added to the config later default to the old behaviour, so older runs still resume."""
    import json

    run_dir = tmp_path / "run"
    run.start(runs.config(run_dir), console=QUIET, should_stop=lambda chunk: chunk == 1)
    (record_file,) = (run_dir / "checkpoints").glob("*/record/metadata")
    record = json.loads(record_file.read_text())
    del record["config"]["per_alpha"], record["config"]["sac"]["flatten_optimizer"]
    record_file.write_text(json.dumps(record))
    assert run.resume(str(run_dir), console=QUIET).stopped_by is None


def test_a_new_run_and_a_resumed_one_hand_their_chunks_one_layout(reference):
    """Argument shardings are part of the compiled chunk and of its key in the persistent compile
    cache: a resumed carry laid out otherwise than a new run's compiles the chunk again (on the
    MJX Ant, minutes of a GPU's time) instead of loading what the new run compiled."""
    loaded = session.load_run(reference.run_dir)

    def layout(carry):
        return [(x.committed, x.sharding) for x in jax.tree.leaves(carry)]

    assert layout(loaded.carry) == layout(reference.carry)


def test_a_time_limit_stops_as_a_signal_does_after_the_chunk_that_fits(reference, tmp_path, capsys):
    """`stop_by` already past: the first chunk runs (nothing is measured before it), the next does
    not begin; the checkpoint is written and the resumed run is the uninterrupted one."""
    console = Console(stderr=True, width=200)
    first = run.start(runs.config(tmp_path / "run"), console=console, stop_by=0.0)
    assert first.stopped_by == driver.TIME_LIMIT
    assert checkpoint.CheckpointStore(tmp_path / "run", create=False).steps() == [first.env_steps[-1]]
    err = capsys.readouterr().err
    assert "stopped (time limit)" in err and "checkpoint written in" in err
    second = run.resume(str(tmp_path / "run"), console=QUIET)
    runs.assert_trees_equal(second.carry, reference.carry)
    assert runs.progress_rows(tmp_path / "run") == runs.progress_rows(reference.run_dir)


@pytest.mark.parametrize(
    "stop", [dict(should_stop=lambda chunk: chunk == 2), dict(stop_by=0.0)], ids=["request", "time limit"]
)
def test_a_run_that_keeps_no_checkpoint_writes_none_even_at_a_stop(reference, tmp_path, capsys, stop):
    """Nothing to resume from, so a time limit stops it as a request does: its evaluations finish."""
    console = Console(stderr=True, width=200)
    result = run.start(runs.config(tmp_path / "run"), console=console, checkpoints=False, **stop)
    assert result.stopped_by == "request"
    assert not (tmp_path / "run" / checkpoint.DIRNAME).exists()
    assert "this run writes no checkpoint" in capsys.readouterr().err
    rows = runs.progress_rows(tmp_path / "run")
    assert len(rows) > 1 and rows == runs.progress_rows(reference.run_dir)[: len(rows)]


@pytest.mark.parametrize("fused_eval", [True, False], ids=["compiled-first", "compiled-ahead"])
def test_the_time_limit_judges_the_next_chunk_by_the_last_ones_time_less_its_compile(
    tmp_path, monkeypatch, fused_eval
):
    """The first chunk waits for its program's compile, which the chunks after it do not: a compile
    made 8 s longer leaves the first chunk's measured time as short as the second's. A fused run
    compiles the chunk just before its first call; a separate one waits for the compile begun
    beside its warm-up."""
    from sac_jax.run import compile_ahead

    def slower(function):
        def slow(*args):
            function(*args)
            time.sleep(8.0)

        return slow

    measured = []

    def record(self):
        if self.last_chunk_s is not None:
            measured.append((self.last_chunk_s, self.chunk_compile_s))
        return False

    monkeypatch.setattr(driver.ChunkDriver, "_compile_chunk", slower(driver.ChunkDriver._compile_chunk))
    monkeypatch.setattr(compile_ahead.CompileAhead, "wait", slower(compile_ahead.CompileAhead.wait))
    monkeypatch.setattr(driver.ChunkDriver, "next_chunk_overruns", record)
    config = runs.config(tmp_path / "run", total_steps=2500, fused_eval=fused_eval)
    run.start(config, console=QUIET, checkpoints=False)
    (first, first_compile), (second, second_compile) = measured[:2]
    assert first_compile >= 8.0 and second_compile < 1.0
    assert first < second + 4.0, (first, second)


def test_the_time_limit_leaves_room_for_the_checkpoint_and_the_last_evaluations(monkeypatch):
    from types import SimpleNamespace

    monkeypatch.setattr(driver.time, "perf_counter", lambda: 100.0)
    state = SimpleNamespace(stop_by=150.0, last_chunk_s=20.0, save_s=25.0, chunk=3, checkpoints=True)
    state.schedule = SimpleNamespace(num_chunks=10)
    overruns = driver.ChunkDriver.next_chunk_overruns
    assert not overruns(state)  # 100 + 20 + 25 = 145: fits
    state.save_s = 35.0
    assert overruns(state)  # 155: the checkpoint would end past 150
    state.save_s, state.chunk = 15.0, 9  # the last chunk: then its evaluations finish too
    assert overruns(state)  # 100 + 20 + 15 + 20 = 155
    state.chunk = 8
    assert not overruns(state)  # not the last: 135
    state.checkpoints, state.save_s = False, 0.0  # every stop finishes the evaluations: 140
    state.stop_by = 139.0
    assert overruns(state)
    state.last_chunk_s = None
    assert not overruns(state)  # nothing measured yet: the first chunk runs
