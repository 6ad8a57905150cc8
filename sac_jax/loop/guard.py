"""Divergence guard: non-finite losses, Q values or parameters, found inside the compiled loop.

Each batched env step reduces the metrics of its k updates to one flag per guarded quantity (a few
scalar ops); each chunk turns the flags into the first env step at which each quantity went
non-finite and checks every parameter once, at its end. Parameters are only checked per chunk
because Adam cannot push finite parameters to inf from finite gradients: a parameter turns
non-finite only after a non-finite gradient, which makes the next update's losses non-finite, so
the per-step loss flags already name the step. The host reads these few integers with the metrics
it fetches anyway, so the guard adds no synchronisation.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

# Metrics of agent.update checked after every batched env step.
GUARDED_METRICS = ("critic_loss", "actor_loss", "q_mean", "alpha")
PREFIX = "first_nonfinite_step/"  # metric key prefix; the value is an env step, or -1 if all finite
_NEVER = jnp.iinfo(jnp.int32).max


def nonfinite_flags(metrics: dict[str, jax.Array]) -> jax.Array:
    """(len(GUARDED_METRICS),) bool: whether any of the step's updates gave a non-finite value."""
    return jnp.stack([~jnp.all(jnp.isfinite(metrics[name])) for name in GUARDED_METRICS])


def first_nonfinite_steps(flags: jax.Array, env_steps: jax.Array, sac_state, chunk_end_step) -> dict:
    """Reduces a chunk's (steps, quantities) flags to the first bad env step of each quantity."""
    first = jnp.min(jnp.where(flags, env_steps[:, None], _NEVER), axis=0)
    out = {
        PREFIX + name: jnp.where(first[i] == _NEVER, -1, first[i]) for i, name in enumerate(GUARDED_METRICS)
    }
    params = (
        sac_state.actor_params,
        sac_state.critic_params,
        sac_state.target_critic_params,
        sac_state.log_alpha,
    )
    finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(leaf)) for leaf in jax.tree.leaves(params)]))
    out[PREFIX + "parameters"] = jnp.where(finite, -1, chunk_end_step)
    return out


class DivergenceError(RuntimeError):
    """Training produced non-finite values; the message names the quantity, seed and env step."""


def check(metrics: dict[str, np.ndarray], seeds: list[int], variants: tuple[str, list] | None = None) -> None:
    """Raises DivergenceError for the earliest non-finite quantity in a chunk's host-side metrics
    (at equal steps, the first in GUARDED_METRICS order, then the parameters). `seeds` (and, for
    variants in one program, `variants`: the field and each agent's value) name each agent."""
    agents = [f"seed {s}" for s in seeds]
    if variants:
        field, values = variants
        agents = [f"{field} {v}, {a}" for v, a in zip(values, agents, strict=True)]
    worst = None
    for name in (*GUARDED_METRICS, "parameters"):
        steps = np.asarray(metrics.get(PREFIX + name, -1)).reshape(-1)
        for agent, step in zip(agents, np.broadcast_to(steps, (len(agents),)), strict=True):
            if step >= 0 and (worst is None or step < worst[0]):
                worst = (int(step), name, agent)
    if worst is not None:
        step, name, agent = worst
        raise DivergenceError(f"non-finite {name} at env step {step:,} ({agent})")
