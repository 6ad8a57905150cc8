"""Train a SAC agent: `python train.py --env ant [--flag value ...]`.

`--env` picks the environment and its preset (sac_jax/presets.py); every other flag overrides one
field of the configuration. `python train.py --env ant --help` lists them with the preset's values.
"""

from __future__ import annotations

import argparse
import sys


def _fail(message: str) -> None:
    print(f"error: {message}", file=sys.stderr)
    sys.exit(2)


def main(argv: list[str] | None = None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--env", default="ant")
    known, _ = pre.parse_known_args(argv)

    import envs

    try:
        envs.check_name(known.env)
    except envs.UnknownEnvError as e:
        _fail(f"--env: {e}")

    import tyro

    from sac_jax.config import TrainConfig
    from sac_jax.presets import preset
    from sac_jax.run import run
    from sac_jax.validation import ConfigError

    config = tyro.cli(
        TrainConfig,
        default=preset(known.env),
        args=argv,
        config=(tyro.conf.OmitArgPrefixes,),
        description=__doc__,
    )
    try:
        run(config)
    except ConfigError as e:
        _fail(str(e))
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        sys.exit(130)


if __name__ == "__main__":
    main()
