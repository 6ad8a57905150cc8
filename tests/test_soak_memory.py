"""benchmarks/memory/soak_memory.py: memory growth after a run's first row, from its system.csv."""

from benchmarks.memory.soak_memory import first_row_after_the_first_checkpoint, growth, read_rows


def test_growth_is_counted_from_the_second_row_and_a_blank_is_unmeasured(tmp_path):
    (tmp_path / "system.csv").write_text(
        "env_steps,wall_time,device_bytes_in_use,device_peak_bytes,host_rss_bytes\n"
        "1000,10.0,,,100\n"  # before the first chunk settled: not counted
        "2000,20.0,,,500\n"
        "3000,30.0,,,800\n"
        "4000,40.0,,,700\n"
    )
    rows = read_rows(str(tmp_path))
    assert [row["env_steps"] for row in rows] == [1000, 2000, 3000, 4000]
    assert growth(rows, "host_rss_bytes") == (200, 300)
    assert growth(rows, "device_bytes_in_use") is None


def test_the_first_row_after_the_first_checkpoint_follows_the_runs_schedule():
    # rows[0] after the warm-up, then one row per chunk of 1,000 env steps, each measured before its
    # chunk's checkpoint: with a checkpoint every 2,500 steps (every 3rd chunk), rows[3] precedes the
    # first and rows[4] is the first to hold it.
    rows = [{"env_steps": 200 + 1000 * k} for k in range(6)]
    assert first_row_after_the_first_checkpoint(rows, {"checkpoint_every": 2500, "fused_eval": False}) == 4
    assert first_row_after_the_first_checkpoint(rows, {"checkpoint_every": 10, "fused_eval": False}) == 2
    assert first_row_after_the_first_checkpoint(rows, {"checkpoint_every": 5000, "fused_eval": False}) is None
    assert first_row_after_the_first_checkpoint(rows, {"checkpoint_every": 10, "fused_eval": True}) is None
