"""Where does a run's host memory go when it writes checkpoints? One process per variant.

    python benchmarks/memory/checkpoint_memory.py              # a soak-sized carry (a 512 MB replay buffer)
    python benchmarks/memory/checkpoint_memory.py --quick      # tiny sizes, to check the script on a CPU

Each variant puts a carry of the soak's size on the default device (a replay buffer of `--rows`
Ant transitions, 64 float32 each, and an agent of 100 leaves of 256 x 256) and writes `--saves`
checkpoints of it with the library's CheckpointStore, reading the process's resident set size
(RSS) before the first and after every save. Before each save after the first the carry is
replaced by a new one on the device (a donated step, as a training chunk does), since JAX keeps an
array's host copy once it has made one: saving the same arrays again copies nothing.
  library     what train.py does: malloc arenas capped at 2, then malloc_trim after every save
  no-trim     the arenas capped, no malloc_trim (train.py before the trim)
  gc-trim     the library's, with a full garbage collection before each malloc_trim: host copies
              held only by objects in reference cycles are freed at the collection, not at the save
  arenas-128  glibc's own arena limit (MALLOC_ARENA_MAX=128, about 8 per core), no malloc_trim
  device-get  no checkpoint at all: the carry copied to host memory and dropped, arenas capped, so
              the copy's own share shows apart from orbax's
It prints, per variant, the step at the first save, then the change from the first save to the last
and the spread (max - min) over them: memory that a checkpoint keeps grows the change; memory that
malloc holds freed only widens the spread. The JSON goes under benchmarks/results/.
"""

from __future__ import annotations

import argparse
import gc
import os
import sys
import tempfile
import time
from typing import Any, NamedTuple

from benchmarks import child_rows
from benchmarks.common import RESULTS

ROW_PREFIX = "CKPT_ROW "
FLOATS_PER_TRANSITION = 64  # Brax's Ant: observation and next observation (27 each), action (8), reward, done
AGENT_LEAVES = 100


class Variant(NamedTuple):
    env: dict = {}  # environment variables of its process
    cap_arenas: bool = True
    trim: bool = False
    collect: bool = False  # gc.collect() after each save, before the trim
    checkpoint: bool = True  # False: device_get the carry and drop it instead


VARIANTS = {
    "library": Variant(trim=True),
    "no-trim": Variant(),
    "gc-trim": Variant(trim=True, collect=True),
    "arenas-128": Variant(env={"MALLOC_ARENA_MAX": "128"}, cap_arenas=False),
    "device-get": Variant(checkpoint=False),
}


class SoakCarry(NamedTuple):
    """As much as the soak's carry, in the two items CheckpointStore writes (`sac` and the rest)."""

    sac: Any
    buffer: Any


def make_carry(rows: int) -> SoakCarry:
    import jax.numpy as jnp

    buffer = {
        "observation": jnp.ones((rows, 27)),
        "next_observation": jnp.ones((rows, 27)),
        "action": jnp.ones((rows, 8)),
        "reward": jnp.ones((rows,)),
        "done": jnp.ones((rows,)),
    }
    assert sum(a.shape[1] if a.ndim > 1 else 1 for a in buffer.values()) == FLOATS_PER_TRANSITION
    sac = {f"w{i:03d}": jnp.full((256, 256), float(i)) for i in range(AGENT_LEAVES)}
    return SoakCarry(sac=sac, buffer=buffer)


def run_child(args) -> None:
    variant = VARIANTS[args.variant]
    from sac_jax.run.host_memory import limit_malloc_arenas, release_free_memory
    from sac_jax.run.resources import host_rss_bytes

    def rss_mb() -> float:
        return host_rss_bytes() / 2**20

    if variant.cap_arenas:
        limit_malloc_arenas()
    import jax

    from sac_jax.run.checkpoint import CheckpointStore

    carry = jax.block_until_ready(make_carry(args.rows))
    # The next chunk's carry in place of this one's, its buffers donated, as the training loop does.
    next_carry = jax.jit(lambda tree: jax.tree.map(lambda x: x + 1, tree), donate_argnums=0)
    before = rss_mb()
    after, seconds = [], []
    with tempfile.TemporaryDirectory() as run_dir:
        store = CheckpointStore(run_dir, keep=3) if variant.checkpoint else None
        for i in range(args.saves):
            if i:
                carry = jax.block_until_ready(next_carry(carry))
            start = time.perf_counter()
            if store is not None:
                store.save(i + 1, carry, dict(saves=i + 1))
            else:
                host = jax.device_get(carry)
                del host
            if variant.collect:
                gc.collect()
            if variant.trim:
                release_free_memory()
            seconds.append(time.perf_counter() - start)
            after.append(rss_mb())
        if store is not None:
            store.close()
    row = dict(
        variant=args.variant,
        device=getattr(jax.devices()[0], "device_kind", jax.devices()[0].platform),
        carry_mb=round(sum(a.nbytes for a in jax.tree.leaves(carry)) / 2**20, 1),
        saves=args.saves,
        rss_before_mb=round(before, 1),
        rss_after_save_mb=[round(v, 1) for v in after],
        save_s=[round(v, 3) for v in seconds],
    )
    child_rows.emit(ROW_PREFIX, row)


def run_variant(name: str, args) -> tuple[dict | None, str]:
    command = [sys.executable, "-m", "benchmarks.memory.checkpoint_memory", "--child", "--variant", name]
    command += ["--rows", str(args.rows), "--saves", str(args.saves)]
    env = {k: v for k, v in os.environ.items() if k != "MALLOC_ARENA_MAX"}
    env.update(VARIANTS[name].env)
    rows, error = child_rows.run(command, child_rows.package_env(env), args.timeout, ROW_PREFIX)
    return (None, error) if error else (rows[-1], "")


def summary(row: dict) -> dict:
    """The first save's step, and the change and spread of RSS from the first save to the last."""
    after = row["rss_after_save_mb"]
    return dict(
        first_save_step_mb=round(after[0] - row["rss_before_mb"], 1),
        change_after_first_mb=round(after[-1] - after[0], 1),
        spread_after_first_mb=round(max(after) - min(after), 1),
        median_save_s=sorted(row["save_s"])[len(row["save_s"]) // 2],
    )


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--variants", nargs="+", choices=list(VARIANTS), default=list(VARIANTS))
    parser.add_argument("--rows", type=int, default=2_000_000, help="replay buffer rows (the soak's)")
    parser.add_argument("--saves", type=int, default=10, help="checkpoints written per variant")
    parser.add_argument("--timeout", type=int, default=240, help="seconds allowed per variant")
    parser.add_argument("--quick", action="store_true", help="tiny sizes, for a CPU check")
    parser.add_argument("--out", default=os.path.join(RESULTS))
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--variant", default="library", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.rows < 1 or args.saves < 2:
        parser.error("--rows must be 1 or more and --saves 2 or more (the change needs two saves)")
    if args.child:
        run_child(args)
        return
    if args.quick:
        args.rows, args.saves = 20_000, 3

    from benchmarks.common import commit, write_rows

    rows, errors = [], {}
    for name in args.variants:
        row, error = run_variant(name, args)
        if row is not None:
            rows.append(dict(row, **summary(row)))
        if error:
            errors[name] = error
        print(f"{name}: {'measured' if row else error}", flush=True)
        device = rows[0]["device"] if rows else "unknown"
        meta = dict(device=device, commit=commit(), rows=args.rows, saves=args.saves, errors=errors)
        path = write_rows(args.out, "checkpoint_memory", meta, rows, "-quick" if args.quick else "")

    carry_mb = rows[0]["carry_mb"] if rows else 0
    print(
        f"\nhost RSS (MB) over {args.saves} saves of a {carry_mb:,.0f} MB carry on {device} "
        f"(commit {meta['commit']}); written to {path}"
    )
    print(f"{'variant':12}{'before':>10}{'1st save':>10}{'last-1st':>10}{'max-min':>10}{'save s':>8}")
    for row in rows:
        print(
            f"{row['variant']:12}{row['rss_before_mb']:>10,.1f}{row['first_save_step_mb']:>+10,.1f}"
            f"{row['change_after_first_mb']:>+10,.1f}{row['spread_after_first_mb']:>10,.1f}"
            f"{row['median_save_s']:>8.2f}"
        )
    for name, error in errors.items():
        print(f"{name:12}{error}")
    if errors:
        sys.exit(1)


if __name__ == "__main__":
    main()
