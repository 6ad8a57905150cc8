"""Which Gymnasium v5 task each of the project's MJX tasks ports, and that task's time limit."""

from __future__ import annotations

# envs.make name -> Gymnasium id of the task it ports (same model file, reward, termination, noise).
GYMNASIUM_IDS = {
    "halfcheetah": "HalfCheetah-v5",
    "hopper": "Hopper-v5",
    "walker2d": "Walker2d-v5",
    "ant": "Ant-v5",
    "humanoid": "Humanoid-v5",
    "inverted_pendulum": "InvertedPendulum-v5",
    "inverted_double_pendulum": "InvertedDoublePendulum-v5",
}


def gymnasium_id(name: str) -> str | None:
    """The Gymnasium id of the task `name` ports, None for an environment that ports none."""
    return GYMNASIUM_IDS.get(name)


def time_limit(name: str) -> int | None:
    """The `max_episode_steps` Gymnasium registers for the original of `name` (1000 for every v5
    task), None for an environment that ports none."""
    gym_id = gymnasium_id(name)
    if gym_id is None:
        return None
    import gymnasium

    return int(gymnasium.spec(gym_id).max_episode_steps)
