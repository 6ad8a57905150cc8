"""Environment steps/s of the project's MJX tasks at 1,024, 4,096 and 16,384 parallel environments,
with Brax's MJX Ant beside the project's Ant in the same process.

    python benchmarks/perf/env_throughput.py                       # every task, every batch size
    python benchmarks/perf/env_throughput.py --tasks ant brax-ant --batches 1024
    python benchmarks/perf/env_throughput.py --tasks ant --resets ended every   # what a reset costs
    python benchmarks/perf/env_throughput.py --compile-threads 3   # three rows compile at once
    python benchmarks/perf/env_throughput.py --tasks ant --batches 1024 --physics jax warp   # MuJoCo Warp too

Each measurement compiles a `lax.scan` of 100 auto-resetting steps with random actions in [-1, 1]
(rescaled to the control range), runs it once to warm up, then times 3 runs. On a GPU a row's compile
(about a minute for the project's Ant) takes longer than its timing, so `--compile-threads N` compiles
N rows at once and then times them one after another, with nothing compiling beside a timed run
(a row's `compile_and_first_s` then overlaps its group's other compiles; `group_compile_s` is the
group's wall time).
Prints a table last and adds each row, as soon as it is measured, to one JSON file per card under
benchmarks/results/ (a later run of the same task, batch, options, resets and XLA flags replaces
that row).

`--resets ended` (the default) steps the batch as the training loop does, computing resets only in
steps where some episode ended; `every` computes one for every env at every step. Under random
actions the Ants end episodes often (on the CPU, at 128 envs, some episode ended in 63-68% of the
project Ant's steps and 91-97% of Brax's Ant's), so "ended" pays for the resets in those steps too;
HalfCheetah's episodes end only at the time limit, so there "ended" times the step without resets.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Any, NamedTuple

import jax
from mujoco import mjx

import envs
from benchmarks.common import RESULTS
from envs import wrappers

TASKS = [
    "ant",
    "brax-ant",
    "halfcheetah",
    "hopper",
    "walker2d",
    "humanoid",
    "inverted_pendulum",
    "inverted_double_pendulum",
]


def with_options(env, options: dict[str, float]):
    """The project env with MuJoCo solver options changed (e.g. tolerance, iterations, ls_iterations)."""
    if not options:
        return env
    if not hasattr(env, "mj_model"):
        raise SystemExit(f"--option applies to the project's MJX tasks, not {type(env).__name__}")
    if env.physics != "jax":
        raise SystemExit("--option applies to the jax physics; leave it out with --physics warp")
    for name, value in options.items():
        setattr(env.mj_model.opt, name, type(getattr(env.mj_model.opt, name))(value))
    env.sys = mjx.put_model(env.mj_model)
    return env


class Prepared(NamedTuple):
    """One row's programs, lowered (traced) and then compiled ahead of time, so that several rows
    can compile at once."""

    task: str
    batch: int
    steps: int
    options: dict
    resets: str
    physics: str
    reset: Any
    rollout: Any
    compile_s: float


def lower(
    task: str,
    batch: int,
    steps: int = 100,
    options: dict | None = None,
    resets: str = "ended",
    physics: str = "jax",
) -> Prepared:
    """Builds one row's env and traces its programs (in the calling thread: tracing holds the GIL,
    and MuJoCo's model loading is left to one thread). `resets` "ended" steps the batch as the
    training loop does (AutoReset.step_batch: resets computed only in steps where an episode ended),
    "every" with `vmap(step)`, which computes a reset for every env at every step. `physics`: MJX's
    implementation of the project's tasks ("jax" or "warp")."""
    t0 = time.perf_counter()
    base = with_options(envs.make(task, physics=physics), options or {})
    env = wrappers.AutoReset(wrappers.TimeLimit(wrappers.ActionRescale(base), 1000))
    step = env.step_batch if resets == "ended" else jax.vmap(env.step)

    def rollout(state, key):
        def body(state, key):
            action = jax.random.uniform(key, (batch, env.action_size), minval=-1.0, maxval=1.0)
            return step(state, action), None

        state, _ = jax.lax.scan(body, state, jax.random.split(key, steps))
        return state

    keys = jax.random.split(jax.random.PRNGKey(0), batch)
    reset = jax.jit(jax.vmap(env.reset)).lower(keys)
    states = jax.eval_shape(jax.vmap(env.reset), keys)
    traced = jax.jit(rollout).lower(states, jax.random.PRNGKey(1))
    elapsed = time.perf_counter() - t0
    return Prepared(task, batch, steps, options or {}, resets, physics, reset, traced, elapsed)


def compile_row(lowered: Prepared) -> Prepared:
    """Compiles a lowered row (XLA compiles outside the GIL, so threads overlap here)."""
    t0 = time.perf_counter()
    reset, rollout = lowered.reset.compile(), lowered.rollout.compile()
    return lowered._replace(
        reset=reset, rollout=rollout, compile_s=lowered.compile_s + time.perf_counter() - t0
    )


def time_row(prepared: Prepared, repeats: int = 3) -> dict:
    """Runs a prepared row once to warm up, then times `repeats` runs."""
    t0 = time.perf_counter()
    state = prepared.reset(jax.random.split(jax.random.PRNGKey(0), prepared.batch))
    state = prepared.rollout(state, jax.random.PRNGKey(1))
    jax.block_until_ready(state)
    first_s = time.perf_counter() - t0
    times = []
    for i in range(repeats):
        t0 = time.perf_counter()
        state = prepared.rollout(state, jax.random.PRNGKey(2 + i))
        jax.block_until_ready(state)
        times.append(time.perf_counter() - t0)
    median = sorted(times)[len(times) // 2]
    batch, steps = prepared.batch, prepared.steps
    return dict(
        task=prepared.task,
        batch=batch,
        steps=steps,
        compile_and_first_s=round(prepared.compile_s + first_s, 2),
        median_s=round(median, 4),
        env_steps_per_s=round(batch * steps / median, 1),
        options=prepared.options,
        resets=prepared.resets,
        physics=prepared.physics,
        # XLA's flags change the compiled step (e.g. command buffers), so a row is keyed on them too.
        xla_flags=os.environ.get("XLA_FLAGS", ""),
    )


def measure(task: str, batch: int, steps: int = 100, repeats: int = 3, **kwargs) -> dict:
    """One row, compiled and timed."""
    return time_row(compile_row(lower(task, batch, steps, **kwargs)), repeats)


def merge_rows(path: str, device: str, rows: list[dict]) -> list[dict]:
    """Writes `rows` into the card's JSON file, replacing earlier rows of the same task, batch,
    options, way of resetting, physics and XLA flags, so that several invocations (one per variant,
    as on a time-limited machine) add up."""

    def key(row):
        options = json.dumps(row["options"], sort_keys=True)
        # Rows from before the `resets` field were measured with a reset at every step, and rows
        # from before the `physics` field on the jax physics.
        resets, physics = row.get("resets", "every"), row.get("physics", "jax")
        return row["task"], row["batch"], options, resets, physics, row.get("xla_flags", "")

    kept = []
    if os.path.exists(path):
        with open(path) as f:
            kept = json.load(f)["rows"]
    new = {key(row) for row in rows}
    merged = [row for row in kept if key(row) not in new] + rows
    with open(path, "w") as f:
        json.dump(dict(device=device, jax=jax.__version__, rows=merged), f, indent=2)
    return merged


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--tasks", nargs="*", default=TASKS)
    parser.add_argument("--batches", nargs="*", type=int, default=[1024, 4096, 16384])
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument(
        "--option",
        nargs="*",
        default=[],
        metavar="NAME=VALUE",
        help="MuJoCo solver options for the project's tasks, e.g. tolerance=1e-6 iterations=10",
    )
    parser.add_argument(
        "--resets",
        nargs="*",
        choices=["ended", "every"],
        default=["ended"],
        help="ended: resets only in steps where an episode ended, as the training loop steps; "
        "every: a reset computed for every env at every step (jax.vmap of AutoReset.step)",
    )
    parser.add_argument(
        "--physics",
        nargs="*",
        choices=envs.PHYSICS,
        default=["jax"],
        help="MJX's implementation of the project's tasks (warp: pip install -e '.[warp]')",
    )
    parser.add_argument(
        "--compile-threads",
        type=int,
        default=1,
        help="rows compiled at once (XLA compiles outside the GIL); each group is timed after it compiled",
    )
    parser.add_argument("--out", default=os.path.join(RESULTS))
    args = parser.parse_args()
    for flag, value in (("--compile-threads", args.compile_threads), ("--steps", args.steps)):
        if value < 1:
            parser.error(f"{flag} is {value}; give 1 or more")
    if not args.batches or min(args.batches) < 1:
        parser.error(f"--batches {' '.join(map(str, args.batches))}: give one or more positive sizes")
    for physics in args.physics:
        for task in args.tasks:
            try:
                envs.check_name(task)
                envs.check_physics(task, physics)
            except envs.UnknownEnvError as e:
                parser.error(str(e))
    malformed = [item for item in args.option if "=" not in item]
    if malformed:
        parser.error(f"--option {malformed[0]!r} is not NAME=VALUE, e.g. iterations=10")
    options = dict(item.split("=", 1) for item in args.option)
    device = getattr(jax.devices()[0], "device_kind", jax.devices()[0].platform)
    os.makedirs(args.out, exist_ok=True)
    path = os.path.join(args.out, f"env_throughput-{device.replace(' ', '_')}.json")
    plan = [(t, b, r, p) for t in args.tasks for b in args.batches for r in args.resets for p in args.physics]
    rows = []
    with ThreadPoolExecutor(args.compile_threads) as pool:
        # Rows compile in groups of --compile-threads at once; a group's rows are timed one by one
        # once all of them have compiled, so no compile runs beside a timed run.
        for first in range(0, len(plan), args.compile_threads):
            group = plan[first : first + args.compile_threads]
            t0 = time.perf_counter()
            lowered = [lower(task, batch, args.steps, options, *how) for task, batch, *how in group]
            compiled = list(pool.map(compile_row, lowered))
            group_s = time.perf_counter() - t0
            for prepared in compiled:
                rows.append(
                    dict(time_row(prepared), compile_group=len(group), group_compile_s=round(group_s, 2))
                )
                print(json.dumps(rows[-1]), flush=True)
                # Saved row by row: a run stopped at a time limit keeps what it measured.
                merged = merge_rows(path, device, rows[-1:])
    print(f"\nenv steps/s on {device} (jax {jax.__version__}); {len(merged)} rows in {path}, this run's:")
    print(
        f"{'task':26} {'physics':>7} {'options':28} {'resets':>7} {'batch':>7} {'env steps/s':>14} "
        f"{'compile s':>10}"
    )
    for row in rows:
        rate, compile_s = row["env_steps_per_s"], row["compile_and_first_s"]
        opts = ",".join(f"{k}={v}" for k, v in row["options"].items()) or "-"
        opts += " +XLA_FLAGS" if row["xla_flags"] else ""
        print(
            f"{row['task']:26} {row['physics']:>7} {opts:28} {row['resets']:>7} {row['batch']:>7} "
            f"{rate:>14,.0f} {compile_s:>10}"
        )


if __name__ == "__main__":
    main()
