"""Cases of tests/test_multidevice.py that need several devices, run as `python
tests/multidevice_cases.py CASE [ARGS...]` in a fresh process whose XLA_FLAGS give it several CPU
devices (the rest of the suite runs in one process with a single CPU device, and the device count
is fixed when JAX starts). Each case raises on failure and prints one JSON line on success.
"""

from __future__ import annotations

import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from jax.sharding import Mesh  # noqa: E402
from jax.sharding import PartitionSpec as P  # noqa: E402

OBS, ACT, BATCH = 5, 2, 32


def _batch(key, batch=BATCH):
    from sac_jax.replay import Transition

    k = jax.random.split(key, 5)
    return Transition(
        obs=jax.random.normal(k[0], (batch, OBS)),
        action=jax.random.uniform(k[1], (batch, ACT), minval=-1, maxval=1),
        reward=jax.random.normal(k[2], (batch,)),
        next_obs=jax.random.normal(k[3], (batch, OBS)),
        terminal=(jax.random.uniform(k[4], (batch,)) < 0.2).astype(jnp.float32),
    )


def _assert_close(a, b, rtol=1e-5, atol=1e-6) -> None:
    assert jax.tree.structure(a) == jax.tree.structure(b)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=rtol, atol=atol)


def update() -> dict:
    """Three updates on len(devices) devices (shard_map, each device batch/N rows) against the
    one-device update on the global batch whose noise is drawn in the same N blocks."""
    from sac_jax.agent import make_agent
    from sac_jax.config import SACConfig

    n = jax.device_count()
    mesh = Mesh(np.array(jax.devices()), ("data",))
    out = {}
    for algorithm in ("twin_q", "value"):
        config = SACConfig(
            hidden_sizes=(16, 16), batch_size=BATCH, algorithm=algorithm, normalize_observations=True
        )
        sharded = make_agent(config, OBS, ACT, axis_name="data")
        reference = make_agent(config, OBS, ACT, noise_shards=n)
        step = jax.jit(
            jax.shard_map(sharded.update, mesh=mesh, in_specs=(P(), P("data"), P()), out_specs=(P(), P()))
        )
        state_n = state_1 = reference.init(jax.random.PRNGKey(0))
        for i in range(3):
            batch, key = _batch(jax.random.PRNGKey(10 + i)), jax.random.PRNGKey(100 + i)
            state_n, metrics_n = step(state_n, batch, key)
            state_1, metrics_1 = jax.jit(reference.update)(state_1, batch, key)
            _assert_close(metrics_n, metrics_1)
            _assert_close(state_n, state_1)  # parameters and Adam's moments of every network
        # The updates did move the parameters (by far more than the tolerance).
        start = reference.init(jax.random.PRNGKey(0)).actor_params
        moved = jax.tree.map(lambda a, b: float(jnp.max(jnp.abs(a - b))), state_1.actor_params, start)
        assert max(jax.tree.leaves(moved)) > 1e-4, moved
        out[algorithm] = float(metrics_n["critic_loss"])
    return out


if __name__ == "__main__":
    case, *args = sys.argv[1:]
    print(json.dumps({case: globals()[case](*args)}))
