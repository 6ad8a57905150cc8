"""How fast could one SAC update be on this device? Its measured time next to two floors.

    python benchmarks/perf/update_floor.py                  # batch 256, hidden 256x256, Ant's sizes
    python benchmarks/perf/update_floor.py --quick          # small sizes, to check the script on a CPU

For the pure update (twin Q, tuned alpha) this reports:
  * measured: updates/s of `lax.scan` over 1,000 updates (median of 5 calls), for each variant
    (the default per-leaf optimiser and `--flatten-optimizer`);
  * FLOPs per update from XLA's cost analysis of the compiled update, and the compute floor
    FLOPs / the device's measured float32 matmul rate (a large square matmul at the precision the
    process runs with, JAX_DEFAULT_MATMUL_PRECISION);
  * kernels per update: the instructions of the compiled scan body that launch work on the device
    (fusions, library calls, copies; not parameters, tuples, bitcasts or constants), and the launch
    floor: kernels x the measured cost of a near-empty dependent kernel, plus what one iteration of
    a while loop adds (both measured here; a small matmul kernel's cost is printed beside them).
Prints a table last and writes JSON to benchmarks/results/.
"""

from __future__ import annotations

import argparse
import dataclasses
import gzip
import os
import re

import jax
import jax.numpy as jnp

from benchmarks.common import RESULTS, commit, device_name, median_time, scanned_updates, write_rows
from sac_jax.config import SACConfig

# HLO instructions that do not launch a kernel of their own.
FREE_OPCODES = {
    "parameter",
    "constant",
    "tuple",
    "get-tuple-element",
    "bitcast",
    "after-all",
    "partition-id",
    "replica-id",
}
INSTRUCTION = re.compile(r"^\s*(?:ROOT\s+)?[%\w.\-]+\s*=\s*[^=]*?\s([a-z][a-z0-9\-]*)\(")


def computations(hlo_text: str) -> dict[str, list[str]]:
    """Optimised HLO text split into its computations: name -> instruction lines; the entry
    computation is also under the key "ENTRY"."""
    out: dict[str, list[str]] = {}
    name = None
    for line in hlo_text.splitlines():
        header = re.match(r"^(ENTRY\s+)?%?([\w.\-]+)\s.*\{\s*$", line)
        if header and not line.startswith(" "):
            name = header.group(2)
            out[name] = []
            if header.group(1):
                out["ENTRY"] = out[name]
        elif name is not None and line.startswith(" "):
            out[name].append(line)
    return out


def launched_ops(lines: list[str]) -> dict[str, int]:
    counts: dict[str, int] = {}
    for line in lines:
        match = INSTRUCTION.match(line)
        if match and match.group(1) not in FREE_OPCODES:
            counts[match.group(1)] = counts.get(match.group(1), 0) + 1
    return counts


def while_body_ops(hlo_text: str) -> dict[str, int]:
    """Kernel-launching instructions of the body of the largest while loop (the scan over updates)."""
    comps = computations(hlo_text)
    bodies = set(re.findall(r"body=%?([\w.\-]+)", hlo_text))
    if not bodies:
        raise RuntimeError("no while loop in the compiled scan")
    return max((launched_ops(comps[b]) for b in bodies if b in comps), key=lambda c: sum(c.values()))


def measure_update(
    config: SACConfig, obs_size: int, action_size: int, updates: int, hlo_path: str | None = None
) -> dict:
    compiled, (agent, state, batches, key) = scanned_updates(config, obs_size, action_size, updates)
    hlo = compiled.as_text()
    if hlo_path:  # the optimised program, to see offline which kernels the device runs
        with gzip.open(hlo_path, "wt") as f:
            f.write(hlo)
    body = while_body_ops(hlo)
    single = jax.jit(agent.update).lower(state, jax.tree.map(lambda x: x[0], batches), key).compile()
    cost = single.cost_analysis()
    cost = cost[0] if isinstance(cost, list) else cost
    seconds = median_time(compiled, state, batches, key)
    return dict(
        flatten_optimizer=config.flatten_optimizer,
        batch_size=config.batch_size,
        hidden=list(config.hidden_sizes),
        updates_per_s=round(updates / seconds, 1),
        us_per_update=round(seconds / updates * 1e6, 2),
        flops_per_update=float(cost.get("flops", float("nan"))),
        kernels_per_update=sum(body.values()),
        kernels_by_opcode=dict(sorted(body.items(), key=lambda kv: -kv[1])),
    )


def matmul_rate(n: int) -> float:
    """float32 FLOP/s of an n x n matmul at the process's default precision."""
    a = jax.random.normal(jax.random.PRNGKey(1), (n, n))
    b = jax.random.normal(jax.random.PRNGKey(2), (n, n))
    seconds = median_time(jax.jit(lambda a, b: a @ b), a, b)
    return 2 * n**3 / seconds


def per_kernel_seconds(step, x, chain: int) -> tuple[float, int]:
    """Seconds per launched kernel of one program chaining `step` `chain` times, and its kernel
    count (from its HLO). Each step must depend on the last so that nothing runs concurrently."""

    def chained(x):
        for _ in range(chain):
            x = step(x)
        return x

    compiled = jax.jit(chained).lower(x).compile()
    kernels = sum(launched_ops(computations(compiled.as_text())["ENTRY"]).values())
    return median_time(compiled, x) / kernels, kernels


# The near-empty kernel's operand. Over 8 x 128 floats one step took 3.3 us on an H200 (commit
# a2aa9bf), twice the update's average kernel (1.7 us), so it was not the launch alone; the sum over
# 32 floats leaves less beside the launch.
NEAR_EMPTY_SHAPE = (32,)


def near_empty_step(x):
    """One kernel that does almost nothing: the sum is needed whole before the next step can start,
    so XLA cannot fuse a step into the next."""
    return x + jnp.sum(x) * 1e-6


def loop_iteration_seconds(iterations: int) -> float:
    """Seconds per iteration of a `fori_loop` whose body is one near-empty kernel: that kernel plus
    what the loop itself costs per iteration (on XLA:GPU, possibly a read of the condition by the host).
    XLA may unroll a loop this small, and then the figure is close to the kernel's alone."""
    run = jax.jit(lambda x: jax.lax.fori_loop(0, iterations, lambda _, x: near_empty_step(x), x))
    return median_time(run, jnp.ones(NEAR_EMPTY_SHAPE)) / iterations


def launch_costs(chain: int) -> dict:
    """What launching costs on this device, in microseconds: a near-empty kernel, a small float32
    matmul kernel (8 x 256 x 256 at the process's precision), and a loop iteration around one
    near-empty kernel."""
    empty_s, empty_kernels = per_kernel_seconds(near_empty_step, jnp.ones(NEAR_EMPTY_SHAPE), chain)
    w = jax.random.normal(jax.random.PRNGKey(3), (256, 256)) / 256
    matmul_s, _ = per_kernel_seconds(lambda x: jnp.tanh(x @ w), jnp.ones((8, 256)), chain)
    iteration_s = loop_iteration_seconds(10 * chain)
    return dict(
        empty_kernel_us=round(empty_s * 1e6, 3),
        empty_chain_kernels=empty_kernels,
        small_matmul_kernel_us=round(matmul_s * 1e6, 3),
        loop_iteration_us=round(iteration_s * 1e6, 3),
    )


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--hidden", type=int, nargs="+", default=[256, 256])
    parser.add_argument("--updates", type=int, default=1000)
    parser.add_argument("--quick", action="store_true", help="small sizes, for a CPU check")
    parser.add_argument("--hlo", help="also write the default variant's optimised HLO here (gzipped text)")
    parser.add_argument("--out", default=os.path.join(RESULTS))
    args = parser.parse_args()
    obs_size, action_size = 27, 8  # Ant's
    matmul_n, chain = (512, 20) if args.quick else (8192, 200)
    updates = 20 if args.quick else args.updates

    base = SACConfig(hidden_sizes=tuple(args.hidden), batch_size=args.batch_size)
    rows = [
        measure_update(
            dataclasses.replace(base, flatten_optimizer=flat),
            obs_size,
            action_size,
            updates,
            hlo_path=None if flat else args.hlo,
        )
        for flat in (False, True)
    ]
    rate = matmul_rate(matmul_n)
    launch = launch_costs(chain)
    loop_overhead_us = max(0.0, launch["loop_iteration_us"] - launch["empty_kernel_us"])
    for row in rows:
        row["compute_floor_us"] = round(row["flops_per_update"] / rate * 1e6, 3)
        # Every kernel launched back to back at the cost of an empty one, plus one loop iteration.
        row["launch_floor_us"] = round(
            row["kernels_per_update"] * launch["empty_kernel_us"] + loop_overhead_us, 2
        )
    meta = dict(
        device=device_name(),
        commit=commit(),
        jax=jax.__version__,
        matmul_precision=jax.config.jax_default_matmul_precision,
        matmul_tflops=round(rate / 1e12, 2),
        **launch,
        xla_flags=os.environ.get("XLA_FLAGS", ""),
        quick=args.quick,
    )
    path = write_rows(args.out, "update_floor", meta, rows, "-quick" if args.quick else "")

    print(
        f"\nupdate floor on {meta['device']} (commit {meta['commit']}, jax {meta['jax']}, precision "
        f"{meta['matmul_precision']}): matmul {meta['matmul_tflops']} TFLOP/s; one near-empty kernel "
        f"{meta['empty_kernel_us']} us, one small matmul kernel {meta['small_matmul_kernel_us']} us, "
        f"one loop iteration {meta['loop_iteration_us']} us; written to {path}"
    )
    print(
        f"{'optimiser':10} {'updates/s':>10} {'us/update':>10} {'GFLOP':>7} {'compute floor us':>17} "
        f"{'kernels':>8} {'launch floor us':>16}"
    )
    for row in rows:
        print(
            f"{'flat' if row['flatten_optimizer'] else 'per-leaf':10} {row['updates_per_s']:>10,.0f} "
            f"{row['us_per_update']:>10.1f} {row['flops_per_update'] / 1e9:>7.3f} "
            f"{row['compute_floor_us']:>17.2f} {row['kernels_per_update']:>8} {row['launch_floor_us']:>16.1f}"
        )


if __name__ == "__main__":
    main()
