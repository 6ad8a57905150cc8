"""Contract of the pure update: structure, purity, determinism, vmap, and the order of its steps."""

import dataclasses

import jax
import jax.extend.core
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from sac_jax.config import SACConfig
from sac_jax.core import distributions, losses
from sac_jax.core.agent import make_agent
from sac_jax.core.replay import random_transitions

OBS, ACT, BATCH = 5, 2, 32
CONFIG = SACConfig(hidden_sizes=(16, 16), batch_size=BATCH)


def make_batch(key, batch=BATCH):
    return random_transitions(key, (batch,), OBS, ACT, terminal_rate=0.2)


@pytest.fixture
def agent():
    return make_agent(CONFIG, OBS, ACT)


def leaves_equal(a, b):
    return all(np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True))


def test_update_preserves_structure_shapes_and_dtypes(agent, key):
    state = agent.init(key)
    new_state, metrics = jax.jit(agent.update)(state, make_batch(key), key)
    assert jax.tree.structure(new_state) == jax.tree.structure(state)
    for old, new in zip(jax.tree.leaves(state), jax.tree.leaves(new_state), strict=True):
        assert old.shape == new.shape and old.dtype == new.dtype
    assert set(metrics) == {
        "critic_loss",
        "actor_loss",
        "alpha_loss",
        "alpha",
        "entropy",
        "q_mean",
        "target_q_mean",
    }
    assert all(m.shape == () and np.isfinite(m) for m in metrics.values())
    assert int(new_state.step) == 1


def test_twin_critics_are_one_batched_module(agent, key):
    params = agent.init(key).critic_params
    kernels = [x for path, x in jax.tree_util.tree_leaves_with_path(params) if "kernel" in str(path)]
    assert all(k.shape[0] == 2 for k in kernels)  # one leading critic axis per layer
    q = agent.critic.apply(params, jnp.zeros((7, OBS)), jnp.zeros((7, ACT)))
    assert q.shape == (7, 2)


def test_jit_and_eager_agree(agent, key):
    state, batch = agent.init(key), make_batch(key)
    eager_state, eager_metrics = agent.update(state, batch, key)
    jit_state, jit_metrics = jax.jit(agent.update)(state, batch, key)
    for a, b in zip(
        jax.tree.leaves((eager_state, eager_metrics)), jax.tree.leaves((jit_state, jit_metrics)), strict=True
    ):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)


def test_no_retrace_on_second_call(agent, key):
    traces = []

    def counted(state, batch, k):
        traces.append(1)
        return agent.update(state, batch, k)

    update = jax.jit(counted)
    state, _ = update(agent.init(key), make_batch(key), key)
    state, _ = update(state, make_batch(jax.random.PRNGKey(1)), jax.random.PRNGKey(2))
    assert len(traces) == 1


def test_same_key_same_result_bit_for_bit(agent, key):
    state, batch = agent.init(key), make_batch(key)
    update = jax.jit(agent.update)
    assert leaves_equal(update(state, batch, key), update(state, batch, key))
    assert not leaves_equal(update(state, batch, key)[0], update(state, batch, jax.random.PRNGKey(9))[0])


def test_vmap_over_seeds_equals_separate_calls(agent):
    keys = jax.random.split(jax.random.PRNGKey(3), 2)
    states = jax.vmap(agent.init)(keys)
    batches = jax.vmap(make_batch)(keys)
    vmapped_state, vmapped_metrics = jax.jit(jax.vmap(agent.update))(states, batches, keys)
    for i in range(2):
        single_state, single_metrics = jax.jit(agent.update)(
            agent.init(keys[i]), make_batch(keys[i]), keys[i]
        )
        for a, b in zip(
            jax.tree.leaves((single_state, single_metrics)),
            jax.tree.leaves(jax.tree.map(lambda x, i=i: x[i], (vmapped_state, vmapped_metrics))),
            strict=True,
        ):
            np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)


def test_usable_inside_a_users_scan(agent, key):
    batches = jax.vmap(make_batch)(jax.random.split(key, 4))
    state, metrics = jax.lax.scan(
        lambda s, xs: agent.update(s, *xs), agent.init(key), (batches, jax.random.split(key, 4))
    )
    assert int(state.step) == 4 and metrics["critic_loss"].shape == (4,)


def test_order_of_updates_and_what_each_loss_sees(key):
    """Replays the documented sequence by hand and requires the update to match it exactly."""
    config = SACConfig(hidden_sizes=(16, 16), batch_size=BATCH, tau=0.1)
    agent = make_agent(config, OBS, ACT)
    state = agent.init(key)
    # Make the target critics differ from the online ones so that a mix-up would show.
    state = state._replace(target_critic_params=jax.tree.map(lambda x: 0.5 * x, state.critic_params))
    batch = make_batch(jax.random.PRNGKey(5))
    update_key = jax.random.PRNGKey(11)
    new_state, metrics = jax.jit(agent.update)(state, batch, update_key)

    key_next, key_actor = jax.random.split(update_key)
    alpha = jnp.exp(state.log_alpha)
    opt = optax.adam(3e-4)
    # 1. critic, with the pre-update actor and the target critics.
    loc, log_std = agent.actor.apply(state.actor_params, batch.next_obs)
    next_action, next_log_prob = distributions.sample_and_log_prob(loc, log_std, key_next)
    next_q = agent.critic.apply(state.target_critic_params, batch.next_obs, next_action)
    target = losses.soft_q_target(batch.reward, batch.terminal, next_q, next_log_prob, alpha, config.discount)
    critic_grads = jax.grad(
        lambda p: losses.critic_loss(p, agent.critic.apply, batch.obs, batch.action, target)[0]
    )(state.critic_params)
    updates, _ = opt.update(critic_grads, state.critic_opt_state, state.critic_params)
    critic_params = optax.apply_updates(state.critic_params, updates)
    # 2. actor, against the *updated* critics.
    actor_loss_new_critic, log_prob = losses.actor_loss(
        state.actor_params, agent.actor.apply, critic_params, agent.critic.apply, batch.obs, alpha, key_actor
    )
    actor_loss_old_critic, _ = losses.actor_loss(
        state.actor_params,
        agent.actor.apply,
        state.critic_params,
        agent.critic.apply,
        batch.obs,
        alpha,
        key_actor,
    )
    # 3. alpha, from the log-probs of step 2.
    alpha_loss = losses.alpha_loss(state.log_alpha, log_prob, -float(ACT))

    rtol = dict(rtol=1e-5, atol=1e-6)
    for a, b in zip(jax.tree.leaves(new_state.critic_params), jax.tree.leaves(critic_params), strict=True):
        np.testing.assert_allclose(a, b, **rtol)
    np.testing.assert_allclose(metrics["actor_loss"], actor_loss_new_critic, **rtol)
    assert abs(float(actor_loss_new_critic) - float(actor_loss_old_critic)) > 1e-6
    np.testing.assert_allclose(metrics["alpha_loss"], alpha_loss, **rtol)
    np.testing.assert_allclose(metrics["target_q_mean"], jnp.mean(target), **rtol)
    # 4. Polyak: target <- (1 - tau) target + tau * updated critic.
    for new_t, old_t, c in zip(
        jax.tree.leaves(new_state.target_critic_params),
        jax.tree.leaves(state.target_critic_params),
        jax.tree.leaves(critic_params),
        strict=True,
    ):
        np.testing.assert_allclose(new_t, 0.9 * old_t + 0.1 * c, **rtol)


def test_fixed_alpha_stays_fixed_and_tuned_alpha_moves(key):
    batch = make_batch(key)
    fixed = make_agent(SACConfig(hidden_sizes=(8,), autotune_alpha=False, alpha=0.2), OBS, ACT)
    state, metrics = jax.jit(fixed.update)(fixed.init(key), batch, key)
    assert float(jnp.exp(state.log_alpha)) == pytest.approx(0.2) and "alpha_loss" not in metrics
    tuned = make_agent(SACConfig(hidden_sizes=(8,), autotune_alpha=True, alpha=0.2), OBS, ACT)
    state, _ = jax.jit(tuned.update)(tuned.init(key), batch, key)
    assert float(jnp.exp(state.log_alpha)) != pytest.approx(0.2, abs=1e-7)


def test_deterministic_action_is_tanh_of_mean(agent, key):
    state = agent.init(key)
    obs = jax.random.normal(key, (4, OBS))
    loc, _ = agent.actor.apply(state.actor_params, obs)
    np.testing.assert_allclose(agent.act_deterministic(state, obs), jnp.tanh(loc))
    action = agent.act(state, obs, key)
    assert action.shape == (4, ACT) and np.all(np.abs(action) <= 1)


@pytest.mark.parametrize("init", ["fanin", "flax"])
def test_initialisation_schemes(init, key):
    agent = make_agent(SACConfig(hidden_sizes=(64, 64), init=init), OBS, ACT)
    params = agent.init(key).actor_params["params"]["MLP_0"]
    first, last = params["Dense_0"], params["Dense_2"]
    if init == "fanin":
        bound = 1 / np.sqrt(OBS)
        assert np.abs(first["kernel"]).max() <= bound and np.abs(first["bias"]).max() <= bound
        assert np.abs(first["kernel"]).max() > 0.8 * bound
        assert np.abs(last["kernel"]).max() <= 3e-3
    else:
        np.testing.assert_array_equal(first["bias"], 0.0)
        assert np.abs(last["kernel"]).max() > 3e-3


def _spans(x: jax.Array, bound: float) -> bool:
    """Every entry within +-bound, and the largest near it (a uniform draw of many entries)."""
    x = np.abs(np.asarray(x))
    return x.max() <= bound and x.max() > 0.9 * bound


@pytest.mark.parametrize("algorithm", ["twin_q", "value"])
def test_report_initialisation_is_the_reports_code(algorithm, key):
    """The report's fanin_init bounds a hidden layer by 1/sqrt(size[0]) of PyTorch's (out, in)
    weight: 1/sqrt(out_features). With widths 64 then 16 and OBS = 5 inputs: 1/8 for the first
    layer (not 1/sqrt(5)) and 1/4 for the second (not 1/8); hidden biases are 0.1; the Q and V
    output layers are uniform in +-3e-3 and the policy's mean and log-std heads in +-1e-3."""
    config = SACConfig(hidden_sizes=(64, 16), init="report", algorithm=algorithm)
    state = make_agent(config, OBS, ACT).init(key)
    actor = state.actor_params["params"]["MLP_0"]
    critics = state.critic_params["q"] if algorithm == "value" else state.critic_params
    nets = [actor, *jax.tree.leaves(critics["params"], is_leaf=lambda t: "Dense_0" in t)]
    if algorithm == "value":
        nets.append(state.critic_params["v"]["params"]["MLP_0"])
    assert len(nets) == (3 if algorithm == "value" else 2)
    for net in nets:
        assert _spans(net["Dense_0"]["kernel"], 1 / 8) and _spans(net["Dense_1"]["kernel"], 1 / 4)
        np.testing.assert_array_equal(net["Dense_0"]["bias"], np.float32(0.1))
        np.testing.assert_array_equal(net["Dense_1"]["bias"], np.float32(0.1))
    head = 1e-3
    # Each head's weights and biases: a (16, 2 x ACT) draw spans its range; 2 x ACT biases lie in it.
    assert _spans(actor["Dense_2"]["kernel"], head) and np.abs(actor["Dense_2"]["bias"]).max() <= head
    for net in nets[1:]:
        assert _spans(net["Dense_2"]["kernel"], 3e-3) and np.abs(net["Dense_2"]["bias"]).max() <= 3e-3


@pytest.mark.parametrize("algorithm", ["twin_q", "value"])
def test_flattened_optimizer_computes_the_same_updates(algorithm, key):
    """optax.flatten changes only how Adam's elementwise arithmetic is laid out in kernels."""
    per_leaf = make_agent(dataclasses.replace(CONFIG, algorithm=algorithm), OBS, ACT)
    flat = make_agent(dataclasses.replace(CONFIG, algorithm=algorithm, flatten_optimizer=True), OBS, ACT)
    batches = jax.vmap(make_batch)(jax.random.split(key, 5))
    keys = jax.random.split(key, 5)

    def run(agent):
        state, metrics = jax.lax.scan(lambda s, xs: agent.update(s, *xs), agent.init(key), (batches, keys))
        return state._replace(actor_opt_state=(), critic_opt_state=(), alpha_opt_state=()), metrics

    for a, b in zip(jax.tree.leaves(run(per_leaf)), jax.tree.leaves(run(flat)), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("policy_l2", [0.0, 1e-3])
def test_shared_actor_forward_computes_the_same_updates(policy_l2, key):
    """One policy pass over [s; s'] with its vjp gives the two passes' targets and gradients."""
    config = dataclasses.replace(CONFIG, policy_l2=policy_l2)
    two_passes = make_agent(config, OBS, ACT)
    one_pass = make_agent(dataclasses.replace(config, shared_actor_forward=True), OBS, ACT)
    batches = jax.vmap(make_batch)(jax.random.split(key, 5))
    keys = jax.random.split(key, 5)

    def run(agent):
        return jax.lax.scan(lambda s, xs: agent.update(s, *xs), agent.init(key), (batches, keys))

    reference, changed = run(two_passes), run(one_pass)
    assert not leaves_equal(reference[0].actor_params, two_passes.init(key).actor_params)
    for a, b in zip(jax.tree.leaves(reference), jax.tree.leaves(changed), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)


def _dot_precisions(jaxpr) -> list:
    """The `precision` of every dot_general in `jaxpr` and the jaxprs nested in it."""
    found = [eqn.params["precision"] for eqn in jaxpr.eqns if eqn.primitive.name == "dot_general"]
    for sub in jax.extend.core.subjaxprs(jaxpr):
        found += _dot_precisions(sub)
    return found


@pytest.mark.parametrize("precision, expected", [("highest", "HIGHEST"), ("bfloat16", "DEFAULT")])
def test_matmul_precision_reaches_every_matmul_of_the_update_and_the_policy(precision, expected, key):
    """A trace-time setting: forward and backward matmuls, whatever JAX's own default is."""
    agent = make_agent(dataclasses.replace(CONFIG, matmul_precision=precision), OBS, ACT)
    state, obs = agent.init(key), jnp.zeros((3, OBS))
    with jax.default_matmul_precision("tensorfloat32"):  # the caller's setting, overridden
        programs = [
            jax.make_jaxpr(agent.update)(state, make_batch(key), key),
            jax.make_jaxpr(agent.act)(state, obs, key),
            jax.make_jaxpr(agent.act_deterministic)(state, obs),
        ]
    for program in programs:
        precisions = _dot_precisions(program.jaxpr)
        wanted = (jax.lax.Precision[expected],) * 2
        assert precisions and all(p == wanted for p in precisions), precisions
