"""Does a run's memory grow after its first chunk? Reads the run's system.csv (one row per
evaluation row: device bytes in use, device peak, host RSS) and prints it as a Markdown table, then
the change of each quantity from the first row after the first chunk to the last row, and from the
first row measured after the first checkpoint (when the run directory's config.json says where it
was) to the last row.

    python benchmarks/memory/soak_memory.py runs/soak             # a run directory
    python benchmarks/memory/soak_memory.py runs/soak/system.csv  # or the file itself

A fused run logs a row when an evaluation is over, some chunks after the env step the row is
labelled with; `wall_time` is when it was measured. The first row measures the process before the
first chunk's compile and evaluation have settled, so growth is counted from the second row on.
A row is measured before its own chunk's checkpoint is written, so the first checkpoint's one-off
allocation (the first device-to-host copy of the carry) shows in the row after it.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys

from sac_jax.config import checkpoint_chunks

QUANTITIES = (
    ("device_bytes_in_use", "device in use"),
    ("device_peak_bytes", "device peak"),
    ("host_rss_bytes", "host RSS"),
)


def read_rows(path: str) -> list[dict]:
    """system.csv's rows, numbers parsed; a blank (a CPU has no device statistics) stays None."""
    if os.path.isdir(path):
        path = os.path.join(path, "system.csv")
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    return [{name: float(value) if value else None for name, value in row.items()} for row in rows]


def growth(rows: list[dict], name: str, start: int = 1) -> tuple[float, float] | None:
    """(last - first, max - min) of one quantity over rows[start:]; None if unmeasured."""
    values = [row[name] for row in rows[start:] if row[name] is not None]
    if not values:
        return None
    return values[-1] - values[0], max(values) - min(values)


def first_row_after_the_first_checkpoint(rows: list[dict], config: dict) -> int | None:
    """The index of the first row measured after the first checkpoint was written, from the run's
    config: rows[0] follows the warm-up and rows[k] the k-th chunk (a run without fused
    evaluation), and a checkpoint follows every checkpoint_chunks-th chunk, the rule
    sac_jax/run/driver.py follows. None where that cannot be told: a fused run, or too few rows."""
    if config.get("fused_eval") or len(rows) < 3:
        return None
    chunk_env_steps = rows[2]["env_steps"] - rows[1]["env_steps"]
    if chunk_env_steps <= 0:
        return None
    every = checkpoint_chunks(config["checkpoint_every"], chunk_env_steps)
    return every + 1 if every + 1 < len(rows) else None


def summarize(rows: list[dict], start: int, title: str) -> None:
    span = f"from {rows[start]['env_steps']:,.0f} to {rows[-1]['env_steps']:,.0f} env steps"
    print(f"\n{title} ({span}, {rows[-1]['wall_time'] - rows[start]['wall_time']:,.1f} s):")
    for name, label in QUANTITIES:
        change = growth(rows, name, start)
        if change is None:
            print(f"  {label:14} not measured")
        else:
            print(
                f"  {label:14} last - first {change[0] / 1e6:+,.2f} MB, max - min {change[1] / 1e6:,.2f} MB"
            )


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("run", help="a run directory, or its system.csv")
    args = parser.parse_args()
    try:
        rows = read_rows(args.run)
    except OSError as e:
        sys.exit(f"error: cannot read {e.filename}: {e.strerror}; pass a run directory that has a system.csv")
    if len(rows) < 2:
        sys.exit(f"error: {args.run} has {len(rows)} row(s); growth needs at least two")

    def mb(value: float | None) -> str:
        return "-" if value is None else f"{value / 1e6:,.1f}"

    print("| env steps | measured at | " + " | ".join(f"{label} (MB)" for _, label in QUANTITIES) + " |")
    print("|---:|---:|" + "---:|" * len(QUANTITIES))
    for row in rows:
        cells = " | ".join(mb(row[name]) for name, _ in QUANTITIES)
        print(f"| {row['env_steps']:,.0f} | {row['wall_time']:,.1f} s | {cells} |")
    summarize(rows, 1, "after the first row")
    run_dir = args.run if os.path.isdir(args.run) else os.path.dirname(args.run)
    config_json = os.path.join(run_dir, "config.json")
    if os.path.exists(config_json):
        with open(config_json) as f:
            start = first_row_after_the_first_checkpoint(rows, json.load(f))
        if start is not None:
            summarize(rows, start, "after the first checkpoint")


if __name__ == "__main__":
    main()
