"""Learning curves in the report's style: mean over seeds, min-max band, env steps on the x axis."""

from __future__ import annotations

import csv
from collections import defaultdict

import numpy as np

from sac_jax.logger import VARIANT_FIELDS


def read_curve(progress_csv: str, variant: tuple[str, object] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Returns env steps (T,) and per-agent mean eval returns (agents, T) from a progress.csv, the
    agents in the order of its rows; `variant` (field, value) keeps only that variant's agents (a
    run of several variants in one program, whose rows name theirs in a column of that field)."""
    field, value = variant if variant else (None, None)
    by_agent: dict[tuple[str, ...], dict[int, float]] = defaultdict(dict)
    with open(progress_csv, newline="") as f:
        for row in csv.DictReader(f):
            agent = (row["seed"], *(row.get(name, "") for name in VARIANT_FIELDS))
            if field is not None and row[field] != str(value):
                continue
            by_agent[agent][int(row["env_steps"])] = float(row["eval_return_mean"])
    steps = sorted(set.intersection(*(set(v) for v in by_agent.values()))) if by_agent else []
    returns = np.array([[curve[s] for s in steps] for curve in by_agent.values()])
    return np.asarray(steps), returns.reshape(len(by_agent), len(steps))


def plot_curves(runs: list[tuple], out_paths: str | list[str], title: str = "") -> list[dict]:
    """Draws one mean curve with a min-max band per (label, progress.csv) pair, or (label,
    progress.csv, (field, value)) for one variant of a run of several variants, to each of
    `out_paths` (the format follows the extension: .png, .svg, .pdf). Returns the plotted series:
    label, env steps, mean, min and max over seeds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams["svg.fonttype"] = "none"  # text stays text in SVG files
    series = []
    fig, ax = plt.subplots(figsize=(6, 4))
    for label, path, *variant in runs:
        steps, returns = read_curve(path, *variant)
        if returns.size == 0:
            continue
        mean, low, high = returns.mean(axis=0), returns.min(axis=0), returns.max(axis=0)
        ax.plot(steps, mean, label=label)
        ax.fill_between(steps, low, high, alpha=0.25)
        series.append(dict(label=label, steps=steps, mean=mean, min=low, max=high, seeds=len(returns)))
    ax.set_xlabel("environment steps")
    ax.set_ylabel("average evaluation return")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    if series:
        ax.legend()
    fig.tight_layout()
    for out_path in [out_paths] if isinstance(out_paths, str) else out_paths:
        fig.savefig(out_path, dpi=120)
    plt.close(fig)
    return series
