"""Evaluations stepped inside the training chunks (config.fused_eval).

Each chunk may begin the evaluation of the agent as it is then, in one of the carry's EvalSlots;
every env step of the chunk steps the training envs and every slot's episodes in one batch, so an
evaluation costs no program of its own and no pause of the training. An evaluation that begins
with a chunk is over once episode_length env steps later, some chunks on (loop.eval_slots).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.envs.base import State

from envs import wrappers
from sac_jax.core.agent import SACState
from sac_jax.loop.agent_steps import AgentSteps
from sac_jax.loop.carry import Carry, ChunkControl, EvalSlots


class FusedEvalSteps(AgentSteps):
    """AgentSteps whose chunk takes a ChunkControl and steps the carry's evaluations too."""

    def __init__(self, *args, slots: int, **kwargs):
        super().__init__(*args, **kwargs)
        self.slots, self.episodes = slots, self.config.eval_episodes

    def idle_evaluations(self, key_env: jax.Array, sac_state: SACState) -> EvalSlots:
        """Idle slots holding valid states (they are stepped all the same, and ignored)."""
        idle = self.eval_reset(jax.random.split(jax.random.fold_in(key_env, 1), self.episodes))
        return jax.tree.map(
            lambda x: jnp.broadcast_to(x, (self.slots, *jnp.shape(x))),
            self.new_evaluation(idle, sac_state)._replace(steps_left=jnp.zeros((), jnp.int32)),
        )

    def eval_reset(self, keys: jax.Array) -> State:
        """Evaluation episodes reset as `evaluate` resets them, as states of the training env (so
        that they can be stepped in one batch with the training envs)."""
        return wrappers.AutoReset.adopt(jax.vmap(self.episode_env.reset)(keys), keys)

    def new_evaluation(self, state: State, sac_state: SACState) -> EvalSlots:
        """One slot's contents: `state`'s episodes, to be run with `sac_state`'s actor."""
        m = self.episodes
        return EvalSlots(
            env_state=state,
            actor_params=sac_state.actor_params,
            obs_stats=sac_state.obs_stats,
            alive=jnp.ones((m,), bool),
            total=jnp.zeros((m,), jnp.float32),
            length=jnp.zeros((m,), jnp.int32),
            steps_left=jnp.asarray(self.config.episode_length, jnp.int32),
        )

    def fused_step(
        self, carry: Carry, control: ChunkControl, index: jax.Array
    ) -> tuple[Carry, tuple[dict, jax.Array, jax.Array, jax.Array]]:
        """Step `index` of a chunk: its env step also steps every evaluation slot's episodes, in one
        batch (the MJX step of n + slots * m envs costs about as much as that of n on a GPU). With
        control.train False only the evaluations move: the training state is left as it was. The
        updates wait until learning_starts transitions are stored, as after a prefill."""
        slots, m = self.slots, self.episodes
        action, key = self.training_actions(carry)
        evals = carry.evals
        eval_action = jax.vmap(
            lambda params, stats, obs: self.agent.act_deterministic(
                carry.sac._replace(actor_params=params, obs_stats=stats), obs
            )
        )(evals.actor_params, evals.obs_stats, evals.env_state.obs)
        flat_evals = jax.tree.map(lambda x: x.reshape(slots * m, *x.shape[2:]), evals.env_state)
        flat_actions = eval_action.reshape(slots * m, self.action_size)
        if self.axis:  # data-parallel: one batch would make the replicated episodes device-varying
            env_state = self.step_envs(carry.env_state, action)
            eval_flat = self.step_envs(flat_evals, flat_actions)
        else:
            both = jax.tree.map(lambda a, b: jnp.concatenate([a, b]), carry.env_state, flat_evals)
            stepped = self.step_envs(both, jnp.concatenate([action, flat_actions]))
            env_state = jax.tree.map(lambda x: x[: self.local_envs], stepped)
            eval_flat = jax.tree.map(lambda x: x[self.local_envs :], stepped)
        eval_state = jax.tree.map(lambda x: x.reshape(slots, m, *x.shape[1:]), eval_flat)
        running = (evals.steps_left > 0)[:, None]
        counted = evals.alive & running  # as `evaluate` counts them
        evals = evals._replace(
            env_state=eval_state,
            total=evals.total + jnp.where(counted, eval_state.reward, 0.0),
            length=evals.length + counted.astype(jnp.int32),
            alive=evals.alive & ~(running & (eval_state.done != 0)),
            steps_left=jnp.maximum(evals.steps_left - 1, 0),
        )
        carry = carry._replace(evals=evals)

        def no_updates(c: Carry):
            shapes = jax.eval_shape(self.update_step, c)[1]
            return c, jax.tree.map(lambda x: jnp.zeros(x.shape, x.dtype), shapes)

        updating = control.train & (control.env_steps + (index + 1) * self.n >= self.config.learning_starts)

        def trained(c: Carry):
            recorded = self.record(c, key, action, env_state)
            return jax.lax.cond(updating, self.update_step, no_updates, recorded)

        carry, (metrics, bad) = jax.lax.cond(control.train, trained, no_updates, carry)
        return carry, (metrics, bad, carry.env_steps, updating)

    def begin_evaluation(self, carry: Carry, key: jax.Array, slot: jax.Array) -> Carry:
        """Starts the evaluation of the agent as it is now in `slot` (none when slot < 0)."""

        def begin(evals: EvalSlots) -> EvalSlots:
            new = self.new_evaluation(self.eval_reset(jax.random.split(key, self.episodes)), carry.sac)
            return jax.tree.map(lambda all_slots, x: all_slots.at[slot].set(x), evals, new)

        return carry._replace(evals=jax.lax.cond(slot >= 0, begin, lambda evals: evals, carry.evals))

    def fused_chunk_one(self, carry: Carry, control: ChunkControl) -> tuple[Carry, dict]:
        carry = self.begin_evaluation(carry, control.eval_key, control.eval_slot)
        return self.scan_chunk(carry, lambda c, index: self.fused_step(c, control, index))
