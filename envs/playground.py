"""MuJoCo Playground's DM Control Suite tasks behind Brax's `Env` interface (optional extra).

    pip install -e ".[playground]"      then      envs.make("playground-CheetahRun")

Playground's environments keep their MJX data in `State.data` and carry their own state class; this
adapter maps them onto Brax's `State` (data in `pipeline_state`) so that the project's wrappers and
training loop use them unchanged.
"""

from __future__ import annotations

import jax
import numpy as np
from brax.envs.base import Env, State

PREFIX = "playground-"


class PlaygroundEnv(Env):
    def __init__(self, name: str, **kwargs):
        from mujoco_playground import registry

        self.name = name
        # Playground 0.2 defaults to MJX's Warp implementation, which cannot be vmapped by the
        # training loop (its FFI call leaks batch tracers); the JAX implementation can.
        overrides = {"impl": "jax", **kwargs.pop("config_overrides", {})}
        self.env = registry.load(name, config_overrides=overrides, **kwargs)
        ctrl_range = np.asarray(self.env.mj_model.actuator_ctrlrange, np.float32)
        self.action_low, self.action_high = ctrl_range[:, 0], ctrl_range[:, 1]
        self._state_cls = None

    def _to_brax(self, state) -> State:
        self._state_cls = type(state)
        return State(
            pipeline_state=state.data,
            obs=state.obs,
            reward=state.reward,
            done=state.done,
            metrics=dict(state.metrics),
            info=dict(state.info),
        )

    def reset(self, rng: jax.Array) -> State:
        return self._to_brax(self.env.reset(rng))

    def step(self, state: State, action: jax.Array) -> State:
        if self._state_cls is None:  # step before any reset in this process: build the class once
            self._to_brax(jax.eval_shape(self.env.reset, jax.random.PRNGKey(0)))
        inner = self._state_cls(
            data=state.pipeline_state,
            obs=state.obs,
            reward=state.reward,
            done=state.done,
            metrics=dict(state.metrics),
            info=dict(state.info),
        )
        return self._to_brax(self.env.step(inner, action))

    @property
    def observation_size(self) -> int:
        return int(self.env.observation_size)

    @property
    def action_size(self) -> int:
        return int(self.env.action_size)

    @property
    def backend(self) -> str:
        return "mjx"


def suite_names() -> list[str]:
    """DM Control Suite task names Playground provides, or [] when it is not installed."""
    try:
        from mujoco_playground import dm_control_suite
    except ImportError:
        return []
    return list(dm_control_suite.ALL_ENVS)


def make(name: str, **kwargs) -> Env:
    task = name.removeprefix(PREFIX)
    try:
        import mujoco_playground  # noqa: F401
    except ImportError:
        raise ImportError(
            f"{name} needs MuJoCo Playground; install it with pip install -e '.[playground]'"
        ) from None
    return PlaygroundEnv(task, **kwargs)
