"""Throughput baseline: Brax's own SAC (`brax.training.agents.sac.train`) on an MJX environment.

The defaults of `run_brax_sac` are Brax's published SAC hopper settings. The function returns wall-clock
timings and the env-step / gradient-update rates measured between the second and the last progress
callbacks, so that the compile time and the first evaluation are kept out of the throughput numbers.

Use it from another benchmark script (`from brax_baseline import run_brax_sac` with `benchmarks/` on
the path) or run it on its own:

    python benchmarks/perf/brax_baseline.py --env hopper --num-timesteps 1000000
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np


def _install_device_put_replicated_shim() -> None:
    """Gives `jax.device_put_replicated` back to Brax if this JAX no longer provides it.

    Why: brax 0.14.2 replicates the initial training state with `jax.device_put_replicated(state,
    jax.local_devices()[:n])` (`_init_training_state` in `brax/training/agents/sac/train.py`, and
    `bcast_local_devices` in `brax/training/pmap.py`). JAX 0.10 removed that function: the `jax`
    module's `__getattr__` raises `AttributeError: jax.device_put_replicated is deprecated`. Brax
    looks it up as an attribute of the `jax` module at call time, so setting the attribute there is
    enough (a module attribute takes precedence over the module's `__getattr__`).

    The replacement does what the original did: it stacks every leaf along a new leading axis of
    length `len(devices)` and places slice i on devices[i]. With one device that is simply
    `jax.device_put(jnp.stack([a]))`.
    """
    try:
        jax.device_put_replicated(jnp.zeros(()), jax.local_devices()[:1])
        return  # This JAX still has a working device_put_replicated: leave it alone.
    except Exception:  # AttributeError on JAX >= 0.10; anything else also means "not usable".
        pass

    def device_put_replicated(x: Any, devices: list[Any]) -> Any:
        if not devices:
            raise ValueError("device_put_replicated needs a non-empty sequence of devices")
        if len(devices) == 1:
            target: Any = devices[0]
        else:
            # One slice of the new leading axis per device, as pmap expects.
            mesh = jax.sharding.Mesh(np.array(devices), ("_replicated",))
            target = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("_replicated"))
        return jax.tree.map(lambda a: jax.device_put(jnp.stack([a] * len(devices)), target), x)

    jax.device_put_replicated = device_put_replicated


def run_brax_sac(
    env_name: str = "ant",
    num_timesteps: int = 1_000_000,
    num_envs: int = 128,
    batch_size: int = 512,
    grad_updates_per_step: int = 64,
    max_replay_size: int = 1_048_576,
    min_replay_size: int = 8192,
    num_evals: int = 2,
    episode_length: int = 1000,
    seed: int = 0,
    reward_scaling: float = 30.0,
    discounting: float = 0.997,
    learning_rate: float = 6e-4,
    normalize_observations: bool = True,
) -> dict[str, Any]:
    """Trains Brax SAC once and returns its timings and throughput.

    Brax calls `progress_fn` once after an initial evaluation at step 0 (only when num_evals > 1) and
    then after every training epoch, so the interval between the first and the last callback covers
    the replay-buffer prefill and the training epochs (including the compile of those programs on
    their first call) plus the evaluations after the first one.

    Returns a dict with:
      env_steps: total env steps run (prefill included), as reported by the last callback.
      wall_s: wall time of the whole `train` call.
      first_eval_s: time from the start of `train` until the first callback (compile + first eval).
      train_s: time between the first and the last callback (None if only one callback fired).
      env_steps_per_s: env steps between the second and last callback / train_s (or None); this
        interval holds Brax's evaluations too, so it understates Brax's training rate.
      updates_per_s: env_steps_per_s / num_envs * grad_updates_per_step (or None).
      training_sps_epochs: Brax's own `training/sps` of every epoch (its env steps over its
        training time, evaluation excluded); the first epoch's includes the compile.
      training_sps: the mean of those after the first epoch: the rate Brax reports for itself.
      final_eval_return: the last `eval/episode_reward`.
    """
    # Imported here so that importing this module stays cheap.
    from brax import envs
    from brax.training.agents.sac import train as sac

    _install_device_put_replicated_shim()

    env = envs.get_environment(env_name, backend="mjx")

    # (num_steps, perf_counter time, metrics) for every progress callback.
    records: list[tuple[int, float, dict[str, Any]]] = []

    def progress_fn(num_steps: int, metrics: dict[str, Any]) -> None:
        records.append((int(num_steps), time.perf_counter(), dict(metrics)))

    start = time.perf_counter()
    sac.train(
        environment=env,
        num_timesteps=num_timesteps,
        episode_length=episode_length,
        num_envs=num_envs,
        learning_rate=learning_rate,
        discounting=discounting,
        seed=seed,
        batch_size=batch_size,
        num_evals=num_evals,
        normalize_observations=normalize_observations,
        reward_scaling=reward_scaling,
        min_replay_size=min_replay_size,
        max_replay_size=max_replay_size,
        grad_updates_per_step=grad_updates_per_step,
        progress_fn=progress_fn,
        max_devices_per_host=1,
    )
    wall_s = time.perf_counter() - start

    if not records:  # Brax always reports after the last epoch, but fail clearly if it did not.
        raise RuntimeError("brax SAC finished without calling progress_fn")

    # The first callback follows the untrained evaluation at step 0; the epoch after it includes the
    # compile of Brax's training step. Rates are therefore taken from the second callback to the
    # last (num_evals >= 3); they still include Brax's own evaluations between epochs.
    first_steps, first_t, _ = records[0]
    last_steps, last_t, last_metrics = records[-1]
    train_s = env_steps_per_s = updates_per_s = None
    if len(records) >= 3:
        steady_steps, steady_t, _ = records[1]
        train_s = last_t - steady_t
        env_steps_per_s = (last_steps - steady_steps) / train_s
        updates_per_s = env_steps_per_s / num_envs * grad_updates_per_step

    # Brax times each epoch itself (`training/sps`, evaluation excluded): the figure it reports.
    epochs_sps = [float(m["training/sps"]) for _, _, m in records if "training/sps" in m]
    steady_sps = epochs_sps[1:] or epochs_sps
    training_sps = sum(steady_sps) / len(steady_sps) if steady_sps else None

    final_return = last_metrics.get("eval/episode_reward")
    return {
        "env": env_name,
        "num_envs": num_envs,
        "grad_updates_per_step": grad_updates_per_step,
        "num_callbacks": len(records),
        "env_steps": last_steps,
        "wall_s": wall_s,
        "first_eval_s": first_t - start,
        "train_s": train_s,
        "env_steps_per_s": env_steps_per_s,
        "updates_per_s": updates_per_s,
        "training_sps_epochs": epochs_sps,
        "training_sps": training_sps,
        "final_eval_return": None if final_return is None else float(final_return),
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--env", default="ant", help="Brax environment name (MJX backend)")
    parser.add_argument("--num-timesteps", type=int, default=1_000_000)
    parser.add_argument("--num-envs", type=int, default=128)
    parser.add_argument("--batch-size", type=int, default=512)
    parser.add_argument("--grad-updates-per-step", type=int, default=64)
    parser.add_argument("--min-replay-size", type=int, default=8192)
    parser.add_argument("--max-replay-size", type=int, default=1_048_576)
    parser.add_argument("--num-evals", type=int, default=3, help=">= 3 so that a steady rate can be measured")
    parser.add_argument("--episode-length", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    result = run_brax_sac(
        env_name=args.env,
        num_timesteps=args.num_timesteps,
        num_envs=args.num_envs,
        batch_size=args.batch_size,
        grad_updates_per_step=args.grad_updates_per_step,
        max_replay_size=args.max_replay_size,
        min_replay_size=args.min_replay_size,
        num_evals=args.num_evals,
        episode_length=args.episode_length,
        seed=args.seed,
    )
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
