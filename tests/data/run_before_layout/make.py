"""Writes the run directory that `tests/test_old_run_dir.py` resumes: a Pendulum run stopped after
its first chunk, made by the code as it was before `sac_jax/` moved into subpackages (commit
fbcc9d3), and what its uninterrupted run wrote (progress rows, a digest of every leaf of the final
loop state), so that a later layout can be checked against it.

    python tests/data/run_before_layout/make.py
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import os
import platform
import shutil
import subprocess

import jax
import numpy as np
from rich.console import Console

from sac_jax import run
from sac_jax.presets import preset

HERE = os.path.dirname(os.path.abspath(__file__))
# Pendulum: 2 chunks of 500 env steps after a 1,000-step warm-up; the stopped run keeps the
# checkpoint after its first chunk.
FLAGS = dict(
    total_steps=2000,
    eval_every=500,
    checkpoint_every=500,
    keep_checkpoints=1,
    eval_episodes=2,
    buffer_size=20_000,
)
TIMING_COLUMNS = ("wall_time", "env_steps_per_sec")


def config(output_dir: str):
    return dataclasses.replace(preset("pendulum"), output_dir=output_dir, **FLAGS)


def progress_rows(run_dir: str) -> list[dict]:
    with open(os.path.join(run_dir, "progress.csv"), newline="") as f:
        return [{k: v for k, v in row.items() if k not in TIMING_COLUMNS} for row in csv.DictReader(f)]


def leaf_digests(tree) -> list[str]:
    leaves = (np.ascontiguousarray(np.asarray(x)).tobytes() for x in jax.tree.leaves(tree))
    return [hashlib.sha256(data).hexdigest()[:16] for data in leaves]


def cpu_model() -> str:
    """The CPU's model name and a digest of its feature flags: XLA's CPU code, and so the float
    results, depend on the vector instructions the CPU has."""
    try:
        with open("/proc/cpuinfo") as f:
            first_cpu = f.read().split("\n\n")[0].splitlines()
        info = dict(map(str.strip, line.split(":", 1)) for line in first_cpu if ":" in line)
        model, flags = info["model name"], info["flags"]
    except (OSError, KeyError):
        model, flags = platform.processor(), ""
    return f"{model} (flags {hashlib.sha256(flags.encode()).hexdigest()[:8]})"


def main() -> None:
    quiet = Console(stderr=True, quiet=True)
    scratch = os.path.join(HERE, "whole")
    shutil.rmtree(scratch, ignore_errors=True)
    shutil.rmtree(os.path.join(HERE, "run"), ignore_errors=True)
    whole = run.start(config(scratch), console=quiet)
    first = run.start(config(os.path.join(HERE, "run")), console=quiet, should_stop=lambda c: c == 1)
    assert first.stopped_by == "request", first.stopped_by
    expected = dict(
        commit=subprocess.check_output(["git", "rev-parse", "--short", "HEAD"], text=True).strip(),
        cpu=cpu_model(),
        jax=jax.__version__,
        env_steps=[int(s) for s in whole.env_steps],
        rows=progress_rows(scratch),
        leaves=leaf_digests(whole.carry),
    )
    shutil.rmtree(scratch)
    for extra in ("tensorboard", "curve.png"):  # not read by a resume
        path = os.path.join(HERE, "run", extra)
        if os.path.isdir(path):
            shutil.rmtree(path)
        elif os.path.exists(path):
            os.remove(path)
    with open(os.path.join(HERE, "expected.json"), "w") as f:
        json.dump(expected, f, indent=1)


if __name__ == "__main__":
    main()
