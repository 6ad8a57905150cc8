"""Each variant's curve set against the base's, evaluation by evaluation: the figures a verdict on one
of the report's conclusions rests on (`ABLATIONS.md`), computed from the per-variant CSVs that
`report_study.py --collect` writes, so that each can be reproduced by that command.

For a variant whose agents were evaluated at the same env steps as the base's:
  final_seeds        the last evaluation's return of each seed, in seed order
  last3_mean         the mean over seeds of the last three evaluations, averaged
  ahead / of         evaluations after the first (the untrained agents) at which the variant's mean
                     over seeds is above the base's
  ahead_last10       the same over the last ten evaluations
  above_all          evaluations after the first at which every seed is above every seed of the base
  below_all          ... below every seed of the base (with above_all: the seed ranges apart)
  apart_at_end       whether the ranges are apart at the last evaluation
  base_ratio         the base's final mean over the variant's
"""

from __future__ import annotations

import csv
from collections import defaultdict

import numpy as np

LAST = 3  # evaluations averaged for last3_mean
RECENT = 10  # evaluations counted for ahead_last10


def read_seeds(progress_csv: str) -> tuple[list[int], np.ndarray, np.ndarray]:
    """The seeds (sorted), the env steps every seed was evaluated at and the returns (seeds, evals)
    of one variant's CSV."""
    curves: dict[int, dict[int, float]] = defaultdict(dict)
    with open(progress_csv, newline="") as f:
        for row in csv.DictReader(f):
            curves[int(row["seed"])][int(row["env_steps"])] = float(row["eval_return_mean"])
    seeds = sorted(curves)
    steps = sorted(set.intersection(*(set(curves[s]) for s in seeds))) if seeds else []
    returns = np.array([[curves[s][t] for t in steps] for s in seeds]).reshape(len(seeds), len(steps))
    return seeds, np.asarray(steps), returns


def against(base_csv: str, variant_csv: str) -> dict:
    """The variant's figures against the base's (module docstring); ValueError where the two were
    not evaluated at the same env steps."""
    _, base_steps, base = read_seeds(base_csv)
    seeds, steps, returns = read_seeds(variant_csv)
    if not np.array_equal(steps, base_steps):
        raise ValueError(f"{variant_csv} and {base_csv} were not evaluated at the same env steps")
    mean, base_mean = returns.mean(axis=0), base.mean(axis=0)
    ahead = mean[1:] > base_mean[1:]
    above = returns.min(axis=0)[1:] > base.max(axis=0)[1:]
    below = returns.max(axis=0)[1:] < base.min(axis=0)[1:]
    return dict(
        final_seeds={str(s): float(r) for s, r in zip(seeds, returns[:, -1], strict=True)},
        last3_mean=float(mean[-LAST:].mean()),
        ahead=int(ahead.sum()),
        of=int(ahead.size),
        ahead_last10=int(ahead[-RECENT:].sum()),
        above_all=int(above.sum()),
        below_all=int(below.sum()),
        apart_at_end=bool(above[-1] or below[-1]),
        base_ratio=float(base_mean[-1] / mean[-1]),
    )


def markdown_table(base_label: str, base_csv: str, results: dict[str, dict]) -> str:
    """One row for the base (its seeds and last three evaluations) and one per variant, from its
    `against` figures (`results`: label to figures)."""
    seeds, _, base = read_seeds(base_csv)
    header = ", ".join(str(s) for s in seeds)
    lines = [
        f"| variant | final return of seeds {header} | mean of the last {LAST} evaluations | "
        f"ahead of the base in the mean | of the last {RECENT} | seed ranges apart: above / below "
        "the base's | base / variant at the end |",
        "|---|---|---:|---:|---:|---:|---:|",
        f"| {base_label} | {', '.join(f'{r:,.0f}' for r in base[:, -1])} | "
        f"{base.mean(axis=0)[-LAST:].mean():,.0f} | - | - | - | - |",
    ]
    for label, r in results.items():
        finals = ", ".join(f"{v:,.0f}" for v in r["final_seeds"].values())
        lines.append(
            f"| {label} | {finals} | {r['last3_mean']:,.0f} | {r['ahead']} of {r['of']} | "
            f"{r['ahead_last10']} of {min(RECENT, r['of'])} | {r['above_all']} / {r['below_all']}"
            f"{' (apart at the end)' if r['apart_at_end'] else ''} | {r['base_ratio']:.2f}x |"
        )
    return "\n".join(lines)
