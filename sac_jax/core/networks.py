"""Flax modules for the policy and the critics.

Both are plain MLPs. The critics are one module vmapped over a leading parameter axis, so the twin Q
networks run as one batched matmul per layer rather than two.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from sac_jax.config import Init, choices
from sac_jax.core import distributions

ACTIVATIONS: dict[str, Callable[[jax.Array], jax.Array]] = {
    "relu": nn.relu,
    "selu": nn.selu,
    "elu": nn.elu,
    "gelu": nn.gelu,
    "silu": nn.silu,
    "tanh": nn.tanh,
}
INITS = choices(Init)
# The small uniform range of the last layers in the SAC reference code: the first Q estimates and
# pre-tanh means sit near zero.
LAST_LAYER_SCALE = 3e-3
# The report's code (its TanhGaussianPolicy) draws the policy's mean and log-std heads from a
# narrower range than the critics' last layers.
REPORT_POLICY_HEAD_SCALE = 1e-3
REPORT_HIDDEN_BIAS = 0.1
# Names of the per-agent constants a network holds in its params when variants of several
# activations or observation sizes share one program (`per_agent=True`, see sac_jax/loop/study.py).
SELU_FLAG = "selu"
INPUT_MASK = "input_mask"


def _uniform(scale: float) -> nn.initializers.Initializer:
    def init(key, shape, dtype=jnp.float32):
        return jax.random.uniform(key, shape, dtype, -scale, scale)

    return init


def _initializers(scheme: str, fan_in: int, features: int, last_scale: float | None):
    """(kernel_init, bias_init) of a (fan_in, features) layer; `last_scale` is None for a hidden
    layer, else the uniform range of an output layer."""
    if scheme == "fanin":
        scale = fan_in**-0.5 if last_scale is None else LAST_LAYER_SCALE
        return _uniform(scale), _uniform(scale)
    if scheme == "report":
        if last_scale is not None:
            return _uniform(last_scale), _uniform(last_scale)
        # The report's fanin_init takes size[0] of PyTorch's (out, in) weight as the fan-in, so
        # a hidden layer's range is 1/sqrt(out_features), not 1/sqrt(in_features): a quirk of
        # that code, kept so that the preset starts where the report's agents started.
        return _uniform(features**-0.5), nn.initializers.constant(REPORT_HIDDEN_BIAS)
    if scheme == "flax":
        return nn.initializers.lecun_normal(), nn.initializers.zeros
    raise ValueError(f"unknown init {scheme!r}; use one of {INITS}")


class Dense(nn.Module):
    """A dense layer with one of the INITS.

    "fanin": weights and biases uniform in +-1/sqrt(fan_in) (report section 3.3), or in
    +-LAST_LAYER_SCALE for an output layer. "report": the report's code exactly: hidden weights
    uniform in +-1/sqrt(features), hidden biases 0.1, output layers uniform in +-`last_scale`
    (3e-3 for Q and V, 1e-3 for the policy's heads). "flax": LeCun-normal weights, zero biases
    (also the initialisation the SNN paper prescribes for SELU).
    """

    features: int
    init_scheme: str = "fanin"
    last: bool = False
    last_scale: float = LAST_LAYER_SCALE

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        fan_in = x.shape[-1]
        kernel_init, bias_init = _initializers(
            self.init_scheme, fan_in, self.features, self.last_scale if self.last else None
        )
        kernel = self.param("kernel", kernel_init, (fan_in, self.features), jnp.float32)
        bias = self.param("bias", bias_init, (self.features,), jnp.float32)
        return x @ kernel + bias


def _constant(module: nn.Module, name: str, value: jax.Array) -> jax.Array:
    """A per-agent constant kept in the params: no gradient reaches it, so the optimisers leave it
    exactly as set (a zero gradient gives Adam's and AMSGrad's moments and steps of exactly zero)."""
    return jax.lax.stop_gradient(module.param(name, lambda _key: value))


def _masked_input(module: nn.Module, obs: jax.Array, per_agent: bool) -> jax.Array:
    """`obs` with the columns this agent does not see set to zero (all seen by default)."""
    if not per_agent:
        return obs
    return obs * _constant(module, INPUT_MASK, jnp.ones(obs.shape[-1], jnp.float32))


class MLP(nn.Module):
    hidden_sizes: Sequence[int]
    out_size: int
    activation: str = "relu"
    init_scheme: str = "fanin"
    layer_norm: bool = False
    last_scale: float = LAST_LAYER_SCALE
    # With per_agent, each hidden layer's activation is SELU where the params' SELU_FLAG is set and
    # `activation` elsewhere: both are computed and one selected, so agents of either share a program.
    per_agent: bool = False

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        act = ACTIVATIONS[self.activation]
        if self.per_agent:
            selu = _constant(self, SELU_FLAG, jnp.zeros((), jnp.float32)) > 0.5
            chosen = act
            act = lambda h: jnp.where(selu, nn.selu(h), chosen(h))  # noqa: E731
        for width in self.hidden_sizes:
            x = Dense(width, self.init_scheme)(x)
            if self.layer_norm:
                x = nn.LayerNorm()(x)
            x = act(x)
        return Dense(self.out_size, self.init_scheme, last=True, last_scale=self.last_scale)(x)


class Actor(nn.Module):
    """State-dependent tanh-Gaussian policy head: returns (loc, bounded log_std), each (..., A).

    One output layer holds both heads (mean, then log-std): the same function as two heads of
    their own, initialised alike."""

    action_size: int
    hidden_sizes: Sequence[int] = (256, 256)
    activation: str = "relu"
    init_scheme: str = "fanin"
    log_std_mode: str = "clip"
    per_agent: bool = False  # see MLP; the observation also passes an input mask

    @nn.compact
    def __call__(self, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        obs = _masked_input(self, obs, self.per_agent)
        out = MLP(
            self.hidden_sizes,
            2 * self.action_size,
            self.activation,
            self.init_scheme,
            last_scale=REPORT_POLICY_HEAD_SCALE,
            per_agent=self.per_agent,
        )(obs)
        loc, raw_log_std = jnp.split(out, 2, axis=-1)
        return loc, distributions.bound_log_std(raw_log_std, self.log_std_mode)


class _QNetwork(nn.Module):
    hidden_sizes: Sequence[int]
    activation: str
    init_scheme: str
    layer_norm: bool
    per_agent: bool

    @nn.compact
    def __call__(self, obs: jax.Array, action: jax.Array) -> jax.Array:
        x = jnp.concatenate([_masked_input(self, obs, self.per_agent), action], axis=-1)
        mlp = MLP(
            self.hidden_sizes, 1, self.activation, self.init_scheme, self.layer_norm, per_agent=self.per_agent
        )
        return mlp(x)[..., 0]


class Critic(nn.Module):
    """n_critics independent Q networks evaluated together: returns (..., n_critics)."""

    n_critics: int = 2
    hidden_sizes: Sequence[int] = (256, 256)
    activation: str = "relu"
    init_scheme: str = "fanin"
    layer_norm: bool = False
    per_agent: bool = False  # see MLP; the observation (not the action) also passes an input mask

    @nn.compact
    def __call__(self, obs: jax.Array, action: jax.Array) -> jax.Array:
        ensemble = nn.vmap(
            _QNetwork,
            variable_axes={"params": 0},
            split_rngs={"params": True},
            in_axes=None,
            out_axes=-1,
            axis_size=self.n_critics,
        )
        q_network = ensemble(
            self.hidden_sizes, self.activation, self.init_scheme, self.layer_norm, self.per_agent
        )
        return q_network(obs, action)


class Value(nn.Module):
    """State-value network V(s) of the original SAC (Spinning Up's first version): returns (...,)."""

    hidden_sizes: Sequence[int] = (256, 256)
    activation: str = "relu"
    init_scheme: str = "fanin"
    layer_norm: bool = False
    per_agent: bool = False  # see Actor

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        obs = _masked_input(self, obs, self.per_agent)
        mlp = MLP(
            self.hidden_sizes, 1, self.activation, self.init_scheme, self.layer_norm, per_agent=self.per_agent
        )
        return mlp(obs)[..., 0]
