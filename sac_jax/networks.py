"""Flax modules for the policy and the critics.

Both are plain MLPs. The critics are one module vmapped over a leading parameter axis, so the twin Q
networks run as one batched matmul per layer rather than two.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from sac_jax import distributions

ACTIVATIONS: dict[str, Callable[[jax.Array], jax.Array]] = {
    "relu": nn.relu,
    "selu": nn.selu,
    "elu": nn.elu,
    "gelu": nn.gelu,
    "silu": nn.silu,
    "tanh": nn.tanh,
}
INITS = ("report", "flax")
# Spinning Up / the SAC reference code draw the last layer from a small uniform range so that the
# first Q estimates and pre-tanh means sit near zero.
LAST_LAYER_SCALE = 3e-3


def _uniform(scale: float) -> nn.initializers.Initializer:
    def init(key, shape, dtype=jnp.float32):
        return jax.random.uniform(key, shape, dtype, -scale, scale)

    return init


class Dense(nn.Module):
    """A dense layer with the report's initialisation or Flax's.

    "report": weights and biases uniform in +-1/sqrt(fan_in) (report section 3.3), or in
    +-LAST_LAYER_SCALE for an output layer. "flax": LeCun-normal weights, zero biases (also the
    initialisation the SNN paper prescribes for SELU).
    """

    features: int
    init_scheme: str = "report"
    last: bool = False

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        fan_in = x.shape[-1]
        if self.init_scheme == "report":
            scale = LAST_LAYER_SCALE if self.last else fan_in**-0.5
            kernel_init, bias_init = _uniform(scale), _uniform(scale)
        elif self.init_scheme == "flax":
            kernel_init, bias_init = nn.initializers.lecun_normal(), nn.initializers.zeros
        else:
            raise ValueError(f"unknown init {self.init_scheme!r}; use one of {INITS}")
        kernel = self.param("kernel", kernel_init, (fan_in, self.features), jnp.float32)
        bias = self.param("bias", bias_init, (self.features,), jnp.float32)
        return x @ kernel + bias


class MLP(nn.Module):
    hidden_sizes: Sequence[int]
    out_size: int
    activation: str = "relu"
    init_scheme: str = "report"
    layer_norm: bool = False

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        act = ACTIVATIONS[self.activation]
        for width in self.hidden_sizes:
            x = Dense(width, self.init_scheme)(x)
            if self.layer_norm:
                x = nn.LayerNorm()(x)
            x = act(x)
        return Dense(self.out_size, self.init_scheme, last=True)(x)


class Actor(nn.Module):
    """State-dependent tanh-Gaussian policy head: returns (loc, bounded log_std), each (..., A)."""

    action_size: int
    hidden_sizes: Sequence[int] = (256, 256)
    activation: str = "relu"
    init_scheme: str = "report"
    log_std_mode: str = "clip"

    @nn.compact
    def __call__(self, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        out = MLP(self.hidden_sizes, 2 * self.action_size, self.activation, self.init_scheme)(obs)
        loc, raw_log_std = jnp.split(out, 2, axis=-1)
        return loc, distributions.bound_log_std(raw_log_std, self.log_std_mode)


class _QNetwork(nn.Module):
    hidden_sizes: Sequence[int]
    activation: str
    init_scheme: str
    layer_norm: bool

    @nn.compact
    def __call__(self, obs: jax.Array, action: jax.Array) -> jax.Array:
        x = jnp.concatenate([obs, action], axis=-1)
        q = MLP(self.hidden_sizes, 1, self.activation, self.init_scheme, self.layer_norm)(x)
        return q[..., 0]


class Critic(nn.Module):
    """n_critics independent Q networks evaluated together: returns (..., n_critics)."""

    n_critics: int = 2
    hidden_sizes: Sequence[int] = (256, 256)
    activation: str = "relu"
    init_scheme: str = "report"
    layer_norm: bool = False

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
        return ensemble(self.hidden_sizes, self.activation, self.init_scheme, self.layer_norm)(obs, action)


class Value(nn.Module):
    """State-value network V(s) of the original SAC (Spinning Up's first version): returns (...,)."""

    hidden_sizes: Sequence[int] = (256, 256)
    activation: str = "relu"
    init_scheme: str = "report"
    layer_norm: bool = False

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        return MLP(self.hidden_sizes, 1, self.activation, self.init_scheme, self.layer_norm)(obs)[..., 0]
