"""benchmarks/gpu_runs.sh: its stages, its refusals, and its stage table."""

import json
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPT = os.path.join(ROOT, "benchmarks", "gpu_runs.sh")


def run_script(*args, log_dir, timeout=60, **settings):
    env = dict(os.environ, LOG_DIR=str(log_dir), PYTHON=sys.executable, RESULTS_DIR=str(log_dir) + "-results")
    env.update(settings)
    return subprocess.run(["bash", SCRIPT, *args], env=env, capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize(
    "args, message",
    [
        ((), "error: no stage given; name one or more of: ckpt soak serial floor levers profile envs fast"),
        (
            ("soak", "sok"),
            "error: unknown stage 'sok'; the stages are: ckpt soak serial floor levers profile envs fast",
        ),
    ],
)
def test_bad_stages_are_refused_before_anything_runs_or_is_written(tmp_path, args, message):
    log_dir = tmp_path / "logs"
    result = run_script(*args, log_dir=log_dir)
    assert result.returncode == 2
    assert result.stderr.strip() == message
    assert not log_dir.exists()


def test_a_directory_holding_an_earlier_jobs_logs_is_refused_and_left_as_it_was(tmp_path):
    (tmp_path / "stages.md").write_text("earlier\n")
    result = run_script("floor", log_dir=tmp_path)
    assert result.returncode == 2
    assert result.stderr.strip() == (
        f"error: {tmp_path} already holds a job's logs; set LOG_DIR to a new directory"
    )
    assert sorted(os.listdir(tmp_path)) == ["stages.md"]
    assert (tmp_path / "stages.md").read_text() == "earlier\n"


@pytest.mark.slow
def test_quick_stages_run_and_each_gets_a_row(tmp_path):
    result = run_script("--quick", "ckpt", "floor", "profile", log_dir=tmp_path / "logs", timeout=600)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    rows = (tmp_path / "logs" / "stages.md").read_text().splitlines()[2:]
    assert [row.split("|")[1:3] for row in rows] == [
        [" ckpt ", " 0 "],
        [" floor ", " 0 "],
        [" profile ", " 0 "],
    ]
    assert sorted(os.listdir(tmp_path / "logs-results")) == [
        "checkpoint_memory-cpu-quick.json",
        "profile_update-cpu-quick.json",
        "update_floor-cpu-quick.json",
    ]


@pytest.mark.slow
def test_the_fast_stage_runs_one_process_per_update_count_at_once(tmp_path):
    result = run_script("--quick", "fast", log_dir=tmp_path / "logs", timeout=900, FAST_UPDATES="1 2")
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    runs = sorted(os.listdir(tmp_path / "logs-results" / "time_to_return"))
    assert len(runs) == 2
    updates = set()
    for run in runs:
        with open(tmp_path / "logs-results" / "time_to_return" / run / "summary.json") as f:
            updates.add(json.load(f)["config"]["updates_per_step"])
    assert updates == {1, 2}
    log = (tmp_path / "logs" / "fast.log").read_text()
    assert "== 1 updates per batched step" in log and "== 2 updates per batched step" in log


@pytest.mark.slow
def test_the_serial_stage_reports_both_set_up_times_next_to_each_other(tmp_path):
    result = run_script("--quick", "soak", "serial", log_dir=tmp_path / "logs", timeout=900)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    lines = (tmp_path / "logs" / "setup_time.md").read_text().splitlines()
    assert lines[0] == "seconds to the first row after the first chunk:"
    seconds = {line.split(":")[0].strip(): float(line.split(":")[1]) for line in lines[1:]}
    assert set(seconds) == {"compiled ahead (the soak)", "compiled after the warm-up"}
    assert all(value > 0 for value in seconds.values())
    with open(tmp_path / "logs" / "serial" / "progress.csv") as f:
        steps = [int(row.split(",")[0]) for row in f.read().splitlines()[1:]]
    # The warm-up's row and the first chunk's, then the run ends.
    assert steps == [400, 1200]
    with open(tmp_path / "logs" / "serial" / "config.json") as f:
        assert json.load(f)["total_steps"] == 1200
