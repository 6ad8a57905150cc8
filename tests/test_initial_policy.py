"""benchmarks/studies/initial_policy.py: the untrained policy's outputs per activation and initialisation."""

import jax.numpy as jnp

from benchmarks.studies.initial_policy import policy_statistics, rows


def test_statistics_of_known_outputs():
    loc = jnp.array([[0.0, 10.0], [-10.0, 0.0]])  # two of four components saturated
    log_std = jnp.array([[-1.0, 2.0], [-5.0, 0.0]])
    stats = policy_statistics(loc, log_std)
    assert stats["mean |loc|"] == 5.0
    assert stats["saturated"] == 0.5
    assert abs(stats["action mean square"] - 0.5) < 1e-6  # tanh(10)^2 = 1 - 8e-9
    assert (stats["log-std mean"], stats["log-std min"], stats["log-std max"]) == (-1.0, -5.0, 2.0)


def test_report_init_starts_near_zero_and_flax_init_does_not():
    # The small last layers (the fan-in scheme's and the report's code's) keep the untrained mean
    # near 0; LeCun-normal last layers scale it with the observations. On the pendulum's own
    # observations that is an order apart.
    table = rows("inverted_pendulum", steps=50, seeds=1)
    assert len(table) == 2 * 3  # two activations, three initialisations
    by_variant = {(row["activation"], row["init"]): row for row in table}
    for activation in ("relu", "selu"):
        flax = by_variant[(activation, "flax")]
        for small in ("fanin", "report"):
            report = by_variant[(activation, small)]
            assert report["saturated"] == 0.0 and report["mean |loc|"] < 0.05
            assert flax["mean |loc|"] > 10 * report["mean |loc|"]
