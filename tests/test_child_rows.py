"""benchmarks/child_rows.py: a variant's rows from its own process, and its failure in one line."""

import os
import sys

from benchmarks import child_rows

PRINT_ROW = "import json; print('ROW ' + json.dumps({'x': 1}), flush=True)"


def child(code: str, timeout_s: float = 30):
    return child_rows.run([sys.executable, "-c", code], dict(os.environ), timeout_s, "ROW ")


def test_rows_are_collected_and_other_output_ignored():
    assert child(f"print('noise'); {PRINT_ROW}; {PRINT_ROW}") == ([{"x": 1}, {"x": 1}], "")


def test_a_failure_keeps_the_rows_before_it_and_names_its_exit_and_last_error_line():
    rows, error = child(f"{PRINT_ROW}; import sys; sys.exit('out of memory')")
    assert rows == [{"x": 1}]
    assert error == "exit 1: out of memory"


def test_a_child_that_prints_no_row_is_a_failure_even_with_exit_zero():
    assert child("pass") == ([], "exit 0: no output")


def test_a_hang_is_stopped_and_the_rows_before_it_kept():
    rows, error = child(f"{PRINT_ROW}; import time; time.sleep(30)", timeout_s=3)
    assert rows == [{"x": 1}]
    assert error == "stopped after 3 s"
