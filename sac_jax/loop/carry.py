"""What the compiled loop carries between its steps and chunks (see trainer.py).

Inside agent_steps.py a Carry is one agent's; the Trainer's programs take and return it with a
leading axis of config.num_agents on every array."""

from __future__ import annotations

from typing import NamedTuple

import jax
from brax.envs.base import State

from sac_jax.core import normalizer, priority
from sac_jax.core.agent import SACState
from sac_jax.core.replay import ReplayState


class Carry(NamedTuple):
    sac: SACState
    env_state: State
    buffer: ReplayState
    key: jax.Array
    env_steps: jax.Array  # () int32: transitions collected by this agent
    # Prioritised replay's sum tree over the buffer's rows when replay_sampling is 'per'; None
    # otherwise, which adds no arrays, so the checkpoints of other runs keep their layout.
    priorities: priority.SumTree | None = None
    # The evaluations under way when config.fused_eval is set; None otherwise (as for priorities).
    evals: EvalSlots | None = None
    # () int32, this agent's replay sampling (an index of study.SAMPLERS) where the program's
    # variants sample differently; None otherwise.
    sampler: jax.Array | None = None


class EvalSlots(NamedTuple):
    """Evaluations stepped inside the training chunks (config.fused_eval). Slot i holds the
    eval_episodes episodes of one evaluation and the actor it follows, frozen when it began; the
    leading axis of every array is the slot's."""

    env_state: State  # (slots, episodes, ...)
    actor_params: dict
    obs_stats: normalizer.RunningStats
    alive: jax.Array  # (slots, episodes) bool: the episode has not ended yet
    total: jax.Array  # (slots, episodes) float32: return so far
    length: jax.Array  # (slots, episodes) int32
    steps_left: jax.Array  # (slots,) int32: env steps still to take; 0 once the evaluation is over


class ChunkControl(NamedTuple):
    """What a chunk does besides training when config.fused_eval is set (see Trainer.train_chunk)."""

    eval_key: jax.Array  # (num_agents, 2): the keys of the evaluation that begins with this chunk
    eval_slot: jax.Array  # () int32: the slot that evaluation takes; -1 when none begins
    train: jax.Array  # () bool: False steps the evaluations only (finishing them at the end of a run)
    # () int32: env steps per agent before the chunk. A fused run has no prefill (its chunks collect
    # the warm-up), so its updates wait until learning_starts transitions are stored.
    env_steps: jax.Array


def strongly_typed(new: Carry, old: Carry) -> Carry:
    """`new` with the dtypes of `old` and no weak types. Some envs' states pick up weak types in a
    step (Brax's Ant, Hopper, Walker2d, Humanoid and inverted pendulum set reward terms from Python
    floats); loops let such a carry through, so a compiled chunk would hand back arrays of another
    type than it took, and the next call would compile the whole chunk a second time. Every loop
    body here ends with this, so every carry between the compiled programs is strongly typed."""
    return jax.tree.map(lambda x, like: jax.lax.convert_element_type(x, like.dtype), new, old)
