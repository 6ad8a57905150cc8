"""Compare runs: `python -m sac_jax.tools.plot RUN_DIR... [--label NAME ...] [--output curves]`.

Draws each run's deterministic evaluation return against env steps (or, with `--x wall_time`,
against the run's wall time, set-up and compile included) in the report's style (mean over seeds,
min-max band), with `--target` as a dashed line if given, and writes OUTPUT.png and OUTPUT.svg.
Existing files are kept unless `--overwrite` is given.
"""

from __future__ import annotations

import math
import os

from sac_jax.cli import Parser, check_output_file, fail
from sac_jax.errors import ConfigError
from sac_jax.run.plotting import X_AXES, CurveError, plot_curves, read_curve


def _parser() -> Parser:
    parser = Parser(prog="python -m sac_jax.tools.plot", description=__doc__)
    parser.add_argument("run_dirs", nargs="+")
    parser.add_argument("--label", nargs="+", help="one legend label per run (default: directory names)")
    parser.add_argument("--output", default="curves", help="path without extension")
    parser.add_argument("--title", default="")
    parser.add_argument("--x", choices=list(X_AXES), default="env_steps", help="what the x axis shows")
    parser.add_argument("--target", type=float, help="a return to draw as a dashed line")
    parser.add_argument("--overwrite", action="store_true")
    return parser


def _curve(run_dir: str) -> str:
    """The progress.csv of a run that has at least one evaluation row."""
    progress = os.path.join(run_dir, "progress.csv")
    if not os.path.isfile(progress):
        raise ConfigError(f"{run_dir} has no progress.csv; pass the directory of a run")
    steps, _ = read_curve(progress)
    if not steps.size:
        raise ConfigError(f"{progress} has no evaluation rows yet; plot the run after its first evaluation")
    return progress


def main(argv: list[str] | None = None) -> None:
    args = _parser().parse_or_fail(argv)
    try:
        if args.target is not None and not math.isfinite(args.target):
            raise ConfigError(f"--target {args.target} is not a return; pass a finite number, e.g. 5000")
        labels = args.label or [os.path.basename(os.path.normpath(d)) for d in args.run_dirs]
        if len(labels) != len(args.run_dirs):
            raise ConfigError(
                f"--label got {len(labels)} names for {len(args.run_dirs)} runs; give one per run"
            )
        outputs = [f"{args.output}.png", f"{args.output}.svg"]
        check_output_file("--output", outputs[0])
        existing = [p for p in outputs if os.path.exists(p)]
        if existing and not args.overwrite:
            raise ConfigError(f"{existing[0]} already exists; pass --overwrite or another --output")
        runs = [(label, _curve(run_dir)) for label, run_dir in zip(labels, args.run_dirs, strict=True)]
        series = plot_curves(runs, outputs, title=args.title, x=args.x, target=args.target)
    except (ConfigError, CurveError) as e:
        fail(str(e))
    except OSError as e:
        written = e.filename or "the figure"
        fail(f"--output {args.output}: cannot write {written} ({e.strerror}); choose another path")
    for s in series:
        final, at = s["mean"][-1], s["steps"][-1]
        where = f"{at:,} steps" if args.x == "env_steps" else f"{at:,.1f} s"
        print(f"{s['label']}: {s['seeds']} seed(s), final return {final:.1f} at {where}")
    print(f"wrote {' and '.join(outputs)}")


if __name__ == "__main__":
    main()
