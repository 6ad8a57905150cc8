#!/usr/bin/env bash
# A long benchmark as a process that outlives the command that starts it: it runs in a process
# session of its own (setsid), so a machine that ends each command's processes keeps it, and later
# commands on the same machine only wait on it and collect what it wrote.
#
#   benchmarks/background.sh start NAME CMD [ARG...]     start CMD; prints the host's CPU and its pid
#   benchmarks/background.sh wait NAME SECONDS [PATH...]  wait up to SECONDS for it to end, print the
#                                                         end of its log, pack PATHs into $OUT/NAME.tgz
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
  echo "usage: $0 start NAME CMD [ARG...] | wait NAME SECONDS [PATH...]" >&2
  exit 2
}

[ $# -ge 2 ] || usage
action=$1 name=$2
shift 2
case $name in
  *[!A-Za-z0-9_.-]*|"") echo "error: NAME '$name' may hold only letters, digits, '.', '_' and '-'" >&2; exit 2 ;;
esac
dir=${BG_DIR:-/tmp}
log=$dir/$name.log pid_file=$dir/$name.pid rc_file=$dir/$name.rc

running() { [ -f "$pid_file" ] && kill -0 "$(cat "$pid_file")" 2>/dev/null; }

case $action in
  start)
    [ $# -ge 1 ] || usage
    if running; then
      echo "error: $name already runs (pid $(cat "$pid_file")); wait on it, or choose another NAME" >&2
      exit 2
    fi
    rm -f "$rc_file"
    grep -m1 "model name" /proc/cpuinfo 2>/dev/null | sed 's/^model name[[:space:]]*: /host CPU: /'
    rm -f "$pid_file"
    # The session's own shell records its pid (setsid may fork, so $! need not be it), runs CMD and
    # writes CMD's exit status when it ends; it outlives this command too.
    setsid bash -c 'log=$0 rc=$1 pid=$2; shift 2; echo $$ > "$pid"
      "$@" > "$log" 2>&1 < /dev/null; echo $? > "$rc.tmp" && mv "$rc.tmp" "$rc"' \
      "$log" "$rc_file" "$pid_file" "$@" > /dev/null 2>&1 < /dev/null &
    # (Its own output goes nowhere: a pipe held open by it would keep this command's reader waiting.)
    for _ in $(seq 50); do [ -s "$pid_file" ] && break; sleep 0.1; done
    [ -s "$pid_file" ] || { echo "error: $name did not start; see $log" >&2; exit 1; }
    echo "started $name: pid $(cat "$pid_file"), log $log"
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
