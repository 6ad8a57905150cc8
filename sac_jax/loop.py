"""The compiled collect-and-update loop.

`make_trainer(config, env)` returns jitted, seed-vmapped functions; Python calls them between
chunks only (for logging, evaluation and checkpoints). One chunk is a `lax.scan` over batched
environment steps, each followed by `updates_per_step` gradient updates, with no host sync inside.
Every array of the carry has a leading axis of size `config.num_agents`: num_seeds agents, or
num_seeds of each variant that shares the program (`config.buffer_sizes`: each agent's ring wraps
at its own capacity, see replay.py; `config.optimizers`: Adam or AMSGrad, see optimizers.py).

On several devices (`devices`, config.devices) the same functions run either data-parallel
(device_mode 'data': shard_map over a mesh axis, each device stepping num_envs/N envs into its own
replay shard of buffer_size/N rows and sampling batch_size/N rows per update, with the gradients
averaged by agent.make_agent(axis_name=...)) or seed-parallel ('seeds': the seed axis of the carry
is sharded over the devices and jit partitions the vmapped program). In data mode the carry's
arrays are global: env states and replay rows are split along their row axis, device d holding
block d; everything else (agent states, keys, counters, each shard's ring position) is replicated.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import Env, State
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from envs import wrappers
from sac_jax import guard, normalizer, optimizers, priority, replay, sampling
from sac_jax.agent import Agent, SACState, make_agent
from sac_jax.config import TrainConfig
from sac_jax.replay import ReplayState, Transition
from sac_jax.validation import device_count

AXIS = "devices"  # the mesh axis of several devices
AGENTS = "agents"  # the vmap axis of the agents (seeds, variants) one program trains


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


class EvalResult(NamedTuple):
    episode_return: jax.Array  # (num_agents, eval_episodes)
    episode_length: jax.Array  # (num_agents, eval_episodes)


class Schedule(NamedTuple):
    """How a run's env steps divide into the prefill and the training chunks."""

    prefill_steps: int  # batched env steps of the warm-up, before any update
    chunk_steps: int  # batched env steps per training chunk
    num_chunks: int

    def env_steps_after(self, chunk: int, num_envs: int) -> int:
        return (self.prefill_steps + chunk * self.chunk_steps) * num_envs


def make_schedule(config: TrainConfig) -> Schedule:
    """A fused run (config.fused_eval) has no prefill: its first chunk collects the warm-up, so
    that one program does all the stepping, and its rows fall at multiples of eval_every."""
    prefill = 0 if config.fused_eval else math.ceil(config.learning_starts / config.num_envs)
    chunk = max(1, config.eval_every // config.num_envs)
    remaining = max(0, config.total_steps - prefill * config.num_envs)
    return Schedule(prefill, chunk, math.ceil(remaining / (chunk * config.num_envs)))


def wrap_for_training(env: Env, config: TrainConfig) -> Env:
    env = wrappers.TimeLimit(wrappers.ActionRescale(env), config.episode_length)
    if config.time_feature:
        env = wrappers.TimeFeature(env, config.episode_length)
    return env


class Trainer(NamedTuple):
    agent: Agent
    schedule: Schedule
    init: Callable[[jax.Array], Carry]  # (num_agents, 2) keys -> carry
    prefill: Callable[[Carry], Carry]
    # Metrics averaged over the chunk, plus guard.FIRST_NONFINITE_* entries (see sac_jax.guard).
    # With config.fused_eval it takes a ChunkControl too; carry.evals then holds the evaluations.
    train_chunk: Callable[..., tuple[Carry, dict]]
    evaluate: Callable[[Carry, jax.Array], EvalResult]  # (num_agents, 2) keys
    obs_size: int
    action_size: int
    # The devices' mesh, None on one device; data_shards: the replay shards of a data-parallel
    # run (1 otherwise), how the carry's replay rows are laid out (see `reshard_replay`).
    mesh: Mesh | None = None
    data_shards: int = 1
    # With config.fused_eval: how many evaluations run at once. The one that begins with chunk c + 1
    # (evaluating the agent after chunk c) takes slot c % eval_slots and is over after chunk
    # c + eval_slots, so the slot is free again for the next chunk's.
    eval_slots: int = 0


def eval_slots(config: TrainConfig, schedule: Schedule) -> int:
    """Evaluations in flight at once with config.fused_eval (0 without): one per chunk that an
    evaluation's episode_length steps span."""
    return math.ceil(config.episode_length / schedule.chunk_steps) if config.fused_eval else 0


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


def make_trainer(
    config: TrainConfig, env: Env, check_finite: bool = True, devices: list | None = None
) -> Trainer:
    """Builds the compiled pieces of a run of `config` on the unbatched environment `env`.

    `check_finite=False` drops the divergence guard (sac_jax.guard), to measure what it costs.
    `devices`: the devices to train on; default the first config.devices of jax.devices() (all of
    them when None). One device is the single-device program, unchanged.
    """
    if devices is None:
        devices = jax.devices()[: device_count(config)]
    shards = len(devices) if config.device_mode == "data" else 1
    axis = AXIS if shards > 1 else None
    sac = config.sac
    episode_env = wrap_for_training(env, config)
    train_env = wrappers.AutoReset(episode_env)
    obs_size, action_size = episode_env.observation_size, env.action_size
    agent = make_agent(
        sac, obs_size, action_size, axis_name=axis, optimizer_per_agent=bool(config.optimizers)
    )
    schedule = make_schedule(config)
    n, k = config.num_envs, config.updates_per_step
    # What one device holds and does of each agent's envs, replay and batch.
    local_envs, local_buffer, local_batch = (
        n // shards,
        config.buffer_size // shards,
        sac.batch_size // shards,
    )
    prioritized = config.replay_sampling == "per"
    fused = config.fused_eval
    slots, m = eval_slots(config, schedule), config.eval_episodes

    def shard_index() -> jax.Array:
        return jax.lax.axis_index(axis) if axis else jnp.zeros((), jnp.int32)

    def own(key: jax.Array) -> jax.Array:
        """This device's key for draws over its own rows; `key` itself on one device."""
        return jax.random.fold_in(key, shard_index()) if axis else key

    def own_rows(x: jax.Array) -> jax.Array:
        """This device's block of a global (n, ...) array; `x` itself on one device."""
        return jax.lax.dynamic_slice_in_dim(x, shard_index() * local_envs, local_envs) if axis else x

    def init_one(key: jax.Array, ring_length: jax.Array | None, amsgrad: jax.Array | None) -> Carry:
        key, key_agent, key_env = jax.random.split(key, 3)
        # Device d resets envs [d n/N, (d+1) n/N) of the single-device run, with the same keys.
        env_state = jax.vmap(train_env.reset)(own_rows(jax.random.split(key_env, n)))
        example = replay.transition_spec(obs_size, action_size)
        sac_state = agent.init(key_agent)
        if amsgrad is not None:
            sac_state = optimizers.use_amsgrad(sac_state, amsgrad)
        evals = None
        if fused:  # idle slots holding valid states (they are stepped all the same, and ignored)
            idle = eval_reset(jax.random.split(jax.random.fold_in(key_env, 1), m))
            evals = jax.tree.map(
                lambda x: jnp.broadcast_to(x, (slots, *jnp.shape(x))),
                new_evaluation(idle, sac_state)._replace(steps_left=jnp.zeros((), jnp.int32)),
            )
        return Carry(
            sac=sac_state,
            env_state=env_state,
            buffer=replay.init(local_buffer, example, ring_length),
            key=key,
            env_steps=jnp.zeros((), jnp.int32),
            priorities=priority.init(config.buffer_size) if prioritized else None,
            evals=evals,
        )

    def eval_reset(keys: jax.Array) -> State:
        """Evaluation episodes reset as `evaluate` resets them, as states of the training env (so
        that they can be stepped in one batch with the training envs)."""
        return wrappers.AutoReset.adopt(jax.vmap(episode_env.reset)(keys), keys)

    def new_evaluation(state: State, sac_state: SACState) -> EvalSlots:
        """One slot's contents: `state`'s episodes, to be run with `sac_state`'s actor."""
        return EvalSlots(
            env_state=state,
            actor_params=sac_state.actor_params,
            obs_stats=sac_state.obs_stats,
            alive=jnp.ones((m,), bool),
            total=jnp.zeros((m,), jnp.float32),
            length=jnp.zeros((m,), jnp.int32),
            steps_left=jnp.asarray(config.episode_length, jnp.int32),
        )

    def training_actions(carry: Carry) -> tuple[jax.Array, jax.Array]:
        """The actions of the next batched step, and the key that remains."""
        key, key_policy, key_random = jax.random.split(carry.key, 3)
        obs = carry.env_state.obs  # (n, obs), this device's n/N rows when data-parallel
        policy_action = agent.act(carry.sac, obs, own(key_policy))
        random_action = jax.random.uniform(own(key_random), policy_action.shape, minval=-1.0, maxval=1.0)
        return jnp.where(carry.env_steps < config.start_steps, random_action, policy_action), key

    def step_envs(env_state: State, action: jax.Array) -> State:
        """One step of a batch of envs; the resets of ended episodes are computed only in steps where
        one ended in some agent's batch (the agents' vmap axis is named, so the condition is one).
        Data-parallel, a collective over the vmap axis inside shard_map fails in JAX's `pvary`
        (jax 0.10.2: it keeps only mesh axes), so there the condition stays per agent: a select,
        computing the resets at every step as before."""
        return train_env.step_batch(env_state, action, axis_names=() if axis else (AGENTS,))

    def collect(carry: Carry) -> Carry:
        action, key = training_actions(carry)
        return record(carry, key, action, step_envs(carry.env_state, action))

    def record(carry: Carry, key: jax.Array, action: jax.Array, env_state: State) -> Carry:
        """The carry after the training envs took `action` and reached `env_state`."""
        obs = carry.env_state.obs
        truncation = env_state.info["truncation"]
        transition = Transition(
            obs=obs,
            action=action,
            reward=env_state.reward,
            next_obs=env_state.info["terminal_obs"],
            terminal=env_state.done * (1.0 - truncation),
        )
        sac_state = carry.sac
        if sac.normalize_observations:  # with every device's observations
            sac_state = sac_state._replace(obs_stats=normalizer.update(sac_state.obs_stats, obs, axis))
        priorities = carry.priorities
        if prioritized:  # new rows get the largest priority so far, so each is soon replayed
            new_rows = replay.write_index(carry.buffer, local_envs)
            priorities = priority.set(priorities, new_rows, jnp.full((local_envs,), priorities.max_priority))
        return carry._replace(
            sac=sac_state,
            env_state=env_state,
            buffer=replay.insert(carry.buffer, transition),
            key=key,
            env_steps=carry.env_steps + n,
            priorities=priorities,
        )

    def prefill_one(carry: Carry) -> Carry:
        return jax.lax.fori_loop(0, schedule.prefill_steps, lambda _, c: strongly_typed(collect(c), c), carry)

    def drawn_updates(carry: Carry, key_sample: jax.Array, key_update: jax.Array) -> tuple[Carry, dict]:
        """The k updates of a step with uniform or ERE sampling: one draw of indices for all k
        updates, then a scan over them."""
        if config.replay_sampling == "ere":
            eta = sampling.annealed_eta(config.ere_eta, carry.env_steps, config.total_steps)
            updates = carry.sac.step + jnp.arange(k, dtype=jnp.int32)
            windows = sampling.ere_windows(
                carry.buffer.size * shards, updates, eta, config.ere_min_window, config.episode_length
            )
            windows = -(-windows // shards)  # each shard's share of the global window
            batches = replay.sample_recent(carry.buffer, own(key_sample), (k, local_batch), windows[:, None])
        else:
            batches = replay.sample(carry.buffer, own(key_sample), (k, local_batch))

        def update_step(sac_state, xs):
            batch, update_key = xs
            return agent.update(sac_state, batch, update_key)

        sac_state, metrics = jax.lax.scan(update_step, carry.sac, (batches, jax.random.split(key_update, k)))
        return carry._replace(sac=sac_state), metrics

    def prioritized_updates(carry: Carry, key_sample: jax.Array, key_update: jax.Array) -> tuple[Carry, dict]:
        """The k updates of a step with prioritised replay. Each draws its own batch from the
        priorities as the previous update left them, as in the paper, rather than one draw for all
        k; the sampled rows then get the priority (|TD error| + eps)^alpha.
        """
        # beta rises to 1 on the same linear schedule as ERE's eta.
        beta = sampling.annealed_eta(config.per_beta, carry.env_steps, config.total_steps)

        def update_step(c, xs):
            sac_state, tree = c
            sample_key, update_key = xs
            index, probability = priority.sample(tree, sample_key, sac.batch_size)
            weights = priority.weights(probability, carry.buffer.size, beta)
            batch = replay.take(carry.buffer, index)
            sac_state, metrics, td_abs = agent.prioritized_update(sac_state, batch, weights, update_key)
            tree = priority.set(tree, index, (td_abs + config.per_eps) ** config.per_alpha)
            return (sac_state, tree), metrics

        xs = (jax.random.split(key_sample, k), jax.random.split(key_update, k))
        (sac_state, tree), metrics = jax.lax.scan(update_step, (carry.sac, carry.priorities), xs)
        return carry._replace(sac=sac_state, priorities=tree), metrics

    def update_step(carry: Carry) -> tuple[Carry, tuple[dict, jax.Array | None]]:
        """The updates that follow a batched env step; per-step mean metrics and the guard's flags."""
        key, key_sample, key_update = jax.random.split(carry.key, 3)
        updates = prioritized_updates if prioritized else drawn_updates
        carry, metrics = updates(carry, key_sample, key_update)
        bad = guard.nonfinite_flags(metrics) if check_finite else None
        return carry._replace(key=key), (jax.tree.map(jnp.mean, metrics), bad)

    def train_step(carry: Carry, _) -> tuple[Carry, tuple[dict, jax.Array, jax.Array]]:
        carry, (metrics, bad) = update_step(collect(carry))
        return carry, (metrics, bad, carry.env_steps)

    def fused_step(
        carry: Carry, control: ChunkControl, index: jax.Array
    ) -> tuple[Carry, tuple[dict, jax.Array, jax.Array, jax.Array]]:
        """Step `index` of a chunk: its env step also steps every evaluation slot's episodes, in one
        batch (the MJX step of n + slots * m envs costs about as much as that of n on a GPU). With
        control.train False only the evaluations move: the training state is left as it was. The
        updates wait until learning_starts transitions are stored, as after a prefill."""
        action, key = training_actions(carry)
        evals = carry.evals
        eval_action = jax.vmap(
            lambda params, stats, obs: agent.act_deterministic(
                carry.sac._replace(actor_params=params, obs_stats=stats), obs
            )
        )(evals.actor_params, evals.obs_stats, evals.env_state.obs)
        flat_evals = jax.tree.map(lambda x: x.reshape(slots * m, *x.shape[2:]), evals.env_state)
        flat_actions = eval_action.reshape(slots * m, action_size)
        if axis:  # data-parallel: one batch would make the replicated episodes device-varying
            env_state = step_envs(carry.env_state, action)
            eval_flat = step_envs(flat_evals, flat_actions)
        else:
            both = jax.tree.map(lambda a, b: jnp.concatenate([a, b]), carry.env_state, flat_evals)
            stepped = step_envs(both, jnp.concatenate([action, flat_actions]))
            env_state = jax.tree.map(lambda x: x[:local_envs], stepped)
            eval_flat = jax.tree.map(lambda x: x[local_envs:], stepped)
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
            shapes = jax.eval_shape(update_step, c)[1]
            return c, jax.tree.map(lambda x: jnp.zeros(x.shape, x.dtype), shapes)

        updating = control.train & (control.env_steps + (index + 1) * n >= config.learning_starts)

        def trained(c: Carry):
            return jax.lax.cond(updating, update_step, no_updates, record(c, key, action, env_state))

        carry, (metrics, bad) = jax.lax.cond(control.train, trained, no_updates, carry)
        return carry, (metrics, bad, carry.env_steps, updating)

    def begin_evaluation(carry: Carry, key: jax.Array, slot: jax.Array) -> Carry:
        """Starts the evaluation of the agent as it is now in `slot` (none when slot < 0)."""

        def begin(evals: EvalSlots) -> EvalSlots:
            new = new_evaluation(eval_reset(jax.random.split(key, m)), carry.sac)
            return jax.tree.map(lambda all_slots, x: all_slots.at[slot].set(x), evals, new)

        return carry._replace(evals=jax.lax.cond(slot >= 0, begin, lambda evals: evals, carry.evals))

    def scan_chunk(carry: Carry, step) -> tuple[Carry, dict]:
        def typed_step(c: Carry, index: jax.Array):
            stepped, outputs = step(c, index)
            return strongly_typed(stepped, c), outputs

        steps_of_chunk = jnp.arange(schedule.chunk_steps, dtype=jnp.int32)
        carry, (metrics, bad, steps, *updated) = jax.lax.scan(typed_step, carry, steps_of_chunk)
        if updated:  # the mean over the steps that did update (NaN if none did)
            weight = updated[0].astype(jnp.float32)
            metrics = jax.tree.map(lambda x: jnp.sum(x * weight) / jnp.sum(weight), metrics)
        else:
            metrics = jax.tree.map(jnp.mean, metrics)
        if check_finite:
            metrics.update(guard.first_nonfinite_steps(bad, steps, carry.sac, carry.env_steps))
        return carry, metrics

    def train_chunk_one(carry: Carry) -> tuple[Carry, dict]:
        return scan_chunk(carry, train_step)

    def fused_chunk_one(carry: Carry, control: ChunkControl) -> tuple[Carry, dict]:
        carry = begin_evaluation(carry, control.eval_key, control.eval_slot)
        return scan_chunk(carry, lambda c, index: fused_step(c, control, index))

    def evaluate_one(carry: Carry, key: jax.Array) -> EvalResult:
        def policy(obs: jax.Array) -> jax.Array:
            return agent.act_deterministic(carry.sac, obs)

        return run_episodes(episode_env, policy, key, config.eval_episodes, config.episode_length)[0]

    common = dict(
        agent=agent, schedule=schedule, obs_size=obs_size, action_size=action_size, eval_slots=slots
    )
    # Each agent's ring length, or its optimizer, when variants of several share the program.
    ring_lengths = amsgrad = None
    if config.variants:
        field, values = config.agent_variants()
        if field == "buffer_size":
            ring_lengths = np.asarray(values, np.int32)
        else:
            amsgrad = np.asarray([v == "amsgrad" for v in values])

    def init(keys: jax.Array) -> Carry:
        carry = jax.vmap(init_one)(keys, ring_lengths, amsgrad)
        return strongly_typed(carry, carry)  # an env's reset may leave weak types too

    prefill = jax.vmap(prefill_one, axis_name=AGENTS)
    evaluate = jax.vmap(evaluate_one)
    if fused:  # the control's slot and train flag are the same for every seed
        train_chunk = jax.vmap(
            fused_chunk_one, in_axes=(0, ChunkControl(0, None, None, None)), axis_name=AGENTS
        )
    else:
        train_chunk = jax.vmap(train_chunk_one, axis_name=AGENTS)
    return _compiled(config, devices, init, prefill, train_chunk, evaluate, common)


def run_episodes(
    env: Env,
    policy: Callable[[jax.Array], jax.Array],
    key: jax.Array,
    episodes: int,
    steps: int,
    record: Callable[[State], Any] | None = None,
) -> tuple[EvalResult, Any]:
    """`episodes` episodes of `env` from resets drawn from `key`, each action `policy(obs)` of the
    whole batch, for `steps` steps; an episode's return and length stop counting where it ends.

    With `record`, also (record(reset state), record(state after each step) stacked over the
    steps), e.g. what a video needs; None without it."""
    state = jax.vmap(env.reset)(jax.random.split(key, episodes))

    def step(c, _):
        state, alive, total, length = c
        state = jax.vmap(env.step)(state, policy(state.obs))
        total = total + jnp.where(alive, state.reward, 0.0)
        length = length + alive.astype(jnp.int32)
        alive = alive & (state.done == 0)
        return (state, alive, total, length), record(state) if record else None

    alive = jnp.ones((episodes,), bool)
    zeros = jnp.zeros((episodes,), jnp.float32)
    init = (state, alive, zeros, zeros.astype(jnp.int32))
    (_, _, total, length), recorded = jax.lax.scan(step, init, None, length=steps)
    return EvalResult(total, length), (record(state), recorded) if record else None


def _compiled(
    config: TrainConfig, devices: list, init, prefill, train_chunk, evaluate, common: dict
) -> Trainer:
    """The Trainer of the agent-vmapped functions: jitted on one device, with the leading agent
    axis split over the devices in seeds mode, and each function under shard_map in data mode."""
    fused = config.fused_eval
    if len(devices) == 1:
        return Trainer(
            init=jax.jit(init),
            prefill=jax.jit(prefill, donate_argnums=0),
            train_chunk=jax.jit(train_chunk, donate_argnums=0),
            evaluate=jax.jit(evaluate),
            **common,
        )
    mesh = Mesh(np.array(devices), (AXIS,))
    replicated = NamedSharding(mesh, P())
    if config.device_mode == "seeds":  # every array has a leading seed axis: split it
        seeds = NamedSharding(mesh, P(AXIS))
        chunk_in = (seeds, ChunkControl(seeds, replicated, replicated, replicated)) if fused else seeds
        return Trainer(
            init=jax.jit(init, in_shardings=seeds, out_shardings=seeds),
            prefill=jax.jit(prefill, in_shardings=seeds, out_shardings=seeds, donate_argnums=0),
            train_chunk=jax.jit(train_chunk, in_shardings=chunk_in, out_shardings=seeds, donate_argnums=0),
            evaluate=jax.jit(evaluate, in_shardings=seeds, out_shardings=seeds),
            mesh=mesh,
            **common,
        )
    specs = carry_specs(config.replay_sampling == "per", fused)

    def sharded(f, in_specs, out_specs, **jit_options):
        return jax.jit(jax.shard_map(f, mesh=mesh, in_specs=in_specs, out_specs=out_specs), **jit_options)

    # Metrics and evaluation results are the same on every device (the update averages them, and
    # every device evaluates the same episodes with the same agent), hence replicated: P().
    init_sharded, evaluate_sharded = sharded(init, P(), specs), sharded(evaluate, (specs, P()), P())
    if fused:
        chunk_sharded = sharded(train_chunk, (specs, P()), (specs, P()), donate_argnums=0)

        def chunk(carry, control):
            return chunk_sharded(carry, jax.device_put(control, replicated))
    else:
        chunk = sharded(train_chunk, (specs,), (specs, P()), donate_argnums=0)
    return Trainer(
        # Keys made on the host become global arrays, so the same call works under jax.distributed.
        init=lambda keys: init_sharded(jax.device_put(keys, replicated)),
        prefill=sharded(prefill, (specs,), specs, donate_argnums=0),
        train_chunk=chunk,
        evaluate=lambda carry, keys: evaluate_sharded(carry, jax.device_put(keys, replicated)),
        mesh=mesh,
        data_shards=len(devices),
        **common,
    )


def strongly_typed(new: Carry, old: Carry) -> Carry:
    """`new` with the dtypes of `old` and no weak types. Some envs' states pick up weak types in a
    step (Brax's Ant, Hopper, Walker2d, Humanoid and inverted pendulum set reward terms from Python
    floats); loops let such a carry through, so a compiled chunk would hand back arrays of another
    type than it took, and the next call would compile the whole chunk a second time. Every loop
    body here ends with this, so every carry between the compiled programs is strongly typed."""
    return jax.tree.map(lambda x, like: jax.lax.convert_element_type(x, like.dtype), new, old)


def place(trainer: Trainer, carry: Carry) -> Carry:
    """`carry` (host or single-device arrays, e.g. read from a checkpoint) laid out on the
    trainer's devices: data mode's env and replay rows split, seed mode's seeds split."""
    if trainer.mesh is None:
        return carry
    if trainer.data_shards == 1:
        specs = jax.tree.map(lambda _: P(AXIS), carry)
    else:
        specs = carry_specs(carry.priorities is not None, carry.evals is not None)
    shardings = jax.tree.map(lambda spec: NamedSharding(trainer.mesh, spec), specs)
    return jax.device_put(carry, shardings)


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


def agent_keys(config: TrainConfig) -> jax.Array:
    """(num_agents, 2) keys: each variant's agents seeded as `seed_keys(config.seed, num_seeds)`."""
    return jnp.tile(seed_keys(config.seed, config.num_seeds), (config.num_variants, 1))


def seed_keys(seed: int, num_seeds: int) -> jax.Array:
    """(num_seeds, 2) keys: agent i is seeded with seed + i, so any agent can be rerun alone.

    Equal to stacking PRNGKey(seed + i) for seeds below 2**31 (validation keeps them there).
    """
    return jax.vmap(jax.random.PRNGKey)(seed + jnp.arange(num_seeds, dtype=jnp.int32))
