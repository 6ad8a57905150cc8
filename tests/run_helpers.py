"""Helpers for the tests that start, stop and resume whole runs on the cheap Pendulum task."""

from __future__ import annotations

import csv
import dataclasses
import glob
import os
import struct

import jax
import numpy as np

from sac_jax.presets import preset

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# progress.csv columns that measure the machine rather than the computation.
TIMING_COLUMNS = ("wall_time", "env_steps_per_sec")

# 8 chunks of 500 env steps after a 1,000-step warm-up; a checkpoint after every chunk.
FLAGS = dict(total_steps=5000, eval_every=500, checkpoint_every=500, eval_episodes=2, buffer_size=20_000)


def config(output_dir: str, **overrides):
    return dataclasses.replace(preset("pendulum"), output_dir=str(output_dir), **{**FLAGS, **overrides})


def cli_flags(output_dir: str, **overrides) -> list[str]:
    flags = ["--env", "pendulum", "--output-dir", str(output_dir)]
    for name, value in {**FLAGS, **overrides}.items():
        flags += [f"--{name.replace('_', '-')}", str(value)]
    return flags


def snapshot(path) -> dict:
    """Every name under `path` with its size and modification time: what a refused command must
    leave as it was."""
    out = {}
    for root, dirs, files in os.walk(path):
        for name in dirs + files:
            full = os.path.join(root, name)
            stat = os.lstat(full)
            out[os.path.relpath(full, path)] = (stat.st_size, stat.st_mtime_ns)
    return out


def progress_rows(run_dir) -> list[dict]:
    """progress.csv without its timing columns: what must match bit for bit across a resume."""
    with open(os.path.join(run_dir, "progress.csv"), newline="") as f:
        return [{k: v for k, v in row.items() if k not in TIMING_COLUMNS} for row in csv.DictReader(f)]


def assert_trees_equal(a, b) -> None:
    leaves_a, leaves_b = jax.tree.leaves(a), jax.tree.leaves(b)
    assert jax.tree.structure(a) == jax.tree.structure(b)
    for i, (x, y) in enumerate(zip(leaves_a, leaves_b, strict=True)):
        assert np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True), f"leaf {i} differs"


def tensorboard_scalars(run_dir) -> dict[str, list[tuple[int, float]]]:
    """Scalars as TensorBoard shows them: files in creation order, each file's purge step (a
    SessionLog START) hiding the earlier files' events at steps >= it."""
    from tensorboardX.proto.event_pb2 import Event, SessionLog

    scalars: dict[str, list[tuple[int, float]]] = {}
    files = sorted(
        glob.glob(os.path.join(run_dir, "tensorboard", "events.out.tfevents.*")), key=os.path.getmtime
    )
    for path in files:
        for event in _records(path, Event):
            if event.HasField("session_log") and event.session_log.status == SessionLog.START:
                for tag in scalars:
                    scalars[tag] = [(s, v) for s, v in scalars[tag] if s < event.step]
            for value in event.summary.value:
                scalars.setdefault(value.tag, []).append((event.step, value.simple_value))
    return scalars


def _records(path: str, message_type):
    # TFRecord framing: uint64 length, uint32 length CRC, payload, uint32 payload CRC.
    with open(path, "rb") as f:
        data = f.read()
    offset = 0
    while offset + 12 <= len(data):
        (length,) = struct.unpack("<Q", data[offset : offset + 8])
        payload = data[offset + 12 : offset + 12 + length]
        if len(payload) < length:
            break  # a record cut off by a kill
        yield message_type.FromString(payload)
        offset += 12 + length + 4
