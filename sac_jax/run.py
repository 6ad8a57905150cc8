"""Runs a whole training job from a TrainConfig: the Python side between compiled chunks.

Writes the run directory (config.json, progress.csv, TensorBoard events, curve.png, final state),
shows live progress and returns the evaluation history.
"""

from __future__ import annotations

import datetime
import json
import os
import time
from typing import NamedTuple

import jax
import numpy as np
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

import envs
from sac_jax import checkpoint, replay
from sac_jax.config import TrainConfig, to_dict
from sac_jax.logger import RunLogger
from sac_jax.loop import Carry, make_trainer, seed_keys
from sac_jax.plotting import plot_curves
from sac_jax.validation import ConfigError, validate


class RunResult(NamedTuple):
    run_dir: str
    env_steps: list[int]
    eval_returns: np.ndarray  # (evaluations, num_seeds) mean return per seed
    carry: Carry


def default_run_dir(config: TrainConfig) -> str:
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    return os.path.join("runs", f"{config.env}-{stamp}")


def _prepare_run_dir(path: str) -> None:
    parent = os.path.dirname(os.path.abspath(path))
    try:
        os.makedirs(parent, exist_ok=True)
        os.mkdir(path)
    except FileExistsError:
        raise ConfigError(f"--output-dir {path} already exists; choose a new directory") from None
    except OSError as e:
        raise ConfigError(
            f"--output-dir {path} cannot be created ({e.strerror}); choose a writable path"
        ) from None


def run(config: TrainConfig, console: Console | None = None) -> RunResult:
    console = console or Console(stderr=True)
    validate(config)
    run_dir = config.output_dir or default_run_dir(config)
    env = envs.make(config.env)
    trainer = make_trainer(config, env)
    schedule = trainer.schedule
    example = replay.transition_spec(trainer.obs_size, trainer.action_size)
    buffer_gib = replay.nbytes(config.buffer_size, example) * config.num_seeds / 2**30
    _prepare_run_dir(run_dir)
    with open(os.path.join(run_dir, "config.json"), "w") as f:
        json.dump(to_dict(config), f, indent=2)

    console.print(
        f"[bold]{config.env}[/]: obs {trainer.obs_size}, actions {trainer.action_size}, "
        f"{config.num_seeds} seed(s) x {config.num_envs} envs, replay {config.buffer_size:,} "
        f"transitions = {buffer_gib:.3f} GiB on {jax.devices()[0].platform}; run dir {run_dir}"
    )
    seeds = [config.seed + i for i in range(config.num_seeds)]
    logger = RunLogger(run_dir, seeds)
    eval_key = jax.random.PRNGKey(config.seed + 1_000_003)

    start = time.perf_counter()
    carry = trainer.prefill(trainer.init(seed_keys(config.seed, config.num_seeds)))
    jax.block_until_ready(carry)

    history_steps: list[int] = []
    history_returns: list[np.ndarray] = []

    def evaluate(chunk: int, metrics: dict, steps_per_sec: float) -> float:
        keys = jax.random.split(jax.random.fold_in(eval_key, chunk), config.num_seeds)
        result = jax.device_get(trainer.evaluate(carry, keys))
        env_steps = schedule.env_steps_after(chunk, config.num_envs)
        logger.log(
            env_steps,
            time.perf_counter() - start,
            result.episode_return,
            result.episode_length,
            metrics,
            steps_per_sec,
        )
        history_steps.append(env_steps)
        history_returns.append(result.episode_return.mean(axis=1))
        return float(result.episode_return.mean())

    last_return = evaluate(0, {}, 0.0)
    console.print(
        f"warm-up of {schedule.env_steps_after(0, config.num_envs):,} steps and compile: "
        f"{time.perf_counter() - start:.1f} s; return {last_return:.1f}"
    )
    total = schedule.env_steps_after(schedule.num_chunks, config.num_envs)
    progress = Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.completed:,.0f}/{task.total:,.0f} steps"),
        TextColumn("{task.fields[rate]:,.0f} steps/s"),
        TextColumn("return {task.fields[last]:.1f}"),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
        console=console,
    )
    with progress:
        task = progress.add_task(
            config.env, total=total, completed=history_steps[-1], rate=0.0, last=last_return
        )
        for chunk in range(1, schedule.num_chunks + 1):
            t0 = time.perf_counter()
            carry, metrics = trainer.train_chunk(carry)
            metrics = jax.device_get(metrics)
            rate = schedule.chunk_steps * config.num_envs / (time.perf_counter() - t0)
            last_return = evaluate(chunk, metrics, rate)
            progress.update(task, completed=history_steps[-1], rate=rate, last=last_return)
            progress.console.print(
                f"steps {history_steps[-1]:>10,}  return {last_return:10.1f}  "
                f"critic {float(np.mean(metrics['critic_loss'])):.3g}  "
                f"alpha {float(np.mean(metrics['alpha'])):.3g}  {rate:,.0f} steps/s"
            )
    logger.close()
    plot_curves(
        [(config.env, os.path.join(run_dir, "progress.csv"))],
        os.path.join(run_dir, "curve.png"),
        title=config.env,
    )
    checkpoint.save_final(os.path.join(run_dir, "final"), carry.sac)
    console.print(f"done in {time.perf_counter() - start:.1f} s; results in {run_dir}")
    return RunResult(run_dir, history_steps, np.stack(history_returns), carry)
