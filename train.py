"""Train a SAC agent: `python train.py --env ant [--flag value ...]`.

`--env` picks the environment and its preset (sac_jax/presets.py); every other flag overrides one
field of the configuration. `python train.py --env ant --help` lists them with the preset's values.
`--preset fast`, `--preset classic` or `--preset classic-parallel` applies a setting on top of it
(massively parallel; SAC's published one env / one update per step; or that ratio with 128 envs).
`python train.py --resume RUN_DIR [--total-steps N]` continues a run from its last checkpoint.
`--stop-after SECONDS` (with either) stops the run by itself within that many seconds of its start,
as Ctrl-C would, its checkpoint written: it begins no chunk that, with the checkpoint after it, would
end later (for a job with a wall-time limit; `--resume` goes on from there).

Exit status: 0 when the run completes or stops on Ctrl-C/SIGTERM with a checkpoint written; 2 for a
mistake in the command line or the files it names (one line on stderr, nothing written); 1 when
training diverges (non-finite values); 130 when a second Ctrl-C stops it at once.
"""

from __future__ import annotations

import sys
import time


def _fail(message: str, status: int = 2) -> None:
    from sac_jax.cli import fail

    fail(message, status)


def _without(flag: str, argv: list[str]) -> list[str]:
    """argv minus `flag VALUE` / `flag=VALUE` (flags that train.py reads before tyro does)."""
    out, skip = [], False
    for arg in argv:
        if skip:
            skip = False
        elif arg == flag:
            skip = True
        elif not arg.startswith(flag + "="):
            out.append(arg)
    return out


def _parse_resume(argv: list[str]) -> tuple[str, int | None, int | None]:
    from sac_jax.cli import Parser, UsageError

    parser = Parser(prog="python train.py", add_help=False)
    parser.add_argument("--resume")
    parser.add_argument("--total-steps", type=int)
    parser.add_argument("--devices", type=int)
    try:
        known, rest = parser.parse_known_args(argv)
    except UsageError as e:
        _fail(str(e))
    if rest:
        flag = next((a for a in rest if a.startswith("-")), rest[0])
        _fail(
            f"{flag} cannot be combined with --resume: a resumed run keeps its config.json; "
            "only --total-steps and --devices may change"
        )
    return known.resume, known.total_steps, known.devices


def _initialize_distributed() -> None:
    """jax.distributed.initialize() when a launcher asks for several processes: JAX_COORDINATOR_ADDRESS
    (with JAX_NUM_PROCESSES and JAX_PROCESS_ID), or a SLURM job of several tasks, which JAX reads
    itself. A single process is left alone."""
    import os

    import jax

    if os.environ.get("JAX_COORDINATOR_ADDRESS"):
        count, index = os.environ.get("JAX_NUM_PROCESSES"), os.environ.get("JAX_PROCESS_ID")
        jax.distributed.initialize(
            os.environ["JAX_COORDINATOR_ADDRESS"],
            None if count is None else int(count),
            None if index is None else int(index),
        )
    elif int(os.environ.get("SLURM_NTASKS", "1")) > 1:
        jax.distributed.initialize()


def main(argv: list[str] | None = None) -> None:
    from sac_jax.run.host_memory import limit_malloc_arenas

    limit_malloc_arenas()  # before JAX starts its threads (sac_jax/run/host_memory.py says why)
    argv = list(sys.argv[1:] if argv is None else argv)
    started = time.perf_counter()  # --stop-after counts from here
    from sac_jax import cli
    from sac_jax.cli import Parser, UsageError

    pre = Parser(prog="python train.py", add_help=False)
    pre.add_argument("--env", default="ant")
    pre.add_argument("--resume")
    pre.add_argument("--preset")
    pre.add_argument("--stop-after", type=float)
    try:
        known, _ = pre.parse_known_args(argv)
    except UsageError as e:
        _fail(str(e))
    stop_by = cli.stop_by(known.stop_after, started)
    argv = _without("--stop-after", argv)

    import envs

    if known.resume is None:
        try:
            envs.check_name(known.env)
        except envs.UnknownEnvError as e:
            _fail(f"--env: {e}")

    _initialize_distributed()
    from sac_jax import run
    from sac_jax.run import compile_cache

    compile_cache.enable(defer_warning=True)  # said before compiling, not before a refusal
    from sac_jax.cli import train_config
    from sac_jax.presets import SETTINGS, named
    from sac_jax.validation import ConfigError

    if known.preset is not None and known.preset not in SETTINGS:
        _fail(f"--preset {known.preset!r} is unknown; use one of {', '.join(SETTINGS)}")

    try:
        if known.resume is not None:
            run_dir, total_steps, devices = _parse_resume(argv)
            result = run.resume(run_dir, total_steps, devices=devices, stop_by=stop_by)
        else:
            default = named(known.preset or known.env, known.env)
            result = run.start(
                train_config(_without("--preset", argv), default, "python train.py", __doc__), stop_by=stop_by
            )
    except ConfigError as e:
        _fail(str(e))
    except run.DivergedError as e:
        _fail(str(e), status=1)
    except run.Interrupted as e:
        cli.fail_at_once(str(e), status=130)
    except KeyboardInterrupt:
        cli.fail_at_once("interrupted before training started; nothing was written", status=130)
    del result


if __name__ == "__main__":
    main()
