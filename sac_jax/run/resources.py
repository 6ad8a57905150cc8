"""Memory: what a run will need before anything is allocated, and what it uses while it runs."""

from __future__ import annotations

import math
import os

import jax

from sac_jax.config import TrainConfig
from sac_jax.validation import ConfigError

# Share of the free memory a run may plan to use; the rest is left to XLA's temporaries.
USABLE_FRACTION = 0.9


def tree_bytes(tree) -> int:
    return sum(math.prod(leaf.shape) * leaf.dtype.itemsize for leaf in jax.tree.leaves(tree))


def _meminfo(field: str) -> int | None:
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith(field + ":"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def free_device_bytes() -> tuple[int | None, str]:
    """Free memory of the default device (host memory for a CPU), and a name for messages."""
    device = jax.devices()[0]
    stats = device.memory_stats() if device.platform != "cpu" else None
    if stats and "bytes_limit" in stats:
        return stats["bytes_limit"] - stats.get("bytes_in_use", 0), f"{device.platform} device memory"
    return _meminfo("MemAvailable"), "host memory"


def check_fits(config: TrainConfig, carry_shapes, transition_bytes: int) -> int:
    """Raises ConfigError if the run's state cannot fit in free memory; returns the estimate in bytes.

    The estimate is the loop carry (replay buffers, environment states, agent states of all agents),
    plus the sampled batches of one env step and one more copy of the environment states for the
    step's temporaries, or the evaluation's environments where they are more (an evaluation of its
    own, not fused, steps eval_episodes environments per agent between chunks); network
    activations are small beside these for the sizes SAC uses.
    """
    carry = tree_bytes(carry_shapes)
    env_states = tree_bytes(carry_shapes.env_state)
    eval_states = 0 if config.fused_eval else env_states // config.num_envs * config.eval_episodes
    batches = config.num_agents * config.updates_per_step * config.sac.batch_size * transition_bytes
    needed = carry + max(env_states, eval_states) + batches
    free, where = free_device_bytes()
    if free is None or needed <= USABLE_FRACTION * free:
        return needed
    buffer = config.num_agents * config.buffer_size * transition_bytes
    other = needed - buffer
    fitting_buffer = int((USABLE_FRACTION * free - other) / (config.num_agents * transition_bytes))
    if eval_states > max(buffer, env_states):
        fix = "use fewer --eval-episodes"
    elif config.variants:  # variants in one program: every agent's arrays take the largest capacity
        fix = "train fewer variants in one program, or use fewer --num-seeds"
    elif fitting_buffer >= config.sac.batch_size:
        fix = f"lower --buffer-size to at most {fitting_buffer:,}, or use fewer --num-seeds"
    else:
        fix = "use fewer --num-seeds or --num-envs"
    raise ConfigError(
        f"the run needs about {needed / 2**30:.1f} GiB but only {free / 2**30:.1f} GiB of {where} is "
        f"free (replay {buffer / 2**30:.1f} GiB, environments {env_states / 2**30:.1f} GiB); {fix}"
    )


def usage() -> dict[str, int | str]:
    """Current and peak device memory (blank on a CPU) and the host's resident set size, in bytes."""
    device = jax.devices()[0]
    stats = device.memory_stats() if device.platform != "cpu" else None
    stats = stats or {}
    return {
        "device_bytes_in_use": stats.get("bytes_in_use", ""),
        "device_peak_bytes": stats.get("peak_bytes_in_use", ""),
        "host_rss_bytes": host_rss_bytes(),
    }


def host_rss_bytes() -> int | str:
    """This process's resident set size in bytes; blank where /proc cannot tell."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return ""
