"""What the constraint solver's iteration limits cost and buy in the project's MJX tasks.

    python benchmarks/physics/solver_options.py --task ant
    python benchmarks/physics/solver_options.py --task ant --variants 10,10 4,8 1,4 --envs 1024

Gymnasium's XML files keep MuJoCo's limits of 100 Newton iterations and 50 line-search steps; the
project's tasks cap them (`envs/mjx_env.py`). MuJoCo C stops both loops once converged, but MJX runs
the line search as a scan of exactly `ls_iterations` steps inside every Newton iteration, and under
`vmap` the Newton `while_loop` runs until the slowest environment has converged, so the limits set
the cost of a batched step. For each variant (the XML's limits first) this measures, from the same
set of states visited by random actions under the XML's limits:
  * the time of one batched env step (frame skip included) at `--envs` environments;
  * the error of one env step against the XML's limits: max |qpos| and |qvel| differences, and
    the qvel difference relative to the qvel norm (median and max over states).
A first row gives the float32 floor: the XML's limits from the same states with qpos and qvel
moved by one float32 rounding (relative 2^-24, random signs), the size of error float32 itself makes.
Prints a table last and writes JSON to benchmarks/results/.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

import envs
from benchmarks.common import RESULTS, commit, device_name
from benchmarks.perf.env_throughput import with_options
from envs.mjx_env import MjxEnv, load_gymnasium_model


def xml_limits(task: str) -> tuple[int, int]:
    """(iterations, ls_iterations) of the task's XML file, before the project's limits."""
    opt = load_gymnasium_model(envs.make(task).xml_file).opt
    return int(opt.iterations), int(opt.ls_iterations)


def make_env(task: str, iterations: int, ls_iterations: int):
    return with_options(envs.make(task), dict(iterations=iterations, ls_iterations=ls_iterations))


def visited_states(env, envs_: int, steps: int, every: int, key):
    """Pipeline states every `every` steps of a random-action rollout of `envs_` environments."""

    @jax.jit
    def rollout(key):
        state = jax.vmap(env.reset)(jax.random.split(key, envs_))

        def body(state, k):
            low, high = env.action_low, env.action_high
            action = jax.random.uniform(k, (envs_, env.action_size), minval=low, maxval=high)
            state = jax.vmap(env.step)(state, action)
            return state, state.pipeline_state

        _, trajectory = jax.lax.scan(body, state, jax.random.split(key, steps))

        def flatten(x):  # (times, envs, ...) -> (times * envs, ...); MJX keeps some zero-size arrays
            x = x[every - 1 :: every]
            return x.reshape(x.shape[0] * x.shape[1], *x.shape[2:])

        return jax.tree.map(flatten, trajectory)

    return rollout(key)


def one_step(env, data, action):
    return jax.jit(jax.vmap(env.simulate))(data, action)


def step_seconds(env, batch: int, repeats: int = 5) -> float:
    state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), batch))
    action = jnp.zeros((batch, env.action_size))
    step = jax.jit(jax.vmap(env.step))
    jax.block_until_ready(step(state, action))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(step(state, action))
        times.append(time.perf_counter() - t0)
    return sorted(times)[len(times) // 2]


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--task", default="ant")
    parser.add_argument(
        "--variants",
        nargs="*",
        default=[f"{MjxEnv.max_solver_iterations},{MjxEnv.max_ls_iterations}", "4,8", "1,4"],
        help="iterations,ls_iterations pairs (default: the project's limits, then two lower ones)",
    )
    parser.add_argument("--envs", type=int, default=64, help="batch of the timed step")
    parser.add_argument("--states", type=int, default=16, help="rollouts whose states are compared")
    parser.add_argument("--steps", type=int, default=60, help="length of those rollouts")
    parser.add_argument("--out", default=os.path.join(RESULTS))
    args = parser.parse_args()

    xml = xml_limits(args.task)
    reference = make_env(args.task, *xml)
    data = visited_states(reference, args.states, args.steps, 10, jax.random.PRNGKey(0))
    n = data.qpos.shape[0]
    action = jax.random.uniform(
        jax.random.PRNGKey(1),
        (n, reference.action_size),
        minval=reference.action_low,
        maxval=reference.action_high,
    )
    expected = one_step(reference, data, action)

    def errors(got) -> dict:
        dqvel = np.abs(np.asarray(got.qvel - expected.qvel))
        norm = np.maximum(np.linalg.norm(np.asarray(expected.qvel), axis=-1), 1e-6)
        relative = np.linalg.norm(dqvel, axis=-1) / norm
        return dict(
            max_qpos_error=float(np.abs(np.asarray(got.qpos - expected.qpos)).max()),
            max_qvel_error=float(dqvel.max()),
            median_relative_qvel_error=float(np.median(relative)),
            max_relative_qvel_error=float(relative.max()),
        )

    def rounded(x, key):  # x moved by one float32 rounding, with a random sign per entry
        return x * (1 + jnp.sign(jax.random.normal(key, x.shape)) * 2.0**-24)

    k1, k2 = jax.random.split(jax.random.PRNGKey(2))
    perturbed = data.replace(qpos=rounded(data.qpos, k1), qvel=rounded(data.qvel, k2))
    rows = [dict(variant="float32 floor", step_ms=None, **errors(one_step(reference, perturbed, action)))]
    print(json.dumps(rows[-1]), flush=True)
    for variant in [f"{xml[0]},{xml[1]}", *args.variants]:
        iterations, ls_iterations = map(int, variant.split(","))
        env = make_env(args.task, iterations, ls_iterations)
        rows.append(
            dict(
                variant=f"iterations {iterations}, line search {ls_iterations}",
                step_ms=round(step_seconds(env, args.envs) * 1e3, 3),
                **errors(one_step(env, data, action)),
            )
        )
        print(json.dumps(rows[-1]), flush=True)
    meta = dict(
        task=args.task, device=device_name(), commit=commit(), jax=jax.__version__, envs=args.envs, states=n
    )
    os.makedirs(args.out, exist_ok=True)
    path = os.path.join(args.out, f"solver_options-{args.task}-{meta['device'].replace(' ', '_')}.json")
    with open(path, "w") as f:
        json.dump(dict(meta=meta, rows=rows), f, indent=2)
    print(
        f"\n{args.task}: one env step from {n} visited states on {meta['device']} (commit {meta['commit']})"
    )
    print(
        f"{'variant':30} {f'step ms ({args.envs} envs)':>18} {'max dqpos':>10} {'max dqvel':>10} "
        f"{'rel dqvel median / max':>24}"
    )
    for r in rows:
        ms = "-" if r["step_ms"] is None else f"{r['step_ms']:.2f}"
        print(
            f"{r['variant']:30} {ms:>18} {r['max_qpos_error']:>10.2e} {r['max_qvel_error']:>10.2e} "
            f"{r['median_relative_qvel_error']:>11.2e} / {r['max_relative_qvel_error']:.2e}"
        )


if __name__ == "__main__":
    main()
