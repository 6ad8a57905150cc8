"""The project's MJX tasks against Gymnasium v5 on MuJoCo's C engine, step by step.

Each case runs tests/gym_parity.py in a float64 subprocess (float64 keeps rounding, which chaotic
contact dynamics amplify, out of the comparison and out of the other tests): from several reset
states and one state five steps before a termination, the same uniform random actions go to both;
observations, rewards and termination flags must agree at every step within the stated tolerances.
"""

import json
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# task: (steps, max |obs diff|, max |reward diff|)
TOLERANCES = {
    # Once the pole falls onto its hinge limit, the limit force is solved to the solver's tolerance.
    "inverted_pendulum": (50, 1e-6, 1e-10),
    "inverted_double_pendulum": (50, 1e-8, 1e-8),
    "halfcheetah": (50, 1e-7, 1e-8),
    "hopper": (50, 1e-10, 1e-10),
    "walker2d": (50, 1e-10, 1e-10),
    # Ant and Humanoid: see envs/locomotion.py. MJX's RK4 leaves ~1e-6 per step in the root
    # orientation; Ant's contacts amplify it past 1e-3 within about five steps, so its step-level
    # check is short and its episode statistics are compared as well. Humanoid (Newton for PGS)
    # stays within 1e-2 in observations (contact forces of hundreds of newtons included) for ten.
    "ant": (3, 5e-3, 5e-3),
    "humanoid": (10, 1e-2, 1e-3),
}
SLOW = {"ant", "humanoid"}


def run_parity(task: str, steps: int, starts: int = 3) -> dict:
    env = dict(os.environ, JAX_ENABLE_X64="1")
    result = subprocess.run(
        [
            sys.executable,
            os.path.join(ROOT, "tests", "gym_parity.py"),
            task,
            "--starts",
            str(starts),
            "--steps",
            str(steps),
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=900,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    return json.loads(result.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize(
    "task", [pytest.param(t, marks=pytest.mark.slow) if t in SLOW else t for t in TOLERANCES]
)
def test_steps_match_gymnasium(task):
    steps, obs_tol, reward_tol = TOLERANCES[task]
    report = run_parity(task, steps)
    assert report["x64"]
    kinds = {run["kind"] for run in report["runs"]}
    assert "reset" in kinds
    for run in report["runs"]:
        assert run["steps"] == steps
        assert max(run["obs_err"]) < obs_tol, (run["kind"], max(run["obs_err"]))
        assert max(run["reward_err"]) < reward_tol, (run["kind"], max(run["reward_err"]))
        assert run["termination_mismatches"] == 0, run["kind"]
    if task in ("hopper", "walker2d", "inverted_pendulum", "inverted_double_pendulum"):
        # A run from just before a termination checks the termination rule itself.
        near = [run for run in report["runs"] if run["kind"] == "near-termination"]
        assert near and near[0]["terminated_at"] is not None


def run_statistics(task: str, episodes: int) -> dict:
    result = subprocess.run(
        [sys.executable, os.path.join(ROOT, "tests", "gym_statistics.py"), task, "--episodes", str(episodes)],
        capture_output=True,
        text=True,
        timeout=3000,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    return json.loads(result.stdout.strip().splitlines()[-1])


@pytest.mark.slow
@pytest.mark.parametrize("task", ["ant"])
def test_episode_statistics_match_gymnasium(task):
    """Return and length distributions agree within 4 combined standard errors (plus 2% of scale)."""
    report = run_statistics(task, episodes=32)
    for policy in ("random", "gait"):
        ours, theirs = report[policy]["mjx"], report[policy]["gymnasium"]
        for name in ("return", "length"):
            gap = abs(ours[f"{name}_mean"] - theirs[f"{name}_mean"])
            allowed = 4 * (ours[f"{name}_se"] ** 2 + theirs[f"{name}_se"] ** 2) ** 0.5
            allowed += 0.02 * abs(theirs[f"{name}_mean"])
            assert gap <= allowed, (policy, name, ours, theirs)
        assert abs(ours["terminated_fraction"] - theirs["terminated_fraction"]) <= 0.25, (
            policy,
            ours,
            theirs,
        )
