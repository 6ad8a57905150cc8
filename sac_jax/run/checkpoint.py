"""Full-state checkpoints of a training run, with orbax.

A checkpoint holds the whole loop carry (every parameter, target and optimiser state, alpha, the
normaliser, the replay buffer, the environment states, the RNG key and the env-step counter of
every seed) and a JSON record: format version, config, chunk index, wall time, the number of
progress rows written so far and the path, shape and dtype of every array. The agent state is an
item of its own, so a policy can be loaded without reading the replay buffer.

Writes are synchronous and atomic: orbax writes into a temporary directory and renames it only once
complete, and lists only renamed ones, so a write cut off at any point (kill -9 included) is never
read back. The last `keep` checkpoints are kept. A store opened for reading changes nothing in the
directory; one opened for writing first removes what cut-off writes left.

Orbax logs what it finds wrong with a damaged checkpoint before raising; the store's own one-line
CheckpointError says it instead, so orbax's log lines are kept back while it reads and writes.

Arrays are stored flat under numbered names, with their tree paths in the record: orbax cannot store
zero-size arrays (MJX keeps some), and the record lets a mismatch be named leaf by leaf.
"""

from __future__ import annotations

import contextlib
import logging
import os
import shutil
from typing import Any

import jax
import jax.numpy as jnp
import orbax.checkpoint as ocp

from sac_jax.errors import CheckpointError, ConfigError, UnreadableCheckpoint  # noqa: F401 (re-exported)

FORMAT_VERSION = 2  # 2: the agent state is its own item
DIRNAME = "checkpoints"
# What orbax names the directory of a write until it is complete.
_UNFINISHED = ".orbax-checkpoint-tmp"


def _specs(tree) -> list[dict]:
    leaves = jax.tree_util.tree_flatten_with_path(tree)[0]
    return [
        dict(path=jax.tree_util.keystr(path), shape=list(leaf.shape), dtype=str(leaf.dtype))
        for path, leaf in leaves
    ]


def _parts(carry) -> dict[str, Any]:
    return {"agent": carry.sac, "loop": carry._replace(sac=None)}


def _name(index: int) -> str:
    return f"leaf{index:05d}"


def _stored(tree) -> dict[str, Any]:
    """The non-empty leaves of `tree` by stored name."""
    return {_name(i): leaf for i, leaf in enumerate(jax.tree.leaves(tree)) if leaf.size}


def describe_mismatch(saved: list[dict], expected: list[dict]) -> str | None:
    """A one-line account of the first differences between two spec lists, or None if they agree."""
    saved_by_path = {s["path"]: s for s in saved}
    expected_by_path = {s["path"]: s for s in expected}
    problems = []
    for path, spec in expected_by_path.items():
        old = saved_by_path.get(path)
        if old is None:
            problems.append(f"{path} is missing")
        elif (old["shape"], old["dtype"]) != (spec["shape"], spec["dtype"]):
            was, now = f"{old['dtype']}{old['shape']}", f"{spec['dtype']}{spec['shape']}"
            problems.append(f"{path} is {was} in the checkpoint, {now} now")
    problems += [f"{path} is not expected" for path in saved_by_path if path not in expected_by_path]
    if not problems:
        return None
    more = f" (and {len(problems) - 3} more)" if len(problems) > 3 else ""
    return "; ".join(problems[:3]) + more


@contextlib.contextmanager
def _orbax_quiet():
    logger = logging.getLogger("absl")
    level = logger.level
    logger.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        logger.setLevel(level)


def _remove_unfinished_writes(directory: str) -> None:
    """Orbax can do this too, but on a thread of its own that outlives the manager's close (and
    then fails noisily at the interpreter's exit)."""
    if os.path.isdir(directory):
        for name in os.listdir(directory):
            if _UNFINISHED in name:
                shutil.rmtree(os.path.join(directory, name), ignore_errors=True)


def _reason(error: Exception) -> str:
    """A short account of an orbax or TensorStore failure, for a one-line message."""
    first = (str(error).splitlines() or [""])[0].split(" See full TensorStore details")[0]
    first = first if len(first) <= 100 else first[:97] + "..."
    return f"{type(error).__name__}: {first}" if first else type(error).__name__


class CheckpointStore:
    """The checkpoints of one run directory: `save` after a chunk, `restore` to resume.
    `create=False` opens an existing checkpoints/ for reading and writes nothing."""

    def __init__(self, run_dir: str, keep: int = 3, create: bool = True):
        self.directory = os.path.join(os.path.abspath(run_dir), DIRNAME)
        if not create and not os.path.isdir(self.directory):
            raise CheckpointError(f"{run_dir} has no {DIRNAME}/ directory; it is not a sac-jax run")
        if create:
            _remove_unfinished_writes(self.directory)
        options = ocp.CheckpointManagerOptions(
            max_to_keep=keep,
            enable_async_checkpointing=False,
            create=create,
            cleanup_tmp_directories=False,
            # Under jax.distributed each process reads (and process 0 alone writes) on its own,
            # with host arrays gathered beforehand: no barrier with the other processes.
            multiprocessing_options=ocp.options.MultiprocessingOptions(
                primary_host=jax.process_index(), active_processes={jax.process_index()}
            )
            if jax.process_count() > 1
            else ocp.options.MultiprocessingOptions(),
        )
        with _orbax_quiet():
            self._manager = ocp.CheckpointManager(self.directory, options=options)

    def steps(self) -> list[int]:
        """Env steps (per seed) of the complete checkpoints, oldest first."""
        with _orbax_quiet():
            return sorted(self._manager.all_steps())

    def save(self, env_steps: int, carry, record: dict) -> None:
        """Writes `carry` (a loop Carry) as two items, the agent and the rest, so that a policy can
        be read without the replay buffer."""
        parts = _parts(carry)
        record = dict(record, format_version=FORMAT_VERSION, specs={k: _specs(v) for k, v in parts.items()})
        items = {name: ocp.args.StandardSave(_stored(tree)) for name, tree in parts.items()}
        args = ocp.args.Composite(record=ocp.args.JsonSave(record), **items)
        with _orbax_quiet():
            self._manager.save(env_steps, args=args, force=True)
            self._manager.wait_until_finished()

    def read_record(self, env_steps: int) -> dict:
        with _orbax_quiet():
            args = ocp.args.Composite(record=ocp.args.JsonRestore())
            return self._manager.restore(env_steps, args=args).record

    def restore(self, env_steps: int, like) -> tuple[Any, dict]:
        """Reads checkpoint `env_steps` into a Carry shaped like `like` (arrays or ShapeDtypeStructs)."""
        parts, record = self._restore_parts(env_steps, _parts(like))
        return parts["loop"]._replace(sac=parts["agent"]), record

    def restore_agent(self, env_steps: int, like) -> tuple[Any, dict]:
        """Reads only the agent state (a SACState shaped like `like`) of checkpoint `env_steps`."""
        parts, record = self._restore_parts(env_steps, {"agent": like})
        return parts["agent"], record

    def _restore_parts(self, env_steps: int, likes: dict[str, Any]) -> tuple[dict[str, Any], dict]:
        path = os.path.join(self.directory, str(env_steps))
        try:
            record = self.read_record(env_steps)
        except Exception as e:  # orbax raises many types for a damaged directory
            raise UnreadableCheckpoint(path, _reason(e)) from None
        if not isinstance(record, dict):
            raise UnreadableCheckpoint(path, "its record is not a JSON object")
        version = record.get("format_version")
        if version != FORMAT_VERSION:
            raise CheckpointError(
                f"checkpoint {path} has format version {version}, this sac-jax reads {FORMAT_VERSION}; "
                "resume it with the sac-jax version that wrote it"
            )
        for name, like in likes.items():
            try:
                mismatch = describe_mismatch(record.get("specs", {}).get(name, []), _specs(like))
            except (AttributeError, KeyError, TypeError):
                raise UnreadableCheckpoint(path, "its record's array specs are damaged") from None
            if mismatch:
                raise CheckpointError(f"checkpoint {path} does not fit this run: {mismatch}")
        flat = {name: jax.tree.flatten(like) for name, like in likes.items()}
        abstract = {
            name: {
                _name(i): jax.ShapeDtypeStruct(leaf.shape, leaf.dtype)
                for i, leaf in enumerate(leaves)
                if leaf.size
            }
            for name, (leaves, _) in flat.items()
        }
        try:
            items = {name: ocp.args.StandardRestore(tree) for name, tree in abstract.items()}
            with _orbax_quiet():
                arrays = self._manager.restore(env_steps, args=ocp.args.Composite(**items))
        except Exception as e:
            raise UnreadableCheckpoint(path, _reason(e)) from None
        out = {}
        for name, (leaves, treedef) in flat.items():
            restored = [
                arrays[name][_name(i)] if leaf.size else jnp.zeros(leaf.shape, leaf.dtype)
                for i, leaf in enumerate(leaves)
            ]
            out[name] = jax.tree.unflatten(treedef, restored)
        return out, record

    def close(self) -> None:
        with _orbax_quiet():
            self._manager.close()


def move_aside(run_dir: str, env_steps: int) -> str:
    """Renames checkpoint `env_steps` of a run so that no store lists it any more; returns its new
    path. (Open stores do not see the change: close them first.)"""
    directory = os.path.join(os.path.abspath(run_dir), DIRNAME)
    source = os.path.join(directory, str(env_steps))
    target, i = os.path.join(directory, f"unreadable-{env_steps}"), 2
    while os.path.lexists(target):  # one moved aside by an earlier resume
        target, i = os.path.join(directory, f"unreadable-{env_steps}-{i}"), i + 1
    os.replace(source, target)
    return target
