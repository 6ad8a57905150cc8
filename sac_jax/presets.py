"""The default configuration of each registered environment, in one place.

`python train.py --env NAME` starts from `preset(NAME)`; every flag then overrides one field.
The locomotion presets step 32 environments in parallel with 16 updates per batched step (half an
update per transition), which keeps a single GPU busy while staying close to SAC's classic
sample efficiency; `--num-envs 1 --updates-per-step 1` gives the classic setting.
"""

from __future__ import annotations

import dataclasses

from sac_jax.config import SACConfig, TrainConfig

_LOCOMOTION = dict(
    num_envs=32,
    updates_per_step=16,
    total_steps=1_000_000,
    start_steps=10_000,
    learning_starts=10_000,
    eval_every=20_000,
)

_PRESETS: dict[str, dict] = {
    "ant": _LOCOMOTION,
    "halfcheetah": _LOCOMOTION,
    "hopper": _LOCOMOTION,
    "walker2d": _LOCOMOTION,
    "humanoid": {**_LOCOMOTION, "total_steps": 2_000_000},
    "inverted_pendulum": dict(
        num_envs=8,
        updates_per_step=8,
        total_steps=50_000,
        start_steps=2_000,
        learning_starts=1_000,
        eval_every=5_000,
    ),
    "inverted_double_pendulum": dict(
        num_envs=8,
        updates_per_step=8,
        total_steps=100_000,
        start_steps=5_000,
        learning_starts=1_000,
        eval_every=10_000,
    ),
    # Gymnasium's Pendulum-v1: 200-step episodes, solved (about -150) within about 10k steps.
    "pendulum": dict(
        num_envs=4,
        updates_per_step=4,
        total_steps=20_000,
        start_steps=2_000,
        learning_starts=1_000,
        eval_every=2_000,
        episode_length=200,
        eval_episodes=5,
        buffer_size=100_000,
        sac=dict(hidden_sizes=(64, 64), batch_size=128, actor_lr=1e-3, critic_lr=1e-3, alpha_lr=1e-3),
    ),
}
for _name in list(_PRESETS):
    _PRESETS.setdefault(f"brax-{_name}", _PRESETS[_name])


def preset(env: str) -> TrainConfig:
    """The documented starting configuration for `env` (TrainConfig's defaults where none is set)."""
    overrides = dict(_PRESETS.get(env, {}))
    sac = SACConfig(**overrides.pop("sac", {}))
    return dataclasses.replace(TrainConfig(), env=env, sac=sac, **overrides)
