"""benchmarks/physics/contact_activity.py: one results file per policy, and one-line refusals."""

import os
import subprocess
import sys

import pytest
import run_helpers as runs

from benchmarks.physics.contact_activity import _policy_name

SHIPPED = "benchmarks/results/time_to_return/ant-v4-fast-NVIDIA_H200-86e31b2/policies/seed-1.npz"


def test_results_are_named_after_the_policy_and_its_run():
    # two runs' seed-1 files must not share a results file
    assert _policy_name(SHIPPED) == "ant-v4-fast-NVIDIA_H200-86e31b2-seed-1"
    assert _policy_name("runs/ant-20261214-010000/") == "ant-20261214-010000"
    assert _policy_name("exported/policy.npz") == "policy"


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--task", "no-such-task"], "unknown environment 'no-such-task'"),
        (["--task", "pendulum"], "measured on the project's MJX tasks (halfcheetah"),
        (["--task", "ant", "--policy", SHIPPED], "acts on ant-v4; pass --task ant-v4"),
        (["--task", "ant-v4", "--policy", "missing.npz"], "missing.npz cannot be read as a policy"),
    ],
)
def test_bad_input_is_refused_on_one_line_before_any_rollout(argv, message, tmp_path):
    script = os.path.join(runs.ROOT, "benchmarks", "physics", "contact_activity.py")
    result = subprocess.run(
        [sys.executable, script, *argv, "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        cwd=runs.ROOT,
        env=dict(os.environ, PYTHONPATH=runs.ROOT),
        timeout=300,
    )
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2 and len(lines) == 1, result.stderr[-2000:]
    assert lines[0].startswith("error: ") and message in lines[0] and not os.listdir(tmp_path)
