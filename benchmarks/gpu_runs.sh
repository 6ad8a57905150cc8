#!/usr/bin/env bash
# The GPU measurements that benchmarks/NOTES.md ("GPU runs still to make") lists, as stages that each
# run under a time limit of their own, so that a job of a few minutes makes as many as fit and keeps
# what each finished. Every benchmark script writes its own rows under benchmarks/results/ as before;
# the logs, the soak's run directory and a table of the stages go to $LOG_DIR.
#
#   benchmarks/gpu_runs.sh soak levers              # issue 4's soak, then the update's levers
#   SOAK_S=600 benchmarks/gpu_runs.sh soak          # a longer soak
#   benchmarks/gpu_runs.sh soak serial              # the soak, then the set-up time compiling ahead saves
#   LEVERS_VARIANTS="baseline tf32" benchmarks/gpu_runs.sh levers
#   LEVERS_SHAPES=256x1 benchmarks/gpu_runs.sh levers   # batch 256 only: about 30 s a variant on an H200
#   benchmarks/gpu_runs.sh ckpt soak                # where checkpoints' host memory goes, then the soak
#   FAST_UPDATES="8 32" benchmarks/gpu_runs.sh fast  # the fast preset's time to 5,000 on the Ant
#   benchmarks/gpu_runs.sh --quick ckpt soak floor levers profile envs   # tiny sizes: checks the script on a CPU
#
# Stages: ckpt (checkpoint_memory.py: host memory over ten checkpoint saves of a soak-sized carry;
# CKPT_VARIANTS picks variants), soak (train.py on Brax's Ant at 4,096 envs, stopped with SIGINT after $SOAK_S seconds, which
# ends the chunk and writes a checkpoint, then benchmarks/memory/soak_memory.py on it), serial (the soak's
# settings to the end of the first chunk with SAC_JAX_COMPILE_AHEAD=0 and no compile cache; prints its
# time to that chunk's row next to the soak's, when the soak ran in the same job), floor
# (update_floor.py), levers (update_levers.py), profile (profile_update.py), envs (env_throughput.py),
# fast (time_to_return.py: the fast preset on the project Ant, 3 seeds, one process per value of
# FAST_UPDATES updates per batched step, all sharing the card at once; each stops at FAST_S seconds).
# Limits in seconds: CKPT_S (120), SOAK_S (330), SERIAL_S (240), FLOOR_S (150), LEVERS_S (300),
# PROFILE_S (150), ENVS_S (400), FAST_S (480, plus 90 for the last evaluations).
# RESULTS_DIR, when set, replaces benchmarks/results/ as where the scripts write their rows.
set -uo pipefail
cd "$(dirname "$0")/.."

quick=0
if [ "${1:-}" = "--quick" ]; then
  quick=1
  shift
fi
stages=(ckpt soak serial floor levers profile envs fast)
if [ $# -eq 0 ]; then
  echo "error: no stage given; name one or more of: ${stages[*]}" >&2
  exit 2
fi
for stage in "$@"; do
  if [[ ! " ${stages[*]} " =~ " $stage " ]]; then
    echo "error: unknown stage '$stage'; the stages are: ${stages[*]}" >&2
    exit 2
  fi
done

LOG_DIR=${LOG_DIR:-runs/gpu-runs-$(date -u +%Y%m%dT%H%M%S)}
if [ -e "$LOG_DIR/stages.md" ]; then
  echo "error: $LOG_DIR already holds a job's logs; set LOG_DIR to a new directory" >&2
  exit 2
fi
mkdir -p "$LOG_DIR" || exit 2
export JAX_DEFAULT_MATMUL_PRECISION=${JAX_DEFAULT_MATMUL_PRECISION:-highest}
python=${PYTHON:-python3}
out_flags=()
[ -n "${RESULTS_DIR:-}" ] && out_flags=(--out "$RESULTS_DIR")
# The update benchmarks' flags; env_throughput.py has no --quick and takes its sizes in envs() instead.
script_flags=("${out_flags[@]}")
[ "$quick" -eq 1 ] && script_flags+=(--quick)

{
  nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv 2>/dev/null || echo "no nvidia-smi"
  git rev-parse --short HEAD 2>/dev/null
  "$python" -c "import jax; print('jax', jax.__version__, jax.devices())"
} > "$LOG_DIR/machine.txt" 2>&1
cat "$LOG_DIR/machine.txt"

# One limited stage: its name, its limit, then the command; stdout and stderr go to its log.
limited() {
  local name=$1 limit=$2
  shift 2
  timeout -k 30 "$limit" "$@" > "$LOG_DIR/$name.log" 2>&1
}

# The soak's settings but its length: sets the array `sizes`. The full run is 20M env steps of
# Brax's Ant at 4,096 envs; --quick is the pendulum at 16 envs.
soak_sizes() {
  if [ "$quick" -eq 1 ]; then
    sizes=(--env inverted_pendulum --num-envs 16 --batch-size 64 --eval-every 800
           --checkpoint-every 1600 --buffer-size 10000 --learning-starts 400 --start-steps 400)
  else
    # A checkpoint after every chunk (its 999,424 env steps round 500,000 up to one chunk), so the
    # first row, after the first chunk, already holds what the first checkpoint allocates, and the
    # 20M env steps write about 20 checkpoints. At a2aa9bf (H200) checkpoints every third chunk added
    # 1,187 MB of host memory once, at the first, and 109 MB over the next five.
    sizes=(--env brax-ant --num-envs 4096 --updates-per-step 2 --batch-size 1024
           --eval-every 1000000 --checkpoint-every 500000 --buffer-size 2000000
           --learning-starts 100000 --start-steps 100000)
  fi
}

# The wall time of a run's second row, the first after the first training chunk: the set-up, the
# warm-up, the first evaluation and the first chunk with their compiles.
first_chunk_row_s() {
  local seconds
  seconds=$(awk -F, 'NR > 1 && $1 != first { if (first == "") first = $1; else { print $2; exit } }' \
    "$1/progress.csv" 2>/dev/null)
  echo "${seconds:-none: no such row in $1}"
}

soak() {
  local run=$LOG_DIR/soak sizes total=20000000
  soak_sizes
  [ "$quick" -eq 1 ] && total=4000
  # SIGINT, not a kill: train.py ends the chunk, writes a checkpoint and exits 0. --preserve-status
  # passes on that exit status rather than timeout's 124 for "the limit was reached". --foreground
  # signals train.py alone: without it timeout signals the whole process group, and a ptxas that
  # XLA runs for a compile under way dies with it (train.py then checkpoints the chunk before).
  timeout --foreground --preserve-status -s INT -k 120 "${SOAK_S:-330}" "$python" train.py "${sizes[@]}" \
    --total-steps "$total" --no-fused-eval --output-dir "$run" > "$LOG_DIR/soak.log" 2>&1
  local rc=$?
  "$python" benchmarks/memory/soak_memory.py "$run" > "$LOG_DIR/soak_memory.md" 2>&1 || rc=1
  return "$rc"
}

# The soak's settings to the end of the first chunk, with that chunk compiled after the warm-up
# instead of beside it (SAC_JAX_COMPILE_AHEAD=0) and no compile cache: after the soak in one job,
# the set-up time that compiling ahead saves, on one card. The soak's figure is a fresh compile only
# where the compile cache held nothing of it (a fresh machine, or SAC_JAX_CACHE_DIR=off for both).
serial() {
  local run=$LOG_DIR/serial sizes total=1099424 rc
  soak_sizes
  [ "$quick" -eq 1 ] && total=1200
  SAC_JAX_COMPILE_AHEAD=0 SAC_JAX_CACHE_DIR=off timeout --foreground --preserve-status -s INT -k 120 \
    "${SERIAL_S:-240}" "$python" train.py "${sizes[@]}" --total-steps "$total" --no-fused-eval \
    --output-dir "$run" > "$LOG_DIR/serial.log" 2>&1
  rc=$?
  {
    echo "seconds to the first row after the first chunk:"
    echo "  compiled ahead (the soak):  $(first_chunk_row_s "$LOG_DIR/soak")"
    echo "  compiled after the warm-up: $(first_chunk_row_s "$run")"
  } > "$LOG_DIR/setup_time.md"  # printed once, after the stages
  return "$rc"
}

ckpt() {
  local variants=()
  [ -n "${CKPT_VARIANTS:-}" ] && read -r -a variants <<< "--variants $CKPT_VARIANTS"
  limited ckpt "${CKPT_S:-120}" "$python" benchmarks/memory/checkpoint_memory.py "${script_flags[@]}" "${variants[@]}"
}

floor() {
  limited floor "${FLOOR_S:-150}" "$python" benchmarks/perf/update_floor.py "${script_flags[@]}" \
    --hlo "$LOG_DIR/update.hlo.txt.gz"
}

levers() {
  local variants=()
  [ -n "${LEVERS_VARIANTS:-}" ] && read -r -a variants <<< "--variants $LEVERS_VARIANTS"
  local shapes=()
  [ -n "${LEVERS_SHAPES:-}" ] && read -r -a shapes <<< "--shapes $LEVERS_SHAPES"
  limited levers "${LEVERS_S:-300}" "$python" benchmarks/perf/update_levers.py "${script_flags[@]}" "${variants[@]}" \
    "${shapes[@]}"
}

profile() {
  limited profile "${PROFILE_S:-150}" "$python" benchmarks/perf/profile_update.py "${script_flags[@]}" --top 30
}

envs() {
  local sizes=(--steps 20 --compile-threads 6)
  [ "$quick" -eq 1 ] && sizes=(--steps 5 --tasks inverted_pendulum --batches 8)
  limited envs "${ENVS_S:-400}" "$python" benchmarks/perf/env_throughput.py "${sizes[@]}" "${out_flags[@]}"
}

fast() {
  local updates sizes pids=() rc=0 out=()
  [ -n "${RESULTS_DIR:-}" ] && out=(--out "$RESULTS_DIR/time_to_return")
  read -r -a updates <<< "${FAST_UPDATES:-8 32}"
  if [ "$quick" -eq 1 ]; then
    sizes=(--env pendulum --preset pendulum --target -300 --seeds 1 --budget-s 60 -- --total-steps 1000
           --eval-every 500 --start-steps 200 --learning-starts 200 --eval-episodes 1)
  else
    sizes=(--env ant --preset fast --target 5000 --seeds 3 --budget-s "${FAST_S:-480}" --)
  fi
  # Sharing one card: each process may take its share of the GPU's memory, not JAX's default 75%.
  local fraction
  fraction=$(awk -v n="${#updates[@]}" 'BEGIN { printf "%.2f", 0.9 / n }')
  for u in "${updates[@]}"; do
    XLA_PYTHON_CLIENT_MEM_FRACTION=$fraction timeout -k 30 $(( ${FAST_S:-480} + 90 )) \
      "$python" benchmarks/perf/time_to_return.py "${out[@]}" "${sizes[@]}" --updates-per-step "$u" \
      > "$LOG_DIR/fast-u$u.log" 2>&1 &
    pids+=($!)
  done
  for pid in "${pids[@]}"; do wait "$pid" || rc=1; done
  for u in "${updates[@]}"; do
    echo "== $u updates per batched step"
    tail -n 8 "$LOG_DIR/fast-u$u.log"
  done > "$LOG_DIR/fast.log"
  return "$rc"
}

table="| stage | exit | seconds | log |"$'\n'"|---|---|---|---|"$'\n'
failed=0
for stage in "$@"; do
  start=$(date +%s)
  "$stage"
  rc=$?
  [ "$rc" -ne 0 ] && failed=1
  table+="| $stage | $rc | $(( $(date +%s) - start )) | $LOG_DIR/$stage.log |"$'\n'
  printf '%s' "$table" > "$LOG_DIR/stages.md"
  echo "== $stage (exit $rc); the end of its log:"
  tail -n 15 "$LOG_DIR/$stage.log"
done
[ -e "$LOG_DIR/soak_memory.md" ] && { echo "== soak memory"; cat "$LOG_DIR/soak_memory.md"; }
[ -e "$LOG_DIR/setup_time.md" ] && { echo "== set-up"; cat "$LOG_DIR/setup_time.md"; }
echo "== stages"
printf '%s' "$table"
exit "$failed"
