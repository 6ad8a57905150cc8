"""The ablation runner's studies: every variant is a valid config that changes only its field."""

import dataclasses
import json
import os
import subprocess
import sys

import pytest
from run_helpers import ROOT, progress_rows

from benchmarks.studies.ablations import (
    STUDIES,
    collect,
    markdown_table,
    passed_fields,
    replaced_override,
    summarise,
    variant_config,
)
from sac_jax import presets
from sac_jax.validation import validate


@pytest.mark.parametrize("study", sorted(STUDIES))
def test_each_variant_changes_only_its_study_field(study):
    base = presets.named("report", "ant")
    configs = [variant_config(base, t, s) for _, t, s in STUDIES[study]]
    for config in configs:
        validate(config)
    assert len({c for c in configs}) == len(configs)  # all distinct
    for (_, train_fields, sac_fields), config in zip(STUDIES[study], configs, strict=True):
        expected = dataclasses.replace(base, **train_fields)
        expected = dataclasses.replace(expected, sac=dataclasses.replace(base.sac, **sac_fields))
        assert config == expected


def test_the_report_variants_are_there():
    assert [s["hidden_sizes"] for _, _, s in STUDIES["hidden_size"]] == [(256, 256), (128, 128), (64, 64)]
    assert [t["buffer_size"] for _, t, _ in STUDIES["buffer_size"]] == [1_000_000, 100_000, 10_000]
    assert STUDIES["activation"][1][2] == dict(activation="selu", init="flax")


def test_summary_reads_final_returns_per_seed(tmp_path):
    (tmp_path / "progress.csv").write_text(
        "env_steps,seed,eval_return_mean\n1000,0,10\n1000,1,20\n2000,0,30\n2000,1,50\n"
    )
    row = summarise("x", str(tmp_path), 90.0)
    assert (row["final_mean"], row["final_min"], row["final_max"], row["best_mean"]) == (
        40.0,
        30.0,
        50.0,
        40.0,
    )
    assert "| x | 2,000 | 40 (30, 50) | 40 | 2 | 1.5 min |" in markdown_table([row])


def test_collect_names_a_variant_copied_from_another_study(tmp_path):
    # A variant whose configuration another study already trained (sampling's uniform is the report
    # base) may be copied in; its summary says so instead of passing it off as trained here.
    run_dir = tmp_path / "halfcheetah-sampling" / "variant0"
    run_dir.mkdir(parents=True)
    (run_dir / "progress.csv").write_text("env_steps,seed,eval_return_mean\n0,0,1\n1000,0,5\n")
    record = dict(label="uniform", wall_s=60.0, device="cpu", commit="abc", base="report", overrides=[])
    record.update(seeds=1, steps=1000, jobs=1, copied_from="halfcheetah-activation/variant0")
    (run_dir / "variant.json").write_text(json.dumps(record))
    rows = collect(str(tmp_path / "halfcheetah-sampling"), "sampling", "halfcheetah")
    assert [r["label"] for r in rows] == ["uniform"]
    summary = (tmp_path / "halfcheetah-sampling" / "summary.md").read_text()
    assert "uniform: not trained for this study; the run of halfcheetah-activation/variant0." in summary
    assert "Not run yet: ERE, PER." in summary


def _ablations(*args, out, study="optimizer"):
    flags = ["--study", study, "--env", "pendulum", "--base", "pendulum", "--steps", "400"]
    flags += ["--seeds", "1", "--eval-every", "200", "--out", str(out), *args]
    flags += ["--", "--learning-starts", "100", "--start-steps", "100", "--eval-episodes", "1"]
    # Run by path, the script finds the benchmarks package (and this tree's sac_jax) through PYTHONPATH.
    env = dict(os.environ, SAC_JAX_CACHE_DIR=str(out / "xla"), PYTHONPATH=ROOT)
    script = os.path.join(ROOT, "benchmarks", "studies", "ablations.py")
    return subprocess.run([sys.executable, script, *flags], capture_output=True, text=True, env=env)


def test_a_study_split_over_calls_and_processes_equals_one_trained_alone(tmp_path):
    alone, split = tmp_path / "alone", tmp_path / "split"
    assert _ablations("--variants", "1", out=alone).returncode == 0
    first = _ablations("--variants", "1", "0", "--jobs", "2", "--separate", out=split)
    assert first.returncode == 0, first.stderr[-2000:]
    study = split / "pendulum-optimizer"
    # The same variant, in a process of its own beside another, learns exactly the same.
    assert progress_rows(alone / "pendulum-optimizer" / "variant1") == progress_rows(study / "variant1")
    records = [json.loads((study / f"variant{i}" / "variant.json").read_text()) for i in (0, 1)]
    assert [(r["label"], r["jobs"], r["seeds"], r["steps"]) for r in records] == [
        ("Adam", 2, 1, 400),
        ("AMSGrad", 2, 1, 400),
    ]
    summary = (study / "summary.md").read_text()
    assert "| Adam |" in summary and "| AMSGrad |" in summary and "Not run yet" not in summary

    # A variant that exists is never trained again: one line, status 2, nothing touched.
    before = {p: p.stat().st_mtime_ns for p in study.rglob("*")}
    again = _ablations("--variants", "0", out=split)
    assert again.returncode == 2
    assert again.stderr.strip().count("\n") == 0 and "variant(s) 0 exist" in again.stderr
    assert {p: p.stat().st_mtime_ns for p in study.rglob("*")} == before

    # --collect redraws the same table from the finished variants.
    (study / "summary.md").unlink()
    collected = _ablations("--collect", out=split)
    assert collected.returncode == 0, collected.stderr[-2000:]
    assert (study / "summary.md").read_text() == summary


@pytest.mark.parametrize(
    "study, indices, field, values, labels",
    [
        ("buffer_size", (1, 2), "buffer_size", (100_000, 10_000), ["buffer 1e+05", "buffer 1e+04"]),
        ("optimizer", (0, 1), "optimizer", ("adam", "amsgrad"), ["Adam", "AMSGrad"]),
    ],
)
def test_the_buffer_and_optimizer_studies_train_their_variants_in_one_program(
    tmp_path, study, indices, field, values, labels
):
    done = _ablations("--variants", *map(str, indices), out=tmp_path, study=study)
    assert done.returncode == 0, done.stderr[-2000:]
    study_dir = tmp_path / f"pendulum-{study}"
    # One directory per variant, as a variant trained alone leaves it; the shared run's is gone.
    assert sorted(p.name for p in study_dir.iterdir() if p.is_dir()) == [f"variant{i}" for i in indices]
    for i, value in zip(indices, values, strict=True):
        run_dir = study_dir / f"variant{i}"
        config = json.loads((run_dir / "config.json").read_text())
        assert (config["buffer_size"] if field == "buffer_size" else config["sac"]["optimizer"]) == value
        record = json.loads((run_dir / "variant.json").read_text())
        assert record["shared_program"] == labels and record["jobs"] == 1
        assert (run_dir / "system.csv").exists()
    rows = [progress_rows(study_dir / f"variant{i}") for i in indices]
    assert field not in rows[0][0] and [r["seed"] for r in rows[0]] == ["0", "0", "0"]
    if study == "buffer_size":  # 400 env steps fit in either capacity: the variants compute the same
        assert rows[0] == rows[1]
    else:  # Adam and AMSGrad do not
        assert rows[0][-1]["critic_loss"] != rows[1][-1]["critic_loss"]
    summary = (study_dir / "summary.md").read_text()
    assert f"trained in one program with {', '.join(labels)}" in summary


def test_an_unfinished_shared_program_is_never_overwritten(tmp_path):
    unfinished = tmp_path / "pendulum-optimizer" / "variants-0-1"
    unfinished.mkdir(parents=True)
    (unfinished / "progress.csv").write_text("env_steps,seed\n")
    again = _ablations("--variants", "0", "1", out=tmp_path)
    assert again.returncode == 2 and again.stderr.strip().count("\n") == 0
    assert "unfinished run of these variants in one program" in again.stderr
    assert [p.name for p in unfinished.iterdir()] == ["progress.csv"]


def test_variant_cost_times_each_network_variant(tmp_path):
    script = os.path.join(ROOT, "benchmarks", "perf", "variant_cost.py")
    flags = ["--env", "pendulum", "--studies", "optimizer", "--updates", "3", "--out", str(tmp_path)]
    env = dict(os.environ, PYTHONPATH=ROOT)
    done = subprocess.run([sys.executable, script, *flags], capture_output=True, text=True, env=env)
    assert done.returncode == 0, done.stderr[-2000:]
    (path,) = tmp_path.glob("variant_cost-pendulum-*.json")
    result = json.loads(path.read_text())
    assert [r["variant"] for r in result["rows"]] == ["Adam", "AMSGrad"]
    assert result["rows"][0]["relative"] == 1.0 and all(r["us_per_update"] > 0 for r in result["rows"])
    assert (result["meta"]["obs_size"], result["meta"]["action_size"]) == (3, 1)


def test_a_flag_that_a_variant_or_the_runner_would_replace_is_named():
    base = presets.named("report", "halfcheetah")
    activation = STUDIES["activation"]
    runner = {"total_steps", "num_seeds", "output_dir"}
    flags = ["--num-envs", "16", "--init=report", "--no-fused-eval"]
    assert passed_fields(flags, base) == ["num_envs", "init", "fused_eval"]
    # SELU's variant sets init to flax: a flag for the report's init would be replaced silently.
    problem = replaced_override(flags, base, "activation", activation, runner)
    assert "variant 'SELU (LeCun-normal init)' sets init to 'flax'" in problem
    # ReLU alone sets no init, and a flag equal to what every chosen variant sets changes nothing.
    assert replaced_override(flags, base, "activation", activation[:1], runner) is None
    flax = dataclasses.replace(base, sac=dataclasses.replace(base.sac, init="flax"))
    assert replaced_override(["--init", "flax"], flax, "activation", activation, runner) is None
    assert "pass the runner's --steps instead" in replaced_override(
        ["--total-steps", "9"], base, "x", [], runner
    )


def test_a_replaced_flag_stops_the_runner_before_anything_is_written(tmp_path):
    refused = _ablations("--", "--optimizer", "adam", out=tmp_path)  # the optimizer study sets it
    assert refused.returncode == 2 and refused.stderr.strip().count("\n") == 0
    assert "variant 'AMSGrad' sets optimizer to 'amsgrad'" in refused.stderr
    assert list(tmp_path.iterdir()) == []
