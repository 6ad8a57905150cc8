"""What dropping the Ant's hip-capsule floor contacts (`envs.make("ant", hip_contacts=False)`)
changes in its trajectories and saves in its step time.

    python benchmarks/physics/contact_filter.py
    python benchmarks/physics/contact_filter.py --policy runs/ant-20261214-010000 --batch 1024

States are visited by the full model (uniform random actions, or a trained run's deterministic
policy). From each, both models are set to the same (qpos, qvel) with `reset_to` and take the same
actions for `--horizon` env steps; the table gives the largest observation and reward differences
after the first step and after the last, and in how many of the visited states a hip capsule was
within its contact margin of the floor (the only states where the two models can differ beyond
float rounding). A floor row runs the full model from the same states moved by one float32 rounding,
the size of difference float32 itself makes after the same steps. Then the time of one batched env
step of each model at `--batch` envs. Prints a table last and writes JSON to benchmarks/results/.
"""

from __future__ import annotations

import argparse
import json
import os

import jax
import numpy as np
from mujoco import mjx

import envs
from benchmarks.common import RESULTS, commit, device_name
from benchmarks.physics.solver_options import step_seconds
from envs import wrappers


def action_fn(env, policy):
    """(obs, key) -> action of the full-range random policy or of the trained one."""
    if policy is not None:
        return lambda obs, key: policy(obs)
    low, high = env.action_low, env.action_high
    return lambda obs, key: jax.random.uniform(key, (obs.shape[0], env.action_size), minval=low, maxval=high)


def visited(env, act, batch: int, steps: int, every: int, key):
    """(qpos, qvel, hip_near) of every `every`-th state of auto-resetting rollouts of the full model;
    hip_near: whether any hip capsule was within its contact margin in that state."""
    wrapped = wrappers.AutoReset(wrappers.TimeLimit(env, 1000))
    contact = jax.jit(env.reset)(key).pipeline_state._impl.contact
    pairs = [[env.mj_model.geom(int(g)).name for g in pair] for pair in np.asarray(contact.geom)]
    hip = np.array([any(name in env.HIP_GEOMS for name in pair) for pair in pairs])

    @jax.jit
    def run(key):
        state = jax.vmap(wrapped.reset)(jax.random.split(key, batch))

        def body(state, k):
            data = state.pipeline_state
            near = (data._impl.contact.dist < data._impl.contact.includemargin)[:, hip].any(-1)
            return jax.vmap(wrapped.step)(state, act(state.obs, k)), (data.qpos, data.qvel, near)

        _, out = jax.lax.scan(body, state, jax.random.split(key, steps))
        return jax.tree.map(lambda x: x[every - 1 :: every].reshape(-1, *x.shape[2:]), out)

    return run(key)


def follow(env, act, qpos, qvel, horizon: int, key):
    """Observations and rewards (horizon, states, ...) from (qpos, qvel) under the same actions."""

    @jax.jit
    def run(qpos, qvel, key):
        state = jax.vmap(env.reset_to)(qpos, qvel)

        def body(state, k):
            state = jax.vmap(env.step)(state, act(state.obs, k))
            return state, (state.obs, state.reward)

        return jax.lax.scan(body, state, jax.random.split(key, horizon))[1]

    return run(qpos, qvel, key)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--envs", type=int, default=16, help="rollouts that visit the states")
    parser.add_argument("--steps", type=int, default=200, help="length of those rollouts")
    parser.add_argument("--every", type=int, default=10, help="keep every n-th visited state")
    parser.add_argument("--horizon", type=int, default=20, help="env steps followed from each state")
    parser.add_argument("--batch", type=int, default=64, help="batch of the timed step")
    parser.add_argument("--policy", metavar="RUN_DIR", help="visit and follow with this run's policy")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=os.path.join(RESULTS))
    args = parser.parse_args()

    full, filtered = envs.make("ant"), envs.make("ant", hip_contacts=False)
    policy = None
    if args.policy:
        from sac_jax.tools.policy import load_policy

        policy = jax.vmap(load_policy(args.policy))
    act = action_fn(full, policy)
    key_visit, key_follow = jax.random.split(jax.random.PRNGKey(args.seed))
    qpos, qvel, near = visited(full, act, args.envs, args.steps, args.every, key_visit)
    # The float32 floor: the full model from the same states moved by one float32 rounding.
    key_q, key_v = jax.random.split(jax.random.PRNGKey(args.seed + 1))
    nudged = [
        x * (1 + 2.0**-24 * jax.random.rademacher(k, x.shape, x.dtype))
        for x, k in ((qpos, key_q), (qvel, key_v))
    ]
    runs = [
        follow(full, act, qpos, qvel, args.horizon, key_follow),
        follow(filtered, act, qpos, qvel, args.horizon, key_follow),
        follow(full, act, *nudged, args.horizon, key_follow),
    ]
    (obs_a, rew_a), *others = jax.device_get(runs)

    def differences(obs_b, rew_b) -> dict:
        obs_diff = np.abs(obs_a - obs_b).max(-1)  # (horizon, states)
        return dict(
            max_obs_diff_first_step=float(obs_diff[0].max()),
            max_obs_diff_last_step=float(obs_diff[-1].max()),
            median_obs_diff_last_step=float(np.median(obs_diff[-1])),
            states_identical_over_horizon=float((obs_diff.max(0) == 0).mean()),
            max_reward_diff=float(np.abs(rew_a - rew_b).max()),
        )

    filtered_diff, floor_diff = (differences(*run) for run in others)
    contacts = [mjx.make_data(env.sys)._impl.contact.dist.shape[0] for env in (full, filtered)]
    times = [step_seconds(env, args.batch) for env in (full, filtered)]

    result = dict(
        meta=dict(
            policy=args.policy or "uniform random",
            states=int(qpos.shape[0]),
            horizon=args.horizon,
            batch=args.batch,
            device=device_name(),
            commit=commit(),
            jax=jax.__version__,
            dtype=str(obs_a.dtype),
        ),
        states_with_a_hip_near_the_floor=float(np.asarray(near).mean()),
        without_hips=filtered_diff,
        float32_floor=floor_diff,
        candidate_contacts=dict(full=contacts[0], filtered=contacts[1]),
        step_seconds=dict(full=times[0], filtered=times[1]),
    )
    os.makedirs(args.out, exist_ok=True)
    tag = "random" if policy is None else "policy"
    path = os.path.join(args.out, f"contact_filter-ant-{tag}-{device_name().replace(' ', '_')}.json")
    with open(path, "w") as f:
        json.dump(result, f, indent=2)

    print(
        f"\nant without hip contacts, {result['meta']['states']:,} states, {result['meta']['policy']}, "
        f"{args.horizon} steps followed; on {result['meta']['device']}; written to {path}"
    )
    print(f"states with a hip within its margin: {result['states_with_a_hip_near_the_floor']:.4f}")
    print(
        f"{'against the full model':28} {'step 1 max':>11} {f'step {args.horizon} max':>11} "
        f"{f'step {args.horizon} median':>14} {'identical':>9} {'reward max':>10}"
    )
    for name, d in (("without hip contacts", filtered_diff), ("float32 floor (1 rounding)", floor_diff)):
        print(
            f"{name:28} {d['max_obs_diff_first_step']:>11.3g} {d['max_obs_diff_last_step']:>11.3g} "
            f"{d['median_obs_diff_last_step']:>14.3g} {d['states_identical_over_horizon']:>9.3f} "
            f"{d['max_reward_diff']:>10.3g}"
        )
    print(f"{'model':10} {'contacts':>8} {'step at ' + str(args.batch) + ' envs':>18}")
    for name, n, t in zip(("full", "no hips"), contacts, times, strict=True):
        print(f"{name:10} {n:>8} {t * 1e3:>15.1f} ms")


if __name__ == "__main__":
    main()
