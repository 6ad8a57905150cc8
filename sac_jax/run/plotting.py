"""Learning curves in the report's style: mean over seeds, min-max band, env steps (or the run's
wall time) on the x axis."""

from __future__ import annotations

import csv
from collections import defaultdict

import numpy as np

from sac_jax.run.logger import VARIANT_FIELDS


class CurveError(ValueError):
    """A progress.csv that cannot be read as one; the message is one line naming the file."""


# The columns a curve is drawn from.
_CURVE_FIELDS = ("env_steps", "seed", "eval_return_mean")

# What a curve's x axis may show, and its label.
X_AXES = {
    "env_steps": "environment steps",
    "wall_time": "wall time, s (set-up and compile included)",
}


def read_curve(
    progress_csv: str, variant: tuple[str, object] | None = None, x: str = "env_steps"
) -> tuple[np.ndarray, np.ndarray]:
    """Returns the x values (T,) and per-agent mean eval returns (agents, T) from a progress.csv, at
    the evaluations every agent has written (a last row only some have written yet is left out),
    the agents in the order of their rows. `x` is "env_steps", or "wall_time": the run's wall time
    at each of those evaluations (its first row's; the agents of one program share it). `variant`
    (field, value) keeps only that variant's agents (a run of several variants in one program,
    whose rows name theirs in a column of that field). An empty file has no rows; a damaged one
    raises CurveError."""
    if x not in X_AXES:
        raise ValueError(f"x must be one of {', '.join(X_AXES)}, got {x!r}")
    field, value = variant if variant else (None, None)
    more_fields = (() if field is None else (field,)) + (() if x == "env_steps" else (x,))
    by_agent: dict[tuple[str, ...], dict[int, float]] = defaultdict(dict)
    x_at: dict[int, float] = {}
    for row in _curve_rows(progress_csv, more_fields):
        agent = (row["seed"], *(row.get(name, "") for name in VARIANT_FIELDS))
        if field is not None and row[field] != str(value):
            continue
        by_agent[agent][row["env_steps"]] = row["eval_return_mean"]
        x_at.setdefault(row["env_steps"], row[x])
    steps = sorted(set.intersection(*(set(v) for v in by_agent.values()))) if by_agent else []
    returns = np.array([[curve[s] for s in steps] for curve in by_agent.values()])
    return np.asarray([x_at[s] for s in steps]), returns.reshape(len(by_agent), len(steps))


def _curve_rows(path: str, more_fields: tuple[str, ...]) -> list[dict]:
    """progress.csv's rows with env_steps as int and eval_return_mean (and wall_time, if asked for)
    as float; CurveError for a file that is unreadable, lacks a column or holds a row cut short or
    not a number."""
    try:
        with open(path, newline="") as f:
            lines = list(csv.reader(f))
    except OSError as e:
        raise CurveError(f"{path} cannot be read ({e.strerror})") from None
    except (UnicodeDecodeError, csv.Error):
        raise CurveError(f"{path} is not a CSV file of a run; restore it from a backup") from None
    if not lines:
        return []
    header, rows = lines[0], []
    missing = [name for name in (*_CURVE_FIELDS, *more_fields) if name not in header]
    if missing:
        raise CurveError(f"{path} has no {missing[0]} column; it is not a sac-jax progress.csv")
    for number, values in enumerate(lines[1:], start=2):
        if len(values) != len(header):
            raise CurveError(
                f"{path} line {number} has {len(values)} of {len(header)} fields (cut short?); "
                "delete that line or restore the file"
            )
        row = dict(zip(header, values, strict=True))
        numbers = ("env_steps", "eval_return_mean", *(f for f in more_fields if f == "wall_time"))
        try:
            row.update({name: (int if name == "env_steps" else float)(row[name]) for name in numbers})
        except ValueError:
            shown = " or ".join(f"{name} {row[name]!r}" for name in numbers)
            raise CurveError(
                f"{path} line {number}: {shown} is not a number; delete that line or restore the file"
            ) from None
        rows.append(row)
    return rows


def plot_curves(
    runs: list[tuple],
    out_paths: str | list[str],
    title: str = "",
    x: str = "env_steps",
    target: float | None = None,
) -> list[dict]:
    """Draws one mean curve with a min-max band per (label, progress.csv) pair, or (label,
    progress.csv, (field, value)) for one variant of a run of several variants, to each of
    `out_paths` (the format follows the extension: .png, .svg, .pdf), against `x` (X_AXES), with
    `target` as a dashed line if given. Returns the plotted series: label, x values (`steps`),
    mean, min and max over seeds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams["svg.fonttype"] = "none"  # text stays text in SVG files
    series = []
    fig, ax = plt.subplots(figsize=(6, 4))
    for label, path, *variant in runs:
        steps, returns = read_curve(path, *variant, x=x)
        if returns.size == 0:
            continue
        mean, low, high = returns.mean(axis=0), returns.min(axis=0), returns.max(axis=0)
        ax.plot(steps, mean, label=label)
        ax.fill_between(steps, low, high, alpha=0.25)
        series.append(dict(label=label, steps=steps, mean=mean, min=low, max=high, seeds=len(returns)))
    if target is not None:
        ax.axhline(target, color="grey", linestyle="--", linewidth=1, label=f"target {target:,.0f}")
    ax.set_xlabel(X_AXES[x])
    ax.set_ylabel("average evaluation return")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    if series or target is not None:
        ax.legend()
    fig.tight_layout()
    for out_path in [out_paths] if isinstance(out_paths, str) else out_paths:
        fig.savefig(out_path, dpi=120)
    plt.close(fig)
    return series
