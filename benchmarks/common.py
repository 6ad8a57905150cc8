"""What the benchmark scripts share: the card, host CPU and commit a figure belongs to, the JSON row file
they write, a median timer and the scanned pure updates that the update's benchmarks time. (Child
processes that report rows are benchmarks/child_rows.py.)"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time

import jax

from sac_jax.config import SACConfig
from sac_jax.core.agent import make_agent
from sac_jax.core.replay import random_transitions

# Where the scripts write their results by default, whichever group's folder they are in.
RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")


def device_name() -> str:
    device = jax.devices()[0]
    return getattr(device, "device_kind", device.platform)


def host_cpu() -> str:
    """The host's CPU model: set-up and compile are CPU-bound, so their times depend on it."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def command_line(script: str) -> str:
    """This process's command as a user types it: `python <script>` and its arguments."""
    return " ".join(["python", script, *sys.argv[1:]])


def commit() -> str:
    """The checkout's short commit; SAC_JAX_COMMIT names it where the copy has no .git."""
    if os.environ.get("SAC_JAX_COMMIT"):
        return os.environ["SAC_JAX_COMMIT"]
    try:
        return subprocess.check_output(["git", "rev-parse", "--short", "HEAD"], text=True).strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def write_rows(out_dir: str, prefix: str, meta: dict, rows: list[dict], suffix: str = "") -> str:
    """Writes {meta, rows} to <out_dir>/<prefix>-<card>[suffix].json and returns the path."""
    os.makedirs(out_dir, exist_ok=True)
    path = os.path.join(out_dir, f"{prefix}-{meta['device'].replace(' ', '_')}{suffix}.json")
    with open(path, "w") as f:
        json.dump(dict(meta=meta, rows=rows), f, indent=2)
    return path


def median_time(fn, *args, repeats: int = 5) -> float:
    """The median of `repeats` timed calls, after one untimed call (the compile)."""
    jax.block_until_ready(fn(*args))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return sorted(times)[len(times) // 2]


def scanned_updates(
    config: SACConfig,
    obs_size: int,
    action_size: int,
    updates: int,
    seeds: int | None = None,
    unroll: int = 1,
):
    """The compiled `lax.scan` of `updates` pure updates on random batches, and its arguments;
    with `seeds`, that many agents vmapped in one program (each argument gains a leading axis)."""
    agent = make_agent(config, obs_size, action_size)

    def many(state, batches, key):
        xs = (batches, jax.random.split(key, updates))
        return jax.lax.scan(lambda s, x: agent.update(s, *x), state, xs, unroll=unroll)

    def inputs(key):
        batches = random_transitions(key, (updates, config.batch_size), obs_size, action_size)
        return agent.init(key), batches, key

    if seeds is None:
        state, batches, key = inputs(jax.random.PRNGKey(0))
    else:
        state, batches, key = jax.vmap(inputs)(jax.random.split(jax.random.PRNGKey(0), seeds))
        many = jax.vmap(many)
    return jax.jit(many).lower(state, batches, key).compile(), (agent, state, batches, key)
