"""Watch a trained policy: `python -m sac_jax.tools.play RUN_DIR [--episodes 10] [--checkpoint STEP]`.

Runs deterministic episodes of the run's latest (or chosen) checkpoint on its environment, prints
the mean, min and max return, and writes an MP4 of the first episode under RUN_DIR/videos/ (MuJoCo's
renderer; `--no-video` skips it, `--html PATH` writes Brax's viewer for brax-* environments). In
place of RUN_DIR, a policy file (POLICY.npz, as `export` or `benchmarks/perf/time_to_return.py`
write one) plays on the task it names, its video under videos/ beside the file.
MuJoCo is imported only once the flags are read (sac_jax.opengl): with `--no-video` it loads no
OpenGL backend at all, and for a video it uses MUJOCO_GL's, EGL unless the variable is set.
"""

from __future__ import annotations

import os

# Neither imports JAX, MuJoCo or the environments: the flags are read before MuJoCo chooses its
# OpenGL backend.
from sac_jax.cli import Parser, check_int, check_output_file, fail
from sac_jax.errors import ConfigError
from sac_jax.tools import policy_file

# Frames larger than this do not fit the MP4 encoder's levels, and a long episode of them not memory.
MAX_FRAME_SIDE = 4096


def _parser() -> Parser:
    parser = Parser(prog="python -m sac_jax.tools.play", description=__doc__)
    parser.add_argument("run_dir", metavar="RUN_DIR", help="a run directory, or a policy file POLICY.npz")
    parser.add_argument("--checkpoint", type=int, help="env steps of the checkpoint (default: latest)")
    parser.add_argument("--seed-index", type=int, help="which of the run's seeds (default: the first)")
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
    import jax

    from sac_jax.run import resources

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
    video = not args.no_video
    try:
        _check_flags(args)
    except ConfigError as e:
        fail(str(e))
    from sac_jax import opengl

    try:
        opengl.choose(video)  # before anything imports MuJoCo
    except opengl.OpenGLError as e:
        fail(str(e))
    import jax

    import envs
    from sac_jax.paths import free_path
    from sac_jax.tools import render
    from sac_jax.tools.playback import run_episodes
    from sac_jax.tools.policy import load_policy, load_policy_file

    try:
        if policy_file.is_policy_file(args.run_dir):
            policy_file.refuse_run_flags(args.run_dir, checkpoint=args.checkpoint, seed_index=args.seed_index)
            policy = load_policy_file(args.run_dir)
            default_video = policy_file.beside(args.run_dir, "videos", ".mp4")
        else:
            policy = load_policy(args.run_dir, args.seed_index or 0, args.checkpoint)
            default_video = os.path.join(args.run_dir, "videos", f"{policy.env_steps}-seed{policy.seed}.mp4")
        env_name = policy.config.env
        if args.html:
            render.check_html(envs.make(env_name))
        path = args.video or default_video
        if video:
            check_output_file("--video", path, make_dirs=True)
            render.check_context(render.scene(envs.make(env_name))[0])  # fails early: no model, no GL
        _check_episodes_fit(envs.make(env_name), args.episodes)
        result = run_episodes(policy, args.episodes, jax.random.PRNGKey(args.key), video, bool(args.html))
        print(
            f"{env_name}: policy of seed {policy.seed} at {policy.env_steps:,} env steps; "
            f"{args.episodes} deterministic episodes: return mean {result.returns.mean():.1f}, "
            f"min {result.returns.min():.1f}, max {result.returns.max():.1f}; "
            f"length mean {result.lengths.mean():.0f}"
        )
        if video:
            path = free_path(path)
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
