"""`python -m sac_jax.tools.evaluate`: a trained run's policy on Gymnasium's InvertedPendulum-v5 and
on MJX."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest
import run_helpers as runs
from run_helpers import snapshot

from sac_jax import export_policy
from sac_jax.tools import evaluate

EPISODES = 4  # the same count everywhere: the MJX loop compiles once per count


def run_evaluate(argv, capsys) -> tuple[str, dict]:
    evaluate.main(argv)
    out = capsys.readouterr().out
    path = out.strip().splitlines()[-1].removeprefix("results: ")
    with open(path) as f:
        return out, json.load(f)


def check_episodes(summary: dict, episode_length: int) -> None:
    """What holds for any policy: InvertedPendulum-v5 pays 1 per step except a terminating one, and
    an episode ends by terminating or at the time limit."""
    assert summary["episodes"] == EPISODES == len(summary["returns"])
    episodes = zip(summary["returns"], summary["lengths"], summary["terminated"], strict=True)
    for ret, length, terminated in episodes:
        assert ret == length - terminated
        assert terminated or length == episode_length
        assert 1 <= length <= episode_length
    assert summary["return_min"] <= summary["return_mean"] <= summary["return_max"]
    assert summary["terminated_fraction"] == sum(summary["terminated"]) / EPISODES
    # the pole's angle past 0.2 is the task's one way to terminate with finite states
    ended = sum(summary["terminated"])
    assert summary["terminations"] == ({"angle outside [-0.2, 0.2]": ended} if ended else {})


def assert_engines_agree(report: dict) -> None:
    """One deterministic policy from reset noise of +-0.01: the engines' episodes are alike."""
    ours, theirs = report["mjx"], report["gymnasium"]
    combined = ((ours["length_se"] or 0) ** 2 + (theirs["length_se"] or 0) ** 2) ** 0.5
    assert abs(ours["length_mean"] - theirs["length_mean"]) <= 4 * combined + 1, (ours, theirs)


def test_evaluate_reports_both_engines_and_never_overwrites(inverted_pendulum_run, capsys):
    run_dir = str(inverted_pendulum_run)
    before = snapshot(run_dir)
    out, report = run_evaluate([run_dir, "--episodes", str(EPISODES)], capsys)
    assert "Gymnasium (MuJoCo C)" in out and "project (MJX)" in out and "at 1,000 env steps" in out
    assert report["gymnasium_id"] == "InvertedPendulum-v5" and report["episode_length"] == 1000
    assert report["checkpoint_env_steps"] == 1000 and report["versions"]["gymnasium"]
    assert report["run_dir"] == ".."  # relative to the results file, RUN_DIR/evaluations/
    for engine in ("gymnasium", "mjx"):
        check_episodes(report[engine], 1000)
    assert_engines_agree(report)

    first = os.path.join(run_dir, "evaluations", "1000-seed0.json")
    first_text = open(first).read()
    _, again = run_evaluate([run_dir, "--episodes", str(EPISODES)], capsys)
    assert os.path.exists(first[: -len(".json")] + "-2.json") and open(first).read() == first_text
    assert again["gymnasium"]["returns"] == report["gymnasium"]["returns"]  # seeded: the same episodes
    after = snapshot(run_dir)
    assert {k: v for k, v in after.items() if not k.startswith("evaluations")} == before


def test_evaluate_with_a_short_time_limit_truncates(inverted_pendulum_run, tmp_path, capsys):
    path = tmp_path / "short.json"
    argv = [str(inverted_pendulum_run), "--episodes", str(EPISODES), "--episode-length", "3"]
    _, report = run_evaluate(argv + ["--json", str(path), "--seed", "7"], capsys)
    assert report["episode_length"] == 3 and report["reset_seed"] == 7
    for engine in ("gymnasium", "mjx"):
        check_episodes(report[engine], 3)
        assert report[engine]["length_max"] == 3  # the pole takes longer than 3 steps to fall


def test_evaluate_an_exported_policy_file_with_numpy(inverted_pendulum_run, tmp_path, capsys):
    run_dir = str(inverted_pendulum_run)
    policy = export_policy(run_dir, str(tmp_path / "exported" / "policy.npz"))
    _, from_run = run_evaluate(
        [run_dir, "--episodes", str(EPISODES), "--json", str(tmp_path / "r.json")], capsys
    )
    out, report = run_evaluate([policy, "--episodes", str(EPISODES)], capsys)
    assert "inverted_pendulum: policy of seed 0 at 1,000 env steps" in out
    assert report["policy_file"] == os.path.join("..", "policy.npz") and "run_dir" not in report
    assert report["checkpoint_env_steps"] == 1000 and report["gymnasium_id"] == "InvertedPendulum-v5"
    assert os.path.exists(tmp_path / "exported" / "evaluations" / "policy.json")
    for engine in ("gymnasium", "mjx"):
        check_episodes(report[engine], 1000)
        # NumPy's float32 forward pass against the jitted one: the same policy, the same resets
        ours, theirs = report[engine], from_run[engine]
        combined = ((ours["length_se"] or 0) ** 2 + (theirs["length_se"] or 0) ** 2) ** 0.5
        assert abs(ours["length_mean"] - theirs["length_mean"]) <= 4 * combined + 1, (ours, theirs)
    not_a_policy = tmp_path / "other.npz"
    np.savez(not_a_policy, a=np.zeros(3))
    cases = [
        ([policy, "--checkpoint", "1000"], "--checkpoint picks from a run directory"),
        ([policy, "--seed-index", "0"], "--seed-index picks from a run directory"),
        ([str(tmp_path / "missing.npz")], "cannot be read as a policy (No such file or directory)"),
        ([str(not_a_policy)], "cannot be read as a policy"),
    ]
    for argv, fragment in cases:
        with pytest.raises(SystemExit) as exit_info:
            evaluate.main(argv)
        err = capsys.readouterr().err.strip()
        assert exit_info.value.code == 2 and len(err.splitlines()) == 1 and fragment in err, err
    assert sorted(os.listdir(tmp_path / "exported" / "evaluations")) == ["policy.json"]


@pytest.mark.slow  # trains the short run: 1 to 4 minutes on a shared 2-core CPU
def test_evaluate_a_trained_run(trained_inverted_pendulum_run, capsys):
    out, report = run_evaluate([str(trained_inverted_pendulum_run), "--episodes", str(EPISODES)], capsys)
    assert "at 2,000 env steps" in out and report["checkpoint_env_steps"] == 2000
    for engine in ("gymnasium", "mjx"):
        check_episodes(report[engine], 1000)
    assert_engines_agree(report)


def test_evaluate_refuses_bad_input_on_one_line(inverted_pendulum_run, tmp_path, capsys):
    run_dir = str(inverted_pendulum_run)
    other = tmp_path / "pendulum-run"
    shutil.copytree(run_dir, other, ignore=shutil.ignore_patterns("evaluations"))
    config = json.loads((other / "config.json").read_text())
    (other / "config.json").write_text(json.dumps(dict(config, env="pendulum")))
    taken = tmp_path / "taken.json"
    taken.write_text("kept\n")
    (tmp_path / "file").write_text("")
    cases = [
        ([], "missing RUN_DIR"),
        ([run_dir, "--episodes", "x"], "--episodes 'x' is not an integer"),
        ([str(tmp_path / "missing")], "no such directory"),
        ([str(other)], "'pendulum', which ports no Gymnasium task"),
        ([run_dir, "--episodes", "0"], "--episodes must be a positive integer"),
        ([run_dir, "--episode-length", "-5"], "--episode-length must be a positive integer"),
        ([run_dir, "--seed", "-5"], "--seed must be an integer >= 0, got -5"),
        ([run_dir, "--checkpoint", "1234"], "--checkpoint 1234 is not in"),
        ([run_dir, "--seed-index", "3"], "--seed-index 3 is out of range"),
        ([run_dir, "--json", str(taken)], "already exists"),
        ([run_dir, "--json", str(tmp_path / "file" / "x.json")], "cannot create the directory"),
    ]
    before = snapshot(run_dir)
    for argv, fragment in cases:
        with pytest.raises(SystemExit) as exit_info:
            evaluate.main(argv)
        err = capsys.readouterr().err.strip()
        assert exit_info.value.code == 2 and len(err.splitlines()) == 1 and fragment in err, err
    assert snapshot(run_dir) == before and taken.read_text() == "kept\n"
    assert not (other / "evaluations").exists()


def test_evaluate_as_a_command_exits_2_without_a_traceback(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "sac_jax.tools.evaluate", str(tmp_path / "missing")],
        capture_output=True,
        text=True,
        cwd=runs.ROOT,
        timeout=300,
    )
    assert result.returncode == 2 and "Traceback" not in result.stderr
    missing = tmp_path / "missing"
    expected = f"error: run directory {missing}: no such directory; pass the directory of an earlier run"
    assert result.stderr.strip().splitlines() == [expected]
