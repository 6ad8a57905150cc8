"""Which of a task's candidate contacts ever carry force: the data behind contact filtering.

    python benchmarks/physics/contact_activity.py --task ant
    python benchmarks/physics/contact_activity.py --task ant --policy runs/ant-20261214-010000
    python benchmarks/physics/contact_activity.py --task ant-v4 --policy \
        benchmarks/results/time_to_return/ant-v4-fast-NVIDIA_H200-86e31b2/policies/seed-1.npz

MJX computes every candidate contact of the model in every solve, active or not, and each one adds
rows to the constraint solver (four per contact for a pyramidal cone of dimension 3). Gymnasium's Ant
lets all 13 body geoms touch the floor (25 candidate contacts, since a capsule against a plane gives
two); Brax's Ant keeps the 4 feet. Dropping a contact pair only changes the physics in states where
that pair would be active, so this measures, over auto-resetting episodes of uniform random actions
(or of a trained run's deterministic policy, or a policy file's), how often each pair is within its
contact margin in the states the policy acts in (every state an episode passes through except the
terminal one; the project's tasks end an episode as soon as it is unhealthy, so these are the
healthy states).
Prints a table last and writes JSON to benchmarks/results/.
"""

from __future__ import annotations

import argparse
import json
import os

import jax
import mujoco
import numpy as np

import envs
from benchmarks.common import RESULTS, commit, device_name
from envs import wrappers
from envs.originals import GYMNASIUM_IDS
from sac_jax.cli import fail
from sac_jax.tools.policy_file import is_policy_file


def rollout(env, policy, batch: int, steps: int, key):
    """Contact distances (steps, batch, ncon) of the state each step starts from."""
    wrapped = wrappers.AutoReset(wrappers.TimeLimit(env, 1000))

    @jax.jit
    def run(key):
        state = jax.vmap(wrapped.reset)(jax.random.split(key, batch))

        def body(state, k):
            if policy is None:
                action = jax.random.uniform(
                    k, (batch, env.action_size), minval=env.action_low, maxval=env.action_high
                )
            else:
                action = policy(state.obs)
            dist = state.pipeline_state._impl.contact.dist
            return jax.vmap(wrapped.step)(state, action), dist

        _, out = jax.lax.scan(body, state, jax.random.split(key, steps))
        return out

    return run(key)


def _policy_name(source: str) -> str:
    """A name for the results file: the run directory's, or for RUN/policies/seed-S.npz, RUN-seed-S
    (one file per policy, whichever run it came from)."""
    path = os.path.abspath(source)
    stem = os.path.basename(path).removesuffix(".npz")
    parent = os.path.dirname(path)
    if is_policy_file(source) and os.path.basename(parent) == "policies":
        return f"{os.path.basename(os.path.dirname(parent))}-{stem}"
    return stem


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--task", default="ant")
    parser.add_argument("--envs", type=int, default=32)
    parser.add_argument("--steps", type=int, default=1000, help="env steps per environment")
    parser.add_argument(
        "--policy", metavar="RUN_DIR", help="act with this run's trained policy, or a policy file's (.npz)"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=os.path.join(RESULTS))
    args = parser.parse_args()

    try:
        env = envs.make(args.task)
    except envs.UnknownEnvError as e:
        fail(str(e))
    if not hasattr(env, "mj_model"):
        ported = ", ".join(GYMNASIUM_IDS)
        fail(f"--task {args.task}: contact activity is measured on the project's MJX tasks ({ported})")
    policy = None
    if args.policy:
        from sac_jax.errors import ConfigError
        from sac_jax.tools.policy import load_policy, load_policy_file

        try:
            loaded = (load_policy_file if is_policy_file(args.policy) else load_policy)(args.policy)
        except ConfigError as e:
            fail(str(e))
        if loaded.config.env != args.task:
            fail(f"--policy {args.policy} acts on {loaded.config.env}; pass --task {loaded.config.env}")
        policy = jax.vmap(loaded)
    model = env.mj_model
    contact = jax.jit(env.reset)(jax.random.PRNGKey(0)).pipeline_state._impl.contact
    geoms = np.asarray(contact.geom)
    margins = np.asarray(contact.includemargin)

    dist = rollout(env, policy, args.envs, args.steps, jax.random.PRNGKey(args.seed))
    active = np.asarray(dist) < margins  # (steps, batch, ncon)

    def name(geom_id: int) -> str:
        return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, int(geom_id)) or f"geom {geom_id}"

    rows = {}
    for index, (g1, g2) in enumerate(geoms):
        pair = f"{name(g1)} - {name(g2)}"
        row = rows.setdefault(pair, dict(pair=pair, contacts=0, any=np.zeros(active.shape[:2], bool)))
        row["contacts"] += 1
        row["any"] = row["any"] | active[..., index]
    table = []
    for row in rows.values():
        hit = row.pop("any")
        table.append(dict(row, active_fraction=float(hit.mean())))
    meta = dict(
        task=args.task,
        policy=args.policy or "uniform random",
        envs=args.envs,
        steps=args.steps,
        states=int(active.shape[0] * active.shape[1]),
        any_active_fraction=float(active.any(-1).mean()),
        candidate_contacts=int(len(geoms)),
        device=device_name(),
        commit=commit(),
        jax=jax.__version__,
    )
    os.makedirs(args.out, exist_ok=True)
    tag = "random" if policy is None else "policy-" + _policy_name(args.policy)
    path = os.path.join(args.out, f"contact_activity-{args.task}-{tag}.json")
    with open(path, "w") as f:
        json.dump(dict(meta=meta, rows=table), f, indent=2)

    print(
        f"\n{args.task}: {meta['candidate_contacts']} candidate contacts, {meta['states']:,} visited states, "
        f"{meta['policy']}; written to {path}"
    )
    print(f"{'geom pair':36} {'contacts':>8} {'states with the pair active':>28}")
    for row in sorted(table, key=lambda r: -r["active_fraction"]):
        print(f"{row['pair']:36} {row['contacts']:>8} {row['active_fraction']:>28.4f}")


if __name__ == "__main__":
    main()
