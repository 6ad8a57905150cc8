"""Weak and strong scaling of the full training loop over the devices of one host (data mode).

    python benchmarks/perf/scaling.py                             # Ant, 1, 2, 4, 8 devices (those visible)
    python benchmarks/perf/scaling.py --modes weak --counts 1 8   # fewer compiles, for a short job
    XLA_FLAGS=--xla_force_host_platform_device_count=4 python benchmarks/perf/scaling.py --quick --counts 1 4

Every row trains the loop of `train.py` data-parallel (`--device-mode data`): each device steps its
share of the envs into its own replay shard and samples its share of every update's batch, and the
gradients are averaged across devices, so one update is one update of the global batch.
  weak    the work per device is fixed: Brax's published SAC setting per device (128 envs, batch
          512, 64 updates per batched env step, 1,048,576 replay rows), so N devices step 128 N envs
          with a global batch of 512 N. Ideal: every count takes the same time per chunk.
  strong  the global work is fixed: the weak setting of the largest count (or of --strong-of M),
          split over 1 .. N devices. Ideal: N devices take 1/N of one device's time per chunk. Its
          row at that count is the weak row of the count (the same program), measured once when
          both modes run.
For both, efficiency = env steps/s on N devices / (N x env steps/s on one device of the same mode).
The chunks after the first are timed, so compile time is excluded; it is reported on its own.
Prints a table last and writes JSON to benchmarks/results/ after every row, so a job stopped at its
time limit keeps the rows it finished; the card's interconnect (`nvidia-smi topo -m`) goes with them.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import subprocess

import jax

import envs
from benchmarks.common import RESULTS, commit, device_name, write_rows
from benchmarks.perf.throughput import BRAX_SETTING, ours_config, time_chunks
from sac_jax.cli import fail
from sac_jax.config import TrainConfig
from sac_jax.loop.trainer import make_trainer
from sac_jax.validation import ConfigError, validate

# Per device, for the weak mode; the strong mode multiplies it by the largest count.
PER_DEVICE = dict(BRAX_SETTING, chunk_steps=200)
QUICK_PER_DEVICE = dict(
    BRAX_SETTING,
    num_envs=4,
    batch_size=16,
    grad_updates_per_step=2,
    max_replay_size=2_000,
    min_replay_size=64,
    chunk_steps=5,
)
SCALED = ("num_envs", "batch_size", "max_replay_size", "min_replay_size")  # the per-device sizes


def scaled(setting: dict, factor: int) -> dict:
    return {k: v * factor if k in SCALED else v for k, v in setting.items()}


def row_config(env: str, setting: dict, devices: int) -> TrainConfig:
    config = ours_config(env, setting)
    return dataclasses.replace(config, devices=devices, device_mode="data")


def measure(env_name: str, config: TrainConfig, chunks: int) -> dict:
    """Env steps/s and updates/s of `chunks` training chunks after a first one that compiles."""
    trainer = make_trainer(config, envs.make(env_name))
    warmup_s, elapsed = time_chunks(trainer, 1, chunks)
    batched_steps = chunks * trainer.schedule.chunk_steps
    return dict(
        warmup_and_compile_s=round(warmup_s, 2),
        chunk_s=round(elapsed / chunks, 4),
        env_steps_per_s=round(batched_steps * config.num_envs / elapsed, 1),
        updates_per_s=round(batched_steps * config.updates_per_step / elapsed, 1),
    )


def with_efficiency(rows: list[dict]) -> list[dict]:
    """Adds each row's efficiency against the one-device row of its mode (None without one)."""
    ones = {r["mode"]: r["env_steps_per_s"] for r in rows if r["devices"] == 1}
    for r in rows:
        one = ones.get(r["mode"])
        r["efficiency"] = round(r["env_steps_per_s"] / (r["devices"] * one), 4) if one else None
    return rows


def interconnect() -> str:
    try:
        return subprocess.check_output(["nvidia-smi", "topo", "-m"], text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return "unavailable (no nvidia-smi)"


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--env", default="ant")
    parser.add_argument("--modes", nargs="+", choices=("weak", "strong"), default=["weak", "strong"])
    parser.add_argument(
        "--counts", type=int, nargs="+", help="device counts (default: 1, 2, 4, 8 of those visible)"
    )
    parser.add_argument(
        "--strong-of",
        type=int,
        help="strong mode: the global setting of this many devices (default: the largest count)",
    )
    parser.add_argument("--chunks", type=int, default=3, help="timed chunks per row")
    parser.add_argument("--chunk-steps", type=int, help="batched env steps per chunk (default 200)")
    parser.add_argument("--quick", action="store_true", help="tiny sizes on the pendulum, for a CPU check")
    parser.add_argument("--out", default=os.path.join(RESULTS))
    args = parser.parse_args()

    visible = jax.device_count()
    counts = sorted(set(args.counts or [n for n in (1, 2, 4, 8) if n <= visible]))
    if counts[0] < 1:
        fail(f"--counts {counts[0]} is not a device count; pass counts of at least 1")
    if counts[-1] > visible:
        fail(f"--counts {counts[-1]} exceeds the {visible} device(s) JAX sees; pass at most {visible}")
    if args.chunks < 1:
        fail(f"--chunks {args.chunks} times nothing; pass at least 1")
    per_device = dict(QUICK_PER_DEVICE if args.quick else PER_DEVICE)
    if args.chunk_steps is not None:
        if args.chunk_steps < 1:
            fail(f"--chunk-steps {args.chunk_steps} is not a chunk; pass at least 1")
        per_device["chunk_steps"] = args.chunk_steps
    env = "pendulum" if args.quick else args.env
    largest = counts[-1]
    strong_of = largest if args.strong_of is None else args.strong_of
    if strong_of < 1:
        fail(f"--strong-of {strong_of} is not a device count; pass at least 1")

    plan = []  # (mode, devices, setting)
    for mode in args.modes:
        for n in counts:
            if mode == "strong" and n == strong_of and "weak" in args.modes:
                continue  # the weak row of that count: the same program
            setting = scaled(per_device, n if mode == "weak" else strong_of)
            plan.append((mode, n, setting))
    for mode, n, setting in plan:  # every row's config checked before the first compile
        try:
            validate(row_config(env, setting, n))
        except ConfigError as e:
            fail(f"{mode} scaling on {n} device(s): {e}")

    meta = dict(
        device=device_name(),
        commit=commit(),
        jax=jax.__version__,
        env=env,
        devices_visible=visible,
        per_device=per_device,
        interconnect=interconnect(),
        quick=args.quick,
    )
    rows: list[dict] = []
    path = None
    for mode, n, setting in plan:
        config = row_config(env, setting, n)
        result = measure(env, config, args.chunks)
        rows.append(
            dict(
                mode=mode,
                devices=n,
                num_envs=config.num_envs,
                batch_size=config.sac.batch_size,
                buffer_size=config.buffer_size,
                updates_per_step=config.updates_per_step,
                **result,
            )
        )
        if mode == "weak" and n == strong_of and "strong" in args.modes:
            rows.append(dict(rows[-1], mode="strong", same_program_as="weak"))
        rows.sort(key=lambda r: (args.modes.index(r["mode"]), r["devices"]))
        path = write_rows(args.out, "scaling", meta, with_efficiency(rows), "-quick" if args.quick else "")
        print(result | dict(mode=mode, devices=n), flush=True)

    print(
        f"\nscaling of the training loop on {meta['device']}, up to {largest} device(s) "
        f"({env}, commit {meta['commit']})"
    )
    print(
        f"{'mode':6} {'devices':>7} {'envs':>6} {'batch':>6} {'env steps/s':>12} {'updates/s':>10} "
        f"{'chunk s':>8} {'efficiency':>10} {'compile s':>9}"
    )
    for r in rows:
        eff = f"{r['efficiency']:.2f}" if r["efficiency"] is not None else "-"
        print(
            f"{r['mode']:6} {r['devices']:>7} {r['num_envs']:>6} {r['batch_size']:>6} "
            f"{r['env_steps_per_s']:>12,.0f} {r['updates_per_s']:>10,.0f} {r['chunk_s']:>8.3f} "
            f"{eff:>10} {r['warmup_and_compile_s']:>9.1f}"
        )
    print(f"written to {path}")


if __name__ == "__main__":
    main()
