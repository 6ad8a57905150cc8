"""A policy written by `sac_jax.export_policy`, run with NumPy alone; copy this file anywhere.

    import gymnasium as gym
    from numpy_policy import NumpyPolicy

    policy = NumpyPolicy("policy.npz")
    env = gym.make("InvertedPendulum-v5")  # the task the run trained
    obs, _ = env.reset(seed=0)
    done = False
    while not done:
        obs, reward, terminated, truncated, _ = env.step(policy(obs))
        done = terminated or truncated

The forward pass, in float32, is the deterministic action that training evaluated:

    x = clip((obs - obs_mean) / obs_std, -obs_clip, obs_clip)    # the observation normaliser
    x = activation(x @ kernel_i + bias_i)                         # each hidden layer i
    mean = x @ kernel_last + bias_last                            # the Gaussian's mean, pre-tanh
    action = center + half_range * tanh(mean)                     # into the control range

with center = (action_high + action_low) / 2 and half_range = (action_high - action_low) / 2. A run
without observation normalisation stores mean 0, std 1 and clip inf. A run trained with the time
feature appends 1 - t / time_feature_horizon to the observation after t steps of the episode; pass
`t` and the policy appends it.
"""

from __future__ import annotations

import numpy as np

FORMAT = "sac-jax-policy/1"

_SELU_ALPHA = 1.6732632423543772
_SELU_SCALE = 1.0507009873554805


# The activations of sac_jax.core.networks as Flax defines them (GELU is its tanh approximation),
# written against an array module `xp` (NumPy here; jax.numpy where sac_jax jits this pass).
ACTIVATIONS = {
    "relu": lambda x, xp: xp.maximum(x, 0),
    "tanh": lambda x, xp: xp.tanh(x),
    "elu": lambda x, xp: xp.where(x > 0, x, xp.expm1(xp.minimum(x, 0))),
    "selu": lambda x, xp: _SELU_SCALE * xp.where(x > 0, x, _SELU_ALPHA * xp.expm1(xp.minimum(x, 0))),
    "gelu": lambda x, xp: (
        0.5 * x * (1 + xp.tanh(xp.asarray(np.sqrt(2 / np.pi), x.dtype) * (x + 0.044715 * x**3)))
    ),
    "silu": lambda x, xp: x * (0.5 + 0.5 * xp.tanh(0.5 * x)),  # x * sigmoid(x), without exp's overflow
}


def load(path: str) -> dict:
    """The arrays of an exported policy, checked to be of this format."""
    with np.load(path, allow_pickle=False) as data:
        params = {name: data[name] for name in data.files}
    if str(params.get("format")) != FORMAT:
        raise ValueError(f"{path} is not a policy of format {FORMAT} (sac_jax.export_policy writes one)")
    return params


def act(params: dict, obs: np.ndarray, xp=np) -> np.ndarray:
    """The action (..., action_size) for observations (..., input_size), as float32; `xp` the
    array module (jax.numpy traces the same pass)."""
    activation = ACTIVATIONS[str(params["activation"])]
    x = (xp.asarray(obs, np.float32) - params["obs_mean"]) / params["obs_std"]
    x = xp.clip(x, -params["obs_clip"], params["obs_clip"])
    layers = int(params["layers"])
    for i in range(layers):
        x = x @ params[f"kernel_{i}"] + params[f"bias_{i}"]
        if i < layers - 1:
            x = activation(x, xp)
    low, high = params["action_low"], params["action_high"]
    return (high + low) / 2 + (high - low) / 2 * xp.tanh(x)


class NumpyPolicy:
    """`NumpyPolicy(path)(obs)` -> action; `(obs, t)` for a run trained with the time feature."""

    def __init__(self, path: str):
        self.params = load(path)
        self.input_size = int(self.params["obs_mean"].shape[-1])
        self.time_feature_horizon = int(self.params["time_feature_horizon"])

    def __call__(self, obs: np.ndarray, t: int | None = None) -> np.ndarray:
        obs = np.asarray(obs, np.float32)
        if self.time_feature_horizon and obs.shape[-1] == self.input_size - 1:
            if t is None:
                raise ValueError("this policy was trained with the time feature: call it as policy(obs, t)")
            remaining = np.float32(1.0 - t / self.time_feature_horizon)
            obs = np.concatenate([obs, np.broadcast_to(remaining, obs.shape[:-1] + (1,))], axis=-1)
        if obs.shape[-1] != self.input_size:
            raise ValueError(f"observations of size {obs.shape[-1]}; this policy takes {self.input_size}")
        return act(self.params, obs)
