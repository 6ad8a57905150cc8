"""Full-state checkpoints of a training run, with orbax.

A checkpoint holds the whole loop carry (every parameter, target and optimiser state, alpha, the
normaliser, the replay buffer, the environment states, the RNG key and the env-step counter of
every seed) and a JSON record: format version, config, chunk index, wall time, the number of
progress rows written so far and the path, shape and dtype of every array. The agent state is an
item of its own, so a policy can be loaded without reading the replay buffer.

Writes are synchronous and atomic: orbax writes into a temporary directory and renames it only once
complete, and lists only renamed ones, so a write cut off at any point (kill -9 included) is never
read back. The last `keep` checkpoints are kept.

Arrays are stored flat under numbered names, with their tree paths in the record: orbax cannot store
zero-size arrays (MJX keeps some), and the record lets a mismatch be named leaf by leaf.
"""

from __future__ import annotations

import os
from typing import Any

import jax
import jax.numpy as jnp
import orbax.checkpoint as ocp

from sac_jax.validation import ConfigError

FORMAT_VERSION = 2  # 2: the agent state is its own item
DIRNAME = "checkpoints"


class CheckpointError(ConfigError):
    """A checkpoint that is missing, unreadable or does not fit the run; the message is one line."""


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


class CheckpointStore:
    """The checkpoints of one run directory: `save` after a chunk, `restore` to resume."""

    def __init__(self, run_dir: str, keep: int = 3, create: bool = True):
        self.directory = os.path.join(os.path.abspath(run_dir), DIRNAME)
        if not create and not os.path.isdir(self.directory):
            raise CheckpointError(f"{run_dir} has no {DIRNAME}/ directory; it is not a sac-jax run")
        options = ocp.CheckpointManagerOptions(
            max_to_keep=keep,
            enable_async_checkpointing=False,
            create=create,
            cleanup_tmp_directories=True,
            # Under jax.distributed each process reads (and process 0 alone writes) on its own,
            # with host arrays gathered beforehand: no barrier with the other processes.
            multiprocessing_options=ocp.options.MultiprocessingOptions(
                primary_host=jax.process_index(), active_processes={jax.process_index()}
            )
            if jax.process_count() > 1
            else ocp.options.MultiprocessingOptions(),
        )
        self._manager = ocp.CheckpointManager(self.directory, options=options)

    def steps(self) -> list[int]:
        """Env steps (per seed) of the complete checkpoints, oldest first."""
        return sorted(self._manager.all_steps())

    def save(self, env_steps: int, carry, record: dict) -> None:
        """Writes `carry` (a loop Carry) as two items, the agent and the rest, so that a policy can
        be read without the replay buffer."""
        parts = _parts(carry)
        record = dict(record, format_version=FORMAT_VERSION, specs={k: _specs(v) for k, v in parts.items()})
        items = {name: ocp.args.StandardSave(_stored(tree)) for name, tree in parts.items()}
        args = ocp.args.Composite(record=ocp.args.JsonSave(record), **items)
        self._manager.save(env_steps, args=args, force=True)
        self._manager.wait_until_finished()

    def read_record(self, env_steps: int) -> dict:
        restored = self._manager.restore(env_steps, args=ocp.args.Composite(record=ocp.args.JsonRestore()))
        return restored.record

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
            raise CheckpointError(f"checkpoint {path} is unreadable ({type(e).__name__})") from None
        version = record.get("format_version")
        if version != FORMAT_VERSION:
            raise CheckpointError(
                f"checkpoint {path} has format version {version}, this sac-jax reads {FORMAT_VERSION}; "
                "resume it with the sac-jax version that wrote it"
            )
        for name, like in likes.items():
            mismatch = describe_mismatch(record.get("specs", {}).get(name, []), _specs(like))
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
            arrays = self._manager.restore(env_steps, args=ocp.args.Composite(**items))
        except Exception as e:
            reason = (str(e).splitlines() or [""])[0][:160]
            raise CheckpointError(f"checkpoint {path} is unreadable ({type(e).__name__}: {reason})") from None
        out = {}
        for name, (leaves, treedef) in flat.items():
            restored = [
                arrays[name][_name(i)] if leaf.size else jnp.zeros(leaf.shape, leaf.dtype)
                for i, leaf in enumerate(leaves)
            ]
            out[name] = jax.tree.unflatten(treedef, restored)
        return out, record

    def move_aside(self, env_steps: int) -> str:
        """Renames checkpoint `env_steps` so that it is no longer listed; returns its new path."""
        source = os.path.join(self.directory, str(env_steps))
        target = os.path.join(self.directory, f"unreadable-{env_steps}")
        os.replace(source, target)
        self._manager.reload()
        return target

    def close(self) -> None:
        self._manager.close()
