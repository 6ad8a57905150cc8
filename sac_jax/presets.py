"""The default configuration of each registered environment, in one place.

`python train.py --env NAME` starts from `preset(NAME)`; every flag then overrides one field.
The locomotion presets step 128 environments in parallel with 64 updates per batched step (half an
update per transition, Brax's published SAC setting). An MJX step of the project's Ant takes about as
long for 128 environments as for 32 on a GPU (the solver's iterations are latency-bound), so four
times the environments cost little wall time while the update-to-data ratio stays the same.
Evaluation (10 deterministic episodes of 1,000 sequential steps) is latency-bound too: about 26 s on
an H200 as a program of its own, the wall time of about 70,000 training steps of the Ant; hence one
every 50,000 steps, fused into the training steps (`fused_eval`: its envs ride in the same batch).
`--num-envs 1 --updates-per-step 1` gives the classic setting.
"""

from __future__ import annotations

import dataclasses

from sac_jax.config import SACConfig, TrainConfig
from sac_jax.errors import ConfigError

_LOCOMOTION = dict(
    num_envs=128,
    updates_per_step=64,
    total_steps=1_000_000,
    start_steps=10_000,
    learning_starts=10_000,
    eval_every=50_000,
    fused_eval=True,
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
_PRESETS["ant-v4"] = _LOCOMOTION  # Gymnasium's Ant-v4 (envs.locomotion.AntV4); Brax has no twin of it


def preset(env: str) -> TrainConfig:
    """The documented starting configuration for `env` (TrainConfig's defaults where none is set)."""
    overrides = dict(_PRESETS.get(env, {}))
    sac = SACConfig(**overrides.pop("sac", {}))
    return dataclasses.replace(TrainConfig(), env=env, sac=sac, **overrides)


# The report's implementation (a Spinning Up fork): the original SAC with a value network, fixed
# alpha 0.2, Polyak 0.995, learning rate 3e-4, batch 256, 10,000 uniform-random start steps, an L2
# penalty of 1e-3 on the policy's mean and log-std, its code's initialisation ('report',
# sac_jax/core/networks.py), one env and one update per step.
_REPORT = dict(
    num_envs=1,
    updates_per_step=1,
    total_steps=1_000_000,
    start_steps=10_000,
    learning_starts=1_000,
    eval_every=5_000,
    buffer_size=1_000_000,
    sac=dict(
        algorithm="value",
        autotune_alpha=False,
        alpha=0.2,
        tau=0.005,
        actor_lr=3e-4,
        critic_lr=3e-4,
        batch_size=256,
        policy_l2=1e-3,
        hidden_sizes=(256, 256),
        init="report",
    ),
)

# Setting presets, applied on top of an environment's own preset by `named(setting, env)`.
SETTINGS: dict[str, dict] = {
    # SAC as published: one environment, one update of batch 256 per env step, 1M steps.
    "classic": dict(
        num_envs=1,
        updates_per_step=1,
        total_steps=1_000_000,
        start_steps=10_000,
        learning_starts=10_000,
        eval_every=10_000,
        buffer_size=1_000_000,
    ),
    # SAC's published ratio, one update of batch 256 per env step, with 128 environments stepping at
    # once (128 updates per batched step): 1M env steps are 7,813 batched steps instead of 1M
    # sequential ones, so a run fits in minutes on a GPU where the one-env form takes hours.
    "classic-parallel": dict(
        num_envs=128,
        updates_per_step=128,
        total_steps=1_000_000,
        start_steps=10_000,
        learning_starts=10_000,
        eval_every=50_000,
        fused_eval=True,
        buffer_size=1_000_000,
        sac=dict(batch_size=256),
    ),
    # Massively parallel collection with large batches, in the spirit of FastSAC/FastTD3: 1,024
    # environments, 8 updates of 4,096 transitions per batched step (each transition is sampled 32
    # times on average), wider LayerNorm critics and observation normalisation, the networks'
    # matmuls in TF32 (at batch 4,096 and 512 units the update is compute-bound; on Ant's
    # precision study TF32 learned as well as float32 within the seeds' spread,
    # benchmarks/ABLATIONS.md; `--matmul-precision highest` restores float32). On one H200 its 3
    # seeds' mean reached 10,000 on HalfCheetah in 274 s and 5,000 on `ant-v4` in 486 s, compile
    # included; on `ant` (v5, with contact forces) its best mean in 600 s was 3,911
    # (benchmarks/RESULTS.md, "Time to a return"). Its tuning for `ant` goes on in
    # benchmarks/NOTES.md.
    "fast": dict(
        num_envs=1024,
        updates_per_step=8,
        total_steps=100_000_000,
        start_steps=50_000,
        learning_starts=50_000,
        eval_every=500_000,
        eval_episodes=8,
        buffer_size=4_000_000,
        sac=dict(
            hidden_sizes=(512, 512),
            batch_size=4096,
            critic_layer_norm=True,
            normalize_observations=True,
            matmul_precision="tensorfloat32",
        ),
    ),
    "report": _REPORT,
    # The report's implementation at its ratio of one update per env step, with 128 envs: 128
    # updates of batch 256 after each batched step, evaluations inside the training steps. The
    # schedule of the report's whole study as one program (benchmarks/studies/report_study.py).
    "report-parallel": dict(_REPORT, num_envs=128, updates_per_step=128, eval_every=50_000, fused_eval=True),
}


def named(setting: str, env: str) -> TrainConfig:
    """`preset(env)` with a setting preset (a key of SETTINGS) applied, or `preset(setting)` if
    `setting` is `env` or another environment with a preset of its own; ConfigError for anything
    else, which would otherwise train on TrainConfig's defaults under a name nobody chose. (The
    registry's names are not consulted: this module sits below the environments.)"""
    if setting not in SETTINGS and setting != env and setting not in _PRESETS:
        settings = ", ".join(SETTINGS)
        raise ConfigError(f"{setting!r} is unknown; use a setting ({settings}) or an env's name")
    if setting not in SETTINGS:
        config = preset(setting)
        return config if setting == env else dataclasses.replace(config, env=env)
    base = preset(env)
    overrides = dict(SETTINGS[setting])
    sac = dataclasses.replace(base.sac, **overrides.pop("sac", {}))
    return dataclasses.replace(base, sac=sac, **overrides)
