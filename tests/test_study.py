"""Variants as data of one program (sac_jax/loop/study.py): each agent learns what its variant learns
when built the ordinary way, and a narrow agent's absent units stay exactly zero."""

import dataclasses

import jax
import numpy as np
import pytest

import envs
from sac_jax.config import SACConfig, TrainConfig
from sac_jax.loop import study
from sac_jax.loop.trainer import agent_keys, make_trainer, seed_keys
from sac_jax.validation import ConfigError, validate

# The report's algorithm and initialisation on the pendulum, small enough for a CPU: 200 batched
# warm-up steps, then one chunk of 50 steps with 4 updates each, so 200 updates per agent.
BASE = TrainConfig(
    env="pendulum",
    num_envs=2,
    total_steps=500,
    start_steps=400,
    learning_starts=400,
    updates_per_step=4,
    eval_every=100,
    episode_length=50,
    buffer_size=1000,
    eval_episodes=2,
    # ERE's windows then narrow below the 500 rows stored, so its rows differ from uniform ones.
    ere_min_window=50,
    sac=SACConfig(
        algorithm="value",
        autotune_alpha=False,
        init="report",
        policy_l2=1e-3,
        hidden_sizes=(16, 16),
        batch_size=16,
    ),
)
SPECS = (
    "base",
    "hidden=8",
    "activation=selu,init=flax",
    "time_feature=on",
    "optimizer=amsgrad",
    "buffer_size=300",
    "replay_sampling=ere",
    "replay_sampling=per",
)


def test_specs_read_as_overrides_of_the_run():
    assert study.parse("base") == {} and study.parse("hidden=64") == {"hidden": 64}
    assert study.parse("activation=selu, init=flax") == {"activation": "selu", "init": "flax"}
    selu = study.variant_config(BASE, "activation=selu,init=flax")
    assert (selu.sac.activation, selu.sac.init, selu.variant_specs) == ("selu", "flax", ())
    assert study.variant_config(BASE, "hidden=8").sac.hidden_sizes == (8, 8)
    assert study.variant_config(BASE, "time_feature=on").time_feature
    assert study.variant_config(BASE, "replay_sampling=PER").replay_sampling == "per"
    for bad in ("hidden", "width=3", "hidden=x", "time_feature=maybe", "replay_sampling=recent"):
        with pytest.raises(study.SpecError):
            study.parse(bad)


@pytest.mark.parametrize(
    "specs, flag_text",
    [
        (("base", "hidden=32"), "wider than --hidden-sizes 16"),
        (("base", "activation=tanh"), "use one of those two"),
        (("base", "buffer_size=2000"), "larger than --buffer-size"),
        (("base", "buffer_size=8"), "below --num-envs"),
        (("base", "base"), "twice"),
        (("base", "colour=red"), "not key=value"),
    ],
)
def test_bad_specs_are_refused_naming_the_flag(specs, flag_text):
    with pytest.raises(ConfigError, match="--variant-specs") as error:
        validate(dataclasses.replace(BASE, variant_specs=specs))
    assert flag_text in str(error.value)


def _without_constants(tree):
    return study._without_constants(tree)


def _embedded(own_params, like_params, own_obs):
    """An ordinary agent's (agents, ...) params placed as study.initial_states places them."""
    return study._embed_params(own_params, _without_constants(like_params), own_obs)


@pytest.fixture(scope="module")
def together():
    config = dataclasses.replace(BASE, seed=3, variant_specs=SPECS)
    validate(config)
    trainer = make_trainer(config, envs.make("pendulum"))
    carry, metrics = trainer.train_chunk(trainer.prefill(trainer.init(agent_keys(config))))
    return config, trainer, carry, metrics


def test_the_program_holds_each_variants_data(together):
    config, trainer, carry, _ = together
    assert trainer.obs_size == 4  # the pendulum's 3 and the time column one variant sees
    np.testing.assert_array_equal(carry.buffer.size, [500, 500, 500, 500, 500, 300, 500, 500])
    np.testing.assert_array_equal(carry.sac.critic_opt_state[0].amsgrad, [0, 0, 0, 0, 1, 0, 0, 0])
    actor = carry.sac.actor_params["params"]
    np.testing.assert_array_equal(actor["MLP_0"]["selu"], [0, 0, 1, 0, 0, 0, 0, 0])
    # Only the time-feature variant sees the time column (index 3).
    np.testing.assert_array_equal(actor["input_mask"][:, 3], [0, 0, 0, 1, 0, 0, 0, 0])
    # uniform 0, ERE 1, PER 2; every agent keeps a sum tree, and only PER's samples from it.
    np.testing.assert_array_equal(carry.sampler, [0, 0, 0, 0, 0, 0, 1, 2])
    assert carry.priorities.tree.shape[0] == len(SPECS)
    np.testing.assert_array_equal(actor["input_mask"][:, :3], 1)


@pytest.mark.parametrize("index", range(len(SPECS)), ids=SPECS)
def test_each_agent_learns_what_its_variant_learns_alone(together, index):
    config, trainer, carry, metrics = together
    alone = study.variant_config(config, SPECS[index])
    t = make_trainer(alone, envs.make("pendulum"))
    c, m = t.train_chunk(t.prefill(t.init(seed_keys(alone.seed, 1))))
    assert not np.any(np.isnan(m["critic_loss"]))
    mine = jax.tree.map(lambda x: x[index : index + 1], carry.sac)
    for name in ("actor_params", "critic_params", "target_critic_params"):
        expected = _embedded(getattr(c.sac, name), getattr(mine, name), t.obs_size)
        got = _without_constants(getattr(mine, name))
        for x, y in zip(jax.tree.leaves(expected), jax.tree.leaves(got), strict=True):
            np.testing.assert_allclose(y, x, rtol=2e-4, atol=2e-6)
            # What the variant lacks (units, the time column's weights) is zero exactly, not nearly.
            np.testing.assert_array_equal(np.asarray(y)[np.asarray(x) == 0], 0.0)
    for key in ("critic_loss", "actor_loss", "value_loss"):
        np.testing.assert_allclose(metrics[key][index], m[key][0], rtol=2e-4, atol=1e-6)


def test_a_narrow_agents_absent_units_and_their_moments_stay_zero(together):
    _, _, carry, _ = together
    narrow = SPECS.index("hidden=8")
    actor = jax.tree.map(lambda x: np.asarray(x[narrow]), carry.sac.actor_params["params"]["MLP_0"])
    assert np.all(actor["Dense_0"]["kernel"][:, 8:] == 0) and np.all(actor["Dense_0"]["bias"][8:] == 0)
    assert np.all(actor["Dense_1"]["kernel"][8:, :] == 0) and np.all(actor["Dense_1"]["kernel"][:, 8:] == 0)
    assert np.all(actor["Dense_2"]["kernel"][8:, :] == 0)
    assert np.any(actor["Dense_1"]["kernel"][:8, :8] != 0)  # the present units did learn
    moments = carry.sac.actor_opt_state[0]
    for tree in (moments.mu, moments.nu):
        first = np.asarray(tree["params"]["MLP_0"]["Dense_1"]["kernel"][narrow])
        assert np.all(first[8:, :] == 0) and np.all(first[:, 8:] == 0) and np.any(first != 0)


def test_a_program_whose_agents_sample_alike_carries_no_sampler_code():
    """Its carry, and so its checkpoints, keep the layout they had before variants of sampling."""
    config = dataclasses.replace(BASE, variant_specs=("base", "hidden=8"))
    assert study.samplers(config) is None
    carry = make_trainer(config, envs.make("pendulum")).init(agent_keys(config))
    assert carry.sampler is None and carry.priorities is None


def test_an_ere_agent_beside_a_uniform_one_learns_what_it_learns_alone():
    """Without PER in the program no agent keeps a sum tree; each picks its own draw of rows."""
    config = dataclasses.replace(BASE, variant_specs=("base", "replay_sampling=ere"))
    trainer = make_trainer(config, envs.make("pendulum"))
    carry, _ = trainer.train_chunk(trainer.prefill(trainer.init(agent_keys(config))))
    assert carry.priorities is None
    np.testing.assert_array_equal(carry.sampler, [0, 1])
    alone = study.variant_config(config, "replay_sampling=ere")
    t = make_trainer(alone, envs.make("pendulum"))
    c, _ = t.train_chunk(t.prefill(t.init(seed_keys(alone.seed, 1))))
    got = _without_constants(jax.tree.map(lambda x: x[1:], carry.sac.critic_params))
    for x, y in zip(jax.tree.leaves(c.sac.critic_params), jax.tree.leaves(got), strict=True):
        np.testing.assert_allclose(y, x, rtol=2e-4, atol=2e-6)


def test_a_program_whose_every_variant_is_ere_samples_as_ere_alone_does():
    """The variants' sampling, not the run's (uniform here), is the program's."""
    config = dataclasses.replace(BASE, variant_specs=("replay_sampling=ere",))
    trainer = make_trainer(config, envs.make("pendulum"))
    carry, _ = trainer.train_chunk(trainer.prefill(trainer.init(agent_keys(config))))
    alone = study.variant_config(config, "replay_sampling=ere")
    t = make_trainer(alone, envs.make("pendulum"))
    c, _ = t.train_chunk(t.prefill(t.init(seed_keys(alone.seed, 1))))
    got = _without_constants(carry.sac.critic_params)
    for x, y in zip(jax.tree.leaves(c.sac.critic_params), jax.tree.leaves(got), strict=True):
        np.testing.assert_allclose(y, x, rtol=2e-4, atol=2e-6)
