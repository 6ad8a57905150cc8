"""Time (wall clock, compile included) and env steps to a target return, per seed and for the
seeds' mean.

    python benchmarks/perf/time_to_return.py --env ant --preset fast --target 5000 --budget-s 600
    python benchmarks/perf/time_to_return.py --env halfcheetah --target 10000 --stop-when-reached
    python benchmarks/perf/time_to_return.py --env ant --preset classic-parallel --target 5000 --budget-s 560
    python benchmarks/perf/time_to_return.py --env pendulum --preset pendulum --target -300 --seeds 2  # CPU

Trains the seeds vmapped in one program (`train.py`'s loop, evaluation after every chunk) until the
end of the preset's steps or the wall-clock budget: no chunk begins that would end past it with the
evaluations under way at the stop, which then finish (judged by the last chunk's time without its
compile; the first chunk always runs: `stop_by` in sac_jax/run/driver.py). `--stop-when-reached`
ends it sooner, before the first chunk that would begin after every seed and the seeds' mean have
reached the target, so that a budget that is only a bound costs no more time than the answer
needs. It writes no checkpoint, which at these replay sizes takes minutes. A seed reaches the
target at the first evaluation whose mean deterministic return is at least `--target`; the time is
the run's wall time at that row, when the agent had trained that far. With fused evaluation (the
locomotion presets) that row's episodes end up to a few chunks later: `known_s` is the wall time
then, from system.csv. Presets: `fast`, `classic`, `classic-parallel` (sac_jax/presets.py), or the
env's default (`--preset <env>`). Flags after `--` override fields as in train.py, e.g.
`-- --batch-size 4096`.
Writes the run under benchmarks/results/time_to_return/ (progress.csv; curve.png, the return
against env steps; curve_wall_time.png, against wall time with the target; config.json; each
seed's final policy as policies/seed-S.npz, which `python -m sac_jax.tools.evaluate` runs on
Gymnasium's task and NumPy alone runs anywhere) and a JSON summary; prints a table last.
`--replot RUN_DIR...` draws curve_wall_time.png again for runs made.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import os
import time

import jax
from rich.console import Console

import envs
from benchmarks.common import RESULTS, command_line, commit, device_name, host_cpu
from sac_jax import presets, run
from sac_jax.cli import Parser, UsageError, fail, train_config
from sac_jax.errors import ConfigError
from sac_jax.run.plotting import CurveError, plot_curves, read_curve
from sac_jax.tools.export import write_policy


def evaluations_known_at(progress_csv: str) -> dict[int, float]:
    """Env steps -> the wall time at which that row's evaluation was over (system.csv, if present)."""
    system_csv = os.path.join(os.path.dirname(progress_csv), "system.csv")
    if not os.path.exists(system_csv):
        return {}
    with open(system_csv, newline="") as f:
        return {int(row["env_steps"]): float(row["wall_time"]) for row in csv.DictReader(f)}


def first_reaching(progress_csv: str, target: float) -> dict[int, dict]:
    """Per seed, the first progress row whose mean return is >= target (seeds never reaching it
    omitted), with the wall time at which its evaluation was over (`known_s`)."""
    known = evaluations_known_at(progress_csv)
    hits: dict[int, dict] = {}
    with open(progress_csv, newline="") as f:
        for row in csv.DictReader(f):
            seed, steps = int(row["seed"]), int(row["env_steps"])
            if seed not in hits and float(row["eval_return_mean"]) >= target:
                wall = float(row["wall_time"])
                hits[seed] = dict(env_steps=steps, wall_time=wall, known_s=known.get(steps, wall))
    return hits


def mean_of_seeds(progress_csv: str, target: float) -> dict:
    """The seeds' mean at each evaluation: the best of it (return, env steps, wall time) and the
    first at or above target (None if none), with `known_s` as in first_reaching. The figure for
    "the preset reaches the target", beside the seeds'."""
    known = evaluations_known_at(progress_csv)
    steps, returns = read_curve(progress_csv)
    walls, _ = read_curve(progress_csv, x="wall_time")
    means = returns.mean(axis=0).tolist() if returns.size else []
    best, reached = None, None
    for at, wall, mean in zip(steps.tolist(), walls.tolist(), means, strict=True):
        if best is None or mean > best["return"]:
            best = {"return": mean, "env_steps": at, "wall_time": wall}
        if reached is None and mean >= target:
            reached = dict(env_steps=at, wall_time=wall, known_s=known.get(at, wall))
    return dict(best=best, reached=reached)


def reached_by_all(progress_csv: str, target: float, seeds: int) -> bool:
    """Whether every one of the `seeds` seeds, and their mean, has reached `target` at an
    evaluation whose episodes are over (a fused run writes a row once they are)."""
    if len(first_reaching(progress_csv, target)) < seeds:
        return False
    return mean_of_seeds(progress_csv, target)["reached"] is not None


def final_returns(progress_csv: str) -> dict[int, float]:
    last: dict[int, float] = {}
    with open(progress_csv, newline="") as f:
        for row in csv.DictReader(f):
            last[int(row["seed"])] = float(row["eval_return_mean"])
    return last


def best_returns(progress_csv: str) -> dict[int, dict]:
    """Per seed, its best evaluation: the mean return and the env steps it came at."""
    best: dict[int, dict] = {}
    with open(progress_csv, newline="") as f:
        for row in csv.DictReader(f):
            seed, value = int(row["seed"]), float(row["eval_return_mean"])
            if seed not in best or value > best[seed]["return"]:
                best[seed] = {"return": value, "env_steps": int(row["env_steps"])}
    return best


def plot_against_wall_time(progress_csv: str, out_path: str, target: float, title: str) -> list[dict]:
    """The seeds' mean return (min-max band) against the run's wall time, with the target as a line:
    the curve this benchmark is about, beside curve.png's against env steps. Returns the series."""
    seeds = len(read_curve(progress_csv)[1])
    label = f"mean of {seeds} seeds"
    return plot_curves([(label, progress_csv)], out_path, title, x="wall_time", target=target)


def replot(run_dirs: list[str]) -> None:
    """Draws curve_wall_time.png again for runs already made, from their progress.csv and summary."""
    for run_dir in run_dirs:
        for name in ("summary.json", "progress.csv"):
            if not os.path.isfile(os.path.join(run_dir, name)):
                fail(f"--replot {run_dir}: no {name} there; pass a directory that time_to_return.py wrote")
    for run_dir in run_dirs:
        with open(os.path.join(run_dir, "summary.json")) as f:
            summary = json.load(f)
        title = f"{summary['env']} / {summary['preset']} on {summary['device']}"
        out = os.path.join(run_dir, "curve_wall_time.png")
        try:
            plot_against_wall_time(os.path.join(run_dir, "progress.csv"), out, summary["target"], title)
        except CurveError as e:
            fail(f"--replot: {e}")
        print(f"wrote {out}")


def write_policies(run_dir: str, config, carry, env_steps: int) -> list[str]:
    """Each seed's policy in the final carry as policies/seed-S.npz (sac_jax.tools.export's format):
    the run writes no checkpoint, and this is what is left to evaluate or play it with."""
    states = jax.device_get(carry.sac)
    paths = []
    for index, seed in enumerate(config.agent_seeds()):
        state = jax.tree.map(lambda x, i=index: x[i], states)
        path = os.path.join(run_dir, "policies", f"seed-{seed}.npz")
        paths.append(write_policy(path, state, config, env_steps, seed))
    return paths


def table_row(label: str, final: float, best: dict, hit: dict | None) -> str:
    """One line of the printed table: a seed's figures, or the seeds' mean."""
    steps = f"{hit['env_steps']:,}" if hit else "not reached"
    wall = f"{hit['wall_time']:.0f}" if hit else "-"
    known = f"{hit['known_s']:.0f}" if hit else "-"
    best_at = f"{best['return']:,.1f} ({best['env_steps']:,})"
    return f"{label:>4} {final:>13,.1f} {best_at:>22} {steps:>21} {wall:>8} {known:>8}"


def checked(args: argparse.Namespace) -> None:
    """Refuses, on one line and before anything compiles or is written, what would not run."""
    if args.target is None:
        fail("--target is missing: pass the return to time, e.g. --target 5000")
    if not math.isfinite(args.target):
        fail(f"--target {args.target} is not a return; pass a finite number, e.g. --target 5000")
    if args.seeds < 1:
        fail(f"--seeds {args.seeds} trains nothing; pass at least 1")
    if not args.budget_s > 0:
        fail(f"--budget-s {args.budget_s} leaves no time to train; pass a positive number of seconds")
    try:
        envs.check_name(args.env)
    except envs.UnknownEnvError as e:
        fail(f"--env: {e}")


def main() -> None:
    parser = Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="ant")
    parser.add_argument(
        "--preset", default="fast", help="a setting (fast, classic, classic-parallel) or an env's name"
    )
    parser.add_argument(
        "--replot", nargs="+", metavar="RUN_DIR", help="only draw curve_wall_time.png again for these runs"
    )
    parser.add_argument("--target", type=float)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--budget-s", type=float, default=600.0, help="wall-clock limit, compile included")
    parser.add_argument(
        "--stop-when-reached",
        action="store_true",
        help="end the run once every seed and the seeds' mean have reached the target",
    )
    parser.add_argument("--out", default=os.path.join(RESULTS, "time_to_return"))
    try:
        args, overrides = parser.parse_known_args()
    except UsageError as e:
        fail(str(e))
    overrides = [a for a in overrides if a != "--"]
    if args.replot:
        replot(args.replot)
        return
    checked(args)

    try:
        config = presets.named(args.preset, args.env)
    except ConfigError as e:
        fail(f"--preset {e}")
    config = dataclasses.replace(config, num_seeds=args.seeds)
    if overrides:
        config = train_config(overrides, config, "python benchmarks/perf/time_to_return.py")
    device = device_name()
    stamp = time.strftime("%Y%m%d-%H%M%S")
    # The process id keeps apart runs started in the same second (gpu_runs.sh's fast stage starts
    # one per update count at once).
    name = f"{args.env}-{args.preset}-{device.replace(' ', '_')}-{stamp}-{os.getpid()}"
    run_dir = os.path.join(args.out, name)
    config = dataclasses.replace(config, output_dir=run_dir)
    progress = os.path.join(run_dir, "progress.csv")
    reached = []  # set once --stop-when-reached has ended the run

    def every_seed_reached(chunk: int) -> bool:
        if reached_by_all(progress, args.target, args.seeds):
            reached.append(chunk)
        return bool(reached)

    started = time.perf_counter()
    try:
        result = run.start(
            config,
            console=Console(stderr=True),
            should_stop=every_seed_reached if args.stop_when_reached else None,
            stop_by=started + args.budget_s,
            checkpoints=False,
        )
    except ConfigError as e:
        fail(str(e))
    policies = write_policies(run_dir, config, result.carry, result.env_steps[-1])
    hits, finals, bests, mean = (
        first_reaching(progress, args.target),
        final_returns(progress),
        best_returns(progress),
        mean_of_seeds(progress, args.target),
    )
    summary = dict(
        env=args.env,
        preset=args.preset,
        device=device,
        host_cpu=host_cpu(),
        commit=commit(),
        command=command_line("benchmarks/perf/time_to_return.py"),
        jax=jax.__version__,
        target=args.target,
        budget_s=args.budget_s,
        stopped_by_budget=result.stopped_by is not None and not reached,
        stopped_when_reached=bool(reached),
        env_steps_done=result.env_steps[-1],
        seeds={
            str(s): dict(final_return=finals[s], best=bests[s], reached=hits.get(s)) for s in sorted(finals)
        },
        mean_of_seeds=mean,
        policies=[os.path.relpath(p, run_dir) for p in policies],
        config=dataclasses.asdict(config),
    )
    with open(os.path.join(run_dir, "summary.json"), "w") as f:
        json.dump(summary, f, indent=2)
    title = f"{args.env} / {args.preset} on {device}"
    plot_against_wall_time(progress, os.path.join(run_dir, "curve_wall_time.png"), args.target, title)
    print(
        f"\n{args.env} / {args.preset} on {device}: target {args.target:,.0f}, budget {args.budget_s:.0f} s"
    )
    print(
        f"{'seed':>4} {'final return':>13} {'best (env steps)':>22} {'reached at env steps':>21} "
        f"{'wall s':>8} {'known s':>8}"
    )
    for seed in sorted(finals):
        print(table_row(str(seed), finals[seed], bests[seed], hits.get(seed)))
    print(table_row("mean", sum(finals.values()) / len(finals), mean["best"], mean["reached"]))
    print(f"written to {run_dir}")


if __name__ == "__main__":
    main()
