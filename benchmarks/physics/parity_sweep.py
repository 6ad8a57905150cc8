"""How closely the project's MJX tasks follow Gymnasium v5 on MuJoCo C, over many action sequences.

    python benchmarks/physics/parity_sweep.py --tasks halfcheetah hopper --seeds 8

For each task and action seed, benchmarks/physics/gym_parity.py compares the two engines from three Gymnasium
reset states and one state five steps before a termination (float64, CPU). Per run it records the
largest synced error (one step from Gymnasium's exact state, at every step), the largest free error
(the project's env running on its own) and the largest drift of Gymnasium against itself started
1e-12 apart (how far the dynamics amplify a rounding-sized difference). These figures set the
tolerances of tests/test_gym_parity.py. Prints a table last (the maxima over all runs of a task)
and writes every run to JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

from benchmarks.common import RESULTS

os.environ["JAX_ENABLE_X64"] = "1"  # before jax is imported, as in the parity tests

from benchmarks.physics import gym_parity  # noqa: E402 (after JAX_ENABLE_X64)

COLUMNS = (
    "synced_obs",
    "synced_reward",
    "free_obs",
    "free_reward",
    "nudged_obs",
    "synced_termination_mismatches",
    "free_termination_mismatches",
)


def summarise(task: str, seed: int, run: dict) -> dict:
    return dict(
        task=task,
        seed=seed,
        start=run["kind"],
        steps=run["steps"],
        synced_obs=max(run["synced_obs_err"]),
        synced_reward=max(run["synced_reward_err"]),
        free_obs=max(run["obs_err"]),
        free_reward=max(run["reward_err"]),
        nudged_obs=max(run["nudged_obs_err"]),
        synced_termination_mismatches=run["synced_termination_mismatches"],
        free_termination_mismatches=run["termination_mismatches"],
        terminated_at=run["terminated_at"],
    )


def versions() -> dict:
    from importlib.metadata import version

    return {name: version(name) for name in ("mujoco", "mujoco-mjx", "gymnasium", "jax")}


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--tasks", nargs="+", default=sorted(gym_parity.GYM_IDS), choices=sorted(gym_parity.GYM_IDS)
    )
    parser.add_argument("--seeds", type=int, default=8, help="action seeds per task")
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument(
        "--project-solver", action="store_true", help="give Gymnasium's model the project's solver (Humanoid)"
    )
    parser.add_argument("--out", default=os.path.join(RESULTS, "parity", "sweep.json"))
    args = parser.parse_args()
    if args.seeds < 1 or args.steps < 1:
        parser.error("--seeds and --steps must be at least 1")

    rows, started = [], time.time()
    for task in args.tasks:
        for seed in range(args.seeds):
            report = gym_parity.compare(task, 3, args.steps, seed, args.project_solver)
            rows += [summarise(task, seed, run) for run in report["runs"]]
            print(f"{task} seed {seed} done ({time.time() - started:.0f} s)", file=sys.stderr, flush=True)

    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(
            dict(
                versions=versions(),
                seeds=args.seeds,
                steps=args.steps,
                project_solver=args.project_solver,
                rows=rows,
            ),
            f,
            indent=1,
        )

    print(
        f"{'task':<26} {'runs':>4} "
        + " ".join(f"{c.replace('_termination_mismatches', ' term.'):>13}" for c in COLUMNS)
    )
    for task in args.tasks:
        mine = [row for row in rows if row["task"] == task]
        cells = []
        for column in COLUMNS:
            value = max(row[column] for row in mine)
            cells.append(f"{value:>13d}" if isinstance(value, int) else f"{value:>13.1e}")
        print(f"{task:<26} {len(mine):>4} " + " ".join(cells))
    print(f"versions: {versions()}; written to {args.out}")


if __name__ == "__main__":
    main()
