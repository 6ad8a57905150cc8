"""Watch a trained policy: `python -m sac_jax.play RUN_DIR [--episodes 10] [--checkpoint STEP]`.

Runs deterministic episodes of the run's latest (or chosen) checkpoint on its environment, prints
the mean, min and max return, and writes an MP4 of the first episode under RUN_DIR/videos/ (MuJoCo's
renderer; `--no-video` skips it, `--html PATH` writes Brax's viewer for brax-* environments).
"""

from __future__ import annotations

import os
import sys

# MuJoCo reads this when first imported; EGL works headless with a GPU driver or Mesa's libEGL.
os.environ.setdefault("MUJOCO_GL", "egl")
try:
    import mujoco  # noqa: F401
except (AttributeError, ImportError, OSError, RuntimeError) as error:  # e.g. EGL asked for, no libEGL
    sys.stderr.write(
        f"error: MuJoCo cannot start its OpenGL backend MUJOCO_GL={os.environ['MUJOCO_GL']} ({error}); "
        "install libEGL or OSMesa (then MUJOCO_GL=osmesa), or use MUJOCO_GL=glfw on a desktop\n"
    )
    raise SystemExit(2) from None

from typing import NamedTuple  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import envs  # noqa: E402
from envs import wrappers  # noqa: E402
from sac_jax import render, resources, study  # noqa: E402
from sac_jax.cli import Parser, check_int, check_output_file, fail  # noqa: E402
from sac_jax.episodes import run_episodes as batched_episodes  # noqa: E402
from sac_jax.policy import Policy, load_policy  # noqa: E402
from sac_jax.validation import ConfigError  # noqa: E402


class Episodes(NamedTuple):
    returns: np.ndarray  # (episodes,)
    lengths: np.ndarray  # (episodes,)
    first_qpos: np.ndarray | None  # (1 + length of episode 0, nq), for the video
    first_states: list | None  # pipeline states of episode 0, for the HTML viewer


def run_episodes(policy: Policy, episodes: int, key: jax.Array, video: bool, html: bool) -> Episodes:
    config = policy.config
    env = envs.make(config.env)
    episode_env = wrappers.TimeLimit(env, config.episode_length)
    if study.program_time_feature(config):  # the observation the agents were trained on
        episode_env = wrappers.TimeFeature(episode_env, config.episode_length)
    qpos_of = render.scene(env)[1] if video else (lambda state: jnp.zeros(()))

    def first(state):
        return jax.tree.map(lambda x: x[0], state.pipeline_state)

    def record(state):  # episode 0's frame of the video and state of the HTML viewer
        return qpos_of(first(state)), first(state) if html else None

    @jax.jit
    def rollout(key):
        result, ((qpos0, state0), (qpos, states)) = batched_episodes(
            episode_env, policy.act, key, episodes, config.episode_length, record
        )
        return result.episode_return, result.episode_length, qpos0, qpos, state0, states

    total, length, qpos0, qpos, state0, states = jax.device_get(rollout(key))
    n = int(length[0])
    first_qpos = np.concatenate([qpos0[None], qpos[:n]]) if video else None
    first_states = None
    if html:
        first_states = [state0] + [jax.tree.map(lambda x, t=t: x[t], states) for t in range(n)]
    return Episodes(np.asarray(total), np.asarray(length), first_qpos, first_states)


def _free_path(path: str) -> str:
    """`path`, or path-2, path-3, ... if it exists: a video is never overwritten."""
    stem, ext = os.path.splitext(path)
    candidate, i = path, 2
    while os.path.exists(candidate):
        candidate, i = f"{stem}-{i}{ext}", i + 1
    return candidate


# Frames larger than this do not fit the MP4 encoder's levels, and a long episode of them not memory.
MAX_FRAME_SIDE = 4096


def _parser() -> Parser:
    parser = Parser(prog="python -m sac_jax.play", description=__doc__)
    parser.add_argument("run_dir")
    parser.add_argument("--checkpoint", type=int, help="env steps of the checkpoint (default: latest)")
    parser.add_argument("--seed-index", type=int, default=0, help="which of the run's seeds")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--key", type=int, default=0, help="seed of the episodes' reset noise")
    parser.add_argument("--video", help="MP4 path (default RUN_DIR/videos/<steps>-seed<seed>.mp4)")
    parser.add_argument("--no-video", action="store_true")
    parser.add_argument("--html", help="also write Brax's HTML viewer here (brax-* environments)")
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    return parser


def _check_flags(args) -> None:
    """What can be refused before the run directory is read."""
    if args.episodes <= 0:
        raise ConfigError(f"--episodes must be a positive integer, got {args.episodes}")
    check_int("--episodes", args.episodes)
    for name in ("width", "height"):
        if getattr(args, name) <= 0:
            raise ConfigError(f"--{name} must be a positive integer, got {getattr(args, name)}")
        check_int(f"--{name}", getattr(args, name), high=MAX_FRAME_SIDE)
    check_int("--key", args.key, low=0, high=2**32 - 1)
    if args.html and os.path.exists(args.html):
        raise ConfigError(f"--html {args.html} already exists; choose a new path")
    if args.html:
        check_output_file("--html", args.html)


def _check_episodes_fit(env, episodes: int) -> None:
    """The episodes run as one batch: their environment states must fit in free memory."""
    state_bytes = resources.tree_bytes(jax.eval_shape(env.reset, jax.random.PRNGKey(0)))
    needed = state_bytes * episodes * 2  # the step's temporaries: about one more copy
    free, where = resources.free_device_bytes()
    if free is not None and needed > resources.USABLE_FRACTION * free:
        most = max(1, int(resources.USABLE_FRACTION * free / (2 * state_bytes)))
        raise ConfigError(
            f"--episodes {episodes:,} needs about {needed / 2**30:.1f} GiB of {where} for its environments, "
            f"{free / 2**30:.1f} GiB is free; use at most {most:,}"
        )


def main(argv: list[str] | None = None) -> None:
    args = _parser().parse_or_fail(argv)
    try:
        _check_flags(args)
        policy = load_policy(args.run_dir, args.seed_index, args.checkpoint)
        env_name = policy.config.env
        if args.html:
            render.check_html(envs.make(env_name))
        video = not args.no_video
        path = args.video or os.path.join(args.run_dir, "videos", f"{policy.env_steps}-seed{policy.seed}.mp4")
        if video:
            render.scene(envs.make(env_name))  # fails early for an environment without a model
            check_output_file("--video", path, make_dirs=True)
        _check_episodes_fit(envs.make(env_name), args.episodes)
        result = run_episodes(policy, args.episodes, jax.random.PRNGKey(args.key), video, bool(args.html))
        print(
            f"{env_name}: policy of seed {policy.seed} at {policy.env_steps:,} env steps; "
            f"{args.episodes} deterministic episodes: return mean {result.returns.mean():.1f}, "
            f"min {result.returns.min():.1f}, max {result.returns.max():.1f}; "
            f"length mean {result.lengths.mean():.0f}"
        )
        if video:
            path = _free_path(path)
            os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
            env = envs.make(env_name)
            mj_model, _ = render.scene(env)
            images = render.frames(mj_model, result.first_qpos, args.width, args.height)
            render.write_mp4(path, images, fps=1.0 / float(env.unwrapped.dt))
            print(f"video of episode 0 ({len(images)} frames): {path}")
        if args.html:
            render.write_html(args.html, envs.make(env_name), result.first_states)
            print(f"HTML viewer: {args.html}")
    except ConfigError as e:
        fail(str(e))


if __name__ == "__main__":
    main()
