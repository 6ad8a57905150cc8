"""Wrappers that turn a Brax-style environment into what the training loop needs.

Composition used by `sac_jax`: AutoReset(TimeFeature?(TimeLimit(ActionRescale(env)))).
All are pure and act on one unbatched environment; the caller vmaps (or, for a batch of envs,
calls AutoReset.step_batch, which skips the resets where no episode ended).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import Env, State, Wrapper


def action_bounds(env: Env) -> tuple[np.ndarray, np.ndarray]:
    """The environment's control range (low, high), each (A,)."""
    base = env.unwrapped
    if hasattr(base, "action_low"):
        return np.asarray(base.action_low, np.float32), np.asarray(base.action_high, np.float32)
    sys = getattr(base, "sys", None)
    ctrl_range = getattr(getattr(sys, "actuator", None), "ctrl_range", None)
    if ctrl_range is not None:
        ctrl_range = np.asarray(ctrl_range, np.float32)
        return ctrl_range[:, 0], ctrl_range[:, 1]
    ones = np.ones((env.action_size,), np.float32)
    return -ones, ones


class ActionRescale(Wrapper):
    """Maps actions from [-1, 1] to the environment's control range (report section 3.8)."""

    def __init__(self, env: Env):
        super().__init__(env)
        low, high = action_bounds(env)
        self._center = jnp.asarray((high + low) / 2)
        self._half_range = jnp.asarray((high - low) / 2)

    def step(self, state: State, action: jax.Array) -> State:
        return self.env.step(state, self._center + self._half_range * action)


class TimeLimit(Wrapper):
    """Ends episodes after `episode_length` steps and flags them in info["truncation"].

    A truncated step has done = 1 and truncation = 1; a true termination has done = 1 and
    truncation = 0, so a learner bootstraps through the first and not the second.
    """

    def __init__(self, env: Env, episode_length: int):
        super().__init__(env)
        self.episode_length = episode_length

    def reset(self, rng: jax.Array) -> State:
        state = self.env.reset(rng)
        state.info["steps"] = jnp.zeros((), jnp.int32)
        state.info["truncation"] = jnp.zeros((), jnp.float32)
        return state

    def step(self, state: State, action: jax.Array) -> State:
        steps = state.info["steps"]
        state = self.env.step(state, action)
        steps = steps + 1
        terminated = state.done.astype(jnp.float32)
        out_of_time = (steps >= self.episode_length).astype(jnp.float32)
        state.info["steps"] = steps
        state.info["truncation"] = out_of_time * (1.0 - terminated)
        return state.replace(done=jnp.maximum(terminated, out_of_time))


class TimeFeature(Wrapper):
    """Appends the remaining fraction of the episode, 1 - t / T, to the observation.

    The time-aware observation of Pardo et al. (report section 5.3). Must wrap a TimeLimit.
    """

    def __init__(self, env: Env, episode_length: int):
        super().__init__(env)
        self.episode_length = episode_length

    def _with_time(self, state: State) -> State:
        remaining = 1.0 - state.info["steps"].astype(jnp.float32) / self.episode_length
        return state.replace(obs=jnp.concatenate([state.obs, remaining[None]], axis=-1))

    def reset(self, rng: jax.Array) -> State:
        return self._with_time(self.env.reset(rng))

    def step(self, state: State, action: jax.Array) -> State:
        inner = state.replace(obs=state.obs[..., :-1])
        return self._with_time(self.env.step(inner, action))

    @property
    def observation_size(self) -> int:
        return self.env.observation_size + 1


def with_elapsed_steps(env: Env, state: State, steps: jax.Array) -> State:
    """`state`, a reset state of `env` (unbatched), as if its episode had already run `steps` steps:
    its TimeLimit ends it `steps` steps sooner, and a TimeFeature in `env` shows the time left.

    Staggered starts (`TrainConfig.stagger_episode_starts`): envs reset together start and end
    their episodes together for as long as none terminates (HalfCheetah never does), so the newest
    rows of the replay all come from one phase of the episode. Cutting each env's first episode at
    its own step spreads their phases from the first time-out on; the physics state is untouched."""
    info = dict(state.info)
    info["steps"] = jnp.asarray(steps, jnp.int32)
    obs = state.obs
    layer = env
    while isinstance(layer, Wrapper):
        if isinstance(layer, TimeFeature):
            obs = obs.at[-1].set(1.0 - info["steps"].astype(jnp.float32) / layer.episode_length)
        layer = layer.env
    if "terminal_obs" in info:
        info["terminal_obs"] = obs
    return state.replace(obs=obs, info=info)


class AutoReset(Wrapper):
    """Starts a fresh random episode after each `done`, keeping the finished episode's last obs.

    Every episode draws its own reset key, so reset noise differs between episodes. After a step,
    info["terminal_obs"] is the observation the transition actually led to (the final observation
    when the episode ended there), while `obs` is already the first observation of the next episode.
    `reward`, `done` and info["truncation"] describe the step just taken.
    """

    def reset(self, rng: jax.Array) -> State:
        rng, reset_rng = jax.random.split(rng)
        return self.adopt(self.env.reset(reset_rng), rng)

    @staticmethod
    def adopt(state: State, rng: jax.Array) -> State:
        """A state of the wrapped env made a state of this one; `rng` seeds its later resets."""
        state.info["reset_key"] = rng
        state.info["terminal_obs"] = state.obs
        return state

    def step(self, state: State, action: jax.Array) -> State:
        dtypes = _dtypes(state)
        key, reset_key = jax.random.split(state.info["reset_key"])
        stepped = self.env.step(_inner(state), action)
        merged = _start_next_episodes(stepped, self.env.reset(reset_key))
        return _cast(dtypes, _with_own_keys(merged, key, stepped.obs))

    def step_batch(self, state: State, action: jax.Array, axis_names: tuple[str, ...] = ()) -> State:
        """`jax.vmap(self.step)` over a batch of envs (leading axis), with the batch's resets
        computed only in steps where some episode ended.

        Under vmap a per-env branch computes both of its sides, so `step` pays a full reset (an MJX
        forward pass) at every step; here the resets sit behind one `lax.cond` on "any episode
        ended", and a step with none skips them. The values are those of `jax.vmap(self.step)`.
        `axis_names`: named vmap axes the batch is itself mapped over (e.g. seeds); the condition
        is taken over them too (a scalar `pmax`), since a condition that varies along a vmapped
        axis would turn the cond back into a select of both sides.
        """
        dtypes = _dtypes(state)
        keys = jax.vmap(jax.random.split)(state.info["reset_key"])
        key, reset_key = keys[:, 0], keys[:, 1]
        stepped = jax.vmap(self.env.step)(_inner(state), action)
        any_done = jnp.any(stepped.done != 0).astype(jnp.int32)
        for name in axis_names:
            any_done = jax.lax.pmax(any_done, name)

        def with_resets(stepped: State) -> State:
            return jax.vmap(_start_next_episodes)(stepped, jax.vmap(self.env.reset)(reset_key))

        merged = jax.lax.cond(any_done > 0, with_resets, lambda stepped: stepped, stepped)
        return _cast(dtypes, _with_own_keys(merged, key, stepped.obs))


def _inner(state: State) -> State:
    """`state` as the wrapped env knows it: without AutoReset's own info entries."""
    return state.replace(info={k: v for k, v in state.info.items() if k not in _OWN_KEYS})


def _start_next_episodes(stepped: State, fresh: State) -> State:
    """`stepped` where its episode goes on; the fresh episode `fresh` where it ended (done).
    `reward`, `done` and info["truncation"] stay those of the step taken."""
    done = stepped.done.astype(bool)

    def pick(fresh_leaf, stepped_leaf):
        cond = jnp.reshape(done, done.shape + (1,) * (stepped_leaf.ndim - done.ndim))
        return jnp.where(cond, fresh_leaf, stepped_leaf)

    info = dict(stepped.info)
    for name, value in stepped.info.items():
        if name != "truncation" and name in fresh.info:
            info[name] = jax.tree.map(pick, fresh.info[name], value)
    return stepped.replace(
        pipeline_state=jax.tree.map(pick, fresh.pipeline_state, stepped.pipeline_state),
        obs=pick(fresh.obs, stepped.obs),
        info=info,
    )


def _with_own_keys(state: State, reset_key: jax.Array, terminal_obs: jax.Array) -> State:
    info = dict(state.info)
    info["reset_key"] = reset_key
    info["terminal_obs"] = terminal_obs
    return state.replace(info=info)


def _dtypes(state: State):
    """The dtype of each leaf of `state`, taken before a step (Brax's envs update the metrics dict
    of the state they are given in place)."""
    return jax.tree.map(lambda leaf: jnp.asarray(leaf).dtype, state)


def _cast(dtypes, state: State) -> State:
    """`state` with the leaves' `dtypes` of the state it was stepped from.

    Several of Brax's envs return a few fields (a constant reward, a metric) as Python or weakly
    typed floats after a step where their reset gave float32 arrays, so a jitted step would compile
    once for the state that reset returns and again for the one it returns itself. The cast changes
    no value."""
    if jax.tree.structure(dtypes) != jax.tree.structure(state):
        return state  # an env whose state changes its structure; jax.lax.scan would refuse it anyway
    return jax.tree.map(lambda dtype, leaf: jnp.asarray(leaf, dtype), dtypes, state)


_OWN_KEYS = ("reset_key", "terminal_obs")
