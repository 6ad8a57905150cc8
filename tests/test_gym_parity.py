"""The project's MJX tasks against Gymnasium v5 on MuJoCo's C engine, step by step.

Each case runs benchmarks/physics/gym_parity.py in a float64 subprocess (float64 keeps rounding, which chaotic
contact dynamics amplify, out of the comparison and out of the other tests): from several reset
states and one state five steps before a termination, the same uniform random actions go to both.

Each task's subprocess starts while the previous task's test runs (the parity_report fixture), so
two compile at once on a machine of two cores or more.

Two checks per start state, 50 steps each:
- synced: at every step the project's env takes one step from Gymnasium's exact state (all of its
  MjData). This is the check of each task's definition; observations, rewards and termination
  flags must agree at every step within tight tolerances.
- free: the project's env runs on its own from the start state. Differences the size of the
  constraint solver's tolerance (where a contact or a joint limit is active) and of rounding grow
  as far as the dynamics amplify them, and that depends on the trajectory: on HalfCheetah,
  Gymnasium started 1e-12 apart from itself drifts by 7e-8 to 0.13 in observations over 50 steps,
  depending on the actions. The free tolerances therefore carry a wide margin over what was
  measured (benchmarks/physics/parity_sweep.py, mujoco and mujoco-mjx 4.1.0); the synced ones are the
  precise statement.
"""

import json
import os
import subprocess
import sys
import tempfile
from typing import IO, NamedTuple

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


class Tolerance(NamedTuple):
    synced_obs: float
    synced_reward: float
    free_obs: float
    free_reward: float


STEPS = 50
# Largest differences measured over 8 action seeds (32 runs; HalfCheetah 24) are in the comments.
TOLERANCES = {
    # Synced 2e-7: once the pole rests on its hinge limit, the limit force is solved only to the
    # solver's tolerance. Free 2.5e-7.
    "inverted_pendulum": Tolerance(1e-5, 1e-12, 1e-5, 1e-12),
    # Synced 4e-7 / 5e-8 and free 8e-5 / 1e-4, both from one run that falls onto a limit; every
    # other run stays within 1e-11.
    "inverted_double_pendulum": Tolerance(1e-5, 1e-6, 1e-3, 1e-3),
    # Synced 1.1e-12 / 2e-14. Free 1.5e-5 / 1.5e-6: the trajectory is chaotic (see above).
    "halfcheetah": Tolerance(1e-10, 1e-12, 1e-3, 1e-4),
    # Synced 2e-8 / 7e-15, in contact steps (likely the solver's tolerance). Free 4e-8 / 3e-9.
    "hopper": Tolerance(1e-6, 1e-12, 1e-6, 1e-7),
    # Synced 4e-13 / 5e-14. Free 3e-12 / 1e-13.
    "walker2d": Tolerance(1e-10, 1e-12, 1e-9, 1e-10),
    # Ant: synced 2e-12 / 1.5e-14, free 1.2e-9 / 4.4e-10 (2 action seeds, 8 runs); Gymnasium nudged
    # by 1e-12 drifts up to 4e-6 from itself, hence the free margin. Before mujoco-mjx 4.1.0 the
    # free run drifted by order 1 within ten steps (envs/locomotion.py).
    "ant": Tolerance(1e-9, 1e-10, 1e-5, 1e-5),
    # Ant-v4 (envs.locomotion.AntV4), Ant's tolerances: synced 6.8e-14 / 1.1e-14, free 8.9e-11 /
    # 2.6e-11 (1 action seed, 4 runs, one terminating at step 30, where v4 pays the healthy reward).
    "ant-v4": Tolerance(1e-9, 1e-10, 1e-5, 1e-5),
    # Humanoid, against Gymnasium with Newton in place of its PGS (the project's solver; PGS's own
    # answer is compared in benchmarks/RESULTS.md): synced 6.6e-2 / 1.8e-5 and free 0.27 / 4e-4
    # (2 action seeds, 8 runs), from the foot-pelvis contact of envs/locomotion.py; observations
    # hold contact forces of hundreds of newtons.
    "humanoid": Tolerance(0.5, 2e-4, 2.0, 4e-3),
}
# Tasks compared against Gymnasium's model with the project's constraint solver.
PROJECT_SOLVER = {"humanoid"}
SLOW = {"ant", "ant-v4", "humanoid"}


class Parity(NamedTuple):
    process: subprocess.Popen
    stdout: IO[str]
    stderr: IO[str]


def start_parity(task: str, steps: int = STEPS, starts: int = 3) -> Parity:
    env = dict(os.environ, JAX_ENABLE_X64="1")
    script = os.path.join(ROOT, "benchmarks", "physics", "gym_parity.py")
    flags = ["--project-solver"] if task in PROJECT_SOLVER else []
    # Files, not pipes: a subprocess started ahead of its test must never wait on a full pipe.
    stdout, stderr = tempfile.TemporaryFile("w+"), tempfile.TemporaryFile("w+")
    process = subprocess.Popen(
        [sys.executable, script, task, "--starts", str(starts), "--steps", str(steps), *flags],
        stdout=stdout,
        stderr=stderr,
        text=True,
        env=env,
    )
    return Parity(process, stdout, stderr)


def finish_parity(parity: Parity) -> dict:
    try:
        parity.process.wait(timeout=900)
    except subprocess.TimeoutExpired:
        parity.process.kill()
        raise
    parity.stdout.seek(0)
    parity.stderr.seek(0)
    assert parity.process.returncode == 0, parity.stderr.read()[-2000:]
    return json.loads(parity.stdout.read().strip().splitlines()[-1])


@pytest.fixture(scope="module")
def parity_processes():
    """One subprocess per task, by task; whatever a stopped session left running is killed."""
    processes: dict[str, Parity] = {}
    yield processes
    for parity in processes.values():
        if parity.process.poll() is None:
            parity.process.kill()
            parity.process.wait()
        parity.stdout.close()
        parity.stderr.close()


@pytest.fixture
def parity_report(request, parity_processes):
    """The report of this test's task. The next selected task's subprocess starts beside it: each
    spends most of its time compiling one float64 step (about 40 s of one core on a CPU), so two at
    once keep a second core busy."""
    selected = [
        item.callspec.params["task"]
        for item in request.session.items
        if getattr(item, "originalname", None) == request.node.originalname
    ]
    task = request.node.callspec.params["task"]
    following = selected[selected.index(task) + 1 :]
    for name in [task, *following[:1]]:
        if name not in parity_processes:
            parity_processes[name] = start_parity(name)
    return finish_parity(parity_processes[task])


@pytest.mark.parametrize(
    "task", [pytest.param(t, marks=pytest.mark.slow) if t in SLOW else t for t in TOLERANCES]
)
def test_steps_match_gymnasium(task, parity_report):
    tol = TOLERANCES[task]
    report = parity_report
    assert report["x64"]
    kinds = {run["kind"] for run in report["runs"]}
    assert "reset" in kinds
    for run in report["runs"]:
        kind = run["kind"]
        assert run["steps"] == STEPS
        assert run["synced_termination_mismatches"] == 0, kind
        assert max(run["synced_obs_err"]) < tol.synced_obs, (kind, max(run["synced_obs_err"]))
        assert max(run["synced_reward_err"]) < tol.synced_reward, (kind, max(run["synced_reward_err"]))
        assert max(run["obs_err"]) < tol.free_obs, (kind, max(run["obs_err"]))
        assert max(run["reward_err"]) < tol.free_reward, (kind, max(run["reward_err"]))
        assert run["termination_mismatches"] == 0, kind
    if task in ("hopper", "walker2d", "inverted_pendulum", "inverted_double_pendulum"):
        # A run from just before a termination checks the termination rule itself.
        near = [run for run in report["runs"] if run["kind"] == "near-termination"]
        assert near and near[0]["terminated_at"] is not None


def run_statistics(task: str, episodes: int) -> dict:
    result = subprocess.run(
        [
            sys.executable,
            os.path.join(ROOT, "benchmarks", "physics", "gym_statistics.py"),
            task,
            "--episodes",
            str(episodes),
        ],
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
