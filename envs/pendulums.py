"""Gymnasium v5 InvertedPendulum and InvertedDoublePendulum on MJX: cheap tasks for tests."""

from __future__ import annotations

import jax.numpy as jnp

from envs.mjx_env import MjxEnv


class InvertedPendulum(MjxEnv):
    xml_file = "inverted_pendulum.xml"
    frame_skip = 2
    metric_names = ("reward_survive",)

    def reset_state(self, rng):
        return self.uniform_noise(rng, 0.01)

    def observation(self, data):
        return jnp.concatenate([data.qpos, data.qvel])

    def reward(self, before, after, action):
        obs = self.observation(after)
        terminated = ~jnp.all(jnp.isfinite(obs)) | (jnp.abs(obs[1]) > 0.2)
        reward = (~terminated).astype(obs.dtype)
        return reward, terminated, {"reward_survive": reward}


class InvertedDoublePendulum(MjxEnv):
    xml_file = "inverted_double_pendulum.xml"
    frame_skip = 5
    metric_names = ("reward_survive", "distance_penalty", "velocity_penalty")

    def reset_state(self, rng):
        return self.uniform_qpos_normal_qvel(rng, 0.1)

    def observation(self, data):
        return jnp.concatenate(
            [
                data.qpos[:1],
                jnp.sin(data.qpos[1:]),
                jnp.cos(data.qpos[1:]),
                jnp.clip(data.qvel, -10.0, 10.0),
                jnp.clip(data.qfrc_constraint, -10.0, 10.0)[:1],
            ]
        )

    def reward(self, before, after, action):
        x, y = after.site_xpos[0, 0], after.site_xpos[0, 2]
        terminated = y <= 1.0
        v1, v2 = after.qvel[1], after.qvel[2]
        distance = 0.01 * x**2 + (y - 2.0) ** 2
        velocity = 1e-3 * v1**2 + 5e-3 * v2**2
        alive = 10.0 * (~terminated).astype(x.dtype)
        metrics = {"reward_survive": alive, "distance_penalty": -distance, "velocity_penalty": -velocity}
        return alive - distance - velocity, terminated, metrics
