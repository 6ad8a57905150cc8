"""benchmarks/studies/report_study.py: the study's one config, and its figures and table from a
program's rows."""

import csv
import json
import os

import pytest

from benchmarks.studies import report_study, versus_base
from sac_jax.config import to_dict
from sac_jax.loop import study
from sac_jax.validation import validate


def test_the_study_is_the_reports_eight_variants_on_its_baseline(tmp_path):
    config = report_study.study_config("halfcheetah", 3, False, [], str(tmp_path / "program"))
    validate(config)
    assert config.num_agents == 24 and (config.num_envs, config.updates_per_step) == (128, 128)
    assert (config.sac.algorithm, config.sac.init, config.sac.batch_size) == ("value", "report", 256)
    alone = {spec: study.variant_config(config, spec) for spec in config.variant_specs}
    base = alone["base"]
    assert (base.sac.hidden_sizes, base.buffer_size, base.sac.optimizer) == ((256, 256), 1_000_000, "adam")
    assert (base.sac.activation, base.time_feature) == ("relu", False)
    assert alone["hidden=128"].sac.hidden_sizes == (128, 128) and alone["hidden=64"].sac.hidden_sizes == (
        64,
        64,
    )
    assert (
        alone["buffer_size=100000"].buffer_size == 100_000
        and alone["buffer_size=10000"].buffer_size == 10_000
    )
    assert alone["optimizer=amsgrad"].sac.optimizer == "amsgrad"
    selu = alone["activation=selu,init=flax"].sac
    assert (selu.activation, selu.init) == ("selu", "flax")
    assert alone["time_feature=on"].time_feature
    # Each study's figure holds the baseline and the variants that differ from it in that field alone.
    assert all(members[0] == 0 for members in report_study.STUDIES.values())
    assert sorted(i for m in report_study.STUDIES.values() for i in m[1:]) == list(range(1, 8))


def test_collect_draws_five_figures_and_a_row_per_variant(tmp_path):
    study_dir = tmp_path / "pendulum"
    program = study_dir / "program"
    config = report_study.study_config("pendulum", 2, True, [], str(program))
    program.mkdir(parents=True)
    (program / "config.json").write_text(json.dumps(to_dict(config)))
    (program / "study.json").write_text(json.dumps(dict(device="cpu", commit="abc", command="x", seeds=2)))
    fields = ["env_steps", "wall_time", "seed", "variant", "eval_return_mean"]
    with open(program / "progress.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        for v, spec in enumerate(config.variant_specs):
            for seed in range(2):
                for e, steps in enumerate((0, 1000, 2000)):
                    # variant v, seed s, evaluation e returns 100 v + 10 e + s
                    row = dict(env_steps=steps, wall_time=10.0 * e, seed=seed, variant=spec)
                    writer.writerow(dict(row, eval_return_mean=100 * v + 10 * e + seed))
    table = report_study.collect(str(study_dir), "pendulum")
    for name in report_study.STUDIES:
        assert (study_dir / f"pendulum-{name}.png").stat().st_size > 0
        assert (study_dir / f"pendulum-{name}.svg").stat().st_size > 0
    summary = json.loads((study_dir / "summary.json").read_text())
    assert [r["final_mean"] for r in summary["rows"]] == [100 * v + 20.5 for v in range(8)]
    assert [r["final_min"] for r in summary["rows"]] == [100 * v + 20 for v in range(8)]
    assert summary["wall_s"] == 20.0 and len(os.listdir(study_dir / "variants")) == 8
    assert "SELU (LeCun-normal init)" in table and "0.3 min of training" in table
    # Against the base, evaluation by evaluation: variant v is 100 v above it at each of the two
    # evaluations after the first.
    sac_128 = summary["against_base"]["SAC-128"]
    assert sac_128["final_seeds"] == {"0": 120.0, "1": 121.0}
    assert sac_128["last3_mean"] == 110.5 and (sac_128["ahead"], sac_128["of"]) == (2, 2)
    assert sac_128["ahead_last10"] == 2 and sac_128["base_ratio"] == 20.5 / 120.5
    assert (sac_128["above_all"], sac_128["below_all"], sac_128["apart_at_end"]) == (2, 0, True)
    assert (
        "| SAC-256 (baseline) | 20, 21 | 10 | - |" in table
        and "| SAC-128 | 120, 121 | 110 | 2 of 2 |" in table
    )


def test_the_sampling_study_is_uniform_ere_and_per_on_the_same_baseline(tmp_path):
    config = report_study.study_config("halfcheetah", 3, False, [], str(tmp_path / "p"), kind="sampling")
    report = report_study.study_config("halfcheetah", 3, False, [], str(tmp_path / "p"))
    validate(config)
    assert config.num_agents == 9
    assert [study.variant_config(config, s).replay_sampling for s in config.variant_specs] == [
        "uniform",
        "ere",
        "per",
    ]
    # The same baseline and schedule as the report's study: only the variants differ.
    assert study.variant_config(config, "base") == study.variant_config(report, "base")
    assert list(study.samplers(config)) == [0] * 3 + [1] * 3 + [2] * 3


def test_the_sampling_study_draws_one_figure_and_says_what_it_is(tmp_path):
    study_dir = tmp_path / "pendulum"
    _finished_program(study_dir, "program", 0, 3, kind="sampling")
    table = report_study.collect(str(study_dir), "pendulum")
    assert sorted(os.listdir(study_dir / "variants")) == ["ere.csv", "per.csv", "uniform--baseline.csv"]
    assert (study_dir / "pendulum-sampling.png").stat().st_size > 0
    assert not (study_dir / "pendulum-hidden_size.png").exists()
    assert "All 9 agents in one program" in table and "| PER |" in table
    assert (
        (study_dir / "summary.md").read_text().startswith("pendulum, replay sampling: uniform, ERE and PER")
    )


def test_a_part_starts_its_agents_as_the_whole_program_does(tmp_path):
    """Seed 2 trained as a part of its own starts every variant's agent from the state the whole
    program gives that agent: its parameters, optimiser state, replay, envs and keys."""
    import jax
    import numpy as np

    import envs
    from sac_jax.loop.trainer import agent_keys, make_trainer

    whole = report_study.study_config("pendulum", 3, True, [], str(tmp_path / "a"))
    part = report_study.study_config("pendulum", 1, True, [], str(tmp_path / "b"), first_seed=2)
    assert part.agent_seeds() == [2] * 8
    carries = [make_trainer(c, envs.make("pendulum")).init(agent_keys(c)) for c in (whole, part)]
    rows = np.arange(8) * 3 + 2  # seed 2 of each variant in the whole program
    for a, b in zip(jax.tree.leaves(carries[0]), jax.tree.leaves(carries[1]), strict=True):
        np.testing.assert_array_equal(np.asarray(a)[rows], np.asarray(b))


def _finished_program(study_dir, name, first_seed, seeds, device="cpu", kind="report"):
    """A finished program's directory: its config and rows (variant v, seed s, evaluation e
    return 100 v + 10 e + s, its clock 10 s an evaluation)."""
    program = study_dir / name
    config = report_study.study_config("pendulum", seeds, True, [], str(program), first_seed, kind)
    program.mkdir(parents=True)
    (program / "config.json").write_text(json.dumps(to_dict(config)))
    record = dict(device=device, commit="abc", command="x", seeds=seeds)
    (program / "study.json").write_text(json.dumps(record))
    fields = ["env_steps", "wall_time", "seed", "variant", "eval_return_mean"]
    with open(program / "progress.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        for v, spec in enumerate(config.variant_specs):
            for seed in range(first_seed, first_seed + seeds):
                for e, steps in enumerate((0, 1000, 2000)):
                    row = dict(env_steps=steps, wall_time=10.0 * e, seed=seed, variant=spec)
                    writer.writerow(dict(row, eval_return_mean=100 * v + 10 * e + seed))
    return config


def test_parts_of_the_study_join_into_one_table(tmp_path):
    study_dir = tmp_path / "pendulum"
    _finished_program(study_dir, report_study.program_name(0, 2), 0, 2)
    _finished_program(study_dir, report_study.program_name(2, 1), 2, 1)
    table = report_study.collect(str(study_dir), "pendulum")
    summary = json.loads((study_dir / "summary.json").read_text())
    # seeds 0, 1 and 2 at the last evaluation: mean 100 v + 21, min 100 v + 20, max 100 v + 22
    assert [r["final_mean"] for r in summary["rows"]] == [100 * v + 21 for v in range(8)]
    assert [(r["final_min"], r["final_max"], r["seeds"]) for r in summary["rows"]][3] == (320, 322, 3)
    assert [(p["program"], p["seeds"], p["agents"]) for p in summary["programs"]] == [
        ("program-seeds-0-1", [0, 1], 16),
        ("program-seed-2", [2], 8),
    ]
    assert summary["wall_s"] == 40.0
    assert "All 24 agents in 2 programs (16 + 8 agents, one after another)" in table
    assert "0.3 + 0.3 = 0.7 min" in table


def test_parts_that_train_the_same_seed_or_other_settings_are_refused(tmp_path):
    import pytest

    study_dir = tmp_path / "pendulum"
    _finished_program(study_dir, "program-seeds-0-1", 0, 2)
    _finished_program(study_dir, "program-seeds-1-2", 1, 2)
    with pytest.raises(report_study.StudyError, match="both train seed 1"):
        report_study.collect(str(study_dir), "pendulum")
    other = tmp_path / "other"
    _finished_program(other, "program-seeds-0-1", 0, 2)
    config = _finished_program(other, "program-seed-2", 2, 1)
    changed = to_dict(config)
    changed["sac"]["actor_lr"] = 1.0
    (other / "program-seed-2" / "config.json").write_text(json.dumps(changed))
    with pytest.raises(report_study.StudyError, match="other settings"):
        report_study.collect(str(other), "pendulum")


def test_a_stopped_program_is_drawn_only_when_asked_and_says_where_it_stopped(tmp_path):
    from types import SimpleNamespace

    import pytest

    study_dir = tmp_path / "pendulum"
    _finished_program(study_dir, report_study.program_name(0, 2), 0, 2)
    program = study_dir / "program-seeds-0-1"
    (program / "study.json").unlink()  # stopped: no record yet
    with pytest.raises(report_study.StudyError, match="no finished program"):
        report_study.collect(str(study_dir), "pendulum")
    # Each call that trained it left a record of where it ran.
    report_study.record_call(str(program), SimpleNamespace(stopped_by="time limit", env_steps=[]))
    report_study.record_call(str(program), SimpleNamespace(stopped_by="SIGINT", env_steps=[]))
    calls = json.loads((program / "calls.json").read_text())
    assert [(c["env_steps"], c["stopped_by"]) for c in calls] == [(0, "time limit"), (0, "SIGINT")]
    assert calls[0]["host_cpu"]  # set-up and compile times depend on it
    table = report_study.collect(str(study_dir), "pendulum", stopped=True)
    summary = json.loads((study_dir / "summary.json").read_text())
    assert [r["final_mean"] for r in summary["rows"]] == [100 * v + 20.5 for v in range(8)]
    assert summary["programs"][0]["stopped_at"] == 2000
    assert "program-seeds-0-1 stopped at 2,000 env steps of 3," in table
    assert f"in one program on {calls[0]['device']}" in table


def test_bad_stop_flags_are_refused_on_one_line(tmp_path):
    import subprocess
    import sys

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    for flags, says in (
        (["--stop-after", "0"], "--stop-after 0: give the seconds"),
        (["--stopped"], "--stopped goes with --collect"),
        (["--no-checkpoints", "--resume"], "--no-checkpoints goes with a new program"),
    ):
        command = [sys.executable, "benchmarks/studies/report_study.py", "--out", str(tmp_path), *flags]
        result = subprocess.run(command, cwd=root, capture_output=True, text=True, timeout=120)
        lines = result.stderr.strip().splitlines()
        assert result.returncode != 0 and len(lines) == 1 and lines[0].startswith(f"error: {says}")
        assert not os.listdir(tmp_path)


def test_a_variant_is_set_against_the_base_only_at_the_same_evaluations(tmp_path):
    def write(name, steps):
        path = tmp_path / name
        with open(path, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=["env_steps", "seed", "eval_return_mean"])
            writer.writeheader()
            for seed in (1, 0):  # rows need not come in seed order
                for i, step in enumerate(steps):
                    writer.writerow(dict(env_steps=step, seed=seed, eval_return_mean=i + 10 * seed))
        return str(path)

    base = write("base.csv", [0, 10, 20, 30])
    behind = versus_base.against(base, write("same.csv", [0, 10, 20, 30]))
    assert behind["final_seeds"] == {"0": 3.0, "1": 13.0} and (behind["ahead"], behind["of"]) == (0, 3)
    assert (behind["above_all"], behind["below_all"], behind["apart_at_end"]) == (0, 0, False)
    with pytest.raises(ValueError, match="not evaluated at the same env steps"):
        versus_base.against(base, write("other.csv", [0, 10, 20]))
