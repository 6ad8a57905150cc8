"""What MuJoCo's constraint-solver options cost and buy in the project's MJX tasks.

    python benchmarks/solver_options.py --task ant
    python benchmarks/solver_options.py --task ant --variants 100,50 10,10 4,8 1,4 --envs 1024

MJX runs the Newton solver in a `while_loop` (at most `iterations`) whose line search is a scan of
exactly `ls_iterations` steps; under `vmap` the loop runs until every environment has converged.
Gymnasium's XML files keep MuJoCo's defaults (100 and 50, tolerance 1e-8), which float32 rarely
meets, so a batched step can pay for every iteration. For each variant this measures, from the same
set of states visited by random actions under the XML's own options:
  * the time of one batched env step (frame skip included) at `--envs` environments;
  * the error of one env step against the XML's options: max |qpos| and |qvel| differences, and
    the qvel difference relative to the qvel norm (median and max over states).
Prints a table last and writes JSON to benchmarks/results/.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import envs  # noqa: E402
from throughput import commit, device_name  # noqa: E402


def make_env(task: str, iterations: int | None = None, ls_iterations: int | None = None):
    env = envs.make(task)
    if iterations is not None:
        env.mj_model.opt.iterations = iterations
        env.mj_model.opt.ls_iterations = ls_iterations
        env.sys = mjx.put_model(env.mj_model)
    return env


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
        "--variants", nargs="*", default=["10,10", "4,8", "1,4"], help="iterations,ls_iterations pairs"
    )
    parser.add_argument("--envs", type=int, default=64, help="batch of the timed step")
    parser.add_argument("--states", type=int, default=16, help="rollouts whose states are compared")
    parser.add_argument("--steps", type=int, default=60, help="length of those rollouts")
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results"))
    args = parser.parse_args()

    reference = make_env(args.task)
    default = f"{reference.mj_model.opt.iterations},{reference.mj_model.opt.ls_iterations}"
    data = visited_states(reference, args.states, args.steps, 10, jax.random.PRNGKey(0))
    n = data.qpos.shape[0]
    action = jax.random.uniform(
        jax.random.PRNGKey(1), (n, reference.action_size), minval=reference.action_low, maxval=reference.action_high
    )
    expected = one_step(reference, data, action)
    rows = []
    for variant in [default, *[v for v in args.variants if v != default]]:
        iterations, ls_iterations = map(int, variant.split(","))
        env = make_env(args.task, iterations, ls_iterations)
        got = one_step(env, data, action)
        dqvel = np.abs(np.asarray(got.qvel - expected.qvel))
        relative = np.linalg.norm(dqvel, axis=-1) / np.maximum(np.linalg.norm(np.asarray(expected.qvel), axis=-1), 1e-6)
        rows.append(
            dict(
                iterations=iterations,
                ls_iterations=ls_iterations,
                step_ms=round(step_seconds(env, args.envs) * 1e3, 3),
                max_qpos_error=float(np.abs(np.asarray(got.qpos - expected.qpos)).max()),
                max_qvel_error=float(dqvel.max()),
                median_relative_qvel_error=float(np.median(relative)),
                max_relative_qvel_error=float(relative.max()),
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
    print(f"\n{args.task}: one env step from {n} visited states on {meta['device']} (commit {meta['commit']})")
    print(f"{'iterations':>10} {'ls':>4} {f'step ms ({args.envs} envs)':>18} {'max dqpos':>10} {'max dqvel':>10} {'rel dqvel median / max':>24}")
    for r in rows:
        print(
            f"{r['iterations']:>10} {r['ls_iterations']:>4} {r['step_ms']:>18.2f} {r['max_qpos_error']:>10.2e} "
            f"{r['max_qvel_error']:>10.2e} {r['median_relative_qvel_error']:>11.2e} / {r['max_relative_qvel_error']:.2e}"
        )


if __name__ == "__main__":
    main()
