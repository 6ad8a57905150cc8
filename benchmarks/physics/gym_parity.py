"""Steps a project task and its Gymnasium v5 original side by side; prints the largest differences.

    JAX_ENABLE_X64=1 python benchmarks/physics/gym_parity.py hopper --starts 3 --steps 50

Run as a subprocess by tests/test_gym_parity.py so that float64 stays out of the other tests. Start
states: Gymnasium resets with different seeds, and states a few steps before a termination found by
a random rollout (for tasks that terminate). Actions: uniform over the action space, shared.

Three comparisons per start state, all along Gymnasium's own trajectory:
- synced: at every step the project's env starts from Gymnasium's exact state (its whole MjData,
  moved to MJX, solver warm start included) and takes that one step. This checks the task's
  definition (physics, observation, reward, termination) with no accumulated error, so its
  tolerances can be tight.
- free: the project's env runs on from the start state on its own. Rounding differences between the
  engines grow along the trajectory, as far as the dynamics amplify them.
- nudged: Gymnasium against itself, started 1e-12 apart in qpos. It measures how far the dynamics
  alone amplify a rounding-sized difference over the same steps: the scale against which the free
  run's error is read.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from envs import PHYSICS
from envs.originals import GYMNASIUM_IDS as GYM_IDS
from envs.originals import make_gymnasium

# How far apart the nudged Gymnasium run starts, in every qpos entry.
NUDGE = 1e-12


def max_abs(a, b) -> float:
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))))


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


def put_like(mj_model, reference, mj_data):
    """`mj_data` moved to MJX with the dtypes of `reference`, an MJX Data of the same model (or, for
    the warp physics, its fields as a `PhysicsState` like `reference`).

    `compare` compiles the step once, for the env's own state (about 40 s on a CPU), and runs it on
    both; under float64 `mjx.put_data` gives the contacts' geom ids as int32 where the env's state
    holds int64 (small integers: the cast changes no value)."""
    import jax
    from mujoco import mjx

    from envs.warp_physics import PhysicsState

    if isinstance(reference, PhysicsState):
        return PhysicsState.from_c(mj_data, like=reference)
    return jax.tree.map(lambda ref, x: x.astype(ref.dtype), reference, mjx.put_data(mj_model, mj_data))


def gymnasium_env(task: str, solver=None):
    """Gymnasium's env for `task`, its constraint solver replaced by `solver` if one is given."""

    gym_env = make_gymnasium(task).unwrapped
    if solver is not None:
        gym_env.model.opt.solver = solver
    return gym_env


def compare(
    task: str, starts: int, steps: int, seed: int, project_solver: bool = False, physics: str = "jax"
) -> dict:
    """With `project_solver`, Gymnasium's C model uses the project's solver (Humanoid: Newton, not
    PGS), so that what is compared is the task's definition, not the two solvers' answers.
    `physics`: MJX's implementation the project's env steps with ("jax" or "warp")."""
    import jax
    import mujoco

    import envs

    env = envs.make(task, physics=physics)
    solver = env.mj_model.opt.solver if project_solver else None
    gym_env = gymnasium_env(task, solver)
    reset_to = jax.jit(env.reset_to)
    step = None

    rng = np.random.default_rng(seed)

    start_states = []
    for s in range(starts):
        gym_env.reset(seed=s)
        start_states.append(("reset", gym_env.data.qpos.copy(), gym_env.data.qvel.copy()))
    near = near_termination_states(gym_env, rng, before=5)
    if near is not None:
        start_states.append(("near-termination", *near))

    nudged_env = gymnasium_env(task, solver)
    runs = []
    for kind, qpos, qvel in start_states:
        # As Gymnasium's reset does: clear the data (contact forces included), then set the state.
        mujoco.mj_resetData(gym_env.model, gym_env.data)
        gym_env.set_state(qpos, qvel)
        mujoco.mj_resetData(nudged_env.model, nudged_env.data)
        nudged_env.set_state(qpos + NUDGE, qvel)
        gym_obs = gym_env._get_obs()
        state = reset_to(qpos, qvel)
        if step is None:
            # Compiled once, ahead of time: the synced and the free steps run this one program, and
            # a state that differs from the env's in dtype is refused instead of compiled for again.
            step = jax.jit(env.step).lower(state, np.zeros(env.action_size)).compile()
        obs_err = [max_abs(state.obs, gym_obs)]
        reward_err, qpos_err, mismatches, terminated_at = [], [], 0, None
        synced_obs_err, synced_reward_err, synced_mismatches, nudged_obs_err = [], [], 0, []
        for t in range(steps):
            action = rng.uniform(gym_env.action_space.low, gym_env.action_space.high)
            # All of Gymnasium's data, not only qpos and qvel: the kinematics it holds after a step
            # are those of the step's last physics step (rewards read them as the "before"
            # positions), and its solver's warm start is the last acceleration. The step reads
            # nothing else of the state it is given.
            gym_state = put_like(env.mj_model, state.pipeline_state, gym_env.data)
            synced = step(state.replace(pipeline_state=gym_state), action)
            gym_obs, gym_reward, gym_terminated, _, _ = gym_env.step(action)
            nudged_obs, *_ = nudged_env.step(action)
            state = step(state, action)
            obs_err.append(max_abs(state.obs, gym_obs))
            reward_err.append(abs(float(state.reward) - float(gym_reward)))
            qpos_err.append(max_abs(state.pipeline_state.qpos, gym_env.data.qpos))
            mismatches += int(bool(state.done) != bool(gym_terminated))
            synced_obs_err.append(max_abs(synced.obs, gym_obs))
            synced_reward_err.append(abs(float(synced.reward) - float(gym_reward)))
            synced_mismatches += int(bool(synced.done) != bool(gym_terminated))
            nudged_obs_err.append(max_abs(nudged_obs, gym_obs))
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
                synced_obs_err=synced_obs_err,
                synced_reward_err=synced_reward_err,
                synced_termination_mismatches=synced_mismatches,
                nudged_obs_err=nudged_obs_err,
            )
        )
    return dict(
        task=task,
        x64=bool(jax.config.jax_enable_x64),
        project_solver=project_solver,
        physics=physics,
        runs=runs,
    )


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("task", choices=sorted(GYM_IDS))
    parser.add_argument("--starts", type=int, default=3)
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--project-solver", action="store_true", help="give Gymnasium's model the project's solver"
    )
    parser.add_argument("--physics", choices=PHYSICS, default="jax", help="MJX's implementation")
    args = parser.parse_args()
    print(
        json.dumps(compare(args.task, args.starts, args.steps, args.seed, args.project_solver, args.physics))
    )


if __name__ == "__main__":
    main()
