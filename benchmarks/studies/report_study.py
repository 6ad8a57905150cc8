"""The report's five studies (hidden size, replay size, optimizer, activation, time feature) as one
compiled program per task: 8 variants x 3 seeds = 24 agents, trained together.

    python benchmarks/studies/report_study.py --env halfcheetah              # 3 seeds x 1M env steps each
    python benchmarks/studies/report_study.py --env halfcheetah --resume     # continue a stopped program
    python benchmarks/studies/report_study.py --env halfcheetah --collect    # only redraw figures and table
    python benchmarks/studies/report_study.py --env pendulum --quick         # tiny sizes: a CPU check
    python benchmarks/studies/report_study.py --env halfcheetah --study sampling   # the second program

`--study sampling` is the study the report points to for its buffer: uniform sampling (the
baseline), emphasising recent experience (ERE) and prioritised replay (PER), 3 variants x 3 seeds =
9 agents in one program on the same baseline and schedule, under benchmarks/results/sampling_study/.
Every flag below works for it as for the report's study (name it again with --resume and --collect).

The variants share the report's baseline (256 units, a ring of 1e6, Adam, ReLU, no time feature)
and each changes one thing: 128 and 64 units, rings of 1e5 and 1e4, AMSGrad, SELU with LeCun-normal
init, the time feature. They are data of one program (train.py's --variant-specs, see
sac_jax/loop/study.py), each agent computing what its variant trained alone computes. The schedule is
the `report-parallel` preset: the report's implementation at its ratio of one update per env step
with 128 envs (128 updates of batch 256 per batched step). Flags after `--` override fields as in
train.py.

A signal (Ctrl-C, or `timeout -s INT`) ends the current chunk and writes a checkpoint; `--resume`
then continues the program where it stopped, on a machine that still holds its run directory.
`--stop-after S` stops it the same way by itself, S seconds after its start at the latest: it
begins no chunk that, with the checkpoint after it, would end later (the chunk's time measured,
the checkpoint's estimated from the carry's size: at Ant's scale a checkpoint takes minutes).
`--no-checkpoints` writes none, not even at the end, for a program trained in one go where its
process outlives the calls that watch it: a stop then ends it for good, its evaluations kept.

Where one program does not fit the time a machine can be had for, the study can be trained in parts,
each a range of seeds of all 8 variants, one program each (agent s of a variant is seeded s in every
case, so the agents are the ones the whole program trains):

    python benchmarks/studies/report_study.py --env ant --seeds 2                 # seeds 0-1: 16 agents
    python benchmarks/studies/report_study.py --env ant --first-seed 2 --seeds 1  # seed 2: 8 agents

Each part that finishes redraws the figures and table from every finished program in the study
directory; parts that train the same seed, or other settings, are refused. `--collect --stopped`
draws programs that stopped before their end as well, each at its last evaluation (a program
whose checkpoint is lost is kept out of the study directory, so that its seeds can be trained again).
Writes under benchmarks/results/report_study/<env>/: program/ (or program-seeds-0-1/ and so on, one
per part; the run: config.json, progress.csv with a row per evaluation and agent, system.csv,
calls.json with the device, commit and command of each call that trained it; its checkpoints are
removed once it is complete),
one progress CSV per variant (variants/), the five figures in the report's form
(<env>-<study>.png/.svg: mean of the seeds, min-max band, env steps on x) and summary.json plus
summary.md (final and best returns per variant, the program's wall time, and each variant against
the base evaluation by evaluation: versus_base.py). Prints the tables last.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import os
import shutil
import sys
import time
from collections.abc import Callable
from typing import NamedTuple

from rich.console import Console

from benchmarks.common import RESULTS, command_line, commit, device_name, host_cpu
from benchmarks.studies import versus_base
from benchmarks.studies.ablations import curve_summary
from sac_jax import cli, presets, run
from sac_jax.cli import fail
from sac_jax.config import TrainConfig, make_schedule
from sac_jax.run import compile_cache
from sac_jax.run.checkpoint import DIRNAME as CHECKPOINTS
from sac_jax.run.checkpoint import CheckpointStore
from sac_jax.run.plotting import plot_curves
from sac_jax.run.saved_config import load_config
from sac_jax.validation import ConfigError, validate

STARTED = time.perf_counter()  # --stop-after counts from here: the imports take a few seconds before it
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


def sampling_variants(buffer_size: int) -> list[tuple[str, str]]:
    """(label, spec) of the sampling study's variants, the baseline (uniform) first."""
    return [("uniform (baseline)", BASELINE), ("ERE", "replay_sampling=ere"), ("PER", "replay_sampling=per")]


class Study(NamedTuple):
    title: str  # what summary.md says the programs are
    variants: Callable[[int], list[tuple[str, str]]]  # of the baseline's replay capacity
    figures: dict[str, list[int]]  # figure -> the variants it draws (indices), the baseline first
    out: str  # the default directory of its task directories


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


SEEDS = 3  # the report's
DEFAULT_OUT = os.path.join(RESULTS, "report_study")
KINDS = {
    "report": Study("the report's five studies", variants, STUDIES, DEFAULT_OUT),
    "sampling": Study(
        "replay sampling: uniform, ERE and PER",
        sampling_variants,
        {"sampling": [0, 1, 2]},
        os.path.join(RESULTS, "sampling_study"),
    ),
}
SCRIPT = "benchmarks/studies/report_study.py"
CALLS = "calls.json"  # in a program's directory: one record per call that trained it


def program_name(first_seed: int, seeds: int) -> str:
    """The run directory of the program that trains seeds first_seed .. first_seed + seeds - 1:
    `program` for the whole study, `program-seeds-0-1` or `program-seed-2` for a part of it."""
    if (first_seed, seeds) == (0, SEEDS):
        return "program"
    if seeds == 1:
        return f"program-seed-{first_seed}"
    return f"program-seeds-{first_seed}-{first_seed + seeds - 1}"


def study_config(
    env: str,
    seeds: int,
    quick: bool,
    overrides: list[str],
    program_dir: str,
    first_seed: int = 0,
    kind: str = "report",
) -> TrainConfig:
    config = presets.named("report-parallel", env)
    if quick:
        config = dataclasses.replace(config, **QUICK)
    if overrides:
        import tyro

        config = tyro.cli(TrainConfig, default=config, args=overrides, config=(tyro.conf.OmitArgPrefixes,))
    specs = tuple(spec for _, spec in KINDS[kind].variants(config.buffer_size))
    return dataclasses.replace(
        config,
        seed=first_seed,  # agent s of each variant is seeded first_seed + s, as in the whole program
        num_seeds=seeds,
        variant_specs=specs,
        # Written at a signal and at the end; a program that fits its budget never writes one before.
        checkpoint_every=2**31 - 1,
        keep_checkpoints=1,
        output_dir=program_dir,
    )


class StudyError(ValueError):
    """The study directory's programs do not fit together."""


def programs(study_dir: str, finished: bool = True) -> list[str]:
    """The study's program directories (those with a config), the finished ones only by default."""
    if not os.path.isdir(study_dir):
        return []
    found = []
    for name in sorted(os.listdir(study_dir)):
        path = os.path.join(study_dir, name)
        if name.startswith("program") and os.path.exists(os.path.join(path, "config.json")):
            if not finished or os.path.exists(os.path.join(path, "study.json")):
                found.append(path)
    return found


def program_seeds(config: TrainConfig) -> range:
    return range(config.seed, config.seed + config.num_seeds)


def seed_owners(configs: dict[str, TrainConfig]) -> dict[int, str]:
    """seed -> the program that trains it; programs of one study train disjoint seeds."""
    owner: dict[int, str] = {}
    for path, config in configs.items():
        for seed in program_seeds(config):
            if seed in owner:
                raise StudyError(
                    f"{path} and {owner[seed]} both train seed {seed}; "
                    "move one of them out of the study directory"
                )
            owner[seed] = path
    return owner


def same_study(configs: dict[str, TrainConfig]) -> None:
    """Every program trains the same study: its configs differ in their seeds and directory alone."""

    def settings(config: TrainConfig) -> TrainConfig:
        return dataclasses.replace(config, seed=0, num_seeds=1, output_dir="")

    (first, reference), *rest = configs.items()
    for path, config in rest:
        if settings(config) != settings(reference):
            raise StudyError(
                f"{path} was trained with other settings than {first}; "
                "a study's programs differ in their seeds alone"
            )


def kind_of(config: TrainConfig, path: str) -> str:
    """Which study (a key of KINDS) the program of `config` trains, by its variants."""
    for name, kind in KINDS.items():
        if config.variant_specs == tuple(spec for _, spec in kind.variants(config.buffer_size)):
            return name
    raise StudyError(f"{path} trains variants of no study here ({' '.join(config.variant_specs)})")


def read_rows(program_dirs: list[str]) -> list[dict]:
    rows: list[dict] = []
    for program_dir in program_dirs:
        with open(os.path.join(program_dir, "progress.csv"), newline="") as f:
            rows.extend(csv.DictReader(f))
    return rows


def split_by_variant(rows: list[dict], out_dir: str, labels: dict[str, str]) -> dict[str, str]:
    """One progress CSV per variant (its rows of the programs' progress.csv); returns spec -> path."""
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
    return max(float(r["wall_time"]) for r in read_rows([program_dir]))


def wall_time_line(parts: list[dict]) -> str:
    """What the study took: one program's time, or each part's and their sum."""
    agents = sum(p["agents"] for p in parts)
    devices = ", ".join(sorted({p.get("device", "a device its record does not name") for p in parts}))
    minutes = sum(p["wall_s"] for p in parts) / 60
    if len(parts) == 1:
        how = f"All {agents} agents in one program on {devices}: {minutes:.1f}"
    else:
        each = " + ".join(f"{p['wall_s'] / 60:.1f}" for p in parts)
        sizes = " + ".join(str(p["agents"]) for p in parts)
        how = (
            f"All {agents} agents in {len(parts)} programs ({sizes} agents, one after another) on "
            f"{devices}: {each} = {minutes:.1f}"
        )
    until = "".join(
        f" {p['program']} stopped at {p['stopped_at']:,} env steps of {p['total_steps']:,}, "
        "its last evaluation."
        for p in parts
        if "stopped_at" in p
    )
    return (
        f"{how} min of training (compile included), against the report's 18 hours per 3 seeds of one "
        f"variant.{until}"
    )


def markdown_table(rows: list[dict], parts: list[dict]) -> str:
    lines = [
        wall_time_line(parts),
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


def collect(study_dir: str, env: str, stopped: bool = False) -> str:
    """Per-variant CSVs, the five figures, summary.json and summary.md from the study's finished
    programs: the whole study's, or its parts' (each a range of seeds), joined. `stopped`: programs
    that stopped before their end count too, each with the evaluations it logged."""
    program_dirs = programs(study_dir, finished=not stopped)
    if not program_dirs:
        kind = "program" if stopped else "finished program"
        raise StudyError(f"{study_dir} holds no {kind}; train one first")
    loaded = {path: load_config(path) for path in program_dirs}
    configs = dict(sorted(loaded.items(), key=lambda item: item[1].seed))  # the parts in seed order
    program_dirs = list(configs)
    same_study(configs)
    seed_owners(configs)
    config = next(iter(configs.values()))
    kind = KINDS[kind_of(config, program_dirs[0])]
    specs_labels = {spec: label for label, spec in kind.variants(config.buffer_size)}
    paths = split_by_variant(read_rows(program_dirs), os.path.join(study_dir, "variants"), specs_labels)
    labels = list(specs_labels.values())
    specs = list(specs_labels)
    for study, members in kind.figures.items():
        figure = os.path.join(study_dir, f"{env}-{study}")
        curves = [(labels[i], paths[specs[i]]) for i in members]
        plot_curves(curves, [figure + ".png", figure + ".svg"], title=f"{env}: {study.replace('_', ' ')}")
    rows = [curve_summary(labels[i], paths[specs[i]]) for i in range(len(specs))]
    # The base is every kind's first variant; the others against it, evaluation by evaluation.
    against_base = {
        labels[i]: versus_base.against(paths[specs[0]], paths[specs[i]]) for i in range(1, len(specs))
    }
    parts = []
    for path, part_config in configs.items():
        record_path = os.path.join(path, "study.json")
        part = dict(
            program=os.path.basename(path),
            seeds=list(program_seeds(part_config)),
            agents=part_config.num_agents,
            wall_s=round(program_wall_s(path), 1),
        )
        if os.path.exists(record_path):
            with open(record_path) as f:
                record = json.load(f)
            part.update({k: record[k] for k in ("device", "commit", "command") if k in record})
        else:  # a stopped program: its record is written when it completes; its calls say where it ran
            steps = max(int(r["env_steps"]) for r in read_rows([path]))
            part.update(stopped_at=steps, total_steps=make_schedule(part_config).end(part_config.num_envs))
            calls_path = os.path.join(path, CALLS)
            if os.path.exists(calls_path):
                with open(calls_path) as f:
                    calls = json.load(f)
                for key in ("device", "commit"):
                    part[key] = ", ".join(sorted({c[key] for c in calls}))
        parts.append(part)
    wall_s = round(sum(p["wall_s"] for p in parts), 1)
    summary = dict(
        env=env, wall_s=wall_s, rows=rows, against_base=against_base, studies=kind.figures, programs=parts
    )
    if len(parts) == 1:  # one program's record at the top, as the whole study has always been written
        summary.update({k: v for k, v in parts[0].items() if k in ("device", "commit", "command")})
    with open(os.path.join(study_dir, "summary.json"), "w") as f:
        json.dump(summary, f, indent=2)
    table = (
        markdown_table(rows, parts)
        + "\n\n"
        + versus_base.markdown_table(labels[0], paths[specs[0]], against_base)
    )
    commands = "; ".join(f"{p.get('command', '?')}, commit {p.get('commit', '?')}" for p in parts)
    with open(os.path.join(study_dir, "summary.md"), "w") as f:
        f.write(f"{env}, {kind.title} ({commands})\n\n{table}\n")
    return table


def trained_env_steps(program_dir: str) -> int:
    """How far the program has trained: its newest checkpoint's env steps (a call ends with one)."""
    if not os.path.isdir(os.path.join(program_dir, CHECKPOINTS)):
        return 0
    store = CheckpointStore(program_dir, create=False)
    try:
        steps = store.steps()
    finally:
        store.close()
    return steps[-1] if steps else 0


def record_call(program_dir: str, result) -> None:
    """Appends this call to the program's calls.json: where and at which commit it ran, and how far
    it got, so that a program that stops for good still says what trained it."""
    path = os.path.join(program_dir, CALLS)
    calls = []
    if os.path.exists(path):
        with open(path) as f:
            calls = json.load(f)
    calls.append(
        dict(
            device=device_name(),
            host_cpu=host_cpu(),
            commit=commit(),
            command=command_line(SCRIPT),
            env_steps=trained_env_steps(program_dir) or max(result.env_steps, default=0),
            stopped_by=result.stopped_by,
        )
    )
    with open(path + ".tmp", "w") as f:
        json.dump(calls, f, indent=2)
    os.replace(path + ".tmp", path)


def resume_command(args: argparse.Namespace) -> str:
    """The command that continues this program, with the flags that name it."""
    words = [f"python {SCRIPT}", f"--env {args.env}"]
    if args.study != "report":
        words.append(f"--study {args.study}")
    if args.out != KINDS[args.study].out:
        words.append(f"--out {args.out}")
    if (args.first_seed, args.seeds) != (0, SEEDS):
        words.append(f"--first-seed {args.first_seed} --seeds {args.seeds}")
    if args.quick:
        words.append("--quick")
    return " ".join([*words, "--resume"])


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--env", default="halfcheetah")
    parser.add_argument(
        "--study",
        choices=list(KINDS),
        default="report",
        help="report: the report's five studies (8 variants); sampling: uniform, ERE and PER (3)",
    )
    parser.add_argument("--seeds", type=int, default=SEEDS, help="seeds this program trains")
    parser.add_argument(
        "--first-seed",
        type=int,
        default=0,
        help="the first of them: a part of the study, joined to the others' by --collect",
    )
    parser.add_argument("--quick", action="store_true", help="tiny sizes, to check the path on a CPU")
    parser.add_argument("--resume", action="store_true", help="continue the stopped program")
    parser.add_argument("--collect", action="store_true", help="only redraw the figures and table")
    parser.add_argument(
        "--stopped",
        action="store_true",
        help="with --collect: count programs that stopped before their end, at their last evaluation",
    )
    parser.add_argument(
        "--out",
        default=None,
        help="where the task directories go (default: benchmarks/results/report_study, "
        "or sampling_study for --study sampling)",
    )
    parser.add_argument(
        "--stop-after",
        type=float,
        default=None,
        metavar="SECONDS",
        help="stop, checkpoint written, by this many seconds after the start; --resume goes on",
    )
    parser.add_argument(
        "--no-checkpoints",
        action="store_true",
        help="write no checkpoint, not even at the end: for a program trained in one go "
        "(a stop then ends it for good, its evaluations kept)",
    )
    args, overrides = parser.parse_known_args()
    overrides = [a for a in overrides if a != "--"]
    args.out = args.out or KINDS[args.study].out
    stop_by = cli.stop_by(args.stop_after, STARTED)
    if args.seeds < 1 or args.first_seed < 0:
        fail(
            f"--seeds {args.seeds} --first-seed {args.first_seed}: "
            "train at least one seed, from seed 0 or above"
        )
    study_dir = os.path.join(args.out, args.env)
    if args.collect:
        try:
            print(collect(study_dir, args.env, stopped=args.stopped))
        except (ConfigError, StudyError) as e:
            fail(str(e))
        return
    if args.stopped:
        fail("--stopped goes with --collect: it draws programs that stopped before their end")
    if args.no_checkpoints and args.resume:
        fail("--no-checkpoints goes with a new program; drop it to --resume one from its checkpoint")
    program_dir = os.path.join(study_dir, program_name(args.first_seed, args.seeds))
    try:
        config = study_config(
            args.env, args.seeds, args.quick, overrides, program_dir, args.first_seed, args.study
        )
        if not args.resume:
            validate(config)
            others = {path: load_config(path) for path in programs(study_dir, finished=False)}
            owners = seed_owners({path: c for path, c in others.items() if path != program_dir})
            taken = [seed for seed in program_seeds(config) if seed in owners]
            if taken:
                raise StudyError(
                    f"seed {taken[0]} is already trained by {owners[taken[0]]}; "
                    "choose --first-seed and --seeds that no other program of the study trains"
                )
    except (ConfigError, StudyError) as e:
        fail(str(e))

    compile_cache.enable()
    console = Console(stderr=True)
    try:
        if args.resume:
            if os.path.exists(os.path.join(program_dir, "study.json")):
                fail(f"--resume: {program_dir} is complete; --collect redraws its figures and table")
            if not os.path.isdir(os.path.join(program_dir, CHECKPOINTS)):
                fail(f"--resume: {program_dir} holds no stopped program; start one without --resume")
            result = run.resume(program_dir, console=console, stop_by=stop_by)
        else:
            if os.path.exists(program_dir):
                fail(f"{program_dir} exists; pass --resume to continue it, or move it away to start again")
            result = run.start(config, console=console, stop_by=stop_by, checkpoints=not args.no_checkpoints)
    except ConfigError as e:
        fail(str(e))
    except run.DivergedError as e:  # one agent's divergence stops the whole program
        fail(str(e))
    record_call(program_dir, result)
    if result.stopped_by and args.no_checkpoints:
        fail(
            f"the program stopped ({result.stopped_by}) with no checkpoint to continue from; "
            f"--collect --stopped draws it as far as it got"
        )
    if result.stopped_by:
        print(
            f"the program stopped ({result.stopped_by}); continue it with: {resume_command(args)}",
            file=sys.stderr,
        )
        sys.exit(3)
    shutil.rmtree(os.path.join(program_dir, CHECKPOINTS), ignore_errors=True)  # large; not a result
    command = command_line(SCRIPT).replace(" --resume", "")
    record = dict(
        device=device_name(),
        host_cpu=host_cpu(),
        commit=commit(),
        command=command,
        seeds=args.seeds,
        quick=args.quick,
    )
    with open(os.path.join(program_dir, "study.json"), "w") as f:
        json.dump(record, f, indent=2)
    try:
        print(collect(study_dir, args.env))
    except (ConfigError, StudyError) as e:
        fail(f"{program_dir} is complete, but the study cannot be drawn: {e}")


if __name__ == "__main__":
    main()
