"""The divergence guard: non-finite values found inside the compiled loop stop the run, name the
quantity and env step, and leave the last good checkpoint in place."""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest
import run_helpers as runs
from rich.console import Console

from sac_jax import run
from sac_jax.core import agent
from sac_jax.loop import guard
from sac_jax.loop import trainer as loop
from sac_jax.run import checkpoint

QUIET = Console(stderr=True, quiet=True)


def test_first_nonfinite_step_of_each_quantity():
    flags = jnp.array([[False, False, False, False], [True, False, True, False], [True, True, False, False]])
    steps = jnp.array([10, 20, 30])
    params = agent.SACState(*([{"w": jnp.ones(2)}] * 3), jnp.zeros(()), None, None, None, None, 0)
    out = guard.first_nonfinite_steps(flags, steps, params, jnp.array(30))
    names = guard.GUARDED_METRICS
    assert [int(out[guard.PREFIX + n]) for n in names] == [20, 30, 20, -1]
    assert int(out[guard.PREFIX + "parameters"]) == -1
    bad_params = params._replace(critic_params={"w": jnp.array([1.0, jnp.nan])})
    out = guard.first_nonfinite_steps(flags, steps, bad_params, jnp.array(30))
    assert int(out[guard.PREFIX + "parameters"]) == 30


def test_check_names_the_earliest_quantity_and_seed():
    metrics = {
        guard.PREFIX + "critic_loss": np.array([-1, 700]),
        guard.PREFIX + "q_mean": np.array([-1, 500]),
    }
    with pytest.raises(guard.DivergenceError, match=r"non-finite q_mean at env step 500 \(seed 8\)"):
        guard.check(metrics, [7, 8])
    guard.check({guard.PREFIX + "critic_loss": np.array([-1, -1])}, [7, 8])


def test_an_overflowing_reward_scale_stops_at_the_first_update(tmp_path):
    base = runs.config(tmp_path / "run")
    config = dataclasses.replace(base, sac=dataclasses.replace(base.sac, reward_scale=1e30))
    with pytest.raises(run.DivergedError, match=r"non-finite critic_loss at env step 1,004 \(seed 0\)"):
        run.start(config, console=QUIET)
    assert not checkpoint.CheckpointStore(tmp_path / "run", create=False).steps()


def test_divergence_keeps_the_last_good_checkpoint(tmp_path, monkeypatch):
    """Makes the critic loss NaN from update 1,500 on (after the checkpoints at 2,000 and 2,500 env
    steps): the run stops in the chunk ending at 3,000 and keeps those checkpoints untouched."""
    make_agent = loop.make_agent

    def poisoned(*args, **kwargs):
        agent = make_agent(*args, **kwargs)

        def update(state, batch, key):
            new_state, metrics = agent.update(state, batch, key)
            metrics["critic_loss"] = jnp.where(state.step >= 1500, jnp.nan, metrics["critic_loss"])
            return new_state, metrics

        return agent._replace(update=update)

    monkeypatch.setattr(loop, "make_agent", poisoned)
    run_dir = tmp_path / "run"
    # Pendulum's preset: 4 envs, 4 updates per batched step, so update 1,500 happens at env step
    # 1,000 + 4 * 1,500 / 4 = 2,504 (the first step of the chunk after the 2,500 checkpoint).
    with pytest.raises(run.DivergedError) as error:
        run.start(runs.config(run_dir), console=QUIET)
    message = str(error.value)
    assert "non-finite critic_loss at env step 2,504 (seed 0)" in message
    assert "the last good checkpoint (2,500 env steps) is kept" in message and str(run_dir) in message
    assert checkpoint.CheckpointStore(run_dir, create=False).steps() == [2000, 2500]
    assert [int(r["env_steps"]) for r in runs.progress_rows(run_dir)][-1] == 2500
