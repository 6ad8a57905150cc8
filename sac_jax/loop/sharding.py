"""How the trainer's programs and its carry lie on several devices.

On several devices (`devices`, config.devices) the same functions run either data-parallel
(device_mode 'data': shard_map over a mesh axis, each device stepping num_envs/N envs into its own
replay shard of buffer_size/N rows and sampling batch_size/N rows per update, with the gradients
averaged by agent.make_agent(axis_name=...)) or seed-parallel ('seeds': the seed axis of the carry
is sharded over the devices and jit partitions the vmapped program). In data mode the carry's
arrays are global: env states and replay rows are split along their row axis, device d holding
block d; everything else (agent states, keys, counters, each shard's ring position) is replicated.
"""

from __future__ import annotations

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, SingleDeviceSharding
from jax.sharding import PartitionSpec as P

from sac_jax.config import TrainConfig
from sac_jax.core.replay import ReplayState
from sac_jax.loop.carry import Carry, ChunkControl

AXIS = "devices"  # the mesh axis of several devices


def carry_specs(prioritized: bool = False, fused_eval: bool = False) -> Carry:
    """PartitionSpecs of a data-parallel carry: rows of env states and replay split over AXIS;
    evaluations replicated (every device steps the same episodes)."""
    rows = P(None, AXIS)  # (seeds, rows, ...)
    return Carry(
        sac=P(),
        env_state=rows,
        buffer=ReplayState(rows, P(), P()),
        key=P(),
        env_steps=P(),
        priorities=P() if prioritized else None,
        evals=P() if fused_eval else None,
    )


def compile_programs(config: TrainConfig, devices: list, init, prefill, train_chunk, evaluate) -> dict:
    """The agent-vmapped functions jitted: on one device as they are, with the leading agent axis
    split over the devices in seeds mode, and each under shard_map in data mode. Returns those
    fields of loop.Trainer: the four programs, and on several devices the mesh (and data_shards)."""
    fused = config.fused_eval
    if len(devices) == 1:
        return dict(
            init=jax.jit(init),
            prefill=jax.jit(prefill, donate_argnums=0),
            train_chunk=jax.jit(train_chunk, donate_argnums=0),
            evaluate=jax.jit(evaluate),
        )
    mesh = Mesh(np.array(devices), (AXIS,))
    replicated = NamedSharding(mesh, P())
    if config.device_mode == "seeds":  # every array has a leading seed axis: split it
        seeds = NamedSharding(mesh, P(AXIS))
        chunk_in = (seeds, ChunkControl(seeds, replicated, replicated, replicated)) if fused else seeds
        return dict(
            init=jax.jit(init, in_shardings=seeds, out_shardings=seeds),
            prefill=jax.jit(prefill, in_shardings=seeds, out_shardings=seeds, donate_argnums=0),
            train_chunk=jax.jit(train_chunk, in_shardings=chunk_in, out_shardings=seeds, donate_argnums=0),
            evaluate=jax.jit(evaluate, in_shardings=seeds, out_shardings=seeds),
            mesh=mesh,
        )
    specs = carry_specs(config.replay_sampling == "per", fused)

    # check_vma=False: mujoco-mjx's constraint solver does not trace under JAX's varying-axes checks
    # (its line search's lax.cond returns a constant False in one branch and a per-device flag in
    # the other), so every env with contacts or limits failed to compile. Without the checks no
    # implicit broadcast is inserted either, so a gradient taken inside is each device's own and
    # the update's pmean makes it the global batch's (agent.make_agent; tests/test_multidevice.py).
    def sharded(f, in_specs, out_specs, **jit_options):
        program = jax.shard_map(f, mesh=mesh, in_specs=in_specs, out_specs=out_specs, check_vma=False)
        return jax.jit(program, **jit_options)

    # Metrics and evaluation results are the same on every device (the update averages them, and
    # every device evaluates the same episodes with the same agent), hence replicated: P().
    init_sharded, evaluate_sharded = sharded(init, P(), specs), sharded(evaluate, (specs, P()), P())
    if fused:
        chunk_sharded = sharded(train_chunk, (specs, P()), (specs, P()), donate_argnums=0)

        def chunk(carry, control):
            return chunk_sharded(carry, jax.device_put(control, replicated))
    else:
        chunk = sharded(train_chunk, (specs,), (specs, P()), donate_argnums=0)
    return dict(
        # Keys made on the host become global arrays, so the same call works under jax.distributed.
        init=lambda keys: init_sharded(jax.device_put(keys, replicated)),
        prefill=sharded(prefill, (specs,), specs, donate_argnums=0),
        train_chunk=chunk,
        evaluate=lambda carry, keys: evaluate_sharded(carry, jax.device_put(keys, replicated)),
        mesh=mesh,
        data_shards=len(devices),
    )


def place(carry: Carry, mesh: Mesh | None, data_shards: int) -> Carry:
    """`carry` (host or single-device arrays, e.g. read from a checkpoint) laid out on a trainer's
    devices (its `mesh` and `data_shards`): data mode's env and replay rows split, seed mode's
    seeds split. Without a mesh, committed to the default device, as a restored checkpoint's
    arrays are: a new run and a resumed one then hand the chunk arguments of the same shardings,
    which are part of the compiled program and of its key in the persistent compile cache, so that
    a resumed run loads the chunk that the new run compiled instead of compiling it again."""
    return jax.device_put(carry, _placements(carry, mesh, data_shards))


def placed_shapes(shapes: Carry, mesh: Mesh | None, data_shards: int) -> Carry:
    """What `place` gives for a carry of `shapes` (jax.eval_shape of the trainer's init), as
    abstract values: the shapes, dtypes, weak types and shardings that a program lowered before
    the carry exists needs in order to be the program that the placed carry's call would compile."""
    placements = _placements(shapes, mesh, data_shards)

    def placed(sharding, subtree):
        return jax.tree.map(
            lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=sharding, weak_type=x.weak_type),
            subtree,
        )

    if not isinstance(placements, Carry):  # one sharding for every array
        return placed(placements, shapes)
    return jax.tree.map(placed, placements, shapes)


def _placements(carry: Carry, mesh: Mesh | None, data_shards: int):
    """The shardings `place` lays `carry` out with: one for every array, or a tree of them."""
    if mesh is None:
        return SingleDeviceSharding(jax.devices()[0])
    if data_shards == 1:
        specs = jax.tree.map(lambda _: P(AXIS), carry)
    else:
        specs = carry_specs(carry.priorities is not None, carry.evals is not None)
    return jax.tree.map(lambda spec: NamedSharding(mesh, spec), specs)


def reshard_replay(buffer: ReplayState, old_shards: int, new_shards: int) -> ReplayState:
    """A replay buffer of `old_shards` ring shards re-split into `new_shards` (host arrays, leading
    seed axis). Shard d of N holds global rows [d B/N, (d+1) B/N), each a ring with the same write
    position. The filled rows are read oldest first (each shard's ring from its oldest row, the
    shards interleaved), the oldest R mod M of the R rows are dropped so the rest split evenly, and
    shard e of M gets every M-th row from the e-th on, oldest first, from its row 0. The stored
    transitions are kept (all but at most M - 1 of the oldest), in the order in which they would
    be overwritten; which shard holds which one, and so what a later sample draws, is re-split.
    """
    if old_shards == new_shards:
        return buffer
    data = jax.tree.map(np.asarray, buffer.data)
    positions, sizes = np.asarray(buffer.insert_pos), np.asarray(buffer.size)
    capacity = jax.tree.leaves(data)[0].shape[1]
    old_cap, new_cap = capacity // old_shards, capacity // new_shards
    rows, new_pos, new_size = [], [], []
    for position, size in zip(positions, sizes, strict=True):
        local = (position - size + np.arange(size)) % old_cap  # (size,) oldest first
        oldest_first = (local[:, None] + old_cap * np.arange(old_shards)[None, :]).reshape(-1)
        per_shard = len(oldest_first) // new_shards
        kept = oldest_first[len(oldest_first) - per_shard * new_shards :]
        index = np.zeros(capacity, np.int64)  # target row -> source row; unfilled rows read row 0
        filled = np.zeros(capacity, bool)
        for e in range(new_shards):
            index[e * new_cap : e * new_cap + per_shard] = kept[e::new_shards]
            filled[e * new_cap : e * new_cap + per_shard] = True
        rows.append((index, filled))
        new_pos.append(per_shard % new_cap)
        new_size.append(per_shard)

    def move(leaf: np.ndarray) -> np.ndarray:
        out = np.zeros_like(leaf)
        for s, (index, filled) in enumerate(rows):
            out[s][filled] = leaf[s][index[filled]]
        return out

    return ReplayState(
        jax.tree.map(move, data),
        np.asarray(new_pos, positions.dtype),
        np.asarray(new_size, sizes.dtype),
    )
