"""Compare runs: `python -m sac_jax.plot RUN_DIR... [--label NAME ...] [--output curves]`.

Draws each run's deterministic evaluation return against env steps in the report's style (mean over
seeds, min-max band) and writes OUTPUT.png and OUTPUT.svg. Existing files are kept unless
`--overwrite` is given.
"""

from __future__ import annotations

import argparse
import os
import sys

from sac_jax.plotting import plot_curves
from sac_jax.validation import ConfigError


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m sac_jax.plot", description=__doc__)
    parser.add_argument("run_dirs", nargs="+")
    parser.add_argument("--label", nargs="+", help="one legend label per run (default: directory names)")
    parser.add_argument("--output", default="curves", help="path without extension")
    parser.add_argument("--title", default="")
    parser.add_argument("--overwrite", action="store_true")
    args = parser.parse_args(argv)
    try:
        labels = args.label or [os.path.basename(os.path.normpath(d)) for d in args.run_dirs]
        if len(labels) != len(args.run_dirs):
            raise ConfigError(
                f"--label got {len(labels)} names for {len(args.run_dirs)} runs; give one per run"
            )
        runs = []
        for label, run_dir in zip(labels, args.run_dirs, strict=True):
            progress = os.path.join(run_dir, "progress.csv")
            if not os.path.isfile(progress):
                raise ConfigError(f"{run_dir} has no progress.csv; pass the directory of a run")
            runs.append((label, progress))
        outputs = [f"{args.output}.png", f"{args.output}.svg"]
        existing = [p for p in outputs if os.path.exists(p)]
        if existing and not args.overwrite:
            raise ConfigError(f"{existing[0]} already exists; pass --overwrite or another --output")
        series = plot_curves(runs, outputs, title=args.title)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
    for s in series:
        final, steps = s["mean"][-1], s["steps"][-1]
        print(f"{s['label']}: {s['seeds']} seed(s), final return {final:.1f} at {steps:,} steps")
    print(f"wrote {' and '.join(outputs)}")


if __name__ == "__main__":
    main()
