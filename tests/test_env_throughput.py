"""benchmarks/perf/env_throughput.py gathers the rows of several invocations in one file per card."""

import json

from benchmarks.perf.env_throughput import merge_rows


def row(task, batch, rate, **options):
    return dict(task=task, batch=batch, env_steps_per_s=rate, options=options)


def test_rows_of_later_runs_add_up_and_replace_the_same_measurement(tmp_path):
    path = str(tmp_path / "env_throughput-card.json")
    merge_rows(path, "card", [row("ant", 32, 1.0), row("ant", 1024, 2.0)])
    merge_rows(path, "card", [row("ant", 32, 3.0, iterations="4")])
    merged = merge_rows(path, "card", [row("ant", 32, 5.0)])
    saved = json.load(open(path))
    assert saved["device"] == "card" and saved["rows"] == merged
    rates = {(r["task"], r["batch"], json.dumps(r["options"])): r["env_steps_per_s"] for r in merged}
    expected = {("ant", 1024, "{}"): 2.0, ("ant", 32, '{"iterations": "4"}'): 3.0, ("ant", 32, "{}"): 5.0}
    assert rates == expected


def test_a_row_under_other_xla_flags_is_kept_beside_the_default_one(tmp_path):
    path = str(tmp_path / "env_throughput-card.json")
    merge_rows(path, "card", [row("ant", 1024, 1.0)])
    merged = merge_rows(path, "card", [dict(row("ant", 1024, 2.0), xla_flags="--xla_gpu_x=1")])
    assert sorted(r["env_steps_per_s"] for r in merged) == [1.0, 2.0]
    merged = merge_rows(path, "card", [dict(row("ant", 1024, 3.0), xla_flags="--xla_gpu_x=1")])
    assert sorted(r["env_steps_per_s"] for r in merged) == [1.0, 3.0]


def test_rows_from_before_the_resets_field_count_as_resetting_every_step(tmp_path):
    path = str(tmp_path / "env_throughput-card.json")
    merge_rows(path, "card", [row("ant", 1024, 1.0)])  # an old row: no "resets"
    merged = merge_rows(path, "card", [dict(row("ant", 1024, 2.0), resets="ended")])
    assert sorted(r["env_steps_per_s"] for r in merged) == [1.0, 2.0]
    merged = merge_rows(path, "card", [dict(row("ant", 1024, 3.0), resets="every")])
    assert sorted(r["env_steps_per_s"] for r in merged) == [2.0, 3.0]


def test_rows_from_before_the_physics_field_count_as_the_jax_physics(tmp_path):
    path = str(tmp_path / "rows.json")
    merge_rows(path, "card", [row("ant", 1024, 1.0)])  # an old row: no "physics"
    merged = merge_rows(path, "card", [dict(row("ant", 1024, 2.0), physics="warp")])
    assert len(merged) == 2
    merged = merge_rows(path, "card", [dict(row("ant", 1024, 3.0), physics="jax")])
    assert sorted(r["env_steps_per_s"] for r in merged) == [2.0, 3.0]
