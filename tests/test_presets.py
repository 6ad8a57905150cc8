"""Presets: each environment's default, and the 'classic' and 'fast' settings on top of it."""

from sac_jax import presets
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
    parallel = presets.named("classic-parallel", "ant")
    # One update of batch 256 per env step, as the classic setting, with the envs stepping at once.
    assert parallel.updates_per_step / parallel.num_envs == classic.updates_per_step / classic.num_envs
    assert parallel.num_envs == 128 and parallel.sac.batch_size == 256 and parallel.fused_eval
    assert presets.named("pendulum", "pendulum") == presets.preset("pendulum")
    for config in (classic, fast, parallel, presets.named("classic", "pendulum")):
        validate(config)


def test_the_mjx_locomotion_presets_fuse_evaluation_into_training_and_the_cheap_tasks_do_not():
    for env in ("ant", "halfcheetah", "hopper", "walker2d", "humanoid", "brax-ant"):
        assert presets.preset(env).fused_eval and presets.named("fast", env).fused_eval
    for env in ("pendulum", "inverted_pendulum", "inverted_double_pendulum"):
        assert not presets.preset(env).fused_eval


# Two seeds' evaluations at three points, as time_to_return.py reads them from progress.csv.
TWO_SEEDS_PROGRESS = (
    "env_steps,wall_time,seed,eval_return_mean\n"
    "1000,10.0,0,-500\n1000,10.0,1,-200\n"
    "2000,20.0,0,-250\n2000,20.0,1,-400\n"
    "3000,30.0,0,-100\n3000,30.0,1,-350\n"
)


def test_time_to_return_reads_the_first_row_at_the_target(tmp_path):
    from benchmarks.perf.time_to_return import best_returns, final_returns, first_reaching

    progress = tmp_path / "progress.csv"
    progress.write_text(TWO_SEEDS_PROGRESS)
    assert first_reaching(str(progress), -300) == {
        1: dict(env_steps=1000, wall_time=10.0, known_s=10.0),
        0: dict(env_steps=2000, wall_time=20.0, known_s=20.0),
    }
    assert final_returns(str(progress)) == {0: -100.0, 1: -350.0}
    assert best_returns(str(progress)) == {
        0: {"return": -100.0, "env_steps": 3000},
        1: {"return": -200.0, "env_steps": 1000},
    }
    # A fused run's evaluation ends after the agent's row time: system.csv says when.
    (tmp_path / "system.csv").write_text("env_steps,wall_time\n1000,31.5\n2000,42.0\n3000,50.0\n")
    assert first_reaching(str(progress), -300)[0] == dict(env_steps=2000, wall_time=20.0, known_s=42.0)


def test_time_to_return_reads_when_the_seeds_mean_reaches_the_target(tmp_path):
    from benchmarks.perf.time_to_return import mean_of_seeds

    progress = tmp_path / "progress.csv"
    # Means -350, -325, -225; a last row that only one seed has written yet is left out.
    progress.write_text(TWO_SEEDS_PROGRESS + "4000,40.0,0,900\n")
    (tmp_path / "system.csv").write_text("env_steps,wall_time\n1000,31.5\n2000,42.0\n3000,50.0\n")
    assert mean_of_seeds(str(progress), -300) == dict(
        best={"return": -225.0, "env_steps": 3000, "wall_time": 30.0},
        reached=dict(env_steps=3000, wall_time=30.0, known_s=50.0),
    )
    # Seed 1 alone reaches -200 (at 1000 steps, in first_reaching); their mean never does.
    assert mean_of_seeds(str(progress), -200)["reached"] is None


def test_time_to_return_draws_the_return_against_wall_time_from_complete_evaluations(tmp_path):
    from benchmarks.perf.time_to_return import evaluations, plot_against_wall_time

    progress = tmp_path / "progress.csv"
    progress.write_text(
        "env_steps,wall_time,seed,eval_return_mean\n"
        "0,5.0,0,1\n0,5.0,1,3\n1000,60.0,0,10\n1000,60.0,1,30\n2000,70.0,1,50\n"
    )
    assert evaluations(str(progress)) == [(0, 5.0, [1.0, 3.0]), (1000, 60.0, [10.0, 30.0])]
    out = tmp_path / "curve_wall_time.png"
    plot_against_wall_time(str(progress), str(out), target=20.0, title="t")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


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
