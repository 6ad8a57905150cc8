"""Using a trained run: the exported policy, playback with a video, and comparison plots."""

from __future__ import annotations

import csv
import ctypes.util
import json
import os
import subprocess
import sys

import jax
import numpy as np
import pytest
import run_helpers as runs
from rich.console import Console

import envs
from envs import wrappers
from sac_jax import export_policy, load_policy, run
from sac_jax.tools import play, plot
from sac_jax.tools.policy import load_policy_file


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """Two seeds of Pendulum trained for 3,000 env steps (checkpoints at 2,000 and 3,000)."""
    run_dir = tmp_path_factory.mktemp("trained") / "run"
    config = runs.config(run_dir, total_steps=3000, eval_every=1000, checkpoint_every=1000, num_seeds=2)
    run.start(config, console=Console(quiet=True))
    return run_dir


def test_exported_policy_gives_the_training_time_actions(trained):
    loaded = run.load_run(str(trained), console=Console(quiet=True))
    env = wrappers.ActionRescale(envs.make("pendulum"))
    obs = jax.random.normal(jax.random.PRNGKey(3), (64, 3))
    for seed_index in (0, 1):
        state = jax.tree.map(lambda x, i=seed_index: x[i], loaded.carry.sac)
        unit = loaded.trainer.agent.act_deterministic(state, obs)
        expected = env._center + env._half_range * unit  # what the environment received in training
        policy = load_policy(str(trained), seed_index=seed_index)
        assert policy.env_steps == 3000 and policy.seed == seed_index
        np.testing.assert_allclose(np.asarray(policy(obs)), np.asarray(expected), rtol=1e-6, atol=1e-6)
        assert np.all(np.abs(np.asarray(policy(obs))) <= 2.0)  # Pendulum's torque limit
    older = load_policy(str(trained), checkpoint=2000)
    assert older.env_steps == 2000 and not np.allclose(older(obs), load_policy(str(trained))(obs))


# This process holds JAX's threads, and starting play (and ffmpeg, to read the video back) forks it;
# the children exec at once, so JAX's fork warning does not apply here. Play's own stays checked below.
@pytest.mark.filterwarnings(r"ignore:os\.fork\(\) was called:RuntimeWarning")
def test_play_prints_returns_and_writes_a_video_of_one_episode(trained, tmp_path):
    import imageio.v2 as imageio

    video = tmp_path / "episode.mp4"
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}  # play chooses EGL itself
    result = subprocess.run(
        [sys.executable, "-m", "sac_jax.tools.play", str(trained), "--episodes", "3", "--video", str(video)],
        capture_output=True,
        text=True,
        cwd=runs.ROOT,
        env=env,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr
    assert "3 deterministic episodes: return mean" in result.stdout and "at 3,000 env steps" in result.stdout
    assert "os.fork() was called" not in result.stderr  # ffmpeg's start is no deadlock; no warning
    reader = imageio.get_reader(str(video))
    # Pendulum episodes are 200 steps: the first state and one frame after each step.
    assert reader.count_frames() == 201
    frame = reader.get_data(100)
    assert frame.shape == (480, 640, 3) and frame.std() > 5  # a picture, not a blank frame


def test_play_refuses_bad_input_on_one_line(trained, tmp_path, capsys):
    cases = [
        ([str(tmp_path / "missing")], "no such directory"),
        ([str(trained), "--checkpoint", "1234"], "--checkpoint 1234 is not in"),
        ([str(trained), "--seed-index", "2"], "--seed-index 2 is out of range"),
        ([str(trained), "--html", str(tmp_path / "x.html")], "--html works for Brax's environments"),
        ([str(trained), "--episodes", "0"], "--episodes must be a positive integer"),
    ]
    for argv, fragment in cases:
        with pytest.raises(SystemExit) as exit_info:
            play.main(argv)
        err = capsys.readouterr().err.strip()
        assert exit_info.value.code == 2 and len(err.splitlines()) == 1 and fragment in err, err
    assert not (trained / "videos").exists()


def test_a_policy_file_acts_as_its_run_does_and_plays(trained, tmp_path, capsys):
    path = export_policy(str(trained), str(tmp_path / "policies" / "pendulum.npz"), seed_index=1)
    from_file, from_run = load_policy_file(path), load_policy(str(trained), seed_index=1)
    obs = jax.random.normal(jax.random.PRNGKey(4), (64, 3))
    np.testing.assert_allclose(np.asarray(from_file(obs)), np.asarray(from_run(obs)), rtol=1e-5, atol=1e-5)
    assert (from_file.env_steps, from_file.seed) == (3000, 1)
    assert from_file.config.env == "pendulum" and from_file.config.episode_length == 200  # the env's preset
    play.main([path, "--episodes", "2", "--no-video"])
    out = capsys.readouterr().out
    assert "pendulum: policy of seed 1 at 3,000 env steps; 2 deterministic episodes: return mean" in out
    assert "length mean 200" in out
    assert sorted(os.listdir(tmp_path / "policies")) == ["pendulum.npz"]  # no video asked, none written


def test_play_refuses_a_bad_policy_file_on_one_line(trained, tmp_path, capsys):
    path = export_policy(str(trained), str(tmp_path / "pendulum.npz"))
    with np.load(path) as data:
        params = {name: data[name] for name in data.files}
    np.savez(tmp_path / "bogus-env.npz", **{**params, "env": np.array("bogus")})
    (tmp_path / "not-a-policy.npz").write_bytes(b"not a zip file")
    cases = [
        ([path, "--checkpoint", "2000"], "--checkpoint picks from a run directory"),
        ([path, "--seed-index", "0"], "--seed-index picks from a run directory"),
        ([str(tmp_path / "missing.npz")], "cannot be read as a policy (No such file or directory)"),
        ([str(tmp_path / "not-a-policy.npz")], "cannot be read as a policy"),
        ([str(tmp_path / "bogus-env.npz")], "unknown environment 'bogus'"),
    ]
    for argv, fragment in cases:
        with pytest.raises(SystemExit) as exit_info:
            play.main([*argv, "--no-video"])
        err = capsys.readouterr().err.strip()
        assert exit_info.value.code == 2 and len(err.splitlines()) == 1 and fragment in err, err
    assert not (tmp_path / "videos").exists()


def test_plot_compares_runs_in_png_and_svg(trained, tmp_path, capsys):
    import matplotlib.image

    output = tmp_path / "compare"
    plot.main([str(trained), str(trained), "--label", "first", "second", "--output", str(output)])
    png, svg = output.with_suffix(".png"), output.with_suffix(".svg")
    assert matplotlib.image.imread(png).shape[:2] == (480, 720)
    text = svg.read_text()
    assert "first" in text and "second" in text
    assert "first: 2 seed(s)" in capsys.readouterr().out
    series = plot.plot_curves([("a", str(trained / "progress.csv"))], [str(tmp_path / "s.png")])
    rows = runs.progress_rows(trained)
    final = [float(r["eval_return_mean"]) for r in rows if r["env_steps"] == "3000"]
    assert list(series[0]["steps"]) == [1000, 2000, 3000] and series[0]["mean"][-1] == pytest.approx(
        np.mean(final)
    )
    with pytest.raises(SystemExit) as exit_info:
        plot.main([str(trained), "--output", str(output)])  # exists: kept
    assert exit_info.value.code == 2 and "already exists" in capsys.readouterr().err


def test_plot_against_wall_time_with_a_target_line(trained, tmp_path, capsys):
    output = tmp_path / "wall"
    plot.main([str(trained), "--x", "wall_time", "--target", "-200", "--output", str(output)])
    with open(trained / "progress.csv", newline="") as f:
        last_wall = float(list(csv.DictReader(f))[-1]["wall_time"])
    out = capsys.readouterr().out
    assert "final return" in out and f"at {last_wall:,.1f} s" in out, out
    text = output.with_suffix(".svg").read_text()
    assert "wall time, s" in text and "target -200" in text
    for argv, fragment in [
        (["--x", "time"], "invalid choice: 'time'"),
        (["--target", "inf"], "--target inf is not a return"),
    ]:
        with pytest.raises(SystemExit) as exit_info:
            plot.main([str(trained), *argv, "--output", str(tmp_path / "bad")])
        err = capsys.readouterr().err.strip()
        assert exit_info.value.code == 2 and len(err.splitlines()) == 1 and fragment in err, err
    assert not list(tmp_path.glob("bad*"))


def test_play_without_a_working_opengl_backend_says_so_on_one_line(tmp_path):
    """A machine whose MuJoCo cannot load the requested GL backend gets a hint, not a traceback."""
    env = dict(os.environ, MUJOCO_GL="no-such-backend")
    result = subprocess.run(
        [sys.executable, "-m", "sac_jax.tools.play", str(tmp_path)], capture_output=True, text=True, env=env
    )
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "MUJOCO_GL=no-such-backend" in lines[0] and "osmesa" in lines[0]
    assert "Traceback" not in result.stderr


def test_play_with_glfw_and_no_display_names_the_cause_on_one_line(trained):
    """GLFW reports a missing display as Python warnings before MuJoCo fails: they become the reason
    in play's one line, not two warnings printed before it."""
    pytest.importorskip("glfw")
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env["MUJOCO_GL"] = "glfw"
    result = subprocess.run(
        [sys.executable, "-m", "sac_jax.tools.play", str(trained), "--episodes", "1"],
        capture_output=True,
        text=True,
        cwd=runs.ROOT,
        env=env,
    )
    assert result.returncode == 2, result.stderr[-2000:]
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: cannot render (GLFW: "), lines
    assert "DISPLAY" in lines[0] and "b'" not in lines[0] and "--no-video" in lines[0]
    assert not (trained / "videos").exists()


# play.main in a fresh interpreter, then the OpenGL modules that interpreter imported.
NO_VIDEO = """
import json, os, sys
from sac_jax import opengl
from sac_jax.tools import play
play.main([sys.argv[1], "--episodes", "2", "--no-video"])
print(json.dumps(dict(gl=opengl.loaded_modules(), mujoco_gl=os.environ["MUJOCO_GL"])))
"""


def test_play_without_video_loads_no_opengl_at_all(trained):
    """Whatever MUJOCO_GL says (here a backend that cannot load), --no-video imports MuJoCo with
    MUJOCO_GL=disable: no EGL, OSMesa, GLFW or PyOpenGL in the process."""
    env = dict(os.environ, MUJOCO_GL="no-such-backend")
    result = subprocess.run(
        [sys.executable, "-c", NO_VIDEO, str(trained)], capture_output=True, text=True, cwd=runs.ROOT, env=env
    )
    assert result.returncode == 0, result.stderr[-2000:]
    lines = result.stdout.strip().splitlines()
    assert "2 deterministic episodes: return mean" in lines[0]
    assert json.loads(lines[-1]) == dict(gl=[], mujoco_gl="disable")
    assert not (trained / "videos").exists()


@pytest.mark.skipif(
    ctypes.util.find_library("OSMesa") is None,
    reason="Mesa's OSMesa library is not installed (Debian: apt-get install libosmesa6)",
)
@pytest.mark.filterwarnings(r"ignore:os\.fork\(\) was called:RuntimeWarning")
def test_play_renders_a_video_with_osmesa_on_the_cpu(trained, tmp_path):
    import imageio.v2 as imageio

    video = tmp_path / "osmesa.mp4"
    env = {k: v for k, v in os.environ.items() if k != "PYOPENGL_PLATFORM"}
    env["MUJOCO_GL"] = "osmesa"
    # 3 episodes, as the EGL video test plays: its compiled rollout serves this one too
    argv = [str(trained), "--episodes", "3", "--video", str(video), "--width", "160", "--height", "120"]
    result = subprocess.run(
        [sys.executable, "-m", "sac_jax.tools.play", *argv],
        capture_output=True,
        text=True,
        cwd=runs.ROOT,
        env=env,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    reader = imageio.get_reader(str(video))
    assert reader.count_frames() == 201
    frame = reader.get_data(100)
    assert frame.shape == (120, 160, 3) and frame.std() > 5
