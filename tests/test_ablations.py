"""The ablation runner's studies: every variant is a valid config that changes only its field."""

import dataclasses
import os
import sys

import pytest

from sac_jax import presets
from sac_jax.validation import validate

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "benchmarks"))
from ablations import STUDIES, markdown_table, summarise, variant_config  # noqa: E402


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
