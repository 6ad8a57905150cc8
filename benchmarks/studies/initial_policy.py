"""What the untrained policy does on a task's own observations, for each activation and
initialisation: how far its pre-tanh mean reaches, how many action components start saturated, and
where its log-std starts. The observations come from one episode of uniform random actions, the
states the first evaluations and the random start steps visit.

    python benchmarks/studies/initial_policy.py --env halfcheetah --seeds 3
    python benchmarks/studies/initial_policy.py --env ant --steps 500 --seeds 1

Prints a Markdown table, one row per activation, initialisation and seed. The actor is built as
train.py builds it (the default SACConfig with the activation and init changed); observations are
not normalised (the report's algorithm, `--base report`, does not normalise them).
"""

from __future__ import annotations

import argparse
import sys

import jax
import jax.numpy as jnp

import envs
from sac_jax.config import SACConfig
from sac_jax.core.agent import make_agent
from sac_jax.core.networks import INITS

ACTIVATIONS = ("relu", "selu")
SATURATED = 0.99  # |tanh(loc)| above this: the component's gradient through tanh is below 2%


def random_observations(env, steps: int, key: jax.Array) -> jax.Array:
    """(steps, obs) observations of one env driven by uniform random actions in [-1, 1]."""

    def step(state, step_key):
        action = jax.random.uniform(step_key, (env.action_size,), minval=-1.0, maxval=1.0)
        state = env.step(state, action)
        return state, state.obs

    reset_key, steps_key = jax.random.split(key)
    _, obs = jax.lax.scan(step, env.reset(reset_key), jax.random.split(steps_key, steps))
    return obs


def policy_statistics(loc: jax.Array, log_std: jax.Array) -> dict[str, float]:
    """Summaries of the policy head's outputs over a batch of observations."""
    action = jnp.tanh(loc)
    return {
        "mean |loc|": float(jnp.abs(loc).mean()),
        "saturated": float((jnp.abs(action) > SATURATED).mean()),
        "action mean square": float((action**2).mean()),
        "log-std mean": float(log_std.mean()),
        "log-std min": float(log_std.min()),
        "log-std max": float(log_std.max()),
    }


def rows(env_name: str, steps: int, seeds: int) -> list[dict]:
    env = envs.make(env_name)
    obs = jax.jit(lambda key: random_observations(env, steps, key))(jax.random.PRNGKey(seeds))
    table = []
    for activation in ACTIVATIONS:
        for init in INITS:
            agent = make_agent(
                SACConfig(activation=activation, init=init), env.observation_size, env.action_size
            )
            for seed in range(seeds):
                state = agent.init(jax.random.PRNGKey(seed))
                loc, log_std = agent.actor.apply(state.actor_params, obs)
                table.append(
                    dict(activation=activation, init=init, seed=seed, **policy_statistics(loc, log_std))
                )
    return table


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--env", default="halfcheetah")
    parser.add_argument("--steps", type=int, default=1000, help="random-action steps observed")
    parser.add_argument("--seeds", type=int, default=3, help="initialisations per variant")
    args = parser.parse_args(argv)
    if args.steps < 1 or args.seeds < 1:
        parser.error("--steps and --seeds must be at least 1")
    try:
        envs.check_name(args.env)
    except ValueError as error:
        parser.error(str(error))
    table = rows(args.env, args.steps, args.seeds)
    columns = list(table[0])
    print(f"{args.env}: the untrained policy on {args.steps} observations of random actions")
    print("| " + " | ".join(columns) + " |")
    print("|" + "---|" * len(columns))
    for row in table:
        cells = [f"{value:+.3f}" if isinstance(value, float) else str(value) for value in row.values()]
        print("| " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
