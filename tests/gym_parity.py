"""Steps a project task and its Gymnasium v5 original side by side; prints the largest differences.

    JAX_ENABLE_X64=1 python tests/gym_parity.py hopper --starts 3 --steps 50

Run as a subprocess by tests/test_gym_parity.py so that float64 stays out of the other tests. Start
states: Gymnasium resets with different seeds, and states a few steps before a termination found by
a random rollout (for tasks that terminate). Actions: uniform over the action space, shared.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

GYM_IDS = {
    "halfcheetah": "HalfCheetah-v5",
    "hopper": "Hopper-v5",
    "walker2d": "Walker2d-v5",
    "ant": "Ant-v5",
    "humanoid": "Humanoid-v5",
    "inverted_pendulum": "InvertedPendulum-v5",
    "inverted_double_pendulum": "InvertedDoublePendulum-v5",
}


def near_termination_states(gym_env, rng, before: int, tries: int = 20):
    """(qpos, qvel) `before` steps ahead of a termination under random actions, if one occurs."""
    for attempt in range(tries):
        gym_env.reset(seed=1000 + attempt)
        history = []
        for _ in range(1000):
            history.append((gym_env.data.qpos.copy(), gym_env.data.qvel.copy()))
            _, _, terminated, _, _ = gym_env.step(
                rng.uniform(gym_env.action_space.low, gym_env.action_space.high)
            )
            if terminated:
                if len(history) > before:
                    return history[-before]
                break
    return None


def compare(task: str, starts: int, steps: int, seed: int) -> dict:
    import gymnasium as gym
    import jax
    import mujoco

    import envs

    env = envs.make(task)
    gym_env = gym.make(GYM_IDS[task]).unwrapped
    reset_to, step = jax.jit(env.reset_to), jax.jit(env.step)
    rng = np.random.default_rng(seed)

    start_states = []
    for s in range(starts):
        gym_env.reset(seed=s)
        start_states.append(("reset", gym_env.data.qpos.copy(), gym_env.data.qvel.copy()))
    near = near_termination_states(gym_env, rng, before=5)
    if near is not None:
        start_states.append(("near-termination", *near))

    runs = []
    for kind, qpos, qvel in start_states:
        # As Gymnasium's reset does: clear the data (contact forces included), then set the state.
        mujoco.mj_resetData(gym_env.model, gym_env.data)
        gym_env.set_state(qpos, qvel)
        gym_obs = gym_env._get_obs()
        state = reset_to(qpos, qvel)
        obs_err = [float(np.max(np.abs(np.asarray(state.obs) - gym_obs)))]
        reward_err, qpos_err, mismatches, terminated_at = [], [], 0, None
        for t in range(steps):
            action = rng.uniform(gym_env.action_space.low, gym_env.action_space.high)
            gym_obs, gym_reward, gym_terminated, _, _ = gym_env.step(action)
            state = step(state, action)
            obs_err.append(float(np.max(np.abs(np.asarray(state.obs) - gym_obs))))
            reward_err.append(abs(float(state.reward) - float(gym_reward)))
            qpos_err.append(float(np.max(np.abs(np.asarray(state.pipeline_state.qpos) - gym_env.data.qpos))))
            mismatches += int(bool(state.done) != bool(gym_terminated))
            # Keep stepping past a termination: the physics stays comparable, and so do the flags.
            if gym_terminated and terminated_at is None:
                terminated_at = t
        runs.append(
            dict(
                kind=kind,
                steps=len(reward_err),
                obs_err=obs_err,
                reward_err=reward_err,
                qpos_err=qpos_err,
                termination_mismatches=mismatches,
                terminated_at=terminated_at,
            )
        )
    return dict(task=task, x64=bool(jax.config.jax_enable_x64), runs=runs)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("task", choices=sorted(GYM_IDS))
    parser.add_argument("--starts", type=int, default=3)
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    print(json.dumps(compare(args.task, args.starts, args.steps, args.seed)))


if __name__ == "__main__":
    main()
