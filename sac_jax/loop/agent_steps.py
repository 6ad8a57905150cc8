"""One agent's part of the compiled loop: its init, its batched env steps into the replay buffer,
the updates after each step, a chunk of such steps and its evaluation episodes.

Every method works on one agent's carry; loop.make_trainer vmaps them over the agents (axis
AGENTS) and jits them. Data-parallel (`shards` > 1), they run under shard_map on each device's
rows: `axis` names the devices' mesh axis, and each device steps num_envs/N envs into its own
replay shard of buffer_size/N rows and samples batch_size/N rows per update.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State

from envs import wrappers
from sac_jax.config import TrainConfig
from sac_jax.core import normalizer, optimizers, priority, replay, sampling
from sac_jax.core.agent import Agent
from sac_jax.core.replay import Transition
from sac_jax.loop import guard, study
from sac_jax.loop.carry import Carry, EvalSlots, strongly_typed
from sac_jax.loop.episodes import EvalResult, run_episodes

AGENTS = "agents"  # the vmap axis of the agents (seeds, variants) one program trains


def agent_init_key(key: jax.Array) -> jax.Array:
    """The key an agent's SACState is initialised from, of the agent's key (as init_one splits it)."""
    return jax.random.split(key, 3)[1]


class AgentSteps:
    def __init__(
        self,
        config: TrainConfig,
        episode_env: Env,
        agent: Agent,
        schedule,
        shards: int,
        axis: str | None,
        check_finite: bool,
    ):
        """`episode_env`: the env with the training wrappers (loop.wrap_for_training), whose
        episodes end; the training envs are it with AutoReset. `schedule`: the loop's Schedule."""
        self.config, self.sac, self.agent, self.schedule = config, config.sac, agent, schedule
        self.episode_env = episode_env
        self.train_env = wrappers.AutoReset(episode_env)
        self.obs_size, self.action_size = episode_env.observation_size, episode_env.action_size
        self.shards, self.axis, self.check_finite = shards, axis, check_finite
        self.n, self.k = config.num_envs, config.updates_per_step
        # What one device holds and does of each agent's envs, replay and batch.
        self.local_envs = self.n // shards
        self.local_buffer = config.buffer_size // shards
        self.local_batch = self.sac.batch_size // shards
        samplings = study.program_samplings(config)
        # Some agent samples by priority: every agent's carry then holds a sum tree.
        self.prioritized = "per" in samplings
        # The agents' samplings differ (study.samplers): each draws its rows every way the
        # program's agents do, and trains on its own way's.
        self.mixed_sampling = len(samplings) > 1
        self.drawn_kinds = sorted(samplings - {"per"})

    def shard_index(self) -> jax.Array:
        return jax.lax.axis_index(self.axis) if self.axis else jnp.zeros((), jnp.int32)

    def own(self, key: jax.Array) -> jax.Array:
        """This device's key for draws over its own rows; `key` itself on one device."""
        return jax.random.fold_in(key, self.shard_index()) if self.axis else key

    def own_rows(self, x: jax.Array) -> jax.Array:
        """This device's block of a global (n, ...) array; `x` itself on one device."""
        if not self.axis:
            return x
        return jax.lax.dynamic_slice_in_dim(x, self.shard_index() * self.local_envs, self.local_envs)

    def init_one(
        self,
        key: jax.Array,
        ring_length: jax.Array | None,
        amsgrad: jax.Array | None,
        sac_state=None,
        sampler: jax.Array | None = None,
    ) -> Carry:
        """`ring_length`, `amsgrad`, `sampler`: this agent's variant when variants share the
        program, or None; `sac_state`: its initial state when it is not `agent.init`'s
        (study.initial_states)."""
        key, key_agent, key_env = jax.random.split(key, 3)
        # Device d resets envs [d n/N, (d+1) n/N) of the single-device run, with the same keys.
        env_state = jax.vmap(self.train_env.reset)(self.own_rows(jax.random.split(key_env, self.n)))
        if self.config.stagger_episode_starts:
            env_state = self.staggered(env_state, jax.random.fold_in(key_env, 2))
        example = replay.transition_spec(self.obs_size, self.action_size)
        if sac_state is None:
            sac_state = self.agent.init(key_agent)
        if amsgrad is not None:
            sac_state = optimizers.use_amsgrad(sac_state, amsgrad)
        evals = self.idle_evaluations(key_env, sac_state)
        return Carry(
            sac=sac_state,
            env_state=env_state,
            buffer=replay.init(self.local_buffer, example, ring_length),
            key=key,
            env_steps=jnp.zeros((), jnp.int32),
            priorities=priority.init(self.config.buffer_size) if self.prioritized else None,
            evals=evals,
            sampler=None if sampler is None else jnp.asarray(sampler, jnp.int32),
        )

    def staggered(self, env_state: State, key: jax.Array) -> State:
        """The training envs' first episodes cut at steps drawn for all n envs of the run (so a
        data-parallel run cuts its envs as the single-device run does)."""
        elapsed = jax.random.randint(key, (self.n,), 0, self.config.episode_length)
        return jax.vmap(lambda state, steps: wrappers.with_elapsed_steps(self.train_env, state, steps))(
            env_state, self.own_rows(elapsed)
        )

    def idle_evaluations(self, key_env: jax.Array, sac_state) -> EvalSlots | None:
        """The carry's evaluations before the first: none without fused evaluation."""
        return None

    def training_actions(self, carry: Carry) -> tuple[jax.Array, jax.Array]:
        """The actions of the next batched step, and the key that remains."""
        key, key_policy, key_random = jax.random.split(carry.key, 3)
        obs = carry.env_state.obs  # (n, obs), this device's n/N rows when data-parallel
        policy_action = self.agent.act(carry.sac, obs, self.own(key_policy))
        random_action = jax.random.uniform(self.own(key_random), policy_action.shape, minval=-1.0, maxval=1.0)
        return jnp.where(carry.env_steps < self.config.start_steps, random_action, policy_action), key

    def step_envs(self, env_state: State, action: jax.Array) -> State:
        """One step of a batch of envs; the resets of ended episodes are computed only in steps where
        one ended in some agent's batch (the agents' vmap axis is named, so the condition is one).
        Data-parallel, each device takes its own condition over its own envs; the `pmax` over the
        vmap axis needs shard_map's varying-axes checks off (sharding.py turns them off)."""
        return self.train_env.step_batch(env_state, action, axis_names=(AGENTS,))

    def collect(self, carry: Carry) -> Carry:
        action, key = self.training_actions(carry)
        return self.record(carry, key, action, self.step_envs(carry.env_state, action))

    def record(self, carry: Carry, key: jax.Array, action: jax.Array, env_state: State) -> Carry:
        """The carry after the training envs took `action` and reached `env_state`."""
        obs = carry.env_state.obs
        # A time-out (truncation) bootstraps unless the config makes it terminal.
        terminal = env_state.done
        if not self.config.timeout_terminal:
            terminal = terminal * (1.0 - env_state.info["truncation"])
        transition = Transition(
            obs=obs,
            action=action,
            reward=env_state.reward,
            next_obs=env_state.info["terminal_obs"],
            terminal=terminal,
        )
        sac_state = carry.sac
        if self.sac.normalize_observations:  # with every device's observations
            stats = normalizer.update(sac_state.obs_stats, obs, self.axis)
            sac_state = sac_state._replace(obs_stats=stats)
        priorities = carry.priorities
        if self.prioritized:  # new rows get the largest priority so far, so each is soon replayed
            new_rows = replay.write_index(carry.buffer, self.local_envs)
            top = jnp.full((self.local_envs,), priorities.max_priority)
            priorities = priority.set(priorities, new_rows, top)
        return carry._replace(
            sac=sac_state,
            env_state=env_state,
            buffer=replay.insert(carry.buffer, transition),
            key=key,
            env_steps=carry.env_steps + self.n,
            priorities=priorities,
        )

    def prefill_one(self, carry: Carry) -> Carry:
        steps = self.schedule.prefill_steps
        return jax.lax.fori_loop(0, steps, lambda _, c: strongly_typed(self.collect(c), c), carry)

    def drawn_index(self, carry: Carry, key_sample: jax.Array, kind: str) -> jax.Array:
        """(k, batch) the rows of a step's k updates, drawn at once, uniformly or by ERE's windows."""
        config, k, shards = self.config, self.k, self.shards
        shape = (k, self.local_batch)
        if kind == "ere":
            eta = sampling.annealed_eta(config.ere_eta, carry.env_steps, config.total_steps)
            updates = carry.sac.step + jnp.arange(k, dtype=jnp.int32)
            windows = sampling.ere_windows(
                carry.buffer.size * shards, updates, eta, config.ere_min_window, config.episode_length
            )
            windows = -(-windows // shards)  # each shard's share of the global window
            return replay.recent_index(carry.buffer, self.own(key_sample), shape, windows[:, None])
        return replay.uniform_index(carry.buffer, self.own(key_sample), shape)

    def drawn_updates(self, carry: Carry, key_sample: jax.Array, key_update: jax.Array) -> tuple[Carry, dict]:
        """The k updates of a step with uniform or ERE sampling: one draw of rows for all k
        updates, then a scan over them."""
        # The program's one sampling: the run's, or that of all its variants.
        index = self.drawn_index(carry, key_sample, self.drawn_kinds[0])
        return self.updates_on(carry, index, key_update)

    def updates_on(self, carry: Carry, index: jax.Array, key_update: jax.Array) -> tuple[Carry, dict]:
        """The k updates of a step on the rows `index` (k, batch)."""

        def update_step(sac_state, xs):
            batch, update_key = xs
            return self.agent.update(sac_state, batch, update_key)

        xs = (replay.take(carry.buffer, index), jax.random.split(key_update, self.k))
        sac_state, metrics = jax.lax.scan(update_step, carry.sac, xs)
        return carry._replace(sac=sac_state), metrics

    def prioritized_updates(
        self, carry: Carry, key_sample: jax.Array, key_update: jax.Array, drawn: jax.Array | None = None
    ) -> tuple[Carry, dict]:
        """The k updates of a step with prioritised replay. Each draws its own batch from the
        priorities as the previous update left them, as in the paper, rather than one draw for all
        k; the sampled rows then get the priority (|TD error| + eps)^alpha. With `drawn` (k, batch,
        from `mixed_updates`), an agent that is not PER trains on those rows instead, with
        importance weights of 1.
        """
        config = self.config
        # beta rises to 1 on the same linear schedule as ERE's eta.
        beta = sampling.annealed_eta(config.per_beta, carry.env_steps, config.total_steps)
        is_per = None if drawn is None else carry.sampler == study.SAMPLERS.index("per")

        def update_step(c, xs):
            sac_state, tree = c
            sample_key, update_key, drawn_rows = xs
            index, probability = priority.sample(tree, sample_key, self.sac.batch_size)
            weights = priority.weights(probability, carry.buffer.size, beta)
            if drawn_rows is not None:
                index = jnp.where(is_per, index, drawn_rows)
                weights = jnp.where(is_per, weights, jnp.ones_like(weights))
            batch = replay.take(carry.buffer, index)
            sac_state, metrics, td_abs = self.agent.prioritized_update(sac_state, batch, weights, update_key)
            tree = priority.set(tree, index, (td_abs + config.per_eps) ** config.per_alpha)
            return (sac_state, tree), metrics

        xs = (jax.random.split(key_sample, self.k), jax.random.split(key_update, self.k), drawn)
        (sac_state, tree), metrics = jax.lax.scan(update_step, (carry.sac, carry.priorities), xs)
        return carry._replace(sac=sac_state, priorities=tree), metrics

    def mixed_updates(self, carry: Carry, key_sample: jax.Array, key_update: jax.Array) -> tuple[Carry, dict]:
        """The k updates of a step in a program whose agents sample differently (study.samplers).
        Each agent draws its rows every way the program's agents do, from the keys its variant
        alone would use (one draw for all k updates for uniform or ERE, one prioritised draw per
        update), and trains on those of its own sampling. Where some agent is PER, every agent
        keeps its sum tree up to date (only PER's is read): that costs what a PER agent's tree
        costs, and keeps the program free of per-agent branches."""
        by_kind = {kind: self.drawn_index(carry, key_sample, kind) for kind in self.drawn_kinds}
        drawn = by_kind[self.drawn_kinds[0]]
        for kind in self.drawn_kinds[1:]:
            drawn = jnp.where(carry.sampler == study.SAMPLERS.index(kind), by_kind[kind], drawn)
        if self.prioritized:
            return self.prioritized_updates(carry, key_sample, key_update, drawn)
        return self.updates_on(carry, drawn, key_update)

    def update_step(self, carry: Carry) -> tuple[Carry, tuple[dict, jax.Array | None]]:
        """The updates that follow a batched env step; per-step mean metrics and the guard's flags."""
        key, key_sample, key_update = jax.random.split(carry.key, 3)
        if self.mixed_sampling:
            updates = self.mixed_updates
        elif self.prioritized:
            updates = self.prioritized_updates
        else:
            updates = self.drawn_updates
        carry, metrics = updates(carry, key_sample, key_update)
        bad = guard.nonfinite_flags(metrics) if self.check_finite else None
        return carry._replace(key=key), (jax.tree.map(jnp.mean, metrics), bad)

    def train_step(self, carry: Carry, _) -> tuple[Carry, tuple[dict, jax.Array, jax.Array]]:
        carry, (metrics, bad) = self.update_step(self.collect(carry))
        return carry, (metrics, bad, carry.env_steps)

    def scan_chunk(self, carry: Carry, step) -> tuple[Carry, dict]:
        """A chunk of `step(carry, index)`s, and its metrics: their mean, over the steps that
        updated when `step` says which did (a 4th output), plus the guard's first bad steps."""

        def typed_step(c: Carry, index: jax.Array):
            stepped, outputs = step(c, index)
            return strongly_typed(stepped, c), outputs

        steps_of_chunk = jnp.arange(self.schedule.chunk_steps, dtype=jnp.int32)
        carry, (metrics, bad, steps, *updated) = jax.lax.scan(typed_step, carry, steps_of_chunk)
        if updated:  # the mean over the steps that did update (NaN if none did)
            weight = updated[0].astype(jnp.float32)
            metrics = jax.tree.map(lambda x: jnp.sum(x * weight) / jnp.sum(weight), metrics)
        else:
            metrics = jax.tree.map(jnp.mean, metrics)
        if self.check_finite:
            metrics.update(guard.first_nonfinite_steps(bad, steps, carry.sac, carry.env_steps))
        return carry, metrics

    def train_chunk_one(self, carry: Carry) -> tuple[Carry, dict]:
        return self.scan_chunk(carry, self.train_step)

    def evaluate_one(self, carry: Carry, key: jax.Array) -> EvalResult:
        def policy(obs: jax.Array) -> jax.Array:
            return self.agent.act_deterministic(carry.sac, obs)

        config = self.config
        return run_episodes(self.episode_env, policy, key, config.eval_episodes, config.episode_length)[0]
