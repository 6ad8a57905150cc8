"""Throughput of the training loop and of the pure update, side by side with Brax's SAC.

    python benchmarks/perf/throughput.py                # Brax's published SAC setting applied to Ant
    python benchmarks/perf/throughput.py --quick        # tiny sizes, to check the script on a CPU

Measures, in one process on one device:
  * ours: env steps/s and updates/s of the compiled loop (chunks after the first, so compile time is
    excluded; the compile and warm-up time is reported on its own);
  * brax: `brax.training.agents.sac` at the same setting, as Brax measures itself: its own
    `training/sps` (each epoch's env steps over that epoch's training time, evaluation excluded),
    averaged over the epochs after the first (which compiles); beside it, labelled, the rate between
    its second and last progress callbacks, which includes its evaluations;
  * update: updates/s of the pure update alone (batch 256, hidden 256x256, twin Q, tuned alpha),
    scanned 1,000 times per call.
Prints a table last and writes JSON to benchmarks/results/.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import jax

import envs
from benchmarks.common import RESULTS, commit, device_name, write_rows
from sac_jax.cli import whole_number
from sac_jax.config import MatmulPrecision, SACConfig, TrainConfig, choices
from sac_jax.core.agent import make_agent
from sac_jax.core.replay import random_transitions
from sac_jax.loop.trainer import make_trainer, seed_keys

# Brax's published SAC hopper setting (its training notebook), applied to Ant.
BRAX_SETTING = dict(
    num_envs=128,
    batch_size=512,
    grad_updates_per_step=64,
    max_replay_size=1_048_576,
    min_replay_size=8192,
    reward_scaling=30.0,
    discounting=0.997,
    learning_rate=6e-4,
)


def ours_config(
    env: str, setting: dict, num_seeds: int = 1, matmul_precision: str | None = None
) -> TrainConfig:
    return TrainConfig(
        env=env,
        num_seeds=num_seeds,
        num_envs=setting["num_envs"],
        updates_per_step=setting["grad_updates_per_step"],
        buffer_size=setting["max_replay_size"],
        learning_starts=setting["min_replay_size"],
        start_steps=setting["min_replay_size"],
        eval_every=setting["num_envs"] * setting["chunk_steps"],
        total_steps=10**9,
        sac=SACConfig(
            batch_size=setting["batch_size"],
            discount=setting["discounting"],
            actor_lr=setting["learning_rate"],
            critic_lr=setting["learning_rate"],
            alpha_lr=setting["learning_rate"],
            reward_scale=setting["reward_scaling"],
            normalize_observations=True,
            matmul_precision=matmul_precision,
        ),
    )


def time_chunks(trainer, num_seeds: int, chunks: int) -> tuple[float, float]:
    """Seconds of the set-up with the first training chunk (which compiles it), and of `chunks`
    training chunks after it."""
    start = time.perf_counter()
    carry = trainer.prefill(trainer.init(seed_keys(0, num_seeds)))
    carry, _ = trainer.train_chunk(carry)
    jax.block_until_ready(carry)
    warmup_s = time.perf_counter() - start
    t0 = time.perf_counter()
    for _ in range(chunks):
        carry, metrics = trainer.train_chunk(carry)
    jax.block_until_ready((carry, metrics))
    return warmup_s, time.perf_counter() - t0


def bench_ours(
    env_name: str,
    setting: dict,
    chunks: int,
    num_seeds: int = 1,
    check_finite: bool = True,
    matmul_precision: str | None = None,
) -> dict:
    config = ours_config(env_name, setting, num_seeds, matmul_precision)
    trainer = make_trainer(config, envs.make(env_name), check_finite=check_finite)
    warmup_s, elapsed = time_chunks(trainer, num_seeds, chunks)
    env_steps = chunks * trainer.schedule.chunk_steps * config.num_envs
    return dict(
        impl="ours",
        env=env_name,
        num_seeds=num_seeds,
        guard=check_finite,
        matmul_precision=matmul_precision or "default",
        warmup_and_compile_s=round(warmup_s, 2),
        env_steps=env_steps,
        train_s=round(elapsed, 3),
        env_steps_per_s=round(env_steps / elapsed, 1),
        updates_per_s=round(env_steps / config.num_envs * config.updates_per_step / elapsed, 1),
    )


def bench_update(batch_size: int = 256, hidden=(256, 256), updates: int = 1000, repeats: int = 5) -> dict:
    obs_size, action_size = 27, 8  # Ant's sizes
    agent = make_agent(SACConfig(hidden_sizes=hidden, batch_size=batch_size), obs_size, action_size)
    key = jax.random.PRNGKey(0)
    batches = random_transitions(key, (updates, batch_size), obs_size, action_size)

    @jax.jit
    def many(state, batches, key):
        return jax.lax.scan(
            lambda s, xs: agent.update(s, *xs), state, (batches, jax.random.split(key, updates))
        )

    state = agent.init(key)
    state, _ = many(state, batches, key)
    jax.block_until_ready(state)
    times = []
    for i in range(repeats):
        t0 = time.perf_counter()
        state, metrics = many(state, batches, jax.random.PRNGKey(i))
        jax.block_until_ready((state, metrics))
        times.append(time.perf_counter() - t0)
    best = sorted(times)[len(times) // 2]
    return dict(
        impl="update",
        batch_size=batch_size,
        hidden=list(hidden),
        updates=updates,
        median_s=round(best, 4),
        updates_per_s=round(updates / best, 1),
    )


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--env", default="brax-ant")
    parser.add_argument("--quick", action="store_true", help="tiny sizes, for a CPU check")
    parser.add_argument("--chunks", type=int, default=4, help="timed chunks of our loop")
    parser.add_argument("--chunk-steps", type=int, default=200, help="batched env steps per chunk")
    parser.add_argument("--brax-steps", type=whole_number, default=400_000, help="env steps of the Brax run")
    parser.add_argument("--skip-brax", action="store_true")
    parser.add_argument("--brax-evals", type=int, default=6, help="Brax's num_evals: epochs + 1")
    parser.add_argument(
        "--precisions",
        nargs="*",
        default=[],
        choices=choices(MatmulPrecision),
        help="also time our loop with the networks' matmuls at these precisions (e.g. tensorfloat32)",
    )
    parser.add_argument(
        "--seeds",
        type=int,
        nargs="*",
        default=[],
        help="also time these seed counts, at JAX's precision and at each of --precisions",
    )
    parser.add_argument(
        "--guard-env",
        help="also time the loop on this env with and without the divergence guard (e.g. pendulum)",
    )
    parser.add_argument("--out", default=os.path.join(RESULTS))
    args = parser.parse_args()
    # Refused before anything compiles: the first row alone takes minutes on a GPU.
    for flag in ("chunks", "chunk_steps", "brax_steps", "brax_evals"):
        if getattr(args, flag) < 1:
            parser.error(f"--{flag.replace('_', '-')} is {getattr(args, flag)}; give 1 or more")
    if any(n < 1 for n in args.seeds):
        parser.error(f"--seeds {' '.join(map(str, args.seeds))}: every seed count is 1 or more")
    for name in filter(None, (args.env, args.guard_env)):
        try:
            envs.check_name(name)
        except envs.UnknownEnvError as e:
            parser.error(str(e))

    setting = dict(BRAX_SETTING, chunk_steps=args.chunk_steps)
    update_kwargs = {}
    if args.quick:
        setting.update(
            num_envs=8,
            batch_size=64,
            grad_updates_per_step=2,
            max_replay_size=20_000,
            min_replay_size=256,
            chunk_steps=10,
        )
        args.brax_steps, args.chunks = 4_000, 2
        update_kwargs = dict(updates=20, repeats=2)
    rows = [bench_ours(args.env, setting, args.chunks)]
    print(json.dumps(rows[-1]), flush=True)
    for precision in args.precisions:
        rows.append(bench_ours(args.env, setting, args.chunks, matmul_precision=precision))
        print(json.dumps(rows[-1]), flush=True)
    # Seed counts at each precision too: issue 5's target 3 (8 seeds within 1.5x one seed's time)
    # is asked of the fast preset, whose networks are TF32.
    for num_seeds in args.seeds:
        for precision in (None, *args.precisions):
            rows.append(bench_ours(args.env, setting, args.chunks, num_seeds, matmul_precision=precision))
            print(json.dumps(rows[-1]), flush=True)
    if args.guard_env:
        for check_finite in (True, False):
            rows.append(bench_ours(args.guard_env, setting, args.chunks, check_finite=check_finite))
            print(json.dumps(rows[-1]), flush=True)
    if not args.skip_brax:
        from benchmarks.perf.brax_baseline import run_brax_sac

        brax_env = args.env.removeprefix("brax-")
        brax_args = {k: v for k, v in setting.items() if k != "chunk_steps"}
        result = run_brax_sac(brax_env, num_timesteps=args.brax_steps, num_evals=args.brax_evals, **brax_args)
        rows.append(dict(impl="brax", **result))
        print(json.dumps(rows[-1]), flush=True)
    rows.append(bench_update(**update_kwargs))
    print(json.dumps(rows[-1]), flush=True)

    meta = dict(
        device=device_name(),
        commit=commit(),
        jax=jax.__version__,
        python=platform.python_version(),
        # What "default" in the matmuls column means: every run in the process, Brax's included.
        default_matmul_precision=jax.config.jax_default_matmul_precision or "jax's default",
        setting={k: v for k, v in setting.items()},
        quick=args.quick,
    )
    path = write_rows(args.out, "throughput", meta, rows, "-quick" if args.quick else "")

    print(f"\nthroughput on {meta['device']} (commit {meta['commit']}, jax {meta['jax']}); written to {path}")
    print(f"matmuls 'default': {meta['default_matmul_precision']}, Brax's networks too")
    print(
        f"{'impl':8} {'env':10} {'guard':>5} {'matmuls':>14} {'seeds':>5} {'env steps/s':>12} "
        f"{'updates/s':>11} {'warm-up+compile s':>18}"
    )
    for row in rows:
        warmup = row.get("warmup_and_compile_s", row.get("first_eval_s")) or 0
        guard = {True: "on", False: "off"}.get(row.get("guard"), "")
        # Brax's row shows its own training/sps, the figure it reports for itself.
        rate = row.get("training_sps") if row["impl"] == "brax" else row.get("env_steps_per_s")
        updates = row.get("updates_per_s") or 0
        if row["impl"] == "brax" and rate:
            updates = rate / row["num_envs"] * row["grad_updates_per_step"]
        print(
            f"{row['impl']:8} {row.get('env', ''):10} {guard:>5} {row.get('matmul_precision', ''):>14} "
            f"{row.get('num_seeds', 1):>5} {rate or 0:>12,.0f} {updates:>11,.0f} {warmup:>18.1f}"
        )
    brax = next((r for r in rows if r["impl"] == "brax"), None)
    if brax:
        ours = rows[0]["env_steps_per_s"]
        if brax.get("training_sps"):
            epochs = ", ".join(f"{v:,.0f}" for v in brax["training_sps_epochs"])
            print(f"brax training/sps per epoch (the first compiles): {epochs}")
            print(f"ours / brax training/sps: {ours / brax['training_sps']:.2f}x")
        if brax.get("env_steps_per_s"):
            print(
                f"ours / brax between callbacks (its evaluations included): "
                f"{ours / brax['env_steps_per_s']:.2f}x"
            )


if __name__ == "__main__":
    main()
