"""Pendulum swing-up in pure JAX: the cheap continuous-control task for tests and CPU runs.

The dynamics, observation, reward and reset follow Gymnasium's Pendulum-v1: obs (cos th, sin th,
th_dot), a torque in [-2, 2], reward -(th^2 + 0.1 th_dot^2 + 0.001 u^2), 200-step episodes (the
time limit is applied by the training loop's TimeLimit), never terminates.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State

MAX_SPEED = 8.0
MAX_TORQUE = 2.0
DT = 0.05
GRAVITY = 10.0
MASS = 1.0
LENGTH = 1.0
EPISODE_LENGTH = 200


def _angle_normalize(x: jax.Array) -> jax.Array:
    return ((x + jnp.pi) % (2 * jnp.pi)) - jnp.pi


class Pendulum(Env):
    action_low = (-MAX_TORQUE,)
    action_high = (MAX_TORQUE,)
    dt = DT

    def _obs(self, q: jax.Array) -> jax.Array:
        th, th_dot = q[0], q[1]
        return jnp.stack([jnp.cos(th), jnp.sin(th), th_dot])

    def reset(self, rng: jax.Array) -> State:
        q = jax.random.uniform(rng, (2,), minval=jnp.array([-jnp.pi, -1.0]), maxval=jnp.array([jnp.pi, 1.0]))
        zero = jnp.zeros((), jnp.float32)
        return State(pipeline_state=q, obs=self._obs(q), reward=zero, done=zero)

    def step(self, state: State, action: jax.Array) -> State:
        th, th_dot = state.pipeline_state[0], state.pipeline_state[1]
        u = jnp.clip(action[0], -MAX_TORQUE, MAX_TORQUE)
        cost = _angle_normalize(th) ** 2 + 0.1 * th_dot**2 + 0.001 * u**2
        new_th_dot = th_dot + (3 * GRAVITY / (2 * LENGTH) * jnp.sin(th) + 3.0 / (MASS * LENGTH**2) * u) * DT
        new_th_dot = jnp.clip(new_th_dot, -MAX_SPEED, MAX_SPEED)
        q = jnp.stack([th + new_th_dot * DT, new_th_dot])
        return state.replace(pipeline_state=q, obs=self._obs(q), reward=-cost, done=jnp.zeros_like(cost))

    @property
    def observation_size(self) -> int:
        return 3

    @property
    def action_size(self) -> int:
        return 1

    @property
    def backend(self) -> str:
        return "jax"

    def render_scene(self):
        """(MuJoCo model, pipeline state -> qpos) for drawing: a pole on a hinge, upright at 0."""
        import mujoco

        return mujoco.MjModel.from_xml_string(_RENDER_XML), lambda q: q[:1]


# Only for pictures: the dynamics above are Gymnasium's closed form, not MuJoCo's.
_RENDER_XML = """
<mujoco>
  <visual><global offwidth="1280" offheight="960" azimuth="90" elevation="-10"/></visual>
  <worldbody>
    <light pos="0 -2 3" dir="0 1 -1"/>
    <geom type="plane" size="2 2 0.1" pos="0 0 -1.2" rgba=".85 .85 .85 1"/>
    <body>
      <joint name="hinge" type="hinge" axis="0 1 0"/>
      <geom type="capsule" fromto="0 0 0 0 0 1" size="0.05" rgba=".8 .3 .2 1"/>
    </body>
  </worldbody>
</mujoco>
"""
