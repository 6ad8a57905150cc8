"""Environment steps/s of the project's MJX tasks at 1,024, 4,096 and 16,384 parallel environments,
with Brax's MJX Ant beside the project's Ant in the same process.

    python benchmarks/env_throughput.py                       # every task, every batch size
    python benchmarks/env_throughput.py --tasks ant brax-ant --batches 1024
    python benchmarks/env_throughput.py --tasks ant --resets ended every   # what a reset costs

Each measurement compiles a `lax.scan` of 100 auto-resetting steps with random actions in [-1, 1]
(rescaled to the control range), runs it once to warm up, then times 3 runs. Prints a table last and
adds each row, as soon as it is measured, to one JSON file per card under benchmarks/results/ (a later
run of the same task, batch, options, resets and XLA flags replaces that row).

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
import sys
import time

import jax
from mujoco import mjx

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import envs  # noqa: E402
from envs import wrappers  # noqa: E402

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
    for name, value in options.items():
        setattr(env.mj_model.opt, name, type(getattr(env.mj_model.opt, name))(value))
    env.sys = mjx.put_model(env.mj_model)
    return env


def measure(
    task: str,
    batch: int,
    steps: int = 100,
    repeats: int = 3,
    options: dict | None = None,
    resets: str = "ended",
) -> dict:
    """One row: `resets` "ended" steps the batch as the training loop does (AutoReset.step_batch:
    resets computed only in steps where an episode ended), "every" with `vmap(step)`, which
    computes a reset for every env at every step."""
    base = with_options(envs.make(task), options or {})
    env = wrappers.AutoReset(wrappers.TimeLimit(wrappers.ActionRescale(base), 1000))
    step = env.step_batch if resets == "ended" else jax.vmap(env.step)

    @jax.jit
    def rollout(state, key):
        def body(state, key):
            action = jax.random.uniform(key, (batch, env.action_size), minval=-1.0, maxval=1.0)
            return step(state, action), None

        state, _ = jax.lax.scan(body, state, jax.random.split(key, steps))
        return state

    t0 = time.perf_counter()
    state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), batch))
    state = rollout(state, jax.random.PRNGKey(1))
    jax.block_until_ready(state)
    compile_s = time.perf_counter() - t0
    times = []
    for i in range(repeats):
        t0 = time.perf_counter()
        state = rollout(state, jax.random.PRNGKey(2 + i))
        jax.block_until_ready(state)
        times.append(time.perf_counter() - t0)
    median = sorted(times)[len(times) // 2]
    return dict(
        task=task,
        batch=batch,
        steps=steps,
        compile_and_first_s=round(compile_s, 2),
        median_s=round(median, 4),
        env_steps_per_s=round(batch * steps / median, 1),
        options=options or {},
        resets=resets,
        # XLA's flags change the compiled step (e.g. command buffers), so a row is keyed on them too.
        xla_flags=os.environ.get("XLA_FLAGS", ""),
    )


def merge_rows(path: str, device: str, rows: list[dict]) -> list[dict]:
    """Writes `rows` into the card's JSON file, replacing earlier rows of the same task, batch,
    options, way of resetting and XLA flags, so that several invocations (one per variant, as on a
    time-limited machine) add up."""

    def key(row):
        options = json.dumps(row["options"], sort_keys=True)
        # Rows from before the `resets` field were measured with a reset at every step.
        return row["task"], row["batch"], options, row.get("resets", "every"), row.get("xla_flags", "")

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
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results"))
    args = parser.parse_args()
    options = dict(item.split("=", 1) for item in args.option)
    device = getattr(jax.devices()[0], "device_kind", jax.devices()[0].platform)
    os.makedirs(args.out, exist_ok=True)
    path = os.path.join(args.out, f"env_throughput-{device.replace(' ', '_')}.json")
    rows = []
    for task in args.tasks:
        for batch in args.batches:
            for resets in args.resets:
                rows.append(measure(task, batch, args.steps, options=options, resets=resets))
                print(json.dumps(rows[-1]), flush=True)
                # Saved row by row: a run stopped at a time limit keeps what it measured.
                merged = merge_rows(path, device, rows[-1:])
    print(f"\nenv steps/s on {device} (jax {jax.__version__}); {len(merged)} rows in {path}, this run's:")
    print(f"{'task':26} {'options':28} {'resets':>7} {'batch':>7} {'env steps/s':>14} {'compile s':>10}")
    for row in rows:
        rate, compile_s = row["env_steps_per_s"], row["compile_and_first_s"]
        opts = ",".join(f"{k}={v}" for k, v in row["options"].items()) or "-"
        opts += " +XLA_FLAGS" if row["xla_flags"] else ""
        print(
            f"{row['task']:26} {opts:28} {row['resets']:>7} {row['batch']:>7} {rate:>14,.0f} {compile_s:>10}"
        )


if __name__ == "__main__":
    main()
