"""Damaged or edited files of a run directory, and mistakes on play's and plot's command lines: one
line on stderr naming the file or flag and a fix, exit status 2, no traceback, and the directory
left exactly as it was. Every file the programs read is covered: config.json, checkpoints/,
progress.csv, system.csv (and tensorboard/, which a resumed run appends to).

Run in-process through each program's main, with the file descriptors captured, so that a line a
library writes below Python's sys.stderr counts too; a few cases run as processes, where the point
is what reaches the terminal at the interpreter's exit or from the environment."""

from __future__ import annotations

import io
import json
import os
import shutil
import subprocess
import sys

import pytest
import run_helpers as runs
from rich.console import Console

import train
from sac_jax import run
from sac_jax.tools import play, plot
from sac_jax.validation import ConfigError

PROGRAMS = {"train": train.main, "play": play.main, "plot": plot.main}


@pytest.fixture(scope="module")
def two_checkpoints(tmp_path_factory):
    """Pendulum trained to 2,000 env steps, with its checkpoints at 1,500 and 2,000."""
    run_dir = tmp_path_factory.mktemp("damaged") / "run"
    run.start(runs.config(run_dir, total_steps=2000), console=Console(quiet=True))
    assert sorted(os.listdir(run_dir / "checkpoints")) == ["1500", "2000"]
    return run_dir


def set_config(path: str, value):
    """A damage: config.json's field at `path` (dotted) set to `value`."""

    def damage(run_dir):
        data = json.loads((run_dir / "config.json").read_text())
        *parents, name = path.split(".")
        node = data
        for parent in parents:
            node = node[parent]
        node[name] = value
        (run_dir / "config.json").write_text(json.dumps(data))

    return damage


def write(name: str, content: str | bytes):
    def damage(run_dir):
        mode = "wb" if isinstance(content, bytes) else "w"
        with open(run_dir / name, mode) as f:
            f.write(content)

    return damage


def keep_lines(name: str, count: int, cut: int = 0):
    """A damage: the file cut back to its first `count` lines, then `cut` characters less."""

    def damage(run_dir):
        text = "".join((run_dir / name).read_text().splitlines(keepends=True)[:count])
        (run_dir / name).write_text(text[: len(text) - cut])

    return damage


def set_cell(name: str, column: str, value: str):
    """A damage: the first row's `column` of a CSV file set to `value`."""

    def damage(run_dir):
        header, first, *rest = (run_dir / name).read_text().splitlines(keepends=True)
        cells = first.rstrip("\n").split(",")
        cells[header.rstrip("\n").split(",").index(column)] = value
        (run_dir / name).write_text("".join([header, ",".join(cells) + "\n", *rest]))

    return damage


def replace_by_directory(name: str):
    def damage(run_dir):
        path = run_dir / name
        shutil.rmtree(path) if path.is_dir() else path.unlink()
        (path / "inside").mkdir(parents=True)

    return damage


def replace_by_file(name: str):
    def damage(run_dir):
        shutil.rmtree(run_dir / name)
        (run_dir / name).write_text("not a directory\n")

    return damage


def remove(name: str):
    def damage(run_dir):
        path = run_dir / name
        shutil.rmtree(path) if path.is_dir() else path.unlink()

    return damage


def truncate_checkpoints(only: str = ""):
    """A damage: every file of every checkpoint (or only those named `only`) cut to half its size."""

    def damage(run_dir):
        for root, _, files in os.walk(run_dir / "checkpoints"):
            for name in files:
                if not only or name == only:
                    path = os.path.join(root, name)
                    os.truncate(path, os.path.getsize(path) // 2)

    return damage


def empty_checkpoints(run_dir):
    shutil.rmtree(run_dir / "checkpoints")
    (run_dir / "checkpoints").mkdir()


def only_a_cut_off_write(run_dir):
    """What a run killed during its first checkpoint leaves: orbax's temporary directory alone."""
    checkpoints = run_dir / "checkpoints"
    shutil.rmtree(checkpoints / "2000")
    os.rename(checkpoints / "1500", checkpoints / "1500.orbax-checkpoint-tmp-1765650000000000")


RESUME = ["--resume", "{run}", "--total-steps", "3000"]  # a run that would train on, if accepted
PLAY = ["{run}", "--no-video", "--episodes", "1"]
PLOT = ["{run}", "--output", "{tmp}/curves"]

# (case id, program, damage, argv, fragments the one line must contain)
CASES = [
    # config.json, read by train.py --resume and play
    (
        "config: a number as text",
        "train",
        set_config("sac.discount", "0.99"),
        RESUME,
        ["sac.discount", '"0.99"'],
    ),
    ("config: env not a string", "train", set_config("env", 5), RESUME, ["config.json's env is 5", "string"]),
    ("config: widths not a list", "train", set_config("sac.hidden_sizes", 5), RESUME, ["sac.hidden_sizes"]),
    ("config: sac not an object", "train", set_config("sac", [1]), RESUME, ["config.json's sac is a list"]),
    ("config: steps as text", "train", set_config("total_steps", "2000"), RESUME, ["total_steps", "integer"]),
    (
        "config: a flag as a number",
        "train",
        set_config("fused_eval", 1),
        RESUME,
        ["fused_eval", "true or false"],
    ),
    ("config: a list", "train", write("config.json", "[1, 2]"), RESUME, ["config.json", "a list"]),
    ("config: empty", "train", write("config.json", ""), RESUME, ["config.json is not valid JSON"]),
    (
        "config: binary",
        "train",
        write("config.json", b"\xff\xfe\x00"),
        RESUME,
        ["config.json is not valid JSON"],
    ),
    (
        "config: a directory",
        "train",
        replace_by_directory("config.json"),
        RESUME,
        ["config.json", "directory"],
    ),
    ("config: out of range", "train", set_config("sac.discount", 5.0), RESUME, ["config.json", "--discount"]),
    (
        "config: huge int",
        "train",
        set_config("episode_length", 10**12),
        RESUME,
        ["config.json", "--episode-length"],
    ),
    (
        "config: misspelt env",
        "train",
        set_config("env", "pendulm"),
        RESUME,
        ["config.json", "did you mean pendulum"],
    ),
    (
        "play config: a number as text",
        "play",
        set_config("sac.tau", "0.005"),
        PLAY,
        ["sac.tau", "config.json"],
    ),
    (
        "play config: a directory",
        "play",
        replace_by_directory("config.json"),
        PLAY,
        ["config.json", "directory"],
    ),
    (
        "play config: out of range",
        "play",
        set_config("episode_length", 0),
        PLAY,
        ["config.json", "--episode-length"],
    ),
    ("play config: missing", "play", remove("config.json"), PLAY, ["no config.json"]),
    # checkpoints/
    (
        "every checkpoint truncated",
        "train",
        truncate_checkpoints(),
        RESUME,
        ["no checkpoint reads back", "1500"],
    ),
    (
        "every record truncated",
        "train",
        truncate_checkpoints("metadata"),
        RESUME,
        ["no checkpoint reads back"],
    ),
    ("checkpoints/ empty", "train", empty_checkpoints, RESUME, ["no complete checkpoint yet"]),
    ("only a cut-off write", "train", only_a_cut_off_write, RESUME, ["no complete checkpoint yet"]),
    ("checkpoints/ a file", "train", replace_by_file("checkpoints"), RESUME, ["no checkpoints/ directory"]),
    (
        "play: every checkpoint truncated",
        "play",
        truncate_checkpoints(),
        PLAY,
        ["unreadable", "--checkpoint"],
    ),
    ("play: checkpoints/ empty", "play", empty_checkpoints, PLAY, ["no complete checkpoint yet"]),
    ("play: no checkpoints/", "play", remove("checkpoints"), PLAY, ["no checkpoints/ directory"]),
    # progress.csv, system.csv and tensorboard/, continued by train.py --resume
    ("resume: progress.csv missing", "train", remove("progress.csv"), RESUME, ["progress.csv is missing"]),
    (
        "resume: progress.csv short",
        "train",
        keep_lines("progress.csv", 2),
        RESUME,
        ["progress.csv has 1 complete"],
    ),
    (
        "resume: progress.csv cut",
        "train",
        keep_lines("progress.csv", 4, cut=5),
        RESUME,
        ["progress.csv has 2"],
    ),
    (
        "resume: progress.csv a dir",
        "train",
        replace_by_directory("progress.csv"),
        RESUME,
        ["progress.csv", "Is a"],
    ),
    ("resume: system.csv missing", "train", remove("system.csv"), RESUME, ["system.csv is missing"]),
    ("resume: system.csv empty", "train", write("system.csv", ""), RESUME, ["system.csv has no header"]),
    (
        "resume: system.csv cut",
        "train",
        keep_lines("system.csv", 4, cut=3),
        RESUME,
        ["system.csv has 2 complete"],
    ),
    (
        "resume: tensorboard a file",
        "train",
        replace_by_file("tensorboard"),
        RESUME,
        ["tensorboard is not a dir"],
    ),
    # progress.csv, drawn by plot
    ("plot: progress.csv cut", "plot", keep_lines("progress.csv", 3, cut=60), PLOT, ["line 3", "cut short"]),
    (
        "plot: no seed column",
        "plot",
        write("progress.csv", "env_steps,eval_return_mean\n1000,-5\n"),
        PLOT,
        ["seed"],
    ),
    ("plot: progress.csv empty", "plot", write("progress.csv", ""), PLOT, ["no evaluation rows yet"]),
    ("plot: header only", "plot", keep_lines("progress.csv", 1), PLOT, ["no evaluation rows yet"]),
    ("plot: not a number", "plot", set_cell("progress.csv", "eval_return_mean", "abc"), PLOT, ["'abc'"]),
    ("plot: binary", "plot", write("progress.csv", b"\xff\xfe\x00\x81"), PLOT, ["progress.csv", "restore"]),
    ("plot: progress.csv a dir", "plot", replace_by_directory("progress.csv"), PLOT, ["has no progress.csv"]),
    # play's and plot's command lines
    ("play: no run dir", "play", None, [], ["missing RUN_DIR", "--help"]),
    ("play: a value missing", "play", None, ["{run}", "--episodes"], ["--episodes needs a value"]),
    (
        "play: not an integer",
        "play",
        None,
        ["{run}", "--episodes", "ten"],
        ["--episodes 'ten' is not an integer"],
    ),
    ("play: misspelt flag", "play", None, ["{run}", "--episdes", "3"], ["did you mean --episodes?"]),
    (
        "play: huge episodes",
        "play",
        None,
        ["{run}", "--episodes", str(10**13)],
        ["--episodes", "2,147,483,647"],
    ),
    ("play: negative key", "play", None, [*PLAY, "--key", "-1"], ["--key"]),
    ("play: huge key", "play", None, [*PLAY, "--key", str(10**20)], ["--key"]),
    ("play: huge width", "play", None, ["{run}", "--width", "100000"], ["--width", "4,096"]),
    ("play: zero height", "play", None, ["{run}", "--height", "0"], ["--height"]),
    (
        "play: html in a missing dir",
        "play",
        None,
        [*PLAY, "--html", "{tmp}/no/v.html"],
        ["--html", "does not exist"],
    ),
    ("play: video under a file", "play", None, ["{run}", "--video", "{run}/config.json/v.mp4"], ["--video"]),
    ("play: a missing run dir", "play", None, ["{tmp}/nowhere"], ["nowhere: no such directory"]),
    ("plot: output in a missing dir", "plot", None, ["{run}", "--output", "{tmp}/no/such/c"], ["--output"]),
    ("plot: no run dir", "plot", None, [], ["missing run_dirs"]),
    ("plot: misspelt flag", "plot", None, ["{run}", "--outptu", "c"], ["did you mean --output?"]),
    ("plot: labels do not match", "plot", None, [*PLOT, "--label", "a", "b"], ["--label got 2 names for 1"]),
]


def _damaged_copy(two_checkpoints, tmp_path, damage):
    run_dir = tmp_path / "run"
    shutil.copytree(two_checkpoints, run_dir)
    if damage is not None:
        damage(run_dir)
    return run_dir


def _one_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err and "ERROR:absl" not in err, err
    return lines[0]


@pytest.mark.parametrize(
    "program, damage, argv, fragments", [c[1:] for c in CASES], ids=[c[0] for c in CASES]
)
def test_a_damaged_file_or_bad_flag_is_one_line_exit_2_and_changes_nothing(
    program, damage, argv, fragments, two_checkpoints, tmp_path, monkeypatch, capfd
):
    run_dir = _damaged_copy(two_checkpoints, tmp_path, damage)
    argv = [arg.replace("{run}", str(run_dir)).replace("{tmp}", str(tmp_path)) for arg in argv]
    monkeypatch.chdir(tmp_path)
    before = runs.snapshot(tmp_path)
    capfd.readouterr()
    with pytest.raises(SystemExit) as exit_info:
        PROGRAMS[program](argv)
    captured = capfd.readouterr()
    assert exit_info.value.code == 2, captured.err
    line = _one_line(captured.err)
    for fragment in fragments:
        assert fragment in line, line
    assert runs.snapshot(tmp_path) == before


def test_a_resume_past_unreadable_checkpoints_moves_them_aside_once_it_succeeds(two_checkpoints, tmp_path):
    run_dir = _damaged_copy(two_checkpoints, tmp_path, truncate_checkpoints())
    # The older checkpoint reads back again: only the newest is damaged.
    shutil.rmtree(run_dir / "checkpoints" / "1500")
    shutil.copytree(two_checkpoints / "checkpoints" / "1500", run_dir / "checkpoints" / "1500")
    result = run.resume(str(run_dir), total_steps=2500, console=Console(quiet=True))
    assert result.env_steps[-1] == 2500
    assert sorted(os.listdir(run_dir / "checkpoints")) == ["2000", "2500", "unreadable-2000"]


def _process(*args, env=None, cwd=None):
    environ = {k: v for k, v in os.environ.items() if not k.startswith("JAX_COMPILATION_CACHE")}
    environ.update(env or {})
    command = [sys.executable, *args]
    return subprocess.run(command, capture_output=True, text=True, env=environ, cwd=cwd, timeout=120)


# What only a process shows: orbax's log lines and its threads at the interpreter's exit, and the
# compile cache the environment names. (case id, damage, argv after the interpreter, whether the
# cache directory lies under a file)
PROCESS_CASES = [
    ("every checkpoint truncated", truncate_checkpoints(), ["train.py", *RESUME], False),
    ("checkpoints/ empty", empty_checkpoints, ["train.py", *RESUME], False),
    ("play: checkpoints/ empty", empty_checkpoints, ["-m", "sac_jax.tools.play", *PLAY], False),
    ("cache dir under a file", None, ["train.py", "--env", "pendulum", "--num-envs", "0"], True),
]


@pytest.mark.parametrize(
    "damage, argv, cache_under_a_file", [c[1:] for c in PROCESS_CASES], ids=[c[0] for c in PROCESS_CASES]
)
def test_a_process_prints_one_line_and_nothing_at_exit(
    damage, argv, cache_under_a_file, two_checkpoints, tmp_path, tmp_path_factory
):
    run_dir = _damaged_copy(two_checkpoints, tmp_path, damage)
    blocker = tmp_path / "a-file"
    blocker.write_text("not a directory\n")
    # A usable cache lies outside the snapshot: reading a checkpoint back may start it.
    cache = blocker / "xla" if cache_under_a_file else tmp_path_factory.mktemp("cache") / "xla"
    argv = [arg.replace("{run}", str(run_dir)) for arg in argv]
    before = runs.snapshot(tmp_path)
    result = _process(*argv, env={"SAC_JAX_CACHE_DIR": str(cache), "PYTHONPATH": runs.ROOT}, cwd=runs.ROOT)
    assert result.returncode == 2, result.stderr
    _one_line(result.stderr)
    assert runs.snapshot(tmp_path) == before


def test_steps_rounded_up_to_whole_chunks_are_said_at_the_start_and_the_resume_hint_works(tmp_path):
    run_dir = tmp_path / "run"
    out = io.StringIO()
    # A warm-up of 1,000 env steps, then chunks of 500: 1,200 steps are reached after 1,500.
    result = run.start(runs.config(run_dir, total_steps=1200), console=Console(file=out, width=300))
    assert result.env_steps[-1] == 1500
    assert "--total-steps 1,200 rounds up to 1,500 env steps" in out.getvalue().splitlines()[1]
    quiet = Console(quiet=True)
    with pytest.raises(ConfigError, match="complete at 1,500 env steps; pass --total-steps above 1,500"):
        run.resume(str(run_dir), total_steps=1400, console=quiet)
    assert run.resume(str(run_dir), total_steps=1501, console=quiet).env_steps[-1] == 2000
