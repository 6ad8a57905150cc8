"""A batched, jitted environment of this package as a `gymnasium.vector.VectorEnv` (NumPy in and out).

`envs.as_gymnasium(name, num_envs)` builds one. Every `step` is one compiled call that steps all
`num_envs` copies with `jax.vmap` and starts new episodes where the autoreset mode says, computing
the resets only in steps where some episode needs one. Its conventions are those of Gymnasium's own
vector environments (`SyncVectorEnv`, Gymnasium 1.x):

- actions are in the task's control range (`single_action_space`, as Gymnasium's `<Task>-v5`);
  observations are float32, as MJX computes them (Gymnasium's MuJoCo tasks declare float64);
- `terminations` are the task's own ends, `truncations` the time limit's (`episode_length` steps,
  Gymnasium's TimeLimit: a step can be both);
- autoreset `NextStep` (Gymnasium's default): the step after an episode ended ignores that env's
  action, starts its next episode and reports reward 0, not terminated, not truncated; `SameStep`:
  the step that ends an episode already returns the next episode's first observation, and the
  last one is in `infos["final_obs"]` (an object array, None where no episode ended; mask
  `infos["_final_obs"]`), that step's infos in `infos["final_info"]`; `Disabled`: episodes restart
  only through `reset(options={"reset_mask": mask})`;
- `infos` holds the task's per-step metrics under Gymnasium's names (`reward_survive`,
  `x_velocity`, ...), each with its `_name` mask of the envs it describes.

`reset(seed=s)` draws the episodes' reset noise from `jax.random.PRNGKey(s)`; later resets and
autoresets go on from that key.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import Env, State
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from envs import wrappers


def _select(mask: jax.Array, fresh: State, state: State) -> State:
    """`fresh` in the envs where `mask` (num_envs,) is set, `state` in the others, in `state`'s dtypes."""

    def pick(new, old):
        cond = jnp.reshape(mask, mask.shape + (1,) * (old.ndim - 1))
        return jnp.where(cond, new, old).astype(old.dtype)

    return jax.tree.map(pick, fresh, state)


def _advance(env: Env, state, actions, key, limit, reset_before, same_step):
    """One step of every env, then the resets: of the envs in `reset_before` (NextStep: the
    episode ended in the previous step; the action is ignored and the step reports reward 0 and no
    end) and, with `same_step`, of the envs whose episode ends in this step. `limit` is the time
    limit, an argument rather than a constant of the program, so that one compile serves every limit."""
    num_envs = actions.shape[0]
    limited = wrappers.TimeLimit(env, limit)
    stepped = jax.vmap(limited.step)(state, actions)
    terminated = (stepped.done > 0) & (stepped.info["truncation"] == 0)
    truncated = stepped.info["steps"] >= limit
    to_reset = reset_before | (same_step & (terminated | truncated))
    key, reset_key = jax.random.split(key)

    def with_resets(stepped):
        return _select(to_reset, jax.vmap(limited.reset)(jax.random.split(reset_key, num_envs)), stepped)

    # Under vmap a reset costs an MJX forward pass per env, so it runs only when some env needs it.
    after = jax.lax.cond(jnp.any(to_reset), with_resets, lambda stepped: stepped, stepped)
    # The carry keeps the reset's dtypes exactly (no weak types), so the step compiles once.
    after = jax.tree.map(lambda x, like: jax.lax.convert_element_type(x, like.dtype), after, state)
    out = dict(
        obs=after.obs,
        reward=jnp.where(reset_before, 0.0, stepped.reward),
        terminated=terminated & ~reset_before,
        truncated=truncated & ~reset_before,
        final_obs=stepped.obs,
        metrics=stepped.metrics,
    )
    return after, key, out


class Programs(NamedTuple):
    """The jitted functions of a vector env of one env and batch size; any time limit shares them."""

    reset: Callable  # key -> batched State of fresh episodes
    advance: Callable  # see _advance
    select: Callable  # see _select


def programs(env: Env, num_envs: int) -> Programs:
    limited = wrappers.TimeLimit(env, 1)  # its reset does not read the limit
    return Programs(
        reset=jax.jit(lambda key: jax.vmap(limited.reset)(jax.random.split(key, num_envs))),
        advance=jax.jit(functools.partial(_advance, env)),
        select=jax.jit(_select),
    )


class MjxVectorEnv(VectorEnv):
    """`num_envs` copies of a Brax-interface env (see the module's docstring for the conventions).
    `jitted`: the `programs(env, num_envs)` to use, for vector envs that share them."""

    def __init__(
        self,
        env: Env,
        num_envs: int,
        episode_length: int,
        autoreset_mode=AutoresetMode.NEXT_STEP,
        jitted: Programs | None = None,
    ):
        if not isinstance(num_envs, int | np.integer) or num_envs <= 0:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if not isinstance(episode_length, int | np.integer) or episode_length <= 0:
            raise ValueError(f"episode_length must be a positive integer, got {episode_length!r}")
        self.autoreset_mode = AutoresetMode(autoreset_mode)
        self.num_envs = int(num_envs)
        self.episode_length = int(episode_length)
        self.metadata = {"autoreset_mode": self.autoreset_mode, "render_modes": []}
        low, high = wrappers.action_bounds(env)
        self.single_action_space = spaces.Box(low, high, dtype=np.float32)
        self.single_observation_space = spaces.Box(-np.inf, np.inf, (env.observation_size,), np.float32)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.brax_env = wrappers.TimeLimit(env, self.episode_length)
        self._jitted = jitted or programs(env, self.num_envs)
        self._limit = jnp.int32(self.episode_length)
        self._same_step = jnp.asarray(self.autoreset_mode == AutoresetMode.SAME_STEP)
        self._state: State | None = None
        self._key: jax.Array | None = None
        self._ended = np.zeros(self.num_envs, bool)  # the episode ended in the last step

    @property
    def state(self) -> State:
        """The batched Brax State of the envs (TimeLimit's step count in `info["steps"]`)."""
        if self._state is None:
            raise RuntimeError("call reset() first")
        return self._state

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._key = jax.random.PRNGKey(seed)
        elif self._key is None:
            self._key = jax.random.PRNGKey(self.np_random.integers(2**31))
        mask = (options or {}).get("reset_mask")
        if mask is not None:
            if self._state is None:
                raise RuntimeError("reset(options={'reset_mask': ...}) needs a first reset() of every env")
            mask = self._checked_mask(mask)
        self._key, key = jax.random.split(self._key)
        fresh = self._jitted.reset(key)
        if mask is None:
            self._state = fresh
            self._ended[:] = False
        else:
            self._state = self._jitted.select(jnp.asarray(mask), fresh, self._state)
            self._ended[mask] = False
        return np.array(self._state.obs), {}

    def step(self, actions):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        actions = np.asarray(actions, np.float32)
        if actions.shape != self.action_space.shape:
            raise ValueError(f"actions of shape {actions.shape}; this env takes {self.action_space.shape}")
        reset_before = np.zeros(self.num_envs, bool)
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            reset_before = self._ended.copy()
        elif self.autoreset_mode == AutoresetMode.DISABLED and self._ended.any():
            raise RuntimeError(
                f"envs {np.flatnonzero(self._ended).tolist()} ended their episodes; with autoreset_mode "
                "Disabled, reset(options={'reset_mask': mask}) them before the next step"
            )
        self._state, self._key, out = self._jitted.advance(
            self._state, actions, self._key, self._limit, jnp.asarray(reset_before), self._same_step
        )
        # Writable copies, as Gymnasium's own vector envs return (JAX's host arrays are read-only).
        out = jax.tree.map(np.array, jax.device_get(out))
        terminated, truncated = out["terminated"], out["truncated"]
        ended = terminated | truncated
        self._ended = ended
        stepped = ~reset_before
        infos: dict = {}
        if self.autoreset_mode == AutoresetMode.SAME_STEP and ended.any():
            final_obs = np.full(self.num_envs, None, dtype=object)
            for i in np.flatnonzero(ended):
                final_obs[i] = out["final_obs"][i]
            infos["final_obs"], infos["_final_obs"] = final_obs, ended.copy()
            infos["final_info"] = _with_masks(out["metrics"], ended)
            infos["_final_info"] = ended.copy()
            stepped = ~ended  # the others' infos are those of the reset, which has none
        infos.update(_with_masks(out["metrics"], stepped))
        rewards = np.asarray(out["reward"], np.float64)
        return out["obs"], rewards, terminated, truncated, infos

    def _checked_mask(self, mask) -> np.ndarray:
        # The same rules as Gymnasium's SyncVectorEnv.
        if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_ or mask.shape != (self.num_envs,):
            raise ValueError(f"options['reset_mask'] must be a bool NumPy array of shape ({self.num_envs},)")
        if not mask.any():
            raise ValueError("options['reset_mask'] must select at least one env")
        return mask

    def close_extras(self, **kwargs) -> None:
        self._state = None


def _with_masks(metrics: dict, mask: np.ndarray) -> dict:
    """Each metric (num_envs,) with its `_name` mask, where `mask` selects any env; as Gymnasium's
    vector envs report infos."""
    if not mask.any():
        return {}
    out = {}
    for name, value in metrics.items():
        out[name], out[f"_{name}"] = value.copy(), mask.copy()
    return out
