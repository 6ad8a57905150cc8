"""Every user mistake on train.py's command line: one line on stderr naming the field and a fix,
exit status 2, no traceback, no file created or changed. Run in-process through `train.main` (the
same code path as the command, without a new interpreter per case); test_cli checks a few of them
as real processes."""

from __future__ import annotations

import json

import pytest
import run_helpers as runs
from rich.console import Console

import train
from sac_jax import run


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("finished") / "run"
    run.start(runs.config(run_dir, total_steps=1500), console=Console(quiet=True))
    return run_dir


def _prepare(kind: str, tmp_path, finished_run) -> str:
    """Creates what a case needs under tmp_path; returns the path its flags refer to as {dir}."""
    if kind == "existing":
        (tmp_path / "run").mkdir()
        (tmp_path / "run" / "progress.csv").write_text("precious\n")
        return str(tmp_path / "run")
    if kind == "file-parent":
        (tmp_path / "notes.txt").write_text("a file, not a directory\n")
        return str(tmp_path / "notes.txt" / "run")
    if kind == "empty-dir":
        (tmp_path / "empty").mkdir()
        return str(tmp_path / "empty")
    if kind in ("corrupt-config", "unknown-field", "no-checkpoint", "finished"):
        import shutil

        target = tmp_path / "copy"
        shutil.copytree(finished_run, target)
        if kind == "corrupt-config":
            (target / "config.json").write_text('{"env": "pendulum", "seed": ')
        elif kind == "unknown-field":
            data = json.loads((target / "config.json").read_text())
            data["learning_rate_typo"] = 1.0
            (target / "config.json").write_text(json.dumps(data))
        elif kind == "no-checkpoint":
            shutil.rmtree(target / "checkpoints")
        return str(target)
    return str(tmp_path / "new-run")


PENDULUM = ["--env", "pendulum", "--output-dir", "{dir}"]

# (case id, setup kind, argv, fragments the one line must contain)
CASES = [
    ("unknown env", "new", ["--env", "antt"], ["--env", "unknown environment 'antt'", "halfcheetah"]),
    (
        "unknown preset",
        "new",
        [*PENDULUM, "--preset", "fastest"],
        ["--preset 'fastest'", "classic, classic-parallel, fast"],
    ),
    ("zero envs", "new", [*PENDULUM, "--num-envs", "0"], ["--num-envs", "positive integer"]),
    (
        "warp physics on a task without MuJoCo",
        "new",
        [*PENDULUM, "--physics", "warp"],
        ["--physics", "physics 'warp' is for the project's MuJoCo tasks", "not pendulum"],
    ),
    ("negative total steps", "new", [*PENDULUM, "--total-steps", "-5"], ["--total-steps"]),
    ("zero seeds", "new", [*PENDULUM, "--num-seeds", "0"], ["--num-seeds"]),
    ("zero updates per step", "new", [*PENDULUM, "--updates-per-step", "0"], ["--updates-per-step"]),
    ("zero batch", "new", [*PENDULUM, "--batch-size", "0"], ["--batch-size"]),
    ("zero buffer", "new", [*PENDULUM, "--buffer-size", "0"], ["--buffer-size"]),
    ("zero episode length", "new", [*PENDULUM, "--episode-length", "0"], ["--episode-length"]),
    ("zero eval episodes", "new", [*PENDULUM, "--eval-episodes", "0"], ["--eval-episodes"]),
    ("zero checkpoint interval", "new", [*PENDULUM, "--checkpoint-every", "0"], ["--checkpoint-every"]),
    ("zero width", "new", [*PENDULUM, "--hidden-sizes", "256", "0"], ["--hidden-sizes"]),
    ("negative start steps", "new", [*PENDULUM, "--start-steps", "-1"], ["--start-steps", ">= 0"]),
    (
        "batch larger than buffer",
        "new",
        [*PENDULUM, "--batch-size", "512", "--buffer-size", "100"],
        ["--batch-size 512 exceeds --buffer-size 100", "lower the batch"],
    ),
    (
        "warm-up longer than the run",
        "new",
        [*PENDULUM, "--learning-starts", "50000", "--total-steps", "1000"],
        ["--learning-starts", "train longer"],
    ),
    ("nan learning rate", "new", [*PENDULUM, "--actor-lr", "nan"], ["--actor-lr", "finite number > 0"]),
    ("negative learning rate", "new", [*PENDULUM, "--critic-lr", "-0.001"], ["--critic-lr"]),
    ("discount above one", "new", [*PENDULUM, "--discount", "1.5"], ["--discount", "(0, 1]"]),
    ("zero discount", "new", [*PENDULUM, "--discount", "0"], ["--discount"]),
    ("tau above one", "new", [*PENDULUM, "--tau", "2"], ["--tau"]),
    ("negative alpha", "new", [*PENDULUM, "--alpha", "-0.1"], ["--alpha"]),
    ("unknown activation", "new", [*PENDULUM, "--activation", "swishy"], ["--activation 'swishy'", "selu"]),
    ("unknown optimizer", "new", [*PENDULUM, "--optimizer", "sgdd"], ["--optimizer 'sgdd'", "amsgrad"]),
    ("unknown init", "new", [*PENDULUM, "--init", "xavier"], ["--init 'xavier'", "flax"]),
    (
        "unknown matmul precision",
        "new",
        [*PENDULUM, "--matmul-precision", "fp8"],
        ["--matmul-precision 'fp8'", "tensorfloat32"],
    ),
    (
        "unknown algorithm",
        "new",
        [*PENDULUM, "--algorithm", "sac1"],
        ["--algorithm 'sac1'", "twin_q or value"],
    ),
    (
        "shared policy pass with the value variant",
        "new",
        [*PENDULUM, "--algorithm", "value", "--shared-actor-forward"],
        ["--shared-actor-forward", "twin_q only"],
    ),
    ("negative policy L2", "new", [*PENDULUM, "--policy-l2", "-1"], ["--policy-l2", ">= 0"]),
    ("zero observation clip", "new", [*PENDULUM, "--obs-clip", "0"], ["--obs-clip", "> 0"]),
    (
        "unknown replay sampling",
        "new",
        [*PENDULUM, "--replay-sampling", "prioritized"],
        ["--replay-sampling 'prioritized'", "uniform, ere or per"],
    ),
    ("ERE eta above one", "new", [*PENDULUM, "--ere-eta", "1.5"], ["--ere-eta", "(0, 1]"]),
    ("PER alpha above one", "new", [*PENDULUM, "--per-alpha", "1.5"], ["--per-alpha", "[0, 1]"]),
    ("negative PER beta", "new", [*PENDULUM, "--per-beta", "-0.1"], ["--per-beta", "[0, 1]"]),
    ("zero PER eps", "new", [*PENDULUM, "--per-eps", "0"], ["--per-eps", "> 0"]),
    ("unknown log-std mode", "new", [*PENDULUM, "--log-std-mode", "soft"], ["--log-std-mode"]),
    (
        "buffer beyond int32 indices",
        "new",
        [*PENDULUM, "--buffer-size", "3000000000"],
        ["--buffer-size", "2**31"],
    ),
    (
        "variants' buffers larger than --buffer-size",
        "new",
        [*PENDULUM, "--buffer-sizes", "200000", "5000"],
        ["--buffer-size 100000 must equal the largest of --buffer-sizes", "pass --buffer-size 200000"],
    ),
    (
        "a variant's buffer smaller than the batch",
        "new",
        [*PENDULUM, "--buffer-sizes", "100000", "100"],
        ["--buffer-sizes 100 is smaller than", "--batch-size"],
    ),
    ("repeated variant buffers", "new", [*PENDULUM, "--buffer-sizes", "100000", "100000"], ["distinct"]),
    (
        "unknown variant optimizer",
        "new",
        [*PENDULUM, "--optimizers", "adam", "sgd"],
        ["--optimizers", "amsgrad"],
    ),
    (
        "two kinds of variants at once",
        "new",
        [*PENDULUM, "--optimizers", "adam", "amsgrad", "--buffer-sizes", "100000", "1000"],
        ["cannot be combined"],
    ),
    ("negative seed", "new", [*PENDULUM, "--seed", "-3"], ["--seed"]),
    ("not a number", "new", [*PENDULUM, "--num-envs", "ten"], ["--num-envs", "'ten'", "--help"]),
    ("misspelt flag", "new", [*PENDULUM, "--nm-envs", "3"], ["--nm-envs", "did you mean --num-envs?"]),
    ("existing output dir", "existing", PENDULUM, ["already exists", "choose a new directory"]),
    ("output dir under a file", "file-parent", PENDULUM, ["cannot be created", "is a file"]),
    (
        "more seeds than fit in memory",
        "new",
        [*PENDULUM, "--num-seeds", "2000000", "--buffer-size", "1000"],
        ["GiB", "free", "--num-seeds"],
    ),
    (
        "buffer larger than memory",
        "new",
        [*PENDULUM, "--num-seeds", "64", "--buffer-size", "2000000000"],
        ["GiB", "lower --buffer-size to at most"],
    ),
    ("resume a missing dir", "new", ["--resume", "{dir}"], ["--resume", "no such directory"]),
    (
        "resume a dir that is no run",
        "empty-dir",
        ["--resume", "{dir}"],
        ["no config.json", "not a sac-jax run"],
    ),
    ("resume a corrupt config", "corrupt-config", ["--resume", "{dir}"], ["config.json is not valid JSON"]),
    ("resume an unknown config field", "unknown-field", ["--resume", "{dir}"], ["learning_rate_typo"]),
    ("resume without checkpoints", "no-checkpoint", ["--resume", "{dir}"], ["no checkpoints/ directory"]),
    ("resume a finished run", "finished", ["--resume", "{dir}"], ["complete", "--total-steps above 1,500"]),
    (
        "resume with another flag",
        "finished",
        ["--resume", "{dir}", "--batch-size", "64"],
        ["--batch-size cannot be combined with --resume", "only --total-steps"],
    ),
    # Values beyond what the device's int32 counters and sizes hold, each named by its own flag.
    (
        "steps beyond any counter",
        "new",
        [*PENDULUM, "--total-steps", str(10**30)],
        ["--total-steps", "2**31"],
    ),
    ("a huge evaluation interval", "new", [*PENDULUM, "--eval-every", str(10**12)], ["--eval-every"]),
    ("a huge episode length", "new", [*PENDULUM, "--episode-length", str(10**12)], ["--episode-length"]),
    ("a huge number of envs", "new", [*PENDULUM, "--num-envs", str(10**12)], ["--num-envs"]),
    (
        "steps rounded up past the counters",
        "new",
        [*PENDULUM, "--total-steps", "2147483000", "--eval-every", "1000000"],
        ["--total-steps 2,147,483,000 runs to", "use --total-steps at most 2,147,001,000"],
    ),
    (
        "updates past the counter",
        "new",
        [*PENDULUM, "--total-steps", "2000000000", "--updates-per-step", "100"],
        ["--updates-per-step 100 makes", "int32"],
    ),
    (
        "evaluations larger than memory",
        "new",
        [*PENDULUM, "--num-seeds", "64", "--eval-episodes", str(2**31 - 1)],
        ["GiB", "use fewer --eval-episodes"],
    ),
    (
        "resume for steps beyond any counter",
        "finished",
        ["--resume", "{dir}", "--total-steps", str(2**31)],
        ["--total-steps"],
    ),
    ("empty output dir", "new", ["--env", "pendulum", "--output-dir", ""], ["--output-dir is empty"]),
    (
        "misspelt env",
        "new",
        ["--env", "pendulm"],
        ["unknown environment 'pendulm'", "did you mean pendulum?"],
    ),
    ("env without a value", "new", ["--env"], ["--env needs a value"]),
    ("resume without a value", "new", ["--resume"], ["--resume needs a value"]),
    ("preset without a value", "new", [*PENDULUM, "--preset"], ["--preset needs a value"]),
    (
        "resume for steps that are no number",
        "finished",
        ["--resume", "{dir}", "--total-steps", "abc"],
        ["--total-steps 'abc' is not an integer"],
    ),
    (
        "resume on devices that are no number",
        "finished",
        ["--resume", "{dir}", "--devices", "x"],
        ["--devices 'x'"],
    ),
]

# Every integer flag, one past what an int32 holds.
INTEGER_FLAGS = (
    "num-seeds", "total-steps", "num-envs", "updates-per-step", "start-steps", "learning-starts",
    "buffer-size", "ere-min-window", "episode-length", "eval-every", "eval-episodes", "checkpoint-every",
    "keep-checkpoints", "devices", "batch-size", "n-critics", "hidden-sizes", "seed",
)  # fmt: skip
CASES += [
    (f"--{flag} beyond int32", "new", [*PENDULUM, f"--{flag}", str(2**31)], [f"--{flag}", str(2**31)])
    for flag in INTEGER_FLAGS
]


@pytest.mark.parametrize("kind, argv, fragments", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_exit_2_and_changes_nothing(
    kind, argv, fragments, tmp_path, finished_run, monkeypatch, capsys
):
    target = _prepare(kind, tmp_path, finished_run)
    argv = [arg.replace("{dir}", target) for arg in argv]
    monkeypatch.chdir(tmp_path)  # the default run directory would appear here
    before, reference_before = runs.snapshot(tmp_path), runs.snapshot(finished_run)
    with pytest.raises(SystemExit) as exit_info:
        train.main(argv)
    captured = capsys.readouterr()
    assert exit_info.value.code == 2, captured.err
    lines = [line for line in captured.err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), captured.err
    assert "Traceback" not in captured.err + captured.out
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
    assert runs.snapshot(tmp_path) == before
    assert runs.snapshot(finished_run) == reference_before


def test_at_least_twenty_distinct_mistakes_are_covered():
    assert len({case[0] for case in CASES}) == len(CASES) >= 20
