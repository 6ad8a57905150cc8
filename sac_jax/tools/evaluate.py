"""Evaluate a trained run in both engines: `python -m sac_jax.tools.evaluate RUN_DIR [--episodes 10]`.

Runs the run's deterministic policy (latest or chosen checkpoint) for N episodes on Gymnasium's own
`<Task>-v5` (MuJoCo's C engine, Gymnasium's reset noise and time limit) and on the project's MJX port
of the task, prints the return's mean, standard error, min and max, the episode length and the
termination rate of each engine side by side, and writes them as JSON to a new file under
RUN_DIR/evaluations/ (nothing in the run directory is overwritten).

In place of RUN_DIR, a policy file (`POLICY.npz`, as `python -m sac_jax.tools.export` or
`benchmarks/perf/time_to_return.py` write one) is run with NumPy alone, its results written under
evaluations/ beside it.
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import sys
from typing import NamedTuple

from sac_jax.cli import Parser
from sac_jax.tools import policy_file
from sac_jax.validation import ConfigError


class Evaluated(NamedTuple):
    """What is evaluated: a run's policy or a policy file's, as engines.Act with what names it."""

    task: str
    act: object  # sac_jax.tools.engines.Act
    env_steps: int  # of training behind the policy
    seed: int  # the agent's seed
    time_feature: bool
    training_episode_length: int | None  # None where a policy file does not say


def _versions() -> dict:
    names = ("gymnasium", "mujoco", "mujoco-mjx", "jax", "sac-jax")
    out = {}
    for name in names:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    return out


def evaluate(task: str, act, episodes: int, seed: int, episode_length: int) -> dict:
    """Both engines' summaries (sac_jax.tools.engines.summarize) of `episodes` episodes of `act`
    (an engines.Act) on `task`."""
    from sac_jax.tools import engines

    return dict(
        gymnasium=engines.gymnasium_episodes(task, act, episodes, seed, episode_length),
        mjx=engines.mjx_episodes(task, act, episodes, seed, episode_length),
    )


def _cell(value, fmt: str) -> str:
    return "n/a" if value is None else format(value, fmt)


def table(report: dict) -> str:
    """The engines' statistics as aligned text, one row per engine, and the gap between the means."""
    from sac_jax.tools.engines import ENGINES

    rows = [
        f"{'engine':<22}{'return mean':>12}{'s.e.':>9}{'min':>10}{'max':>10}{'length':>9}{'terminated':>12}"
    ]
    for engine, title in ENGINES.items():
        s = report[engine]
        rows.append(
            f"{title:<22}{s['return_mean']:>12.2f}{_cell(s['return_se'], '.2f'):>9}"
            f"{s['return_min']:>10.2f}{s['return_max']:>10.2f}{s['length_mean']:>9.1f}"
            f"{s['terminated_fraction']:>12.0%}"
        )
    for engine, title in ENGINES.items():
        ended_by = report[engine].get("terminations")
        if ended_by:
            causes = ", ".join(f"{cause} {count}" for cause, count in ended_by.items())
            rows.append(f"terminations, {title}: {causes}")
    ours, theirs = report["mjx"], report["gymnasium"]
    gap = ours["return_mean"] - theirs["return_mean"]
    line = f"MJX - Gymnasium: return mean {gap:+.2f}"
    if ours["return_se"] is not None and theirs["return_se"] is not None:
        combined = (ours["return_se"] ** 2 + theirs["return_se"] ** 2) ** 0.5
        if combined > 0:
            line += f" ({abs(gap) / combined:.1f} combined standard errors)"
    return "\n".join(rows + [line])


def _check_task(task: str, source: str) -> None:
    """ConfigError unless `task` (what `source` trained) ports a Gymnasium one."""
    from envs.originals import GYMNASIUM_IDS

    if task not in GYMNASIUM_IDS:
        raise ConfigError(
            f"{source} trained {task!r}, which ports no Gymnasium task; evaluate takes runs of "
            f"{', '.join(sorted(GYMNASIUM_IDS))} (python -m sac_jax.tools.play RUN_DIR runs any run)"
        )


def _from_run(args) -> Evaluated:
    """The policy of a run directory's checkpoint (args.checkpoint, args.seed_index)."""
    from sac_jax.run.saved_config import load_config
    from sac_jax.tools import engines
    from sac_jax.tools.policy import load_policy

    _check_task(load_config(args.source, source=f"run directory {args.source}").env, args.source)
    policy = load_policy(args.source, args.seed_index, args.checkpoint)
    config = policy.config
    return Evaluated(
        config.env,
        engines.policy_acts(policy),
        policy.env_steps,
        policy.seed,
        config.time_feature,
        config.episode_length,
    )


def _from_file(args) -> Evaluated:
    """The policy in an exported .npz file, run with NumPy alone."""
    policy_file.refuse_run_flags(args.source, checkpoint=args.checkpoint, seed_index=args.seed_index)
    read = policy_file.PolicyFile(args.source)
    _check_task(read.env, args.source)
    horizon = read.time_feature_horizon
    return Evaluated(read.env, read.policy, read.env_steps, read.seed, bool(horizon), horizon or None)


def _outputs(args, evaluated: Evaluated) -> tuple[int, str]:
    """(time limit, JSON path) of the evaluation, the path's directory made."""
    from envs.originals import time_limit
    from sac_jax.paths import free_path

    if args.json and os.path.exists(args.json):
        raise ConfigError(f"--json {args.json} already exists; choose a new path")
    if policy_file.is_policy_file(args.source):
        default = policy_file.beside(args.source, "evaluations", ".json")
    else:
        default = os.path.join(args.source, "evaluations", f"{evaluated.env_steps}-seed{evaluated.seed}.json")
    path = args.json or free_path(default)
    try:
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    except OSError as e:
        raise ConfigError(f"cannot create the directory of {path} ({e.strerror}); pass --json PATH") from None
    return args.episode_length or time_limit(evaluated.task), path


def main(argv: list[str] | None = None) -> None:
    parser = Parser(prog="python -m sac_jax.tools.evaluate", description=__doc__)
    parser.add_argument("source", metavar="RUN_DIR", help="a run directory, or a policy file POLICY.npz")
    parser.add_argument("--episodes", type=int, default=10, help="episodes per engine")
    parser.add_argument("--seed", type=int, default=0, help="reset seeds: Gymnasium's seed+i, MJX's key")
    parser.add_argument("--checkpoint", type=int, help="env steps of the checkpoint (default: latest)")
    parser.add_argument("--seed-index", type=int, help="which of the run's seeds (default: the first)")
    parser.add_argument(
        "--episode-length", type=int, help="time limit (default: Gymnasium's, 1000 for the v5 tasks)"
    )
    parser.add_argument(
        "--json", help="where to write the results (default: evaluations/ in RUN_DIR or beside POLICY.npz)"
    )
    args = parser.parse_or_fail(argv)
    try:
        for name in ("episodes", "episode_length"):
            value = getattr(args, name)
            if value is not None and value <= 0:
                raise ConfigError(f"--{name.replace('_', '-')} must be a positive integer, got {value}")
        if args.seed < 0:  # Gymnasium refuses a negative reset seed, after the policy has loaded
            raise ConfigError(f"--seed must be an integer >= 0, got {args.seed}")
        if policy_file.is_policy_file(args.source):
            evaluated = _from_file(args)
        else:
            args.seed_index = args.seed_index or 0
            evaluated = _from_run(args)
        episode_length, path = _outputs(args, evaluated)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)

    from envs.originals import gymnasium_id

    trained = evaluated.training_episode_length
    print(
        f"{evaluated.task}: policy of seed {evaluated.seed} at {evaluated.env_steps:,} env steps; "
        f"{args.episodes} deterministic episodes per engine, time limit {episode_length}"
        + (f" (training's: {trained})" if trained else "")
    )
    report = evaluate(evaluated.task, evaluated.act, args.episodes, args.seed, episode_length)
    print(table(report))
    source = "policy_file" if policy_file.is_policy_file(args.source) else "run_dir"
    result = {
        # relative to the results file, so a committed evaluation still names its policy where
        # the repository is cloned, and names no directory of the machine that ran it
        source: os.path.relpath(os.path.abspath(args.source), os.path.dirname(os.path.abspath(path))),
        "env": evaluated.task,
        "gymnasium_id": gymnasium_id(evaluated.task),
        "checkpoint_env_steps": evaluated.env_steps,
        "seed_index": args.seed_index,
        "agent_seed": evaluated.seed,
        "episodes": args.episodes,
        "episode_length": episode_length,
        "reset_seed": args.seed,
        "time_feature": evaluated.time_feature,
        "versions": _versions(),
        **report,
    }
    with open(path, "x") as f:  # exclusive: a file that appeared meanwhile is kept
        json.dump(result, f, indent=1)
    print(f"results: {path}")


if __name__ == "__main__":
    main()
