"""Evaluate a trained run in both engines: `python -m sac_jax.tools.evaluate RUN_DIR [--episodes 10]`.

Runs the run's deterministic policy (latest or chosen checkpoint) for N episodes on Gymnasium's own
`<Task>-v5` (MuJoCo's C engine, Gymnasium's reset noise and time limit) and on the project's MJX port
of the task, prints the return's mean, standard error, min and max, the episode length and the
termination rate of each engine side by side, and writes them as JSON to a new file under
RUN_DIR/evaluations/ (nothing in the run directory is overwritten).
"""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import os
import sys

from sac_jax.validation import ConfigError


def _versions() -> dict:
    names = ("gymnasium", "mujoco", "mujoco-mjx", "jax", "sac-jax")
    out = {}
    for name in names:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    return out


def evaluate(policy, episodes: int, seed: int, episode_length: int) -> dict:
    """Both engines' summaries (sac_jax.tools.engines.summarize) of `episodes` episodes of `policy`."""
    from sac_jax.tools import engines

    task = policy.config.env
    act = engines.policy_acts(policy)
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
    ours, theirs = report["mjx"], report["gymnasium"]
    gap = ours["return_mean"] - theirs["return_mean"]
    line = f"MJX - Gymnasium: return mean {gap:+.2f}"
    if ours["return_se"] is not None and theirs["return_se"] is not None:
        combined = (ours["return_se"] ** 2 + theirs["return_se"] ** 2) ** 0.5
        if combined > 0:
            line += f" ({abs(gap) / combined:.1f} combined standard errors)"
    return "\n".join(rows + [line])


def _check_task(args) -> None:
    """ConfigError unless the run trained a task that ports a Gymnasium one."""
    from envs.originals import GYMNASIUM_IDS
    from sac_jax.run.saved_config import load_config

    task = load_config(args.run_dir, source=f"run directory {args.run_dir}").env
    if task not in GYMNASIUM_IDS:
        raise ConfigError(
            f"{args.run_dir} trained {task!r}, which ports no Gymnasium task; evaluate takes runs of "
            f"{', '.join(sorted(GYMNASIUM_IDS))} (python -m sac_jax.tools.play RUN_DIR runs any run)"
        )
    if args.json and os.path.exists(args.json):
        raise ConfigError(f"--json {args.json} already exists; choose a new path")


def _outputs(args, policy) -> tuple[int, str]:
    """(time limit, JSON path) of the evaluation, the path's directory made."""
    from envs.originals import time_limit
    from sac_jax.paths import free_path

    name = f"{policy.env_steps}-seed{policy.seed}.json"
    path = args.json or free_path(os.path.join(args.run_dir, "evaluations", name))
    try:
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    except OSError as e:
        raise ConfigError(f"cannot create the directory of {path} ({e.strerror}); pass --json PATH") from None
    return args.episode_length or time_limit(policy.config.env), path


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m sac_jax.tools.evaluate", description=__doc__)
    parser.add_argument("run_dir")
    parser.add_argument("--episodes", type=int, default=10, help="episodes per engine")
    parser.add_argument("--seed", type=int, default=0, help="reset seeds: Gymnasium's seed+i, MJX's key")
    parser.add_argument("--checkpoint", type=int, help="env steps of the checkpoint (default: latest)")
    parser.add_argument("--seed-index", type=int, default=0, help="which of the run's seeds")
    parser.add_argument(
        "--episode-length", type=int, help="time limit (default: Gymnasium's, 1000 for the v5 tasks)"
    )
    parser.add_argument("--json", help="where to write the results (default: RUN_DIR/evaluations/)")
    args = parser.parse_args(argv)
    try:
        for name in ("episodes", "episode_length"):
            value = getattr(args, name)
            if value is not None and value <= 0:
                raise ConfigError(f"--{name.replace('_', '-')} must be a positive integer, got {value}")
        if args.seed < 0:  # Gymnasium refuses a negative reset seed, after the policy has loaded
            raise ConfigError(f"--seed must be an integer >= 0, got {args.seed}")
        _check_task(args)
        from sac_jax.tools.policy import load_policy

        policy = load_policy(args.run_dir, args.seed_index, args.checkpoint)
        episode_length, path = _outputs(args, policy)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)

    from envs.originals import gymnasium_id

    config = policy.config
    print(
        f"{config.env}: policy of seed {policy.seed} at {policy.env_steps:,} env steps; {args.episodes} "
        f"deterministic episodes per engine, time limit {episode_length} "
        f"(training's: {config.episode_length})"
    )
    report = evaluate(policy, args.episodes, args.seed, episode_length)
    print(table(report))
    result = dict(
        run_dir=os.path.abspath(args.run_dir),
        env=config.env,
        gymnasium_id=gymnasium_id(config.env),
        checkpoint_env_steps=policy.env_steps,
        seed_index=args.seed_index,
        agent_seed=policy.seed,
        episodes=args.episodes,
        episode_length=episode_length,
        reset_seed=args.seed,
        time_feature=config.time_feature,
        versions=_versions(),
        **report,
    )
    with open(path, "x") as f:  # exclusive: a file that appeared meanwhile is kept
        json.dump(result, f, indent=1)
    print(f"results: {path}")


if __name__ == "__main__":
    main()
