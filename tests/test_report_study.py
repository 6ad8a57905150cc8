"""benchmarks/studies/report_study.py: the study's one config, and its figures and table from a
program's rows."""

import csv
import json
import os

from benchmarks.studies import report_study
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
    table = report_study.collect(str(study_dir), "pendulum", str(program))
    for name in report_study.STUDIES:
        assert (study_dir / f"pendulum-{name}.png").stat().st_size > 0
        assert (study_dir / f"pendulum-{name}.svg").stat().st_size > 0
    summary = json.loads((study_dir / "summary.json").read_text())
    assert [r["final_mean"] for r in summary["rows"]] == [100 * v + 20.5 for v in range(8)]
    assert [r["final_min"] for r in summary["rows"]] == [100 * v + 20 for v in range(8)]
    assert summary["wall_s"] == 20.0 and len(os.listdir(study_dir / "variants")) == 8
    assert "SELU (LeCun-normal init)" in table and "0.3 min of training" in table
