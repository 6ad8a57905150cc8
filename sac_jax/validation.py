"""Checks a TrainConfig before anything is compiled; each problem is one line naming field and fix."""

from __future__ import annotations

import math
import os

import jax

import envs
from sac_jax.config import (
    Activation,
    Algorithm,
    DeviceMode,
    Init,
    LogStdMode,
    MatmulPrecision,
    Optimizer,
    ReplaySampling,
    TrainConfig,
    choices,
    make_schedule,
    unknown_choice,
)
from sac_jax.errors import INT32_MAX, ConfigError
from sac_jax.loop import study


def _positive_int(name: str, value: int) -> None:
    if not isinstance(value, int) or value <= 0:
        raise ConfigError(f"--{name} must be a positive integer, got {value!r}")
    _at_most_int32(name, value)


def _at_most_int32(name: str, value: int) -> None:
    if value > INT32_MAX:
        raise ConfigError(f"--{name} {value} is out of range; use at most {INT32_MAX:,} (2**31 - 1)")


def _check_choice(flag: str, value: str, kind) -> None:
    """`value` is one of the Literal type `kind`'s values (sac_jax/config.py); train.py words
    tyro's refusal of a command-line value the same way (`config.unknown_choice`)."""
    if value not in choices(kind):
        raise ConfigError(unknown_choice(flag, value, kind))


def _finite_positive(name: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ConfigError(f"--{name} must be a finite number > 0, got {value!r}")


def validate(config: TrainConfig) -> None:
    """Raises ConfigError on the first invalid field."""
    try:
        envs.check_name(config.env)
    except envs.UnknownEnvError as e:
        raise ConfigError(f"--env: {e}") from None
    try:
        envs.check_physics(config.env, config.physics)
    except envs.UnknownEnvError as e:
        raise ConfigError(f"--physics: {e}") from None
    for name in (
        "num_seeds",
        "total_steps",
        "num_envs",
        "updates_per_step",
        "buffer_size",
        "episode_length",
        "eval_every",
        "eval_episodes",
        "checkpoint_every",
        "ere_min_window",
        "keep_checkpoints",
    ):
        _positive_int(name.replace("_", "-"), getattr(config, name))
    if not isinstance(config.seed, int) or not 0 <= config.seed <= 2**31 - 1 - config.num_seeds:
        raise ConfigError(f"--seed must be an integer in [0, 2**31 - num_seeds), got {config.seed!r}")
    for name in ("start_steps", "learning_starts"):
        value = getattr(config, name)
        if not isinstance(value, int) or value < 0:
            raise ConfigError(f"--{name.replace('_', '-')} must be an integer >= 0, got {value!r}")
        _at_most_int32(name.replace("_", "-"), value)
    _check_choice("replay-sampling", config.replay_sampling, ReplaySampling)
    if not (math.isfinite(config.ere_eta) and 0 < config.ere_eta <= 1):
        raise ConfigError(f"--ere-eta must be in (0, 1], got {config.ere_eta!r}")
    for name in ("per_alpha", "per_beta"):
        value = getattr(config, name)
        if not (isinstance(value, (int, float)) and 0 <= value <= 1):
            raise ConfigError(f"--{name.replace('_', '-')} must be in [0, 1], got {value!r}")
    _finite_positive("per-eps", config.per_eps)
    sac = config.sac
    _positive_int("batch-size", sac.batch_size)
    _positive_int("n-critics", sac.n_critics)
    if not sac.hidden_sizes or any(not isinstance(w, int) or w <= 0 for w in sac.hidden_sizes):
        raise ConfigError(f"--hidden-sizes must be one or more positive widths, got {sac.hidden_sizes!r}")
    for width in sac.hidden_sizes:
        _at_most_int32("hidden-sizes", width)
    _check_choice("activation", sac.activation, Activation)
    _check_choice("init", sac.init, Init)
    _check_choice("optimizer", sac.optimizer, Optimizer)
    if sac.matmul_precision is not None:
        _check_choice("matmul-precision", sac.matmul_precision, MatmulPrecision)
    _check_choice("algorithm", sac.algorithm, Algorithm)
    if sac.shared_actor_forward and sac.algorithm != "twin_q":
        raise ConfigError(
            "--shared-actor-forward applies to --algorithm twin_q only (the value variant's target "
            "needs no policy pass over s'); drop the flag or use twin_q"
        )
    if not (math.isfinite(sac.policy_l2) and sac.policy_l2 >= 0):
        raise ConfigError(f"--policy-l2 must be finite and >= 0, got {sac.policy_l2!r}")
    _check_choice("log-std-mode", sac.log_std_mode, LogStdMode)
    for name in ("actor_lr", "critic_lr", "alpha_lr"):
        _finite_positive(name.replace("_", "-"), getattr(sac, name))
    if not (math.isfinite(sac.discount) and 0 < sac.discount <= 1):
        raise ConfigError(f"--discount must be in (0, 1], got {sac.discount!r}")
    if not (math.isfinite(sac.tau) and 0 < sac.tau <= 1):
        raise ConfigError(f"--tau must be in (0, 1], got {sac.tau!r}")
    if not math.isfinite(sac.alpha) or sac.alpha < 0 or (sac.autotune_alpha and sac.alpha == 0):
        raise ConfigError(f"--alpha must be finite and >= 0 (> 0 when tuned), got {sac.alpha!r}")
    if sac.target_entropy is not None and not math.isfinite(sac.target_entropy):
        raise ConfigError(f"--target-entropy must be finite, got {sac.target_entropy!r}")
    if sac.obs_clip is not None and not (
        isinstance(sac.obs_clip, (int, float)) and math.isfinite(sac.obs_clip) and sac.obs_clip > 0
    ):
        raise ConfigError(f"--obs-clip must be finite and > 0 (or None for no clip), got {sac.obs_clip!r}")
    if not math.isfinite(sac.reward_scale):
        raise ConfigError(f"--reward-scale must be finite, got {sac.reward_scale!r}")
    if sac.batch_size > config.buffer_size:
        raise ConfigError(
            f"--batch-size {sac.batch_size} exceeds --buffer-size {config.buffer_size}; "
            "lower the batch or enlarge the buffer"
        )
    if config.num_envs > config.buffer_size:
        raise ConfigError(f"--num-envs {config.num_envs} exceeds --buffer-size {config.buffer_size}")
    if config.buffer_size + config.num_envs > INT32_MAX:
        raise ConfigError(
            f"--buffer-size {config.buffer_size} is too large: replay indices are int32; use less than 2**31"
        )
    _check_buffer_sizes(config)
    _check_optimizers(config)
    _check_variant_specs(config)
    if config.learning_starts > config.total_steps:
        raise ConfigError(
            f"--learning-starts {config.learning_starts} exceeds --total-steps {config.total_steps}; "
            "lower the warm-up or train longer"
        )
    _check_schedule(config)
    check_devices(config)
    if config.output_dir is not None:
        check_new_dir(config.output_dir)


def _check_schedule(config: TrainConfig) -> None:
    """The run's last env step and update, after rounding up to whole chunks, fit the int32
    counters of every agent."""
    schedule = make_schedule(config)
    chunk = schedule.chunk_steps * config.num_envs
    end = schedule.end(config.num_envs)
    if end > INT32_MAX:
        warm_up = schedule.prefill_steps * config.num_envs
        limit = warm_up + (INT32_MAX - warm_up) // chunk * chunk
        raise ConfigError(
            f"--total-steps {config.total_steps:,} runs to {end:,} env steps in whole chunks of "
            f"--eval-every; the step counters are int32: use --total-steps at most {limit:,}"
        )
    updates = schedule.num_chunks * schedule.chunk_steps * config.updates_per_step
    if updates > INT32_MAX:
        raise ConfigError(
            f"--updates-per-step {config.updates_per_step} makes {updates:,} updates per agent in "
            f"{end:,} env steps; the update counter is int32: lower --updates-per-step or --total-steps"
        )


def _check_buffer_sizes(config: TrainConfig) -> None:
    """Variants of several replay capacities in one program (config.buffer_sizes)."""
    sizes = config.buffer_sizes
    if not sizes:
        return
    if any(not isinstance(b, int) or b <= 0 for b in sizes) or len(set(sizes)) != len(sizes):
        got = " ".join(map(str, sizes))
        raise ConfigError(f"--buffer-sizes must be distinct positive integers, got {got}")
    if max(sizes) != config.buffer_size:
        raise ConfigError(
            f"--buffer-size {config.buffer_size} must equal the largest of --buffer-sizes "
            f"({max(sizes)}): every variant's arrays take that many rows; pass --buffer-size {max(sizes)}"
        )
    smallest = min(sizes)
    if smallest < max(config.num_envs, config.sac.batch_size):
        raise ConfigError(
            f"--buffer-sizes {smallest} is smaller than --num-envs {config.num_envs} or --batch-size "
            f"{config.sac.batch_size}; use capacities of at least both"
        )
    if device_count(config) > 1 and config.device_mode == "data":
        raise ConfigError(
            "--buffer-sizes trains variants side by side, which --device-mode data cannot split; "
            "use --device-mode seeds or --devices 1"
        )


def _check_optimizers(config: TrainConfig) -> None:
    """Variants of Adam and AMSGrad in one program (config.optimizers)."""
    names = config.optimizers
    if not names:
        return
    if config.buffer_sizes:
        raise ConfigError("--optimizers and --buffer-sizes cannot be combined; pass one of them per run")
    if any(n not in choices(Optimizer) for n in names) or len(set(names)) != len(names):
        raise ConfigError(f"--optimizers must be distinct names of adam and amsgrad, got {' '.join(names)}")


def _check_variant_specs(config: TrainConfig) -> None:
    """Variants as data of one program (config.variant_specs, sac_jax/loop/study.py)."""
    specs = config.variant_specs
    if not specs:
        return
    flag = "--variant-specs"
    if config.buffer_sizes or config.optimizers:
        raise ConfigError(
            f"{flag} cannot be combined with --buffer-sizes or --optimizers; use buffer_size= "
            "and optimizer= in the specs instead"
        )
    if len(set(specs)) != len(specs):
        raise ConfigError(f"{flag} names a variant twice ({' '.join(specs)}); give each once")
    try:
        variants = study.variant_configs(config)
    except study.SpecError as e:
        raise ConfigError(f"{flag}: {e}") from None
    sac = config.sac
    widths = set(sac.hidden_sizes)
    for spec, variant in zip(specs, variants, strict=True):
        if variant.sac.hidden_sizes != sac.hidden_sizes:
            if len(widths) != 1:
                raise ConfigError(f"{flag} {spec}: hidden= needs one width in every layer of --hidden-sizes")
            if variant.sac.hidden_sizes[0] > sac.hidden_sizes[0]:
                raise ConfigError(
                    f"{flag} {spec}: wider than --hidden-sizes {sac.hidden_sizes[0]}, which every agent's "
                    "arrays take; pass the widest variant's width as --hidden-sizes"
                )
            if sac.critic_layer_norm:
                raise ConfigError(
                    f"{flag} {spec}: narrower variants need --no-critic-layer-norm (LayerNorm would mix "
                    "the absent units into the present ones)"
                )
        if variant.sac.activation not in (sac.activation, "selu"):
            raise ConfigError(
                f"{flag} {spec}: a program chooses between --activation {sac.activation} and selu per "
                "agent; use one of those two"
            )
        if variant.sac.optimizer not in choices(Optimizer):
            raise ConfigError(f"{flag} {spec}: optimizer must be one of {', '.join(choices(Optimizer))}")
        if variant.sac.init not in choices(Init):
            raise ConfigError(f"{flag} {spec}: init must be one of {', '.join(choices(Init))}")
        if variant.buffer_size > config.buffer_size:
            raise ConfigError(
                f"{flag} {spec}: larger than --buffer-size {config.buffer_size}, which every agent's "
                "arrays take; pass the largest variant's capacity as --buffer-size"
            )
        if variant.buffer_size < max(config.num_envs, sac.batch_size):
            raise ConfigError(
                f"{flag} {spec}: a capacity below --num-envs {config.num_envs} or --batch-size "
                f"{sac.batch_size}; use at least both"
            )
    if device_count(config) > 1 and config.device_mode == "data":
        raise ConfigError(
            f"{flag} trains variants side by side, which --device-mode data cannot split; "
            "use --device-mode seeds or --devices 1"
        )


def check_new_dir(path: str) -> None:
    """A run directory must not exist yet and must be creatable: its nearest existing ancestor is a
    writable directory."""
    if not path.strip():
        raise ConfigError(
            "--output-dir is empty; pass a directory path, or leave the flag out for runs/<env>-<time>"
        )
    if os.path.lexists(path):
        raise ConfigError(
            f"--output-dir {path} already exists; choose a new directory (nothing was overwritten)"
        )
    ancestor = os.path.dirname(os.path.abspath(path))
    while not os.path.lexists(ancestor):
        ancestor = os.path.dirname(ancestor)
    if not os.path.isdir(ancestor):
        raise ConfigError(f"--output-dir {path} cannot be created: {ancestor} is a file; choose another path")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise ConfigError(
            f"--output-dir {path} cannot be created: {ancestor} is not writable; choose another path"
        )


def device_count(config: TrainConfig) -> int:
    """The number of devices `config` trains on (None: every device JAX sees)."""
    return jax.device_count() if config.devices is None else config.devices


def check_devices(config: TrainConfig) -> None:
    """--devices and --device-mode, and the sizes that must split evenly across the devices."""
    _check_choice("device-mode", config.device_mode, DeviceMode)
    if config.devices is not None:
        _positive_int("devices", config.devices)
        if config.devices > jax.device_count():
            raise ConfigError(
                f"--devices {config.devices} exceeds the {jax.device_count()} device(s) JAX sees; "
                "pass at most that many"
            )
    n = device_count(config)
    if n == 1:
        return
    if config.device_mode == "seeds":
        if config.num_agents % n:
            agents = f"--num-seeds {config.num_seeds}"
            if config.variants:
                agents = f"{config.num_agents} agents ({agents} x {config.num_variants} variants)"
            raise ConfigError(
                f"{agents} does not split across {n} devices in --device-mode "
                f"seeds; use a multiple of {n} or other --devices"
            )
        return
    if config.replay_sampling == "per":
        raise ConfigError(
            "--replay-sampling per runs on one device only; use uniform or ere with several devices, "
            "or --devices 1"
        )
    for name, value in (
        ("num-envs", config.num_envs),
        ("buffer-size", config.buffer_size),
        ("batch-size", config.sac.batch_size),
    ):
        if value % n:
            raise ConfigError(
                f"--{name} {value} does not split across {n} devices in --device-mode data; "
                f"use a multiple of {n} or other --devices"
            )
