"""Writes a run's progress: progress.csv (one row per evaluation and seed) and TensorBoard events."""

from __future__ import annotations

import csv
import os

import numpy as np

FIELDS = (
    "env_steps",
    "wall_time",
    "seed",
    "eval_return_mean",
    "eval_return_min",
    "eval_return_max",
    "eval_length_mean",
    "critic_loss",
    "actor_loss",
    "alpha",
    "entropy",
    "q_mean",
    "env_steps_per_sec",
)


class RunLogger:
    def __init__(self, run_dir: str, seeds: list[int]):
        from tensorboardX import SummaryWriter

        self.seeds = seeds
        self._csv_file = open(os.path.join(run_dir, "progress.csv"), "w", newline="")
        self._csv = csv.DictWriter(self._csv_file, fieldnames=FIELDS)
        self._csv.writeheader()
        self._tb = SummaryWriter(os.path.join(run_dir, "tensorboard"))

    def log(
        self,
        env_steps: int,
        wall_time: float,
        returns: np.ndarray,  # (num_seeds, episodes)
        lengths: np.ndarray,  # (num_seeds, episodes)
        metrics: dict[str, np.ndarray],  # each (num_seeds,)
        steps_per_sec: float,
    ) -> None:
        for i, seed in enumerate(self.seeds):
            row = {
                "env_steps": env_steps,
                "wall_time": round(wall_time, 3),
                "seed": seed,
                "eval_return_mean": float(np.mean(returns[i])),
                "eval_return_min": float(np.min(returns[i])),
                "eval_return_max": float(np.max(returns[i])),
                "eval_length_mean": float(np.mean(lengths[i])),
                "env_steps_per_sec": round(steps_per_sec, 1),
            }
            for name in ("critic_loss", "actor_loss", "alpha", "entropy", "q_mean"):
                row[name] = float(metrics[name][i]) if name in metrics else ""
            self._csv.writerow(row)
            for name, value in row.items():
                if name not in ("env_steps", "seed") and value != "":
                    self._tb.add_scalar(f"seed_{seed}/{name}", value, env_steps)
        self._csv_file.flush()
        self._tb.flush()

    def close(self) -> None:
        self._csv_file.close()
        self._tb.close()
