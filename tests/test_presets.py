"""Presets: each environment's default, and the 'classic' and 'fast' settings on top of it."""

import dataclasses

import pytest

from sac_jax import presets
from sac_jax.errors import ConfigError
from sac_jax.validation import validate


def test_settings_apply_on_top_of_the_environment_preset():
    classic = presets.named("classic", "halfcheetah")
    assert (classic.env, classic.num_envs, classic.updates_per_step, classic.sac.batch_size) == (
        "halfcheetah",
        1,
        1,
        256,
    )
    fast = presets.named("fast", "ant")
    assert fast.env == "ant" and fast.num_envs == 1024 and fast.sac.critic_layer_norm
    assert fast.sac.hidden_sizes == (512, 512) and fast.sac.normalize_observations
    # TF32 networks (ABLATIONS.md, "Beyond the report: matmul precision"); the flag restores float32.
    assert fast.sac.matmul_precision == "tensorfloat32"
    parallel = presets.named("classic-parallel", "ant")
    # One update of batch 256 per env step, as the classic setting, with the envs stepping at once.
    assert parallel.updates_per_step / parallel.num_envs == classic.updates_per_step / classic.num_envs
    assert parallel.num_envs == 128 and parallel.sac.batch_size == 256 and parallel.fused_eval
    assert presets.named("pendulum", "pendulum") == presets.preset("pendulum")
    for config in (classic, fast, parallel, presets.named("classic", "pendulum")):
        validate(config)


def test_a_flag_overrides_the_fast_presets_tf32_networks():
    """The runs of the fast preset made before its networks were TF32 are reproduced with
    `--matmul-precision highest` (RESULTS.md's commands); the flag must reach the config."""
    from sac_jax.cli import train_config

    fast = presets.named("fast", "halfcheetah")
    assert train_config(["--matmul-precision", "highest"], fast, "train.py").sac.matmul_precision == "highest"
    assert train_config([], fast, "train.py").sac.matmul_precision == "tensorfloat32"


def test_a_name_that_is_neither_a_setting_nor_an_environment_is_refused():
    with pytest.raises(ConfigError, match="'bogus' is unknown; use a setting"):
        presets.named("bogus", "ant")
    # Another environment's preset moves to this env; an env without a preset of its own has
    # TrainConfig's defaults.
    assert presets.named("hopper", "ant") == dataclasses.replace(presets.preset("hopper"), env="ant")
    assert presets.named("probe-constant", "probe-constant").env == "probe-constant"


def test_the_mjx_locomotion_presets_fuse_evaluation_into_training_and_the_cheap_tasks_do_not():
    for env in ("ant", "ant-v4", "halfcheetah", "hopper", "walker2d", "humanoid", "brax-ant"):
        assert presets.preset(env).fused_eval and presets.named("fast", env).fused_eval
    for env in ("pendulum", "inverted_pendulum", "inverted_double_pendulum"):
        assert not presets.preset(env).fused_eval


def test_the_cores_tables_are_keyed_by_the_configs_choices():
    """config.py's Literal types are the one list of each choice: the command line offers them,
    validation checks them, and the core's tables implement exactly them."""
    from sac_jax import config
    from sac_jax.core import agent, networks

    assert tuple(networks.ACTIVATIONS) == config.choices(config.Activation)
    assert tuple(agent.OPTIMIZERS) == config.choices(config.Optimizer)
    assert networks.INITS == config.choices(config.Init)
    assert agent.MATMUL_PRECISIONS == config.choices(config.MatmulPrecision)
    flags = config.choice_flags()
    assert flags["activation"] is config.Activation and flags["optimizers"] is config.Optimizer
    assert flags["matmul-precision"] is config.MatmulPrecision and "env" not in flags
