"""train.py as a user runs it: the files a run writes, and clear errors for bad input."""

import csv
import json
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def train(*args, cwd=None):
    return subprocess.run(
        [sys.executable, os.path.join(ROOT, "train.py"), *args],
        capture_output=True,
        text=True,
        cwd=cwd or ROOT,
        timeout=600,
    )


def test_tiny_run_writes_every_file(tmp_path):
    run_dir = tmp_path / "run"
    result = train(
        "--env",
        "pendulum",
        "--total-steps",
        "3000",
        "--eval-every",
        "1000",
        "--num-seeds",
        "2",
        "--output-dir",
        str(run_dir),
    )
    assert result.returncode == 0, result.stderr
    assert {"config.json", "progress.csv", "system.csv", "curve.png", "tensorboard", "checkpoints"} <= set(
        os.listdir(run_dir)
    )
    config = json.loads((run_dir / "config.json").read_text())
    assert (
        config["env"] == "pendulum"
        and config["total_steps"] == 3000
        and config["sac"]["hidden_sizes"] == [64, 64]
    )
    rows = list(csv.DictReader(open(run_dir / "progress.csv")))
    # Evaluations after the warm-up (1,000 steps) and after each of two chunks, for each of 2 seeds.
    assert [int(r["env_steps"]) for r in rows] == [1000, 1000, 2000, 2000, 3000, 3000]
    assert [r["seed"] for r in rows] == ["0", "1"] * 3
    assert all(
        float(r["eval_return_min"]) <= float(r["eval_return_mean"]) <= float(r["eval_return_max"])
        for r in rows
    )
    assert rows[-1]["critic_loss"] != "" and float(rows[-1]["alpha"]) > 0
    assert any(name.startswith("events.out.tfevents") for name in os.listdir(run_dir / "tensorboard"))
    assert (run_dir / "curve.png").stat().st_size > 1000
    assert os.listdir(run_dir / "checkpoints") == ["3000"]  # the default keeps every 100,000 steps
    system = list(csv.DictReader(open(run_dir / "system.csv")))
    assert [int(r["env_steps"]) for r in system] == [1000, 2000, 3000] and int(
        system[-1]["host_rss_bytes"]
    ) > 0


def test_the_final_checkpoint_loads_back(tmp_path):
    import jax
    import numpy as np
    from rich.console import Console

    from sac_jax import run
    from sac_jax.loop.trainer import seed_keys

    run_dir = tmp_path / "run"
    assert (
        train(
            "--env", "pendulum", "--total-steps", "2000", "--eval-every", "1000", "--output-dir", str(run_dir)
        ).returncode
        == 0
    )
    loaded = run.load_run(str(run_dir), console=Console(quiet=True))
    config = loaded.config
    assert loaded.record["env_steps"] == 2000 and int(loaded.carry.env_steps[0]) == 2000
    assert int(loaded.carry.sac.step[0]) == 1000 * config.updates_per_step // config.num_envs
    initial = loaded.trainer.init(seed_keys(config.seed, config.num_seeds)).sac
    assert not np.allclose(
        jax.tree.leaves(loaded.carry.sac.actor_params)[0], jax.tree.leaves(initial.actor_params)[0]
    )


def check_user_error(result, *fragments):
    assert result.returncode == 2, (result.returncode, result.stderr)
    lines = [line for line in result.stderr.splitlines() if line.strip() and "warp" not in line]
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr
    for fragment in fragments:
        assert fragment in lines[0], lines[0]


def test_unknown_env_lists_the_known_ones(tmp_path):
    result = train("--env", "antt", "--output-dir", str(tmp_path / "never"))
    check_user_error(result, "unknown environment 'antt'", "halfcheetah")
    assert not (tmp_path / "never").exists()


def test_existing_output_dir_is_never_overwritten(tmp_path):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "progress.csv").write_text("precious\n")
    result = train("--env", "pendulum", "--output-dir", str(run_dir))
    check_user_error(result, "already exists")
    assert (run_dir / "progress.csv").read_text() == "precious\n"
    assert os.listdir(run_dir) == ["progress.csv"]


def test_help_explains_every_field():
    result = train("--env", "pendulum", "--help")
    assert result.returncode == 0
    for flag in (
        "--num-envs",
        "--updates-per-step",
        "--batch-size",
        "--hidden-sizes",
        "--autotune-alpha",
        "--log-std-mode",
        "--critic-layer-norm",
        "--time-feature",
        "--num-seeds",
    ):
        assert flag in result.stdout, flag


def test_example_drives_the_update_from_a_users_scan():
    result = subprocess.run(
        [sys.executable, os.path.join(ROOT, "examples", "custom_scan.py")],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr
    chosen = float(result.stdout.split("chosen action")[1].split()[0])
    assert chosen > 0.9


def test_stop_after_stops_with_a_checkpoint_and_resume_goes_on(tmp_path):
    run_dir = tmp_path / "run"
    flags = ["--env", "pendulum", "--total-steps", "3000", "--eval-every", "1000"]
    # Already past when the first chunk ends: that chunk runs (nothing is measured before it), no other.
    result = train(*flags, "--output-dir", str(run_dir), "--stop-after", "0.001")
    assert result.returncode == 0, result.stderr
    assert "stopped (time limit) at 2,000 env steps; checkpoint written" in " ".join(result.stderr.split())
    assert os.listdir(run_dir / "checkpoints") == ["2000"]
    result = train("--resume", str(run_dir), "--stop-after", "600")
    assert result.returncode == 0, result.stderr
    rows = list(csv.DictReader(open(run_dir / "progress.csv")))
    assert [int(r["env_steps"]) for r in rows] == [1000, 2000, 3000]


def test_a_stop_after_that_is_not_a_positive_number_is_refused(tmp_path):
    for value in ("0", "-5", "soon"):
        result = train("--env", "pendulum", "--output-dir", str(tmp_path / "never"), "--stop-after", value)
        check_user_error(result, "--stop-after")
        assert not (tmp_path / "never").exists()
