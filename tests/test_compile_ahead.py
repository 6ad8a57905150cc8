"""The first chunk compiled beside the warm-up: one compile of it, and the same run as without."""

from __future__ import annotations

import collections

import jax
import jax.numpy as jnp
import pytest
import run_helpers as runs
from jax._src import monitoring
from rich.console import Console

from sac_jax import run
from sac_jax.run import compile_ahead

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


def test_a_run_compiles_its_chunk_once_and_trains_as_without_compiling_ahead(tmp_path, monkeypatch, compiles):
    flags = dict(total_steps=3000, checkpoint_every=100_000, fused_eval=False)
    ahead = run.start(runs.config(tmp_path / "ahead", **flags), console=QUIET)
    assert compiles["jit(train_chunk_one)"] == 1
    monkeypatch.setenv(compile_ahead.SWITCH, "0")
    alone = run.start(runs.config(tmp_path / "alone", **flags), console=QUIET)
    runs.assert_trees_equal(ahead.carry, alone.carry)
    assert runs.progress_rows(tmp_path / "ahead") == runs.progress_rows(tmp_path / "alone")


def test_a_fused_run_compiles_nothing_ahead_and_its_chunk_once(tmp_path, monkeypatch, compiles):
    """Nothing comes before a fused run's first chunk to compile beside; its compile, timed apart
    from its run (`ChunkDriver._compile_chunk`), is the one the chunk's calls use."""
    started = []
    monkeypatch.setattr(compile_ahead, "start", lambda *args: started.append(args))
    run.start(runs.config(tmp_path / "run", total_steps=2000, fused_eval=True), console=QUIET)
    assert started == []
    assert compiles["jit(fused_chunk_one)"] == 1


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
