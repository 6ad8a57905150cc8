"""The report's analyses (its sections 4 and 5), rerun with this library.

    python benchmarks/studies/ablations.py --study hidden_size --env ant
    python benchmarks/studies/ablations.py --study buffer_size --env halfcheetah --steps 1000000 --seeds 3
    python benchmarks/studies/ablations.py --study optimizer --env pendulum --steps 3000 --seeds 2  # CPU

Studies and their variants (the report's, plus the buffer sampling it points to):
  hidden_size   64, 128, 256 units in both hidden layers
  buffer_size   1e4, 1e5, 1e6 transitions
  optimizer     Adam, AMSGrad
  activation    ReLU, SELU (with the SNN paper's LeCun-normal initialisation)
  time_feature  off, on, on with time-outs stored as terminations (Pardo et al.'s time-aware agent)
  sampling      uniform, emphasise recent experience (ERE), prioritised experience replay (PER)
  precision     the networks' matmuls in full float32 or TF32 (--matmul-precision; not the report's:
                TF32 makes the update faster on recent NVIDIA GPUs, and this asks what it costs learning)

Every variant starts from `--base` (default `report`: the report's own algorithm and schedule, one
env and one update per step; `classic` is today's twin-Q SAC at the same schedule) with the study's
field changed; flags after `--` override further fields as in train.py (one for a field that a
chosen variant sets, such as SELU's --init, or that the runner sets, such as --total-steps, is
refused: it would be replaced). The seeds of a variant train together in one compiled program
(vmap). The buffer and optimizer studies' variants share one program too, unless `--separate`
(train.py's --buffer-sizes: every agent's arrays take the largest capacity, each ring wraps at its
own; --optimizers: Adam or AMSGrad by a flag in each agent's optimizer state); the other studies
change the networks' shapes or functions, so their variants run one after another (or N at once,
`--jobs`). Writes, under benchmarks/results/ablations/<env>-<study>/: one run directory per
variant (config.json, progress.csv with a row per evaluation and seed, variant.json with its label,
wall time, device, commit and the call's setting), the figure in the report's form
(<env>-<study>.png/.svg: mean over seeds, min-max band), and summary.json plus a markdown table of
final returns and wall times. Prints the table last.

A study can be split over several jobs (a GPU job of limited length, say):
    python benchmarks/studies/ablations.py --study hidden_size --env ant --variants 0 1 --jobs 2
    python benchmarks/studies/ablations.py --study hidden_size --env ant --variants 2
Each call trains only the variants it names (never one whose directory exists) and redraws the figure
and table from every finished variant of the study; `--collect` only redraws (a variant directory
copied in from another study, with "copied_from" added to its variant.json, is named so in the
summary). `--jobs N` trains N variants at once, each in a process of its own: their compiles
overlap on the host's cores, and on a GPU each process may take 0.9/N of its memory
(XLA_PYTHON_CLIENT_MEM_FRACTION, unless set).
"""

from __future__ import annotations

import argparse
import concurrent.futures
import csv
import dataclasses
import json
import multiprocessing
import os
import shutil
import sys
import time

import numpy as np
from rich.console import Console

from benchmarks.common import RESULTS, commit, device_name
from sac_jax import presets, run
from sac_jax.cli import fail, train_config, whole_number
from sac_jax.config import TrainConfig, to_dict
from sac_jax.run import compile_cache
from sac_jax.run.plotting import plot_curves, read_curve
from sac_jax.validation import ConfigError, validate

VARIANT_FILE = "variant.json"  # written last in a variant's directory: the variant finished
# Studies whose variants differ only in a field that one program can vary per agent.
SHARED_PROGRAM = ("buffer_size", "optimizer")

# study -> [(label, {field: value} on TrainConfig, {field: value} on SACConfig)]
STUDIES: dict[str, list[tuple[str, dict, dict]]] = {
    "hidden_size": [(f"SAC-{h}", {}, dict(hidden_sizes=(h, h))) for h in (256, 128, 64)],
    "buffer_size": [(f"buffer {n:.0e}", dict(buffer_size=n), {}) for n in (1_000_000, 100_000, 10_000)],
    "optimizer": [("Adam", {}, dict(optimizer="adam")), ("AMSGrad", {}, dict(optimizer="amsgrad"))],
    "activation": [
        ("ReLU", {}, dict(activation="relu")),
        ("SELU (LeCun-normal init)", {}, dict(activation="selu", init="flax")),
    ],
    "time_feature": [
        ("no time feature", dict(time_feature=False), {}),
        ("time feature", dict(time_feature=True), {}),
        ("time feature, time-out terminal", dict(time_feature=True, timeout_terminal=True), {}),
    ],
    "sampling": [
        ("uniform", dict(replay_sampling="uniform"), {}),
        ("ERE", dict(replay_sampling="ere"), {}),
        ("PER", dict(replay_sampling="per"), {}),
    ],
    "precision": [
        ("float32 matmuls", {}, dict(matmul_precision="highest")),
        ("TF32 matmuls", {}, dict(matmul_precision="tensorfloat32")),
    ],
}


def variant_config(base: TrainConfig, train_fields: dict, sac_fields: dict, **overrides) -> TrainConfig:
    config = dataclasses.replace(base, **train_fields, **overrides)
    return dataclasses.replace(config, sac=dataclasses.replace(config.sac, **sac_fields))


# The fields the runner sets on every variant itself, and the runner's flag for each, where it has one.
RUNNER_FLAGS = {
    "total_steps": "--steps",
    "num_seeds": "--seeds",
    "eval_every": "--eval-every",
    "output_dir": "--out",
}


def _field_names(config: TrainConfig) -> set[str]:
    return {f.name for f in dataclasses.fields(config)} | {f.name for f in dataclasses.fields(config.sac)}


def passed_fields(flags: list[str], config: TrainConfig) -> list[str]:
    """The config fields that flags after `--` name (`--num-envs 16`, `--init=flax`, `--no-fused-eval`),
    in their order; a value's own tokens are skipped since they are no field's flag."""
    known, names = _field_names(config), []
    for flag in flags:
        if not flag.startswith("--"):
            continue
        name = flag[2:].split("=", 1)[0].replace("-", "_")
        if name not in known and name.startswith("no_"):
            name = name[3:]
        if name in known and name not in names:
            names.append(name)
    return names


def replaced_override(
    flags: list[str], given: TrainConfig, study: str, variants: list[tuple[str, dict, dict]], runner_fields
) -> str | None:
    """Why a flag after `--` would not take effect, or None. A variant's own fields and the runner's
    (the names in `runner_fields`) are set after the flags, so a flag for one of them would be
    silently replaced: the runner refuses it instead. `given` is the base with the flags applied."""
    for name in passed_fields(flags, given):
        flag = "--" + name.replace("_", "-")
        if name in runner_fields:
            fix = (
                f"pass the runner's {RUNNER_FLAGS[name]} instead"
                if name in RUNNER_FLAGS
                else "leave the flag out"
            )
            return f"-- {flag}: the runner sets {name} on every variant itself; {fix}"
        value = getattr(given.sac if hasattr(given.sac, name) else given, name)
        for label, train_fields, sac_fields in variants:
            fields = {**train_fields, **sac_fields}
            if name in fields and fields[name] != value:
                return (
                    f"-- {flag} {value}: the {study} study's variant {label!r} sets {name} to "
                    f"{fields[name]!r}, which would replace it; leave the flag out, leave the variant "
                    "out (--variants), or train that configuration with train.py"
                )
    return None


def curve_summary(label: str, progress_csv: str) -> dict:
    """Final (mean, min, max over seeds) and best mean return of one variant's progress rows."""
    steps, returns = read_curve(progress_csv)  # returns (seeds, evals)
    final = returns[:, -1]
    return dict(
        label=label,
        env_steps=int(steps[-1]),
        final_mean=float(final.mean()),
        final_min=float(final.min()),
        final_max=float(final.max()),
        best_mean=float(returns.mean(axis=0).max()),
        seeds=int(returns.shape[0]),
    )


def summarise(label: str, run_dir: str, wall_s: float) -> dict:
    return dict(curve_summary(label, os.path.join(run_dir, "progress.csv")), wall_s=round(wall_s, 1))


def markdown_table(rows: list[dict]) -> str:
    lines = [
        "| variant | env steps | final return mean (min, max) | best mean | seeds | wall time |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['label']} | {r['env_steps']:,} | {r['final_mean']:,.0f} ({r['final_min']:,.0f}, "
            f"{r['final_max']:,.0f}) | {r['best_mean']:,.0f} | {r['seeds']} | {r['wall_s'] / 60:.1f} min |"
        )
    return "\n".join(lines)


class VariantStopped(Exception):
    """A signal stopped the variant's run: it is not a result, and no variant.json is written."""


def _train(config: TrainConfig, label: str, log_path: str | None) -> float:
    """Trains config into config.output_dir, drops its checkpoints (large, not a result) and
    returns the wall time; raises VariantStopped if a signal stopped it."""
    compile_cache.enable()
    log = open(log_path, "w") if log_path else None
    console = Console(file=log, width=100) if log else Console(stderr=True)
    started = time.perf_counter()
    try:
        result = run.start(config, console=console)
    finally:
        if log:
            log.close()
    wall_s = time.perf_counter() - started
    if result.stopped_by:
        raise VariantStopped(
            f"variant {label!r} stopped ({result.stopped_by}) before its last step; {config.output_dir} is "
            "kept unfinished: move it away and train the variant again"
        )
    shutil.rmtree(os.path.join(config.output_dir, "checkpoints"), ignore_errors=True)
    return wall_s


def _finish(run_dir: str, label: str, wall_s: float, setting: dict) -> dict:
    """Writes the variant's variant.json (label, wall time, device, commit and `setting`: how the
    study was called) and returns its table row."""
    record = dict(label=label, wall_s=round(wall_s, 1), device=device_name(), commit=commit(), **setting)
    with open(os.path.join(run_dir, VARIANT_FILE), "w") as f:
        json.dump(record, f, indent=2)
    return summarise(label, run_dir, wall_s)


def train_variant(config: TrainConfig, label: str, setting: dict, log_path: str | None = None) -> dict:
    """Trains one variant into config.output_dir and writes its variant.json; returns its table
    row. With `log_path` the run's console goes to that file (a variant trained in a process of
    its own)."""
    return _finish(config.output_dir, label, _train(config, label, log_path), setting)


def shared_config(study: str, configs: list[TrainConfig], run_dir: str) -> TrainConfig:
    """One run of the variants `configs` of `study` (a SHARED_PROGRAM one), into `run_dir`."""
    if study == "buffer_size":
        sizes = tuple(c.buffer_size for c in configs)
        return dataclasses.replace(configs[0], buffer_size=max(sizes), buffer_sizes=sizes, output_dir=run_dir)
    names = tuple(c.sac.optimizer for c in configs)
    return dataclasses.replace(configs[0], optimizers=names, output_dir=run_dir)


def train_together(shared: TrainConfig, variants: list[tuple[str, TrainConfig]], setting: dict) -> list[dict]:
    """Trains the variants in their one program `shared` (made by `shared_config`, so in their
    order), then splits its run into a directory per variant as a run of its own writes it
    (config.json, progress.csv without the column naming the variant, system.csv) and removes the
    shared run's directory."""
    labels = [label for label, _ in variants]
    wall_s = _train(shared, " + ".join(labels), None)
    with open(os.path.join(shared.output_dir, "progress.csv"), newline="") as f:
        rows = list(csv.DictReader(f))
    column, values = shared.variants
    results = []
    for (label, config), value in zip(variants, values, strict=True):
        run_dir = config.output_dir
        os.makedirs(run_dir)
        with open(os.path.join(run_dir, "config.json"), "w") as f:
            json.dump(to_dict(config), f, indent=2)
        with open(os.path.join(run_dir, "progress.csv"), "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=[n for n in rows[0] if n != column], extrasaction="ignore")
            writer.writeheader()
            writer.writerows(r for r in rows if r[column] == str(value))
        shutil.copy(os.path.join(shared.output_dir, "system.csv"), run_dir)
        results.append(_finish(run_dir, label, wall_s, dict(setting, shared_program=labels)))
    shutil.rmtree(shared.output_dir)
    return results


def _train_in_child(config: TrainConfig, label: str, setting: dict, log_path: str) -> dict:
    # Read when the child's backend starts, i.e. after this: N processes share the GPU's memory.
    os.environ.setdefault("XLA_PYTHON_CLIENT_MEM_FRACTION", f"{0.9 / setting['jobs']:.3f}")
    return train_variant(config, label, setting, log_path)


def describe(setting: dict) -> str:
    overrides = f" {' '.join(setting['overrides'])}" if setting["overrides"] else ""
    return (
        f"base `{setting['base']}{overrides}`, {setting['seeds']} seeds, {setting['steps']:,} env steps each"
    )


def collect(study_dir: str, study: str, env: str) -> list[dict]:
    """Redraws the study's figure, summary.json and summary.md from its finished variants."""
    rows, curves, records, missing = [], [], [], []
    for index, (label, _, _) in enumerate(STUDIES[study]):
        run_dir = os.path.join(study_dir, f"variant{index}")
        try:
            with open(os.path.join(run_dir, VARIANT_FILE)) as f:
                record = json.load(f)
        except FileNotFoundError:
            missing.append(label)
            continue
        rows.append(dict(summarise(label, run_dir, record["wall_s"]), device=record["device"]))
        records.append(record)
        curves.append((label, os.path.join(run_dir, "progress.csv")))
    if not rows:
        return rows
    figure = os.path.join(study_dir, f"{env}-{study}")
    plot_curves(curves, [figure + ".png", figure + ".svg"], title=f"{env}: {study.replace('_', ' ')}")
    settings = sorted({describe(r) for r in records})
    devices = ", ".join(sorted({r["device"] for r in records}))
    summary = dict(study=study, env=env, device=devices, settings=settings, rows=rows, not_run=missing)
    with open(os.path.join(study_dir, "summary.json"), "w") as f:
        json.dump(summary, f, indent=2)
    notes = []
    if len(settings) > 1:
        notes.append(f"The variants were trained at different settings: {'; '.join(settings)}.")
    for r in records:
        if r["jobs"] > 1:
            notes.append(f"{r['label']}: trained beside other variants ({r['jobs']} processes at once).")
        if r.get("copied_from"):
            notes.append(f"{r['label']}: not trained for this study; the run of {r['copied_from']}.")
        if r.get("shared_program"):
            notes.append(
                f"{r['label']}: trained in one program with {', '.join(r['shared_program'])}; "
                "its wall time is the program's."
            )
    if missing:
        notes.append(f"Not run yet: {', '.join(missing)}.")
    with open(os.path.join(study_dir, "summary.md"), "w") as f:
        f.write(f"{env}, {study}: {settings[0]}, on {devices}\n\n{markdown_table(rows)}\n")
        f.write("".join(f"\n{n}" for n in notes) + ("\n" if notes else ""))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--study", required=True, choices=sorted(STUDIES))
    parser.add_argument("--env", default="ant")
    parser.add_argument("--base", default="report", help="setting preset the variants start from")
    parser.add_argument("--steps", type=whole_number, default=1_000_000, help="env steps per seed")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--eval-every", type=whole_number, default=None, help="default: the base preset's")
    parser.add_argument(
        "--variants", type=int, nargs="+", default=None, help="indices to train (default: all)"
    )
    parser.add_argument("--jobs", type=int, default=1, help="variants trained at once, one process each")
    parser.add_argument(
        "--separate",
        action="store_true",
        help="train the buffer and optimizer studies' variants one program each, not in one shared program",
    )
    parser.add_argument("--collect", action="store_true", help="only redraw the figure and table")
    parser.add_argument("--out", default=os.path.join(RESULTS, "ablations"))
    args, extra = parser.parse_known_args()
    extra = [a for a in extra if a != "--"]
    variants = STUDIES[args.study]
    indices = list(range(len(variants))) if args.variants is None else args.variants
    bad = [i for i in indices if not 0 <= i < len(variants)]
    if bad or len(set(indices)) != len(indices):
        fail(f"--variants {' '.join(map(str, indices))}: pick distinct indices in 0..{len(variants) - 1}")
    if args.jobs < 1:
        fail(f"--jobs must be at least 1, got {args.jobs}")
    study_dir = os.path.join(args.out, f"{args.env}-{args.study}")
    if args.collect:
        rows = collect(study_dir, args.study, args.env)
        if not rows:
            fail(f"{study_dir} holds no finished variant; train one first")
        print(markdown_table(rows))
        return

    try:
        base = presets.named(args.base, args.env)
    except ConfigError as e:
        fail(f"--base {e}")
    if extra:
        base = train_config(extra, base, "python benchmarks/studies/ablations.py")
    common = dict(
        total_steps=args.steps,
        num_seeds=args.seeds,
        checkpoint_every=2**31 - 1,
        keep_checkpoints=1,
        learning_starts=min(base.learning_starts, args.steps),
        **({"eval_every": args.eval_every} if args.eval_every else {}),
    )
    # learning_starts is only capped at the run's length, so a flag for it still counts.
    runner_fields = {*common, "output_dir"} - {"learning_starts"}
    problem = replaced_override(extra, base, args.study, [variants[i] for i in indices], runner_fields)
    if problem:
        fail(problem)
    taken = [i for i in indices if os.path.exists(os.path.join(study_dir, f"variant{i}"))]
    if taken:
        fail(
            f"{study_dir}: variant(s) {' '.join(map(str, taken))} exist; "
            "leave them out of --variants, move them away, or pass --out"
        )
    configs = {}
    for i in indices:
        label, train_fields, sac_fields = variants[i]
        run_dir = os.path.join(study_dir, f"variant{i}")
        configs[i] = (label, variant_config(base, train_fields, sac_fields, output_dir=run_dir, **common))
    together = args.study in SHARED_PROGRAM and len(indices) > 1 and not args.separate
    shared = None
    if together:
        shared_dir = os.path.join(study_dir, "variants-" + "-".join(map(str, indices)))
        if os.path.exists(shared_dir):
            fail(
                f"{shared_dir} holds an unfinished run of these variants in one program; "
                "move it away to train them again"
            )
        shared = shared_config(args.study, [c for _, c in configs.values()], shared_dir)
    try:
        for _, config in configs.values():
            validate(config)
        if shared:
            validate(shared)
    except ConfigError as e:
        fail(str(e))
    os.makedirs(study_dir, exist_ok=True)

    jobs = 1 if together else min(args.jobs, len(indices))
    setting = dict(base=args.base, overrides=extra, seeds=args.seeds, steps=args.steps, jobs=jobs)
    started, failed = time.perf_counter(), []
    if together:
        if args.jobs > 1:
            print(
                f"--jobs: the {args.study} study's variants share one program; training them in it",
                flush=True,
            )
        try:
            for row in train_together(shared, list(configs.values()), setting):
                print(json.dumps(row), flush=True)
        except ConfigError as e:
            fail(str(e))
        except (run.DivergedError, VariantStopped) as e:
            failed.extend(label for label, _ in configs.values())
            print(f"error: {e}", file=sys.stderr)
            if isinstance(e, run.DivergedError):  # one agent's divergence stops the whole program
                print(
                    "the variants shared one program, so all of them stopped; train them with "
                    "--separate to let the others finish",
                    file=sys.stderr,
                )
    elif jobs == 1:
        for label, config in configs.values():
            try:
                print(json.dumps(train_variant(config, label, setting)), flush=True)
            except ConfigError as e:  # e.g. more than fits in memory: the same for every variant
                fail(str(e))
            except run.DivergedError as e:
                failed.append(label)
                print(f"error: variant {label!r}: {e}", file=sys.stderr)
            except VariantStopped as e:
                failed.append(label)
                print(f"error: {e}", file=sys.stderr)
                break
    else:
        # Each process its own: shapes and functions differ, so the variants cannot share a program.
        # Ctrl-C reaches the children too: each checkpoints and stops, and is reported below.
        spawn = multiprocessing.get_context("spawn")
        with concurrent.futures.ProcessPoolExecutor(jobs, mp_context=spawn) as pool:
            futures = {}
            for i, (label, config) in configs.items():
                log_path = os.path.join(study_dir, f"variant{i}.log")
                future = pool.submit(_train_in_child, config, label, setting, log_path)
                futures[future] = (label, log_path)
            pending = set(futures)
            while pending:
                try:
                    done, pending = concurrent.futures.wait(pending, return_when="FIRST_COMPLETED")
                except KeyboardInterrupt:
                    continue  # wait for the children to stop
                for future in done:
                    label, log_path = futures[future]
                    try:
                        print(json.dumps(future.result()), flush=True)
                    except Exception as e:  # the others go on; this one's log says what happened
                        failed.append(label)
                        print(
                            f"error: variant {label!r}: {type(e).__name__}: {e}; see {log_path}",
                            file=sys.stderr,
                        )
    elapsed = time.perf_counter() - started

    rows = collect(study_dir, args.study, args.env)
    if not rows:
        sys.exit(1)
    ranking = sorted(rows, key=lambda r: -r["final_mean"])
    trained = f"{len(indices) - len(failed)} of {len(indices)} variant(s) trained in {elapsed / 60:.1f} min"
    print(f"\n{args.env}, {args.study}: {describe(setting)}; {trained} ({jobs} at once)")
    print(markdown_table(rows))
    print(f"best final mean: {ranking[0]['label']} ({np.round(ranking[0]['final_mean'], 1)})")
    print(f"written to {study_dir}")
    if failed:
        sys.exit(f"{len(failed)} variant(s) failed: {', '.join(failed)}")


if __name__ == "__main__":
    main()
