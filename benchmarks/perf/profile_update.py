"""Where the pure update's time goes on the device: one profiled scan, kernel by kernel.

    python benchmarks/perf/profile_update.py                 # batch 256, hidden 256x256, Ant's sizes
    python benchmarks/perf/profile_update.py --batch-size 512 --top 30
    python benchmarks/perf/profile_update.py --quick         # small sizes, to check the script on a CPU

Runs a compiled `lax.scan` of `--updates` pure updates once under JAX's profiler (a Perfetto trace,
plain JSON) and reads back the device's own events: every kernel and copy with its duration. Per
update it reports the wall time, the time the device was busy (the union of its events), the rest
(the gaps between kernels: launching, the loop's own work, waiting on the host), the number of
kernels, and the dearest kernels by total time. On a CPU the trace has no device events, so only
the wall time is reported. Prints a table last and writes JSON to benchmarks/results/.
"""

from __future__ import annotations

import argparse
import dataclasses
import glob
import gzip
import json
import os
import tempfile
import time

import jax

from benchmarks.common import RESULTS, commit, device_name, scanned_updates, write_rows
from sac_jax.config import SACConfig


def device_lines(trace: dict | list) -> dict[str, list[dict]]:
    """The complete ('X') events of the trace's device processes (named '/device:...'), by the name
    of the thread ('line') they are on: "Stream #..." lines hold the kernels and copies as the device
    ran them, an "XLA Ops" line the same time by HLO instruction (names as in `update_floor.py
    --hlo`), others the modules and steps around them."""
    events = trace["traceEvents"] if isinstance(trace, dict) else trace
    meta = [e for e in events if e.get("ph") == "M"]
    devices = {
        e["pid"]
        for e in meta
        if e.get("name") == "process_name" and str(e.get("args", {}).get("name", "")).startswith("/device:")
    }
    names = {
        (e["pid"], e.get("tid")): str(e.get("args", {}).get("name", ""))
        for e in meta
        if e.get("name") == "thread_name" and e["pid"] in devices
    }
    lines: dict[str, list[dict]] = {}
    for e in events:
        if e.get("ph") == "X" and e.get("pid") in devices and "dur" in e:
            lines.setdefault(names.get((e["pid"], e.get("tid")), ""), []).append(e)
    return lines


def kernel_events(lines: dict[str, list[dict]]) -> list[dict]:
    """The events of the stream lines, or of every line where none is named as a stream."""
    streams = [e for name, events in lines.items() if name.startswith("Stream") for e in events]
    return streams or [e for events in lines.values() for e in events]


def busy_us(events: list[dict]) -> float:
    """Microseconds in which at least one event ran (overlapping events counted once)."""
    total, end = 0.0, float("-inf")
    for start, stop in sorted((e["ts"], e["ts"] + e["dur"]) for e in events):
        if start > end:
            total += stop - start
        elif stop > end:
            total += stop - end
        end = max(end, stop)
    return total


def by_kernel(events: list[dict]) -> list[dict]:
    """Per event name: how many ran and their total microseconds, the dearest first."""
    table: dict[str, dict] = {}
    for e in events:
        row = table.setdefault(e["name"], dict(name=e["name"], count=0, total_us=0.0))
        row["count"] += 1
        row["total_us"] += e["dur"]
    return sorted(table.values(), key=lambda r: -r["total_us"])


def per_update(rows: list[dict], updates: int) -> list[dict]:
    return [
        dict(
            name=r["name"],
            per_update=round(r["count"] / updates, 2),
            us_per_update=round(r["total_us"] / updates, 3),
        )
        for r in rows
    ]


def summarize(trace: dict | list, updates: int, wall_s: float, top: int) -> dict:
    lines = device_lines(trace)
    events = kernel_events(lines)
    wall_us = wall_s * 1e6 / updates
    summary = dict(updates=updates, wall_us_per_update=round(wall_us, 2), device_events=len(events))
    if not events:
        return summary
    busy = busy_us(events) / updates
    summary.update(
        busy_us_per_update=round(busy, 2),
        idle_us_per_update=round(wall_us - busy, 2),
        events_per_update=round(len(events) / updates, 2),
        kernels=per_update(by_kernel(events)[:top], updates),
        ops=per_update(by_kernel(lines.get("XLA Ops", []))[:top], updates),
    )
    for row in summary["kernels"]:
        row["share_of_busy"] = round(row["us_per_update"] / busy, 4)
    return summary


def profile(config: SACConfig, updates: int) -> tuple[dict | list, float]:
    """The trace of one call of the compiled scan (compiled and run once before), and its wall time."""
    compiled, (_, state, batches, key) = scanned_updates(config, 27, 8, updates)
    jax.block_until_ready(compiled(state, batches, key))
    with tempfile.TemporaryDirectory() as log_dir:
        with jax.profiler.trace(log_dir, create_perfetto_trace=True):
            start = time.perf_counter()
            jax.block_until_ready(compiled(state, batches, key))
            wall_s = time.perf_counter() - start
        path = glob.glob(os.path.join(log_dir, "**", "perfetto_trace.json.gz"), recursive=True)[0]
        with gzip.open(path, "rt") as f:
            return json.load(f), wall_s


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--hidden", type=int, nargs="+", default=[256, 256])
    parser.add_argument("--updates", type=int, default=200, help="updates in the profiled scan")
    parser.add_argument("--top", type=int, default=20, help="kernels listed, the dearest first")
    parser.add_argument("--quick", action="store_true", help="small sizes, for a CPU check")
    parser.add_argument("--out", default=os.path.join(RESULTS))
    args = parser.parse_args()
    updates = 10 if args.quick else args.updates
    config = dataclasses.replace(SACConfig(), hidden_sizes=tuple(args.hidden), batch_size=args.batch_size)

    trace, wall_s = profile(config, updates)
    summary = summarize(trace, updates, wall_s, args.top)
    meta = dict(
        device=device_name(),
        commit=commit(),
        jax=jax.__version__,
        matmul_precision=jax.config.jax_default_matmul_precision,
        xla_flags=os.environ.get("XLA_FLAGS", ""),
        batch_size=args.batch_size,
        hidden=list(args.hidden),
        quick=args.quick,
    )
    path = write_rows(args.out, "profile_update", meta, [summary], "-quick" if args.quick else "")

    print(f"\nprofiled update on {meta['device']} (commit {meta['commit']}, batch {args.batch_size},")
    print(f"{updates} updates in one scan); written to {path}")
    print(f"wall {summary['wall_us_per_update']:.1f} us per update", end="")
    if not summary["device_events"]:
        print("; the trace has no device events (a CPU run), so nothing to attribute")
        return
    print(
        f", device busy {summary['busy_us_per_update']:.1f} us, idle {summary['idle_us_per_update']:.1f} us,"
        f" {summary['events_per_update']:.1f} device events per update"
    )
    print(f"{'us/update':>10} {'share':>6} {'calls':>6}  kernel")
    for k in summary["kernels"]:
        share = f"{k['share_of_busy']:.1%}"
        print(f"{k['us_per_update']:>10.2f} {share:>6} {k['per_update']:>6.2f}  {k['name'][:90]}")
    if summary["ops"]:
        print(f"\n{'us/update':>10} {'calls':>6}  HLO instruction")
        for op in summary["ops"]:
            print(f"{op['us_per_update']:>10.2f} {op['per_update']:>6.2f}  {op['name'][:90]}")


if __name__ == "__main__":
    main()
