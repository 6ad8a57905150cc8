"""benchmarks/perf/time_to_return.py: what it reads from a run's rows, and the input it refuses."""

import json
import os

import numpy as np
import pytest

from benchmarks.perf import time_to_return
from sac_jax.tools.numpy_policy import NumpyPolicy

# Two seeds' evaluations at three points, as time_to_return.py reads them from progress.csv.
TWO_SEEDS_PROGRESS = (
    "env_steps,wall_time,seed,eval_return_mean\n"
    "1000,10.0,0,-500\n1000,10.0,1,-200\n"
    "2000,20.0,0,-250\n2000,20.0,1,-400\n"
    "3000,30.0,0,-100\n3000,30.0,1,-350\n"
)


def test_each_seed_reaches_the_target_at_its_first_row_at_or_above_it(tmp_path):
    progress = tmp_path / "progress.csv"
    progress.write_text(TWO_SEEDS_PROGRESS)
    assert time_to_return.first_reaching(str(progress), -300) == {
        1: dict(env_steps=1000, wall_time=10.0, known_s=10.0),
        0: dict(env_steps=2000, wall_time=20.0, known_s=20.0),
    }
    assert time_to_return.final_returns(str(progress)) == {0: -100.0, 1: -350.0}
    assert time_to_return.best_returns(str(progress)) == {
        0: {"return": -100.0, "env_steps": 3000},
        1: {"return": -200.0, "env_steps": 1000},
    }
    # A fused run's evaluation ends after the agent's row time: system.csv says when.
    (tmp_path / "system.csv").write_text("env_steps,wall_time\n1000,31.5\n2000,42.0\n3000,50.0\n")
    assert time_to_return.first_reaching(str(progress), -300)[0] == dict(
        env_steps=2000, wall_time=20.0, known_s=42.0
    )


def test_the_seeds_mean_reaches_the_target_where_every_seeds_row_is_in(tmp_path):
    progress = tmp_path / "progress.csv"
    # Means -350, -325, -225; a last row that only one seed has written yet is left out.
    progress.write_text(TWO_SEEDS_PROGRESS + "4000,40.0,0,900\n")
    (tmp_path / "system.csv").write_text("env_steps,wall_time\n1000,31.5\n2000,42.0\n3000,50.0\n")
    assert time_to_return.mean_of_seeds(str(progress), -300) == dict(
        best={"return": -225.0, "env_steps": 3000, "wall_time": 30.0},
        reached=dict(env_steps=3000, wall_time=30.0, known_s=50.0),
    )
    # Seed 1 alone reaches -200 (at 1000 steps, in first_reaching); their mean never does.
    assert time_to_return.mean_of_seeds(str(progress), -200)["reached"] is None


def test_stop_when_reached_asks_every_seed_and_their_mean(tmp_path):
    progress = tmp_path / "progress.csv"
    progress.write_text(TWO_SEEDS_PROGRESS)
    # -300: seed 1 at 1000 steps, seed 0 at 2000, the mean (-225) at 3000.
    assert time_to_return.reached_by_all(str(progress), -300, seeds=2)
    # -200: both seeds reach it (seed 0 at 3000), their mean never does.
    assert not time_to_return.reached_by_all(str(progress), -200, seeds=2)
    # A third seed whose rows are not in yet has not reached it.
    assert not time_to_return.reached_by_all(str(progress), -300, seeds=3)


def test_a_run_with_stop_when_reached_ends_at_the_first_evaluation_past_the_target(
    tmp_path, monkeypatch, capsys
):
    argv = ["--env", "pendulum", "--preset", "pendulum", "--target", "-5000", "--seeds", "2"]
    argv += ["--stop-when-reached", "--out", str(tmp_path), "--", "--total-steps", "8000"]
    monkeypatch.setattr("sys.argv", ["time_to_return.py", *argv])
    time_to_return.main()
    capsys.readouterr()
    (run_dir,) = tmp_path.iterdir()
    summary = json.loads((run_dir / "summary.json").read_text())
    # Any return beats -5,000: the first evaluation (after the warm-up) ends the run, not 8,000 steps.
    first_row = summary["mean_of_seeds"]["reached"]["env_steps"]
    assert summary["env_steps_done"] == first_row < 8000
    assert summary["stopped_when_reached"] and not summary["stopped_by_budget"]
    assert summary["policies"] == ["policies/seed-0.npz", "policies/seed-1.npz"]


def test_the_wall_time_curve_is_drawn_from_evaluations_every_seed_has(tmp_path):
    progress = tmp_path / "progress.csv"
    progress.write_text(
        "env_steps,wall_time,seed,eval_return_mean\n"
        "0,5.0,0,1\n0,5.0,1,3\n1000,60.0,0,10\n1000,60.0,1,30\n2000,70.0,1,50\n"
    )
    out = tmp_path / "curve_wall_time.png"
    (series,) = time_to_return.plot_against_wall_time(str(progress), str(out), target=20.0, title="t")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert series["label"] == "mean of 2 seeds"
    assert series["steps"].tolist() == [5.0, 60.0]  # the x axis: wall time, not env steps
    assert series["mean"].tolist() == [2.0, 20.0]
    assert (series["min"].tolist(), series["max"].tolist()) == ([1.0, 10.0], [3.0, 30.0])


def test_replot_of_a_damaged_progress_csv_is_one_line_exit_2(tmp_path, monkeypatch, capsys):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "summary.json").write_text('{"env": "ant", "preset": "fast", "device": "cpu", "target": 5}')
    (run_dir / "progress.csv").write_text("env_steps,wall_time,seed,eval_return_mean\n1000,soon,0,1\n")
    monkeypatch.setattr("sys.argv", ["time_to_return.py", "--replot", str(run_dir)])
    with pytest.raises(SystemExit) as exit_:
        time_to_return.main()
    err = capsys.readouterr().err
    assert exit_.value.code == 2
    assert err.startswith("error: --replot: ") and err.count("\n") == 1, err
    assert "line 2" in err and "wall_time 'soon'" in err, err
    assert sorted(os.listdir(run_dir)) == ["progress.csv", "summary.json"]


def test_a_short_run_writes_its_summary_curves_and_each_seeds_policy(tmp_path, monkeypatch, capsys):
    argv = ["--env", "pendulum", "--preset", "pendulum", "--target", "-300", "--seeds", "2"]
    argv += ["--out", str(tmp_path), "--", "--total-steps", "2000"]
    monkeypatch.setattr("sys.argv", ["time_to_return.py", *argv])
    time_to_return.main()
    assert "mean" in capsys.readouterr().out
    (run_dir,) = tmp_path.iterdir()
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["policies"] == ["policies/seed-0.npz", "policies/seed-1.npz"]
    for name in ("curve.png", "curve_wall_time.png", "progress.csv", "config.json"):
        assert (run_dir / name).is_file(), name
    actions = []
    for seed, name in enumerate(summary["policies"]):
        policy = NumpyPolicy(str(run_dir / name))
        assert str(policy.params["env"]) == "pendulum" and int(policy.params["seed"]) == seed
        assert int(policy.params["env_steps"]) == summary["env_steps_done"]
        actions.append(policy(np.array([1.0, 0.0, 0.5], np.float32)))
        assert actions[-1].shape == (1,) and abs(float(actions[-1][0])) <= 2.0  # Pendulum's torque limit
    assert actions[0] != actions[1]  # each seed's own agent


@pytest.mark.parametrize(
    "argv, names",
    [
        (["--preset", "bogus", "--target", "5"], "--preset 'bogus' is unknown"),
        (["--env", "bogus", "--target", "5"], "--env: unknown environment 'bogus'"),
        (["--preset", "fast"], "--target is missing"),
        (["--target", "nan"], "--target nan is not a return"),
        (["--target", "x"], "--target 'x' is not a number"),
        (["--target", "5", "--seeds", "0"], "--seeds 0 trains nothing"),
        (["--target", "5", "--budget-s", "0"], "--budget-s 0.0 leaves no time"),
        (["--target", "5", "--", "--activation", "sleu"], "--activation 'sleu' is unknown"),
        (["--target", "5", "--", "--num-envs", "0"], "--num-envs must be a positive integer"),
        (["--replot", "missing-run"], "--replot missing-run: no summary.json there"),
    ],
)
def test_bad_input_is_one_line_exit_2_and_writes_nothing(argv, names, tmp_path, monkeypatch, capsys):
    out = tmp_path / "results"
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr("sys.argv", ["time_to_return.py", "--out", str(out), *argv])
    with pytest.raises(SystemExit) as exit_:
        time_to_return.main()
    err = capsys.readouterr().err
    assert exit_.value.code == 2
    assert err.startswith("error: ") and err.count("\n") == 1 and names in err, err
    assert os.listdir(tmp_path) == []
