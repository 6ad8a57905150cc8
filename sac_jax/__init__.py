"""sac-jax: Soft Actor-Critic in JAX with batched Brax/MJX environments and a compiled loop.

The pure update is the core: `make_update(config, obs_size, action_size)` returns
`update(state, batch, key) -> (state, metrics)`; `make_agent` also gives `init` and the policies.
"""

from sac_jax.config import SACConfig, TrainConfig
from sac_jax.core.agent import Agent, SACState, make_agent, make_update
from sac_jax.core.replay import Transition

__all__ = [
    "Agent",
    "SACConfig",
    "SACState",
    "TrainConfig",
    "Transition",
    "export_policy",
    "load_policy",
    "make_agent",
    "make_update",
]


def __getattr__(name: str):
    # load_policy and export_policy need the environments (MuJoCo); importing sac_jax alone should not.
    if name == "load_policy":
        from sac_jax.tools.policy import load_policy

        return load_policy
    if name == "export_policy":
        from sac_jax.tools.export import export_policy

        return export_policy
    raise AttributeError(f"module 'sac_jax' has no attribute {name!r}")
