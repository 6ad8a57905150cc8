"""The report's analyses (its sections 4 and 5), rerun with this library.

    python benchmarks/ablations.py --study hidden_size --env ant
    python benchmarks/ablations.py --study buffer_size --env halfcheetah --steps 1000000 --seeds 3
    python benchmarks/ablations.py --study optimizer --env pendulum --steps 3000 --seeds 2   # CPU check

Studies and their variants (the report's, plus the buffer sampling it points to):
  hidden_size   64, 128, 256 units in both hidden layers
  buffer_size   1e4, 1e5, 1e6 transitions
  optimizer     Adam, AMSGrad
  activation    ReLU, SELU (with the SNN paper's LeCun-normal initialisation)
  time_feature  off, on
  sampling      uniform, emphasise recent experience (ERE), prioritised experience replay (PER)

Every variant starts from `--base` (default `report`: the report's own algorithm and schedule, one
env and one update per step; `classic` is today's twin-Q SAC at the same schedule) with the study's
field changed; flags after `--` override further fields as in train.py. The seeds of a variant
train together in one compiled program (vmap); variants run one after another, since each changes
the networks' shapes or functions. Writes, under benchmarks/results/ablations/<env>-<study>/: one run
directory per variant (config.json, progress.csv with a row per evaluation and seed), the figure in
the report's form (<env>-<study>.png/.svg: mean over seeds, min-max band), and summary.json plus a
markdown table of final returns and wall times. Prints the table last.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shutil
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from rich.console import Console  # noqa: E402

from sac_jax import presets, run  # noqa: E402
from sac_jax.config import TrainConfig  # noqa: E402
from sac_jax.plotting import plot_curves, read_curve  # noqa: E402

# study -> [(label, {field: value} on TrainConfig, {field: value} on SACConfig)]
STUDIES: dict[str, list[tuple[str, dict, dict]]] = {
    "hidden_size": [(f"SAC-{h}", {}, dict(hidden_sizes=(h, h))) for h in (256, 128, 64)],
    "buffer_size": [(f"buffer {n:.0e}", dict(buffer_size=n), {}) for n in (1_000_000, 100_000, 10_000)],
    "optimizer": [("Adam", {}, dict(optimizer="adam")), ("AMSGrad", {}, dict(optimizer="amsgrad"))],
    "activation": [
        ("ReLU", {}, dict(activation="relu")),
        ("SELU (LeCun-normal init)", {}, dict(activation="selu", init="flax")),
    ],
    "time_feature": [
        ("no time feature", dict(time_feature=False), {}),
        ("time feature", dict(time_feature=True), {}),
    ],
    "sampling": [
        ("uniform", dict(replay_sampling="uniform"), {}),
        ("ERE", dict(replay_sampling="ere"), {}),
        ("PER", dict(replay_sampling="per"), {}),
    ],
}


def variant_config(base: TrainConfig, train_fields: dict, sac_fields: dict, **overrides) -> TrainConfig:
    config = dataclasses.replace(base, **train_fields, **overrides)
    return dataclasses.replace(config, sac=dataclasses.replace(config.sac, **sac_fields))


def summarise(label: str, run_dir: str, wall_s: float) -> dict:
    steps, returns = read_curve(os.path.join(run_dir, "progress.csv"))  # returns (seeds, evals)
    final = returns[:, -1]
    return dict(
        label=label,
        env_steps=int(steps[-1]),
        final_mean=float(final.mean()),
        final_min=float(final.min()),
        final_max=float(final.max()),
        best_mean=float(returns.mean(axis=0).max()),
        seeds=int(returns.shape[0]),
        wall_s=round(wall_s, 1),
    )


def markdown_table(rows: list[dict]) -> str:
    lines = [
        "| variant | env steps | final return mean (min, max) | best mean | seeds | wall time |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['label']} | {r['env_steps']:,} | {r['final_mean']:,.0f} ({r['final_min']:,.0f}, "
            f"{r['final_max']:,.0f}) | {r['best_mean']:,.0f} | {r['seeds']} | {r['wall_s'] / 60:.1f} min |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--study", required=True, choices=sorted(STUDIES))
    parser.add_argument("--env", default="ant")
    parser.add_argument("--base", default="report", help="setting preset the variants start from")
    parser.add_argument("--steps", type=int, default=1_000_000, help="env steps per seed")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--eval-every", type=int, default=None, help="default: the base preset's")
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results", "ablations"))
    args, extra = parser.parse_known_args()
    extra = [a for a in extra if a != "--"]

    base = presets.named(args.base, args.env)
    if extra:
        import tyro

        base = tyro.cli(TrainConfig, default=base, args=extra, config=(tyro.conf.OmitArgPrefixes,))
    study_dir = os.path.join(args.out, f"{args.env}-{args.study}")
    if os.path.exists(study_dir):
        sys.exit(f"error: {study_dir} exists; move it away or pass --out")
    os.makedirs(study_dir)
    common = dict(
        total_steps=args.steps,
        num_seeds=args.seeds,
        checkpoint_every=10**12,
        keep_checkpoints=1,
        learning_starts=min(base.learning_starts, args.steps),
        **({"eval_every": args.eval_every} if args.eval_every else {}),
    )
    rows, curves = [], []
    for index, (label, train_fields, sac_fields) in enumerate(STUDIES[args.study]):
        run_dir = os.path.join(study_dir, f"variant{index}")
        config = variant_config(base, train_fields, sac_fields, output_dir=run_dir, **common)
        started = time.perf_counter()
        run.start(config, console=Console(stderr=True))
        shutil.rmtree(os.path.join(run_dir, "checkpoints"), ignore_errors=True)  # large, not a result
        rows.append(summarise(label, run_dir, time.perf_counter() - started))
        curves.append((label, os.path.join(run_dir, "progress.csv")))
        print(json.dumps(rows[-1]), flush=True)

    figure = os.path.join(study_dir, f"{args.env}-{args.study}")
    plot_curves(
        curves, [figure + ".png", figure + ".svg"], title=f"{args.env}: {args.study.replace('_', ' ')}"
    )
    import jax

    device = getattr(jax.devices()[0], "device_kind", jax.devices()[0].platform)
    summary = dict(study=args.study, env=args.env, base=args.base, device=device, steps=args.steps, rows=rows)
    with open(os.path.join(study_dir, "summary.json"), "w") as f:
        json.dump(summary, f, indent=2)
    table = markdown_table(rows)
    with open(os.path.join(study_dir, "summary.md"), "w") as f:
        f.write(f"{args.env}, {args.study}, base `{args.base}`, {args.seeds} seeds, on {device}\n\n{table}\n")
    ranking = sorted(rows, key=lambda r: -r["final_mean"])
    print(f"\n{args.env} / {args.study} on {device} ({args.seeds} seeds, {args.steps:,} steps each)")
    print(table)
    print(f"best final mean: {ranking[0]['label']} ({np.round(ranking[0]['final_mean'], 1)})")
    print(f"written to {study_dir}")


if __name__ == "__main__":
    main()
