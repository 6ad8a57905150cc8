"""What one update costs in each variant of the report's network studies, next to the report's own
wall times (its section 4.1: 18, 11 and 8 hours for hidden sizes 256, 128, 64; section 5.2: SELU
about 50% slower than ReLU).

    python benchmarks/perf/variant_cost.py --env halfcheetah
    python benchmarks/perf/variant_cost.py --env ant --studies hidden_size activation --updates 2000

For each variant of each study (those that change the networks or the optimiser), the pure update
at the base setting's batch size and the task's observation and action sizes: updates/s of a
`lax.scan` over `--updates` updates on random batches (median of 5 calls), and its time relative to
the study's first variant. The update is what a 1M-step study spends most of its compute on at the
report's schedule (one update per env step). Prints a table last and writes JSON to
benchmarks/results/.
"""

from __future__ import annotations

import argparse
import json
import os

import jax

import envs
from benchmarks.common import RESULTS, commit, device_name, median_time, scanned_updates, write_rows
from benchmarks.studies.ablations import STUDIES, variant_config
from sac_jax import presets

NETWORK_STUDIES = ("hidden_size", "activation", "optimizer")


def seconds_per_update(config, obs_size: int, action_size: int, updates: int) -> float:
    compiled, (_, *args) = scanned_updates(config, obs_size, action_size, updates)
    return median_time(compiled, *args) / updates


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--env", default="halfcheetah")
    parser.add_argument("--base", default="report", choices=sorted(presets.SETTINGS))
    parser.add_argument("--studies", nargs="+", default=list(NETWORK_STUDIES), choices=NETWORK_STUDIES)
    parser.add_argument("--updates", type=int, default=1000)
    parser.add_argument("--out", default=os.path.join(RESULTS))
    args = parser.parse_args()
    try:
        envs.check_name(args.env)
    except envs.UnknownEnvError as e:
        parser.error(f"--env: {e}")
    if args.updates < 1:
        parser.error(f"--updates is {args.updates}; give 1 or more")
    base = presets.named(args.base, args.env)
    env = envs.make(args.env)
    obs_size = env.observation_size + (1 if base.time_feature else 0)

    rows = []
    for study in args.studies:
        first = None
        for label, train_fields, sac_fields in STUDIES[study]:
            config = variant_config(base, train_fields, sac_fields).sac
            seconds = seconds_per_update(config, obs_size, env.action_size, args.updates)
            first = first or seconds
            rows.append(
                dict(
                    study=study,
                    variant=label,
                    us_per_update=round(seconds * 1e6, 1),
                    updates_per_s=round(1 / seconds, 1),
                    relative=round(seconds / first, 3),
                )
            )
            print(json.dumps(rows[-1]), flush=True)

    meta = dict(
        env=args.env,
        base=args.base,
        obs_size=obs_size,
        action_size=env.action_size,
        batch_size=base.sac.batch_size,
        updates=args.updates,
        device=device_name(),
        commit=commit(),
        jax=jax.__version__,
        matmul_precision=jax.config.jax_default_matmul_precision,
    )
    path = write_rows(args.out, f"variant_cost-{args.env}", meta, rows)
    print(
        f"\n{args.env} (obs {obs_size}, actions {env.action_size}), base {args.base}, "
        f"batch {base.sac.batch_size}, on {meta['device']} (commit {meta['commit']}); written to {path}"
    )
    print("| study | variant | us per update | updates/s | relative to the first |")
    print("|---|---|---:|---:|---:|")
    for r in rows:
        print(
            f"| {r['study']} | {r['variant']} | {r['us_per_update']:,.1f} | {r['updates_per_s']:,.0f} | "
            f"{r['relative']:.2f} |"
        )


if __name__ == "__main__":
    main()
