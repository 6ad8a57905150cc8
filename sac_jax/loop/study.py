"""Variants of different widths, activations, observations, replays and optimisers as data of one
program (TrainConfig.variant_specs): the report's five studies trained as one compiled program.

A variant is a spec of overrides of the run's settings, for example `hidden=128`,
`buffer_size=100000`, `optimizer=amsgrad`, `activation=selu,init=flax` or `time_feature=on`
(`base` overrides nothing). Every agent of the program holds arrays of the run's shapes, and each
is made to compute what its variant built the ordinary way (its own config, `variant_config`)
computes:
- width: a narrower agent's absent hidden units start with zero weights in and out and zero
  biases. Their pre-activations are then 0, ReLU(0) = SELU(0) = 0, and every gradient that reaches
  them is a product with one of those zeros: exactly zero, so Adam's and AMSGrad's moments and
  steps for them stay exactly zero too, and so do their targets. They never become non-zero (no
  LayerNorm, which would mix them in; validation refuses it).
- initialisation: each agent starts from the parameters its own variant draws (its fan-in, its
  scheme), embedded in the run's shapes with zeros (`initial_states`).
- activation: each network computes both the run's activation and SELU and keeps one, by a
  constant flag in its params (networks.SELU_FLAG) that no gradient reaches.
- time feature: the program's observation has the time column when any variant uses it; an agent
  without it multiplies that column by 0 (networks.INPUT_MASK), and its first layers' rows for it
  start at zero and get zero gradients, so the column never reaches it.
- replay capacity: each agent's ring wraps at its own length (replay.py); optimiser: Adam or
  AMSGrad by a flag in each agent's optimiser state (optimizers.py).
- replay sampling (uniform, ERE or PER): where the variants differ in it, every agent draws each
  update's rows every way the program's agents do, from the keys its variant alone would use (and
  keeps a sum tree where one of them is PER); a code in its carry (`samplers`) picks which rows it
  trains on, and agents that are not PER train with importance weights of exactly 1.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from sac_jax.config import TrainConfig
from sac_jax.core.agent import make_agent
from sac_jax.core.networks import INPUT_MASK, SELU_FLAG

BASE = "base"
# The code of each replay sampling in a program whose variants differ in it (Carry.sampler).
SAMPLERS = ("uniform", "ere", "per")
# spec key -> how its value is read
_READERS = {
    "hidden": int,
    "buffer_size": int,
    "optimizer": str,
    "activation": str,
    "init": str,
    "time_feature": lambda v: {"on": True, "true": True, "off": False, "false": False}[v.lower()],
    "replay_sampling": lambda v: {s: s for s in SAMPLERS}[v.lower()],
}
# The values of the keys that take one of a few words, named in the error for any other.
_CHOICES = {"time_feature": ("on", "off"), "replay_sampling": SAMPLERS}
KEYS = tuple(_READERS)


class SpecError(ValueError):
    """A variant spec that cannot be read; validation turns it into a ConfigError."""


def parse(spec: str) -> dict:
    """{key: value} of a spec such as 'hidden=128' or 'activation=selu,init=flax' ({} for 'base')."""
    if spec.strip() in ("", BASE):
        return {}
    out = {}
    for item in spec.split(","):
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or key not in _READERS:
            raise SpecError(f"{item!r} is not key=value with a key among {', '.join(KEYS)}")
        try:
            out[key] = _READERS[key](value.strip())
        except (ValueError, KeyError):
            if key in _CHOICES:
                hint = f"; use one of {', '.join(_CHOICES[key])}"
            else:
                hint = "; use a whole number" if _READERS[key] is int else ""
            raise SpecError(f"{item!r}: {value.strip()!r} is not a valid {key}{hint}") from None
    return out


def variant_config(config: TrainConfig, spec: str) -> TrainConfig:
    """The ordinary run of one variant: `config` with the spec's overrides, trained alone."""
    fields = parse(spec)
    sac = config.sac
    if "hidden" in fields:
        sac = dataclasses.replace(sac, hidden_sizes=(fields["hidden"],) * len(sac.hidden_sizes))
    sac = dataclasses.replace(
        sac, **{k: fields[k] for k in ("optimizer", "activation", "init") if k in fields}
    )
    train = {k: fields[k] for k in ("buffer_size", "time_feature", "replay_sampling") if k in fields}
    return dataclasses.replace(config, sac=sac, variant_specs=(), **train)


def variant_configs(config: TrainConfig) -> list[TrainConfig]:
    return [variant_config(config, spec) for spec in config.variant_specs]


def program_time_feature(config: TrainConfig) -> bool:
    """Whether the program's observation carries the time column: some variant (or the run) uses it."""
    return config.time_feature or any(c.time_feature for c in variant_configs(config))


def agent_options(config: TrainConfig) -> dict:
    """make_agent's keywords for the agents of `config`'s program."""
    return dict(
        optimizer_per_agent=bool(config.optimizers or config.variant_specs),
        per_agent=bool(config.variant_specs),
    )


def ring_lengths(config: TrainConfig) -> np.ndarray:
    """(num_agents,) each agent's replay capacity."""
    return np.asarray(
        [c.buffer_size for c in variant_configs(config) for _ in range(config.num_seeds)], np.int32
    )


def program_samplings(config: TrainConfig) -> set[str]:
    """The replay samplings the program's agents use: the run's, or its variants'."""
    if not config.variant_specs:
        return {config.replay_sampling}
    return {c.replay_sampling for c in variant_configs(config)}


def samplers(config: TrainConfig) -> np.ndarray | None:
    """(num_agents,) int32 each agent's replay sampling (an index of SAMPLERS) where the variants
    differ in it; None where every agent samples alike (the carry then holds no code)."""
    if len(program_samplings(config)) == 1:
        return None
    return np.asarray(
        [SAMPLERS.index(c.replay_sampling) for c in variant_configs(config) for _ in range(config.num_seeds)],
        np.int32,
    )


def amsgrad_flags(config: TrainConfig) -> np.ndarray:
    """(num_agents,) whether each agent's optimisers are AMSGrad."""
    return np.asarray(
        [c.sac.optimizer == "amsgrad" for c in variant_configs(config) for _ in range(config.num_seeds)]
    )


def _embed(own: jax.Array, like: jax.Array, first_layer: bool, obs_size: int) -> jax.Array:
    """`own` (a variant's leaf, leading agent axis) placed in zeros of `like`'s shape: at the start
    of every axis, except that a first layer's rows for the program's time column (index obs_size,
    after the variant's own observation and before a Q network's action) stay zero."""
    pads = [(0, 0)] + [(0, b - a) for a, b in zip(own.shape[1:], like.shape[1:], strict=True)]
    if first_layer and own.shape[-2] != like.shape[-2]:
        missing = like.shape[-2] - own.shape[-2]
        zeros = jnp.zeros(own.shape[:-2] + (missing, own.shape[-1]), own.dtype)
        own = jnp.concatenate([own[..., :obs_size, :], zeros, own[..., obs_size:, :]], axis=-2)
        pads[-2] = (0, 0)
    return jnp.pad(own, pads)


def _embed_params(own, like, obs_size: int):
    def place(path, own_leaf, like_leaf):
        names = [getattr(p, "key", None) for p in path]
        return _embed(own_leaf, like_leaf, "Dense_0" in names and names[-1] == "kernel", obs_size)

    return jax.tree_util.tree_map_with_path(place, own, like)


def _set_constants(params, selu: bool, time_column: int | None):
    """The params with each network's SELU flag and input mask set for one variant (time_column:
    the index of the time column this variant does not see, or None)."""

    def value(path, leaf):
        name = getattr(path[-1], "key", None)
        if name == SELU_FLAG:
            return jnp.full_like(leaf, 1.0 if selu else 0.0)
        if name == INPUT_MASK and time_column is not None:
            return leaf.at[..., time_column].set(0.0)
        return leaf

    return jax.tree_util.tree_map_with_path(value, params)


def initial_states(config: TrainConfig, agent, obs_size: int, action_size: int, keys: jax.Array):
    """(num_agents, ...) SACStates of the program's agent `agent`, each agent starting from the
    parameters its own variant draws from its key (keys: (num_agents, 2), variant-major), embedded
    in the program's shapes, with its constants set."""
    template = jax.vmap(agent.init)(keys)
    with_time = program_time_feature(config)
    states = []
    for v, own_config in enumerate(variant_configs(config)):
        rows = slice(v * config.num_seeds, (v + 1) * config.num_seeds)
        own_obs = obs_size - (1 if with_time and not own_config.time_feature else 0)
        own_agent = make_agent(own_config.sac, own_obs, action_size)
        own = jax.vmap(own_agent.init)(keys[rows])
        like = jax.tree.map(lambda x, rows=rows: x[rows], template)
        masked_column = own_obs if own_obs != obs_size else None
        nets = {}
        for name in ("actor_params", "critic_params", "target_critic_params"):
            placed = _embed_params(getattr(own, name), _without_constants(getattr(like, name)), own_obs)
            merged = _merge(getattr(like, name), placed)
            nets[name] = _set_constants(merged, own_config.sac.activation == "selu", masked_column)
        states.append(like._replace(**nets))
    return jax.tree.map(lambda *xs: jnp.concatenate(xs), *states)


def _without_constants(params):
    """The params with the per-agent constants' entries removed (an ordinary agent has none)."""
    if isinstance(params, dict):
        return {k: _without_constants(v) for k, v in params.items() if k not in (SELU_FLAG, INPUT_MASK)}
    return params


def _merge(like, placed):
    """`like` with every entry that `placed` has replaced by it (the constants kept from `like`)."""
    if isinstance(like, dict):
        return {k: _merge(v, placed[k]) if k in placed else v for k, v in like.items()}
    return placed
