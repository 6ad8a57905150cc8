"""Which Gymnasium task (v5, and Ant's v4) each of the project's MJX tasks ports, that task's time
limit, and which of its healthy bounds a terminal observation breaks."""

from __future__ import annotations

import contextlib

import numpy as np

# envs.make name -> Gymnasium id of the task it ports (same model file, reward, termination, noise).
GYMNASIUM_IDS = {
    "halfcheetah": "HalfCheetah-v5",
    "hopper": "Hopper-v5",
    "walker2d": "Walker2d-v5",
    "ant": "Ant-v5",
    "ant-v4": "Ant-v4",
    "humanoid": "Humanoid-v5",
    "inverted_pendulum": "InvertedPendulum-v5",
    "inverted_double_pendulum": "InvertedDoublePendulum-v5",
}


def gymnasium_id(name: str) -> str | None:
    """The Gymnasium id of the task `name` ports, None for an environment that ports none."""
    return GYMNASIUM_IDS.get(name)


def make_gymnasium(name: str, **kwargs):
    """`gymnasium.make` of the original of `name` (keyword arguments passed on), without two notices
    that speak of the files rather than the task: Gymnasium's that Ant-v4 is out of date (`ant-v4`
    names that version on purpose), and MuJoCo 4's that HalfCheetah's file uses the deprecated
    `settotalmass` (printed, and written to a MUJOCO_LOG.TXT in the working directory). Every other
    MuJoCo warning is passed on."""
    import warnings

    import gymnasium

    with warnings.catch_warnings(), _mujoco_warnings_without("'settotalmass' is deprecated"):
        warnings.filterwarnings("ignore", message=r".*Ant-v4 is out of date", category=DeprecationWarning)
        return gymnasium.make(GYMNASIUM_IDS[name], **kwargs)


@contextlib.contextmanager
def _mujoco_warnings_without(phrase: str):
    """MuJoCo's warnings, less those containing `phrase`, while the block runs. A handler of one's
    own replaces MuJoCo's printing and its log file, so the others are printed and logged here as
    MuJoCo would."""
    import mujoco

    previous = mujoco.get_mju_user_warning()

    def handler(message: str) -> None:
        if phrase in message:
            return
        if previous is not None:
            previous(message)
            return
        print(f"WARNING: {message}\n", flush=True)
        mujoco.mju_writeLog("WARNING", message)

    mujoco.set_mju_user_warning(handler)
    try:
        yield
    finally:
        mujoco.set_mju_user_warning(previous)


def time_limit(name: str) -> int | None:
    """The `max_episode_steps` Gymnasium registers for the original of `name` (1000 for each task
    ported here), None for an environment that ports none."""
    gym_id = gymnasium_id(name)
    if gym_id is None:
        return None
    import gymnasium

    return int(gymnasium.spec(gym_id).max_episode_steps)


def _outside(x, low: float, high: float) -> bool:
    return not low < x < high


# Each task's termination rules in Gymnasium v5's order, as (cause, test of the terminal
# observation) on the default observation layout (the root's x and y left out): for the walkers
# obs[0] is the torso's height, and for the planar ones obs[1] its angle. Ant's bounds are inclusive,
# the others' exclusive, as in Gymnasium (and envs/locomotion.py).
_TERMINATIONS = {
    "ant": (
        ("not finite", lambda o: not np.all(np.isfinite(o))),
        ("height below 0.2", lambda o: o[0] < 0.2),
        ("height above 1.0", lambda o: o[0] > 1.0),
    ),
    "hopper": (
        ("height below 0.7", lambda o: o[0] <= 0.7),
        ("angle outside (-0.2, 0.2)", lambda o: _outside(o[1], -0.2, 0.2)),
        # The range covers qpos[2:] and the unclipped qvel; the observation clips qvel at 10, so
        # only its positions can be tested here.
        ("state outside (-100, 100)", lambda o: not np.all(np.abs(o[1:5]) < 100.0)),
    ),
    "walker2d": (
        ("height outside (0.8, 2.0)", lambda o: _outside(o[0], 0.8, 2.0)),
        ("angle outside (-1, 1)", lambda o: _outside(o[1], -1.0, 1.0)),
    ),
    "humanoid": (("height outside (1.0, 2.0)", lambda o: _outside(o[0], 1.0, 2.0)),),
    "inverted_pendulum": (
        ("not finite", lambda o: not np.all(np.isfinite(o))),
        ("angle outside [-0.2, 0.2]", lambda o: abs(o[1]) > 0.2),
    ),
    # Its one rule, the pole's tip at or below 1.0, is a site's height, not in the observation.
    "inverted_double_pendulum": (("tip at or below 1.0", lambda o: True),),
}


# Ant-v4's observation starts as Ant-v5's (the torso's height first), and its rules are the same.
_TERMINATIONS["ant-v4"] = _TERMINATIONS["ant"]


def termination_cause(name: str, obs) -> str:
    """The first of task `name`'s termination rules (Gymnasium v5's) that its terminal observation
    `obs` breaks, for example "height above 1.0" for an Ant that jumped; "unknown" where none
    does or the task has none (HalfCheetah never terminates)."""
    obs = np.asarray(obs, np.float64)
    for cause, breaks in _TERMINATIONS.get(name, ()):
        if breaks(obs):
            return cause
    return "unknown"
