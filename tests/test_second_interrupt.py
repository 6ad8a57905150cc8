"""A second Ctrl-C while the first chunk compiles: one line, status 130, no abort at shutdown.

Before `cli.fail_at_once`, `python train.py --env ant` with the compile cache off and two SIGINTs
some 45 s into the first chunk's compile printed its line and then aborted while the interpreter
shut down ("terminate called after throwing an instance of '' / FATAL: exception not rethrown",
status 134): XLA's threads were still at the compile the signal cut short. It needs the project
Ant's uncached compile (a minute or more on a CPU), hence slow."""

import os
import signal
import subprocess
import sys
import time

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.slow
def test_a_second_interrupt_during_the_first_compile_exits_130_on_one_line(tmp_path):
    run_dir = tmp_path / "run"
    process = subprocess.Popen(
        [sys.executable, os.path.join(ROOT, "train.py"), "--env", "ant", "--output-dir", str(run_dir)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "SAC_JAX_CACHE_DIR": "off"},
    )
    # The set-up line comes before the first chunk; its compile takes over a minute on a CPU.
    lines = []
    for line in process.stderr:
        lines.append(line)
        if line.startswith("set-up:"):
            break
    else:
        raise AssertionError(f"train.py ended before its set-up line: {''.join(lines)}")
    time.sleep(40)
    assert process.poll() is None, "the first chunk ended before the signals; nothing was tested"
    process.send_signal(signal.SIGINT)
    time.sleep(1)  # the first signal's handler runs before the second arrives
    process.send_signal(signal.SIGINT)
    rest = process.stderr.read()
    process.wait(timeout=300)
    assert process.returncode == 130, rest
    assert "FATAL" not in rest and "Traceback" not in rest, rest
    last = rest.strip().splitlines()[-1]
    assert last.startswith("error: interrupted again before the first checkpoint; nothing to resume: remove ")
    assert last.endswith(f"{run_dir} and start the run again")
