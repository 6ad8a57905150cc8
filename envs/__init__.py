"""Environments with Brax's `Env` interface (`reset(key)`, `step(state, action)`), pure and vmappable.

`make(name, **kwargs)` builds one unbatched environment; the training loop batches it with vmap and
adds the time limit, action rescaling and automatic resets from `envs.wrappers`.
`as_gymnasium(name, num_envs)` gives the batched environment as a `gymnasium.vector.VectorEnv`.
"""

from __future__ import annotations

import contextlib
import difflib
import functools
import io
from collections.abc import Callable

import jax

# mujoco.mjx prints a notice to stdout when its optional Warp backend is missing; MJX's JAX backend,
# the one used here, does not need it.
with contextlib.redirect_stdout(io.StringIO()):
    import mujoco.mjx  # noqa: F401

from brax.envs.base import Env, Wrapper  # noqa: E402

_BRAX_MJX = (
    "ant",
    "halfcheetah",
    "hopper",
    "walker2d",
    "humanoid",
    "inverted_pendulum",
    "inverted_double_pendulum",
)


# MJX's implementations of the project's MuJoCo tasks' physics: "jax" (the default) and "warp"
# (MuJoCo Warp, envs/warp_physics.py).
PHYSICS = ("jax", "warp")


class UnknownEnvError(ValueError):
    pass


class _TracedObservationSize(Wrapper):
    """A Brax environment whose observation size comes from tracing its reset, not running it.

    Brax's `PipelineEnv.observation_size` runs `reset` eagerly, one small compiled program per
    operation: for its MJX Ant that is about a thousand compiles, 24 s on a CPU, each time the size
    is asked for. `jax.eval_shape` gives the same size from a trace in about a second.
    """

    @functools.cached_property
    def observation_size(self) -> int:
        obs = jax.eval_shape(self.env.reset, jax.random.PRNGKey(0)).obs
        return obs.shape[-1]


def _brax(name: str) -> Callable[..., Env]:
    def factory(**kwargs) -> Env:
        from brax import envs as brax_envs

        return _TracedObservationSize(brax_envs.get_environment(name, backend="mjx", **kwargs))

    return factory


def _task(module: str, cls_name: str) -> Callable[..., Env]:
    def factory(**kwargs) -> Env:
        import importlib

        return getattr(importlib.import_module(f"envs.{module}"), cls_name)(**kwargs)

    return factory


# The project's Gymnasium-v5-faithful tasks on MJX.
_GYM_TASKS = {
    "ant": ("locomotion", "Ant"),
    "ant-v4": ("locomotion", "AntV4"),
    "halfcheetah": ("locomotion", "HalfCheetah"),
    "hopper": ("locomotion", "Hopper"),
    "walker2d": ("locomotion", "Walker2d"),
    "humanoid": ("locomotion", "Humanoid"),
    "inverted_pendulum": ("pendulums", "InvertedPendulum"),
    "inverted_double_pendulum": ("pendulums", "InvertedDoublePendulum"),
}


def _pendulum(**kwargs) -> Env:
    from envs.pendulum import Pendulum

    return Pendulum(**kwargs)


def _probe(cls_name: str) -> Callable[..., Env]:
    def factory(**kwargs) -> Env:
        from envs import probes

        return getattr(probes, cls_name)(**kwargs)

    return factory


_REGISTRY: dict[str, Callable[..., Env]] = {
    **{name: _task(*where) for name, where in _GYM_TASKS.items()},
    # Brax's own versions of these tasks (different rewards, contacts and observations).
    **{f"brax-{name}": _brax(name) for name in _BRAX_MJX},
    "pendulum": _pendulum,
    "probe-constant": _probe("ConstantReward"),
    "probe-action": _probe("RewardIsAction"),
    "probe-two-step": _probe("TwoStep"),
}


def names() -> list[str]:
    return sorted(_REGISTRY)


def check_name(name: str) -> None:
    if name in _REGISTRY:
        return
    if name.startswith("playground-"):
        from envs import playground

        suite = playground.suite_names()
        if not suite:
            raise UnknownEnvError(
                f"{name} needs MuJoCo Playground, which is not installed; run pip install -e '.[playground]'"
            )
        task = name.removeprefix("playground-")
        if task in suite:
            return
        raise UnknownEnvError(
            f"unknown Playground task {name!r}; {_closest(task, suite)}known: {', '.join(suite)}"
        )
    raise UnknownEnvError(
        f"unknown environment {name!r}; {_closest(name, names())}known: {_known_names()}, "
        "and playground-<DM Control task>"
    )


def _closest(name: str, candidates: list[str]) -> str:
    close = difflib.get_close_matches(name, candidates, n=1)
    return f"did you mean {close[0]}? " if close else ""


def _known_names() -> str:
    """The registry's names, with the Brax twin (brax-NAME) of each NAME said once for all."""
    twinned = [n for n in names() if f"brax-{n}" in _REGISTRY]
    others = [n for n in names() if n not in twinned and n.removeprefix("brax-") not in twinned]
    if not twinned:
        return ", ".join(others)
    return f"{', '.join(twinned)} (each also as brax-<name>, Brax's version), {', '.join(others)}"


def check_physics(name: str, physics: str) -> None:
    """Whether the task `name` can run on MJX's implementation `physics` ("jax" or "warp")."""
    if physics == "jax":
        return
    if physics not in PHYSICS:
        raise UnknownEnvError(f"unknown physics {physics!r}; choose one of {', '.join(PHYSICS)}")
    if name not in _GYM_TASKS:
        raise UnknownEnvError(
            f"physics 'warp' is for the project's MuJoCo tasks ({', '.join(_GYM_TASKS)}), not {name}; "
            "use physics 'jax'"
        )
    from envs.warp_physics import MissingWarpError, require_warp

    try:
        require_warp()
    except MissingWarpError as e:
        raise UnknownEnvError(str(e)) from None


def make(name: str, physics: str = "jax", **kwargs) -> Env:
    """Builds the environment registered under `name` (see `names()`; also playground-<Task>).

    `physics`: MJX's implementation for the project's MuJoCo tasks, "jax" (the default) or "warp"
    (MuJoCo Warp, envs/warp_physics.py)."""
    check_name(name)
    check_physics(name, physics)
    if physics != "jax":
        kwargs["physics"] = physics
    if name not in _REGISTRY:
        from envs import playground

        return playground.make(name, **kwargs)
    return _REGISTRY[name](**kwargs)


def as_gymnasium(
    name: str, num_envs: int, *, episode_length: int | None = None, autoreset_mode="NextStep", **kwargs
):
    """`num_envs` copies of the environment `name` as a `gymnasium.vector.VectorEnv`, stepped as one
    batched, jitted MJX (or JAX) program; NumPy in and out (see envs/gymnasium_vector.py).

    `episode_length`: the time limit, by default that of the Gymnasium task `name` ports (1000 for
    the v5 tasks), else 1000. `autoreset_mode`: "NextStep", "SameStep" or "Disabled" (or a
    `gymnasium.vector.AutoresetMode`). Other keyword arguments go to `make`."""
    from envs import originals
    from envs.gymnasium_vector import MjxVectorEnv

    if episode_length is None:
        episode_length = originals.time_limit(name) or 1000
    try:
        env, jitted = _vector_programs(name, tuple(sorted(kwargs.items())), num_envs)
    except TypeError:  # unhashable keyword arguments: programs of its own
        env, jitted = make(name, **kwargs), None
    return MjxVectorEnv(env, num_envs, episode_length, autoreset_mode, jitted)


@functools.lru_cache(maxsize=8)
def _vector_programs(name: str, kwargs: tuple, num_envs: int):
    """The env and jitted programs of `as_gymnasium(name, num_envs, **kwargs)`, shared by every
    vector env of the same name, arguments and size: tracing an MJX step and reset takes 5 to 15 s
    on a CPU, and a program traced once is not traced again."""
    from envs.gymnasium_vector import programs

    if not isinstance(num_envs, int) or num_envs <= 0:
        raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
    env = make(name, **dict(kwargs))
    return env, programs(env, num_envs)


def register(name: str, factory: Callable[..., Env]) -> None:
    """Adds a user environment factory under `name`."""
    _REGISTRY[name] = factory
