"""Integer flags written in scientific notation, as the literature writes step counts (1e6)."""

import argparse

import pytest

from sac_jax import presets
from sac_jax.cli import train_config, whole_number


def parse(*argv):
    return train_config(list(argv), presets.preset("pendulum"), "python train.py")


def test_whole_numbers_in_scientific_notation_reach_integer_fields():
    config = parse(
        "--total-steps", "1e6", "--eval-every=2.5e4", "--buffer-sizes", "1e4", "1E5", "--actor-lr", "3e-4"
    )
    assert config.total_steps == 1_000_000 and config.eval_every == 25_000
    assert config.buffer_sizes == (10_000, 100_000)
    assert config.sac.actor_lr == pytest.approx(3e-4)  # a float flag parses as before


def test_a_fraction_in_scientific_notation_is_still_refused_on_one_line(capsys):
    with pytest.raises(SystemExit) as exit_info:
        parse("--num-envs", "1.5e0")
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--num-envs" in err and "1.5e0" in err


def test_a_value_too_long_to_expand_is_refused_naming_it(capsys):
    """tyro wraps this message over two lines of its box; the one-line error keeps both."""
    with pytest.raises(SystemExit):
        parse("--total-steps", "1e999999999")
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "'1e999999999'" in err


def test_the_benchmarks_step_counts_read_scientific_notation_too():
    assert [whole_number(text) for text in ("1e6", "2.5E5", "300")] == [1_000_000, 250_000, 300]
    with pytest.raises(argparse.ArgumentTypeError, match="'1.5e0' is not a whole number"):
        whole_number("1.5e0")
