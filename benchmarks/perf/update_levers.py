"""Which launch-latency levers move the pure SAC update on this device? One process per variant.

    python benchmarks/perf/update_levers.py                        # every variant
    python benchmarks/perf/update_levers.py --variants baseline tf32
    python benchmarks/perf/update_levers.py --shapes 256x1        # batch 256, one seed only (target 2)
    python benchmarks/perf/update_levers.py --quick                # tiny sizes, to check the script on a CPU

XLA reads its flags once per process, so every variant runs in a child process of its own:
  baseline       the caller's settings (JAX_DEFAULT_MATMUL_PRECISION and XLA_FLAGS as they are)
  while-graphs   command buffers that also capture while loops and conditionals, so a whole scan
                 over updates can run as one graph
  tf32           matmuls in TensorFloat-32 instead of the caller's precision
  unroll-4       the scan over updates unrolled 4 times (fewer loop iterations, fusion across updates)
  shared-forward one policy pass over [s; s'] instead of two (SACConfig.shared_actor_forward)
  no-graphs      XLA's command buffers (CUDA graphs) off: what the default ones already save
  cublas         matmuls through cuBLAS instead of XLA's Triton gemm fusions, which split the
                 256-deep contractions in four (split-K) and leave four partial products to sum
  tf32-unroll-4  the two that paid at afaaab0 (H200), together: do they add up?
  no-autotune    XLA's autotuner off (--xla_gpu_autotune_level=0): its share of the compile, and
                 what the kernels it picks are worth
For each: microseconds per update of a scan of `--updates` pure updates (twin Q, tuned alpha, hidden
256 x 256, Ant's sizes) at batch 256 with one seed, and at batch 512 (Brax's SAC setting) with one
seed and with 8 seeds vmapped in one program (issue 5's target 3), and the time to set them up
(initial states, random batches) and compile them. Each shape costs a compile of its own (about
25-45 s on an H200), so `--shapes` picks fewer where a job has little time.
Prints a table last; the JSON under benchmarks/results/ is rewritten after every variant, so a job
stopped at its time limit keeps the variants it finished.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from typing import NamedTuple

from benchmarks import child_rows
from benchmarks.common import RESULTS

COMMAND_BUFFERS = "FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN"


class Variant(NamedTuple):
    env: dict = {}  # environment variables set for its process
    unroll: int = 1  # of the scan over updates
    sac: dict = {}  # SACConfig fields changed from their defaults


# In the order they run: the likeliest to matter first, so that a job cut short still answers them.
VARIANTS = {
    "baseline": Variant(),
    "while-graphs": Variant(
        env={"XLA_FLAGS": f"--xla_gpu_enable_command_buffer={COMMAND_BUFFERS},WHILE,CONDITIONAL"}
    ),
    "shared-forward": Variant(sac={"shared_actor_forward": True}),
    "tf32": Variant(env={"JAX_DEFAULT_MATMUL_PRECISION": "tensorfloat32"}),
    "unroll-4": Variant(unroll=4),
    "no-graphs": Variant(env={"XLA_FLAGS": "--xla_gpu_enable_command_buffer="}),
    "cublas": Variant(env={"XLA_FLAGS": "--xla_gpu_enable_triton_gemm=false"}),
    "tf32-unroll-4": Variant(env={"JAX_DEFAULT_MATMUL_PRECISION": "tensorfloat32"}, unroll=4),
    "no-autotune": Variant(env={"XLA_FLAGS": "--xla_gpu_autotune_level=0"}),
}
# (batch size, seeds) of each measurement
SHAPES = ((256, 1), (512, 1), (512, 8))
ROW_PREFIX = "LEVER_ROW "


def parse_shape(text: str) -> tuple[int, int]:
    """'512x8' -> (512, 8): batch size, seeds."""
    try:
        batch_size, seeds = (int(part) for part in text.split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not BATCHxSEEDS, e.g. 256x1 or 512x8") from None
    if batch_size < 1 or seeds < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: batch size and seeds must be 1 or more")
    return batch_size, seeds


def child_env(overrides: dict) -> dict:
    env = dict(os.environ)
    for name, value in overrides.items():
        if name == "XLA_FLAGS" and env.get("XLA_FLAGS"):
            value = f"{env['XLA_FLAGS']} {value}"  # the variant's flag last, so it wins
        env[name] = value
    return env


def measure(batch_size: int, seeds: int, updates: int, variant: Variant) -> dict:
    """Microseconds per update (of all seeds at once) of a compiled scan over `updates` updates."""
    from benchmarks.common import median_time, scanned_updates
    from sac_jax.config import SACConfig

    start = time.perf_counter()
    config = SACConfig(batch_size=batch_size, **variant.sac)
    compiled, (_, *args) = scanned_updates(config, 27, 8, updates, seeds, variant.unroll)
    setup_s = time.perf_counter() - start
    seconds = median_time(compiled, *args)
    return dict(
        batch_size=batch_size,
        seeds=seeds,
        us_per_update=round(seconds / updates * 1e6, 2),
        setup_and_compile_s=round(setup_s, 2),
    )


def run_child(args) -> None:
    import jax

    for batch_size, seeds in args.shapes:
        row = measure(batch_size, seeds, args.updates, VARIANTS[args.variant])
        row.update(
            device=getattr(jax.devices()[0], "device_kind", jax.devices()[0].platform),
            precision=jax.config.jax_default_matmul_precision,
            xla_flags=os.environ.get("XLA_FLAGS", ""),
        )
        child_rows.emit(ROW_PREFIX, row)


def run_variant(name: str, updates: int, timeout_s: int, shapes) -> tuple[list[dict], str]:
    """The variant's rows, and an error line where its process failed (rows measured before the
    failure are kept)."""
    variant = VARIANTS[name]
    command = [sys.executable, "-m", "benchmarks.perf.update_levers", "--child", "--updates", str(updates)]
    command += ["--variant", name, "--shapes", *(f"{b}x{n}" for b, n in shapes)]
    env = child_rows.package_env(child_env(variant.env))
    rows, error = child_rows.run(command, env, timeout_s, ROW_PREFIX)
    return [dict(variant=name, unroll=variant.unroll, **variant.sac, **row) for row in rows], error


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--variants", nargs="+", choices=list(VARIANTS), default=list(VARIANTS))
    parser.add_argument("--updates", type=int, default=1000, help="updates per timed scan")
    parser.add_argument(
        "--shapes",
        nargs="+",
        type=parse_shape,
        default=list(SHAPES),
        metavar="BATCHxSEEDS",
        help="what to measure for each variant (default: 256x1 512x1 512x8)",
    )
    parser.add_argument("--timeout", type=int, default=240, help="seconds allowed per variant")
    parser.add_argument("--quick", action="store_true", help="tiny sizes, for a CPU check")
    parser.add_argument("--out", default=os.path.join(RESULTS))
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--variant", default="baseline", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        run_child(args)
        return
    updates = 10 if args.quick else args.updates

    from benchmarks.common import commit, write_rows

    rows, errors = [], {}
    for name in args.variants:
        variant_rows, error = run_variant(name, updates, args.timeout, args.shapes)
        rows += variant_rows
        if error:
            errors[name] = error
        print(
            f"{name}: {len(variant_rows)} of {len(args.shapes)} measurements{'; ' + error if error else ''}",
            flush=True,
        )
        # Rewritten after every variant, so a job stopped at its time limit keeps what it measured.
        if rows or name == args.variants[-1]:
            device = rows[0]["device"] if rows else "unknown"
            meta = dict(device=device, commit=commit(), updates=updates, quick=args.quick, errors=errors)
            path = write_rows(args.out, "update_levers", meta, rows, "-quick" if args.quick else "")

    print(f"\nus per update on {device} (commit {meta['commit']}, {updates} updates per scan)")
    print(f"written to {path}")
    header = "".join(f"{f'b{b} x{s}':>12}" for b, s in args.shapes)
    print(f"{'variant':16}{header}{'8 / 1 seeds':>13}{'set-up+compile s':>18}")
    for name in args.variants:
        by_shape = {(r["batch_size"], r["seeds"]): r for r in rows if r["variant"] == name}
        cells = "".join(
            f"{by_shape[shape]['us_per_update']:>12.1f}" if shape in by_shape else f"{'-':>12}"
            for shape in args.shapes
        )
        one, eight = by_shape.get((512, 1)), by_shape.get((512, 8))
        ratio = f"{eight['us_per_update'] / one['us_per_update']:.2f}x" if one and eight else "-"
        setup_s = sum(r["setup_and_compile_s"] for r in by_shape.values())
        print(f"{name:16}{cells}{ratio:>13}{setup_s:>18.1f}{'  ' + errors[name] if name in errors else ''}")


if __name__ == "__main__":
    main()
