#!/usr/bin/env bash
# A long benchmark as a process that outlives the command that starts it: it runs in a process
# session of its own (setsid), so a machine that ends each command's processes keeps it, and later
# commands on the same machine only wait on it and collect what it wrote.
#
#   benchmarks/background.sh start NAME CMD [ARG...]     start CMD; prints the host's CPU and its pid
#   benchmarks/background.sh start NAME --after FIRST CMD [ARG...]
#                                                         start CMD once the process FIRST has ended
#                                                         (whatever its status), queued at once
#   benchmarks/background.sh wait NAME SECONDS [PATH...]  wait up to SECONDS for it to end, print the
#                                                         end of its log, pack PATHs into $OUT/NAME.tgz
#   benchmarks/background.sh stop NAME                    SIGINT to every process it started: a
#                                                         training run ends its chunk and writes out
#
# Queue a second benchmark with --after rather than chaining both in one `bash -c` under a
# `timeout`: a limit set for one card cuts the first short on a slower one, and the second never
# shares the card with the first.
#
# Its log, pid and exit status are $BG_DIR/NAME.{log,pid,rc} (BG_DIR defaults to /tmp). `wait` exits
# 0 once the process has ended with status 0, 3 while it still runs, and the process's own status
# if it failed; it packs the PATHs every time (checkpoints and TensorBoard files left out), so a
# process cut off later still leaves what it had written. For example, on a GPU machine:
#
#   benchmarks/background.sh start rs python benchmarks/studies/report_study.py --env ant \
#       --first-seed 1 --seeds 2 --out /tmp/rs --no-checkpoints
#   benchmarks/background.sh wait rs 570 /tmp/rs/ant            # again, until it exits 0
set -uo pipefail

usage() {
  echo "usage: $0 start NAME [--after FIRST] CMD [ARG...] | wait NAME SECONDS [PATH...] | stop NAME" >&2
  exit 2
}

valid_name() {
  case $1 in
    *[!A-Za-z0-9_.-]*|"") echo "error: NAME '$1' may hold only letters, digits, '.', '_' and '-'" >&2; exit 2 ;;
  esac
}

[ $# -ge 2 ] || usage
action=$1 name=$2
shift 2
valid_name "$name"
dir=${BG_DIR:-/tmp}
log=$dir/$name.log pid_file=$dir/$name.pid rc_file=$dir/$name.rc

running() { [ -f "$pid_file" ] && kill -0 "$(cat "$pid_file")" 2>/dev/null; }

case $action in
  start)
    first_pid= first_rc=
    if [ "${1:-}" = --after ]; then
      [ $# -ge 3 ] || usage
      valid_name "$2"
      first_pid=$dir/$2.pid first_rc=$dir/$2.rc
      [ -f "$first_pid" ] || { echo "error: --after $2: no process named $2 was started here; start it first" >&2; exit 2; }
      [ "$2" != "$name" ] || { echo "error: --after $2: a process cannot wait on itself; choose another NAME" >&2; exit 2; }
      shift 2
    fi
    [ $# -ge 1 ] || usage
    if running; then
      echo "error: $name already runs (pid $(cat "$pid_file")); wait on it, or choose another NAME" >&2
      exit 2
    fi
    rm -f "$rc_file"
    grep -m1 "model name" /proc/cpuinfo 2>/dev/null | sed 's/^model name[[:space:]]*: /host CPU: /'
    rm -f "$pid_file"
    # The session's own shell records its pid (setsid forks, so no $! names it), waits for
    # FIRST's status file (or for FIRST to be gone without one, if killed), runs CMD and writes
    # CMD's exit status when it ends; it outlives this command too. Its trap on SIGINT (`stop`)
    # lets it write the status while CMD, whose handlers are its own, ends on its own terms; a
    # queued CMD that is stopped never starts. It is forked by setsid rather than started with `&`:
    # a shell without job control starts its `&` commands with SIGINT ignored, and a shell cannot
    # trap what it was started ignoring; env --default-signal (coreutils 8.31 and later) undoes
    # that where the caller itself ignores SIGINT.
    default_int=()
    env --default-signal=INT true 2>/dev/null && default_int=(env --default-signal=INT)
    setsid -f "${default_int[@]}" bash -c 'log=$0 rc=$1 pid=$2 first_pid=$3 first_rc=$4; shift 4; echo $$ > "$pid"
      stopped=; trap "stopped=1" INT; : > "$log"
      if [ -n "$first_pid" ]; then
        echo "queued after $(basename "$first_pid" .pid)" >> "$log"
        while [ -z "$stopped" ] && [ ! -f "$first_rc" ] && kill -0 "$(cat "$first_pid")" 2>/dev/null; do
          sleep 2
        done
      fi
      if [ -n "$stopped" ]; then status=130; else "$@" >> "$log" 2>&1 < /dev/null; status=$?; fi
      echo $status > "$rc.tmp" && mv "$rc.tmp" "$rc"' \
      "$log" "$rc_file" "$pid_file" "$first_pid" "$first_rc" "$@" > /dev/null 2>&1 < /dev/null
    # (Its own output goes nowhere: a pipe held open by it would keep this command's reader waiting.)
    for _ in $(seq 50); do [ -s "$pid_file" ] && break; sleep 0.1; done
    [ -s "$pid_file" ] || { echo "error: $name did not start; see $log" >&2; exit 1; }
    echo "started $name: pid $(cat "$pid_file"), log $log${first_pid:+, after $(basename "$first_pid" .pid)}"
    ;;
  stop)
    [ $# -eq 0 ] || usage
    [ -f "$pid_file" ] || { echo "error: no process named $name was started here ($pid_file is missing)" >&2; exit 2; }
    running || { echo "$name has already ended; wait on it to collect what it wrote"; exit 0; }
    # The session's shell leads its own process group, so the signal reaches CMD and its children.
    kill -INT -- "-$(cat "$pid_file")"
    echo "sent SIGINT to $name (process group $(cat "$pid_file")); wait on it to collect what it wrote"
    ;;
  wait)
    [ $# -ge 1 ] || usage
    seconds=$1
    shift
    case $seconds in *[!0-9]*|"") echo "error: SECONDS '$seconds' is not a whole number of seconds" >&2; exit 2 ;; esac
    [ -f "$pid_file" ] || { echo "error: no process named $name was started here ($pid_file is missing)" >&2; exit 2; }
    end=$((SECONDS + seconds))
    while running && [ $SECONDS -lt $end ]; do sleep 2; done
    # Progress bars redraw one line many times; the log's other lines say what happened.
    grep -v "━" "$log" | tail -n 25
    if [ $# -gt 0 ] && [ -n "${OUT:-}" ]; then
      # A PATH the process has not written yet is left out, and said so; the rest is packed.
      if tar czf "$OUT/$name.tgz" --exclude=checkpoints --exclude=tensorboard "$@" "$log" 2>/dev/null; then
        echo "packed into $OUT/$name.tgz: $*"
      else
        echo "packed into $OUT/$name.tgz what exists of: $*"
      fi
    fi
    if [ -f "$rc_file" ]; then
      rc=$(cat "$rc_file")
      echo "$name ended with status $rc"
      exit "$rc"
    fi
    if running; then
      echo "$name still runs (pid $(cat "$pid_file")); wait on it again"
      exit 3
    fi
    echo "error: $name ended without a status (killed?); its log is $log" >&2
    exit 1
    ;;
  *)
    usage
    ;;
esac
