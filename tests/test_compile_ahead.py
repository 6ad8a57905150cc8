"""The first chunk compiled before the initial state: one compile of it, and the same run as without."""

from __future__ import annotations

import collections

import jax
import jax.numpy as jnp
import pytest
import run_helpers as runs
from jax._src import monitoring
from rich.console import Console

import envs
from sac_jax import run
from sac_jax.loop.sharding import place, placed_shapes
from sac_jax.loop.trainer import agent_keys, make_trainer
from sac_jax.run import compile_ahead, driver

QUIET = Console(stderr=True, quiet=True)
COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"


@pytest.fixture
def compiles():
    """Backend compiles (and loads from the persistent cache) by program name, from now on."""
    counts = collections.Counter()

    def listen(event, duration, **kwargs):
        if event == COMPILE_EVENT:
            counts[kwargs.get("fun_name")] += 1

    monitoring.register_event_duration_secs_listener(listen)
    yield counts
    monitoring.unregister_event_duration_listener(listen)


@pytest.mark.parametrize("fused_eval", [False, True])
def test_a_run_compiles_its_chunk_once_and_trains_as_without_compiling_ahead(
    tmp_path, monkeypatch, compiles, fused_eval
):
    """Ahead of the initial state's program: the chunk's calls find the program compiled from
    shapes alone (one compile), and the run is the one that compiles nothing ahead."""
    flags = dict(total_steps=2000 if fused_eval else 3000, checkpoint_every=100_000, fused_eval=fused_eval)
    chunk_program = "jit(fused_chunk_one)" if fused_eval else "jit(train_chunk_one)"
    events = []
    start, place_carry = compile_ahead.start, driver.place
    monkeypatch.setattr(compile_ahead, "start", lambda *args: events.append("compile") or start(*args))
    monkeypatch.setattr(driver, "place", lambda *args: events.append("place") or place_carry(*args))
    ahead = run.start(runs.config(tmp_path / "ahead", **flags), console=QUIET)
    assert events == ["compile", "place"]  # begun before the initial state exists
    assert compiles[chunk_program] == 1
    monkeypatch.setenv(compile_ahead.SWITCH, "0")
    alone = run.start(runs.config(tmp_path / "alone", **flags), console=QUIET)
    runs.assert_trees_equal(ahead.carry, alone.carry)
    assert runs.progress_rows(tmp_path / "ahead") == runs.progress_rows(tmp_path / "alone")


def test_the_placed_shapes_are_the_placed_carrys():
    """What the chunk is compiled ahead for is what it is later called with (sharding.place)."""
    config = runs.config(None, fused_eval=True, replay_sampling="per")
    trainer = make_trainer(config, envs.make(config.env))
    keys = agent_keys(config)
    placed = place(trainer.init(keys), trainer.mesh, trainer.data_shards)
    shapes = placed_shapes(jax.eval_shape(trainer.init, keys), trainer.mesh, trainer.data_shards)
    assert jax.tree.structure(shapes) == jax.tree.structure(placed)
    assert jax.tree.leaves(shapes) == jax.tree.leaves(compile_ahead.abstract(placed))


def test_the_spec_of_an_uncommitted_array_has_no_sharding_and_a_committed_one_keeps_it():
    uncommitted = jnp.ones(3)
    committed = jax.device_put(jnp.ones(3), jax.devices()[0])
    weak = jnp.asarray(1.0)
    specs = compile_ahead.abstract(dict(u=uncommitted, c=committed, w=weak, n=None))
    assert specs["u"].sharding is None and specs["c"].sharding == committed.sharding
    assert specs["w"].weak_type and not specs["u"].weak_type
    assert specs["n"] is None


def test_the_switch_or_a_function_that_cannot_be_lowered_compiles_nothing(monkeypatch):
    assert compile_ahead.start(lambda x: x, jnp.ones(2)) is None  # a plain Python function
    monkeypatch.setenv(compile_ahead.SWITCH, "off")
    assert compile_ahead.start(jax.jit(lambda x: x), jnp.ones(2)) is None


def test_a_failed_compile_ahead_is_kept_for_the_call_to_meet_not_raised():
    class Unlowerable:
        def lower(self, *args):
            raise ValueError("cannot lower")

    pending = compile_ahead.CompileAhead(Unlowerable(), jnp.ones(2))
    pending.wait()
    assert isinstance(pending.error, ValueError)
