"""Writes a run's progress: progress.csv (one row per evaluation and seed), system.csv (memory per
chunk) and TensorBoard events. A run of several variants in one program (config.buffer_sizes,
config.optimizers or config.variant_specs) writes one row per evaluation and agent, with a column
naming its variant (`buffer_size`, `optimizer` or `variant`).

A resumed run keeps exactly the rows its checkpoint counted and drops any written after it; its
TensorBoard writer starts with a purge step, so TensorBoard discards the old events from that step on.
The curves continue without a gap or a repeat.
"""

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


# The column a run of several variants in one program adds after "seed", one per kind of variant.
VARIANT_FIELDS = ("buffer_size", "optimizer", "variant")

SYSTEM_FIELDS = ("env_steps", "wall_time", "device_bytes_in_use", "device_peak_bytes", "host_rss_bytes")


def keep_rows(path: str, rows: int) -> None:
    """Cuts a CSV file back to its header and first `rows` rows, atomically."""
    with open(path, newline="") as f:
        lines = f.readlines()
    if len(lines) < rows + 1:
        raise ValueError(f"{path} has {len(lines) - 1} rows, expected at least {rows}")
    tmp = path + ".tmp"
    with open(tmp, "w", newline="") as f:
        f.writelines(lines[: rows + 1])
    os.replace(tmp, path)


def resume_problem(run_dir: str, rows: tuple[int, int]) -> str | None:
    """Why a resumed run could not continue its files from the `rows` (progress.csv, system.csv)
    its checkpoint counted, and the fix; None if it can. Asked before the run changes any of them."""
    if not os.access(run_dir, os.W_OK | os.X_OK):
        return "the run directory is not writable; make it writable (chmod u+w) or copy the run"
    restore = "restore it from a backup, or start a new run"
    for name, count in zip(("progress.csv", "system.csv"), rows, strict=True):
        problem = _csv_problem(os.path.join(run_dir, name), count)
        if problem:
            return f"{name} {problem}; {restore}"
    tensorboard = os.path.join(run_dir, "tensorboard")
    if os.path.lexists(tensorboard) and not os.path.isdir(tensorboard):
        return f"tensorboard is not a directory; {restore}"
    return None


def _csv_problem(path: str, rows: int) -> str | None:
    try:
        with open(path, newline="") as f:
            lines = f.readlines()
    except FileNotFoundError:
        return "is missing"
    except OSError as e:
        return f"cannot be read ({e.strerror})"
    except UnicodeDecodeError:
        return "is not text"
    whole = 0
    while whole < min(len(lines), rows + 1) and lines[whole].endswith("\n"):
        whole += 1
    if whole == 0:
        return "has no header line"
    if whole < rows + 1:
        return f"has {whole - 1} complete rows where its checkpoint counted {rows}"
    if not os.access(path, os.W_OK):
        return "is not writable"
    return None


class _Csv:
    def __init__(self, path: str, fields: tuple[str, ...], keep: int | None):
        if keep is None:
            self._file = open(path, "w", newline="")
            self._writer = csv.DictWriter(self._file, fieldnames=fields)
            self._writer.writeheader()
        else:
            keep_rows(path, keep)
            self._file = open(path, "a", newline="")
            self._writer = csv.DictWriter(self._file, fieldnames=fields)
        self.rows = keep or 0

    def write(self, row: dict) -> None:
        self._writer.writerow(row)
        self.rows += 1

    def flush(self) -> None:
        self._file.flush()

    def close(self) -> None:
        self._file.close()


class RunLogger:
    """`seeds`: each agent's seed; `variants`: (field, each agent's value) when variants share the
    program. `resume=(progress_rows, system_rows, env_steps)` continues the files of a resumed run."""

    def __init__(
        self,
        run_dir: str,
        seeds: list[int],
        resume: tuple[int, int, int] | None = None,
        variants: tuple[str, list] | None = None,
    ):
        from tensorboardX import SummaryWriter

        self.seeds = seeds
        self.variant_field, self.variant_values = variants if variants else (None, None)
        progress_rows, system_rows, purge_step = resume if resume else (None, None, None)
        fields = FIELDS if variants is None else (*FIELDS[:3], self.variant_field, *FIELDS[3:])
        self._progress = _Csv(os.path.join(run_dir, "progress.csv"), fields, progress_rows)
        self._system = _Csv(os.path.join(run_dir, "system.csv"), SYSTEM_FIELDS, system_rows)
        # Events at steps >= purge_step in earlier files are discarded by TensorBoard. The suffix keeps
        # a resumed run started within the same second from reusing the earlier file's name.
        self._tb = SummaryWriter(
            os.path.join(run_dir, "tensorboard"),
            purge_step=None if purge_step is None else purge_step + 1,
            filename_suffix=f".{os.getpid()}",
        )

    @property
    def rows(self) -> tuple[int, int]:
        """Rows written to progress.csv and system.csv, for the checkpoint record."""
        return self._progress.rows, self._system.rows

    def log_system(self, env_steps: int, wall_time: float, usage: dict) -> None:
        self._system.write({"env_steps": env_steps, "wall_time": round(wall_time, 3), **usage})
        for name, value in usage.items():
            if value != "":
                self._tb.add_scalar(f"system/{name}", value, env_steps)
        self.flush()

    def flush(self) -> None:
        """Puts every row and event on disk; called before each checkpoint, which counts them."""
        self._progress.flush()
        self._system.flush()
        self._tb.flush()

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
                **({self.variant_field: self.variant_values[i]} if self.variant_field else {}),
                "eval_return_mean": float(np.mean(returns[i])),
                "eval_return_min": float(np.min(returns[i])),
                "eval_return_max": float(np.max(returns[i])),
                "eval_length_mean": float(np.mean(lengths[i])),
                "env_steps_per_sec": round(steps_per_sec, 1),
            }
            for name in ("critic_loss", "actor_loss", "alpha", "entropy", "q_mean"):
                row[name] = float(metrics[name][i]) if name in metrics else ""
            self._progress.write(row)
            tag = f"seed_{seed}"
            if self.variant_field:
                tag = f"{self.variant_field}_{self.variant_values[i]}/{tag}"
            for name, value in row.items():
                if name not in ("env_steps", "seed", self.variant_field) and value != "":
                    self._tb.add_scalar(f"{tag}/{name}", value, env_steps)
        self.flush()

    def close(self) -> None:
        self._progress.close()
        self._system.close()
        self._tb.close()
