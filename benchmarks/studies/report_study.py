"""The report's five studies (hidden size, replay size, optimizer, activation, time feature) as one
compiled program per task: 8 variants x 3 seeds = 24 agents, trained together.

    python benchmarks/studies/report_study.py --env halfcheetah              # 3 seeds x 1M env steps each
    python benchmarks/studies/report_study.py --env halfcheetah --resume     # continue a stopped program
    python benchmarks/studies/report_study.py --env halfcheetah --collect    # only redraw figures and table
    python benchmarks/studies/report_study.py --env pendulum --quick         # tiny sizes: a CPU check

The variants share the report's baseline (256 units, a ring of 1e6, Adam, ReLU, no time feature)
and each changes one thing: 128 and 64 units, rings of 1e5 and 1e4, AMSGrad, SELU with LeCun-normal
init, the time feature. They are data of one program (train.py's --variant-specs, see
sac_jax/loop/study.py), each agent computing what its variant trained alone computes. The schedule is
the `report-parallel` preset: the report's implementation at its ratio of one update per env step
with 128 envs (128 updates of batch 256 per batched step). Flags after `--` override fields as in
train.py.

A signal (Ctrl-C, or `timeout -s INT`) ends the current chunk and writes a checkpoint; `--resume`
then continues the program where it stopped, on a machine that still holds its run directory.
Writes under benchmarks/results/report_study/<env>/: program/ (the run: config.json, progress.csv
with a row per evaluation and agent, system.csv; its checkpoints are removed once it is complete),
one progress CSV per variant (variants/), the five figures in the report's form
(<env>-<study>.png/.svg: mean of the seeds, min-max band, env steps on x) and summary.json plus
summary.md (final and best returns per variant, the program's wall time). Prints the table last.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import os
import shutil
import sys

from rich.console import Console

from benchmarks.common import RESULTS, commit, device_name
from benchmarks.studies.ablations import curve_summary
from sac_jax import presets, run
from sac_jax.cli import fail
from sac_jax.config import TrainConfig
from sac_jax.run import compile_cache
from sac_jax.run.plotting import plot_curves
from sac_jax.run.saved_config import load_config
from sac_jax.validation import ConfigError, validate

BASELINE = "base"


def variants(buffer_size: int) -> list[tuple[str, str]]:
    """(label, spec) of the study's variants; the replay variants are a tenth and a hundredth of
    the baseline's capacity (1e5 and 1e4 for the report's 1e6)."""
    return [
        ("SAC-256 (baseline)", BASELINE),
        ("SAC-128", "hidden=128"),
        ("SAC-64", "hidden=64"),
        (f"buffer {buffer_size // 10:.0e}", f"buffer_size={buffer_size // 10}"),
        (f"buffer {buffer_size // 100:.0e}", f"buffer_size={buffer_size // 100}"),
        ("AMSGrad", "optimizer=amsgrad"),
        ("SELU (LeCun-normal init)", "activation=selu,init=flax"),
        ("time feature", "time_feature=on"),
    ]


# study -> the variants (by index into `variants`) of its figure, the baseline first
STUDIES = {
    "hidden_size": [0, 1, 2],
    "buffer_size": [0, 3, 4],
    "optimizer": [0, 5],
    "activation": [0, 6],
    "time_feature": [0, 7],
}
# Sizes of --quick: the whole path (compile, train, stop, resume, split, figures) in minutes on a CPU.
QUICK = dict(
    total_steps=3_000,
    num_envs=8,
    updates_per_step=2,
    start_steps=1_000,
    learning_starts=500,
    eval_every=1_000,
    eval_episodes=2,
    buffer_size=50_000,
)


def study_config(env: str, seeds: int, quick: bool, overrides: list[str], program_dir: str) -> TrainConfig:
    config = presets.named("report-parallel", env)
    if quick:
        config = dataclasses.replace(config, **QUICK)
    if overrides:
        import tyro

        config = tyro.cli(TrainConfig, default=config, args=overrides, config=(tyro.conf.OmitArgPrefixes,))
    specs = tuple(spec for _, spec in variants(config.buffer_size))
    return dataclasses.replace(
        config,
        num_seeds=seeds,
        variant_specs=specs,
        # Written at a signal and at the end; a program that fits its budget never writes one before.
        checkpoint_every=2**31 - 1,
        keep_checkpoints=1,
        output_dir=program_dir,
    )


def split_by_variant(program_dir: str, out_dir: str, labels: dict[str, str]) -> dict[str, str]:
    """One progress CSV per variant (its rows of the program's progress.csv); returns spec -> path."""
    with open(os.path.join(program_dir, "progress.csv"), newline="") as f:
        rows = list(csv.DictReader(f))
    os.makedirs(out_dir, exist_ok=True)
    paths = {}
    for spec, label in labels.items():
        slug = "".join(c if c.isalnum() else "-" for c in label.lower()).strip("-")
        path = os.path.join(out_dir, f"{slug}.csv")
        with open(path, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(r for r in rows if r["variant"] == spec)
        paths[spec] = path
    return paths


def program_wall_s(program_dir: str) -> float:
    """The program's training time over all its calls: the last progress row's wall time (a resumed
    run's clock continues from its checkpoint's)."""
    with open(os.path.join(program_dir, "progress.csv"), newline="") as f:
        rows = list(csv.DictReader(f))
    return max(float(r["wall_time"]) for r in rows)


def markdown_table(rows: list[dict], wall_s: float, device: str) -> str:
    lines = [
        f"All 24 agents in one program on {device}: {wall_s / 60:.1f} min of training "
        "(compile included), against the report's 18 hours per 3 seeds of one variant.",
        "",
        "| variant | env steps | final return mean (min, max) | best mean | seeds |",
        "|---|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['label']} | {r['env_steps']:,} | {r['final_mean']:,.0f} ({r['final_min']:,.0f}, "
            f"{r['final_max']:,.0f}) | {r['best_mean']:,.0f} | {r['seeds']} |"
        )
    return "\n".join(lines)


def collect(study_dir: str, env: str, program_dir: str) -> str:
    """Per-variant CSVs, the five figures, summary.json and summary.md from the finished program."""
    config = load_config(program_dir)
    specs_labels = {spec: label for label, spec in variants(config.buffer_size)}
    paths = split_by_variant(program_dir, os.path.join(study_dir, "variants"), specs_labels)
    labels = list(specs_labels.values())
    specs = list(specs_labels)
    for study, members in STUDIES.items():
        figure = os.path.join(study_dir, f"{env}-{study}")
        curves = [(labels[i], paths[specs[i]]) for i in members]
        plot_curves(curves, [figure + ".png", figure + ".svg"], title=f"{env}: {study.replace('_', ' ')}")
    rows = [curve_summary(labels[i], paths[specs[i]]) for i in range(len(specs))]
    with open(os.path.join(program_dir, "study.json")) as f:
        record = json.load(f)
    wall_s = program_wall_s(program_dir)
    summary = dict(env=env, wall_s=round(wall_s, 1), rows=rows, studies=STUDIES, **record)
    with open(os.path.join(study_dir, "summary.json"), "w") as f:
        json.dump(summary, f, indent=2)
    table = markdown_table(rows, wall_s, record["device"])
    with open(os.path.join(study_dir, "summary.md"), "w") as f:
        f.write(f"{env}, the report's five studies in one program ({record['command']}, commit ")
        f.write(f"{record['commit']})\n\n{table}\n")
    return table


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--env", default="halfcheetah")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--quick", action="store_true", help="tiny sizes, to check the path on a CPU")
    parser.add_argument("--resume", action="store_true", help="continue the stopped program")
    parser.add_argument("--collect", action="store_true", help="only redraw the figures and table")
    parser.add_argument("--out", default=os.path.join(RESULTS, "report_study"))
    args, overrides = parser.parse_known_args()
    overrides = [a for a in overrides if a != "--"]
    study_dir = os.path.join(args.out, args.env)
    program_dir = os.path.join(study_dir, "program")
    try:
        config = study_config(args.env, args.seeds, args.quick, overrides, program_dir)
        if not (args.resume or args.collect):
            validate(config)
    except ConfigError as e:
        fail(str(e))
    if args.collect:
        if not os.path.exists(os.path.join(program_dir, "study.json")):
            fail(f"{program_dir} holds no finished program; train it first")
        print(collect(study_dir, args.env, program_dir))
        return

    compile_cache.enable()
    console = Console(stderr=True)
    try:
        if args.resume:
            if os.path.exists(os.path.join(program_dir, "study.json")):
                fail(f"--resume: {program_dir} is complete; --collect redraws its figures and table")
            if not os.path.isdir(os.path.join(program_dir, "checkpoints")):
                fail(f"--resume: {program_dir} holds no stopped program; start one without --resume")
            result = run.resume(program_dir, console=console)
        else:
            if os.path.exists(program_dir):
                fail(f"{program_dir} exists; pass --resume to continue it, or move it away to start again")
            result = run.start(config, console=console)
    except ConfigError as e:
        fail(str(e))
    except run.DivergedError as e:  # one agent's divergence stops the whole program
        fail(str(e))
    if result.stopped_by:
        print(
            f"the program stopped ({result.stopped_by}); continue it with: python "
            f"benchmarks/studies/report_study.py --env {args.env} --resume",
            file=sys.stderr,
        )
        sys.exit(3)
    shutil.rmtree(os.path.join(program_dir, "checkpoints"), ignore_errors=True)  # large; not a result
    command = " ".join(["python benchmarks/studies/report_study.py", *sys.argv[1:]]).replace(" --resume", "")
    record = dict(device=device_name(), commit=commit(), command=command, seeds=args.seeds, quick=args.quick)
    with open(os.path.join(program_dir, "study.json"), "w") as f:
        json.dump(record, f, indent=2)
    print(collect(study_dir, args.env, program_dir))


if __name__ == "__main__":
    main()
