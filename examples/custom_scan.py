"""Embedding the pure SAC update in your own JAX code, without the library's loop or CLI.

Here the "environment" is a fixed dataset of transitions from a 1-d task whose reward is the action
(so the best action is +1); we drive `update` from our own `lax.scan`, then read the policy off.

    python examples/custom_scan.py
"""

import jax
import jax.numpy as jnp

from sac_jax import SACConfig, Transition, make_agent


def make_dataset(key: jax.Array, n: int) -> Transition:
    action = jax.random.uniform(key, (n, 1), minval=-1.0, maxval=1.0)
    return Transition(
        obs=jnp.ones((n, 1)),
        action=action,
        reward=action[:, 0],
        next_obs=jnp.ones((n, 1)),
        terminal=jnp.ones((n,)),  # every transition ends its episode
    )


def main() -> float:
    config = SACConfig(
        hidden_sizes=(32, 32), batch_size=128, actor_lr=3e-3, critic_lr=3e-3, autotune_alpha=False, alpha=0.01
    )
    agent = make_agent(config, obs_size=1, action_size=1)
    key_init, key_data, key_train = jax.random.split(jax.random.PRNGKey(0), 3)
    data = make_dataset(key_data, 10_000)

    @jax.jit
    def train(state, key):
        def one_update(state, key):
            key_batch, key_update = jax.random.split(key)
            index = jax.random.randint(key_batch, (config.batch_size,), 0, 10_000)
            batch = jax.tree.map(lambda x: x[index], data)
            return agent.update(state, batch, key_update)

        return jax.lax.scan(one_update, state, jax.random.split(key, 2_000))

    state, metrics = train(agent.init(key_init), key_train)
    best_action = float(agent.act_deterministic(state, jnp.ones((1, 1)))[0, 0])
    print(f"critic loss {float(metrics['critic_loss'][-1]):.4f}, chosen action {best_action:.3f} (best: 1)")
    return best_action


if __name__ == "__main__":
    main()
