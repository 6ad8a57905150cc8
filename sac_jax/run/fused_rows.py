"""Which progress.csv rows wait for an evaluation fused into the training chunks, and in which slot."""

from __future__ import annotations

import jax
import numpy as np

from sac_jax.loop.trainer import Carry, ChunkControl


def json_metrics(metrics: dict) -> dict:
    """Host metrics as JSON-ready lists (per seed)."""
    return {name: np.asarray(value).tolist() for name, value in metrics.items()}


def metrics_from_json(metrics: dict) -> dict:
    """`json_metrics`' lists back as arrays, as a row is logged from a checkpoint's record."""
    return {name: np.asarray(value) for name, value in metrics.items()}


def _as_from_json(value) -> np.ndarray:
    """A metric as `metrics_from_json(json_metrics(...))` gives it back, without the lists: floats
    widen to float64 and integers to int64, exactly; so a row logged in the run that made it and
    one logged from a checkpoint's record are the same row."""
    value = np.asarray(value)
    if value.dtype.kind == "f":
        return value.astype(np.float64)
    if value.dtype.kind in "iu":
        return value.astype(np.int64)
    return value


class FusedRows:
    """The rows of progress.csv whose evaluation runs inside the training chunks (config.fused_eval).

    The row of chunk c (the agent after c chunks; c = 0 after the warm-up) is added when chunk c
    ends, with that chunk's metrics, rate and wall time; its evaluation begins with the next chunk
    in slot c % slots and the row is logged once the slot's episodes are over. The rows keep their
    metrics as arrays; `record()` writes them as JSON into each checkpoint's record, and a resumed
    run takes them up from there (`recorded`), so that it logs the same rows.
    """

    def __init__(self, slots: int, recorded: list[dict]):
        self.slots = slots
        self.rows = [dict(row, metrics=metrics_from_json(row["metrics"])) for row in recorded]

    def record(self) -> list[dict]:
        """The waiting rows as a checkpoint's record holds them (JSON)."""
        return [dict(row, metrics=json_metrics(row["metrics"])) for row in self.rows]

    def add(self, chunk: int, metrics: dict, rate: float, wall_time: float) -> None:
        # A metric that is NaN for every seed comes from a chunk without updates (the warm-up's).
        measured = {name: _as_from_json(v) for name, v in metrics.items() if not np.isnan(v).all()}
        row = dict(chunk=chunk, metrics=measured, rate=rate, wall_time=wall_time, begun=False)
        self.rows.append(row)

    def control(self, chunk: int, keys: jax.Array, train: bool, env_steps: int) -> ChunkControl:
        """The control of the chunk after chunk `chunk` (which ended at `env_steps`): it begins the
        evaluation of chunk `chunk`'s row unless that has begun."""
        slot = -1
        for row in self.rows:
            if row["chunk"] == chunk and not row["begun"]:
                slot, row["begun"] = chunk % self.slots, True
                assert not any(
                    r["begun"] and r["chunk"] % self.slots == slot for r in self.rows if r is not row
                ), "an evaluation slot was reused before its row was logged"
        return chunk_control(keys, slot, train, env_steps)

    def take_finished(self, carry: Carry) -> list[tuple[dict, np.ndarray, np.ndarray]]:
        """The rows whose evaluation is over, oldest first, each with its (num_seeds, episodes)
        returns and lengths; they leave the list."""
        if not any(row["begun"] for row in self.rows):
            return []
        total, length, steps_left = jax.device_get(
            (carry.evals.total, carry.evals.length, carry.evals.steps_left)
        )
        done = []
        for row in self.rows:
            slot = row["chunk"] % self.slots
            if row["begun"] and not steps_left[:, slot].any():
                done.append((row, total[:, slot], length[:, slot]))
        self.rows = [row for row in self.rows if all(row is not d[0] for d in done)]
        return sorted(done, key=lambda d: d[0]["chunk"])


def chunk_control(keys: jax.Array, slot: int, train: bool, env_steps: int) -> ChunkControl:
    """A chunk's control with the dtypes every chunk's call hands it (slot -1: none begins), so that
    the first chunk's compile ahead and the chunks' calls are one program."""
    return ChunkControl(keys, np.int32(slot), np.bool_(train), np.int32(env_steps))
