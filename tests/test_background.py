"""benchmarks/background.sh: a process that outlives the command starting it, waited on later."""

import os
import subprocess
import sys
import tarfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPT = os.path.join(ROOT, "benchmarks", "background.sh")


def _run(tmp_path, *args, out=None):
    env = dict(os.environ, BG_DIR=str(tmp_path))
    if out is not None:
        env["OUT"] = str(out)
    return subprocess.run([SCRIPT, *args], capture_output=True, text=True, env=env, timeout=60)


def test_a_started_process_is_waited_on_until_it_ends_and_its_files_are_packed(tmp_path):
    made = tmp_path / "made"
    command = f"echo begun; sleep 2; mkdir {made}; echo result > {made}/row.csv; echo over"
    started = _run(tmp_path, "start", "job", "bash", "-c", command)
    assert started.returncode == 0 and "started job" in started.stdout
    early = _run(tmp_path, "wait", "job", "0")
    assert early.returncode == 3 and "still runs" in early.stdout
    out = tmp_path / "out"
    out.mkdir()
    done = _run(tmp_path, "wait", "job", "30", str(made), out=out)
    assert done.returncode == 0 and "begun" in done.stdout and "over" in done.stdout
    with tarfile.open(out / "job.tgz") as packed:
        names = packed.getnames()
    assert any(n.endswith("made/row.csv") for n in names) and any(n.endswith("job.log") for n in names)


def test_a_failed_process_passes_its_status_on_and_bad_calls_say_why(tmp_path):
    assert _run(tmp_path, "start", "bad", "bash", "-c", "exit 7").returncode == 0
    assert _run(tmp_path, "wait", "bad", "30").returncode == 7
    for args, says in (
        (("wait", "never", "5"), "no process named never"),
        (("start", "a b", "true"), "NAME 'a b'"),
        (("wait", "bad", "soon"), "SECONDS 'soon'"),
    ):
        result = _run(tmp_path, *args)
        assert result.returncode == 2 and says in result.stderr


def test_a_second_start_of_a_running_name_is_refused(tmp_path):
    assert _run(tmp_path, "start", "long", "sleep", "30").returncode == 0
    try:
        again = _run(tmp_path, "start", "long", "true")
        assert again.returncode == 2 and "already runs" in again.stderr
    finally:
        subprocess.run(["kill", (tmp_path / "long.pid").read_text().strip()], check=False)


def _wait_for_line(tmp_path, name, line, seconds=20):
    log = tmp_path / f"{name}.log"
    for _ in range(seconds * 10):
        if log.exists() and line in log.read_text():
            return
        time.sleep(0.1)
    raise AssertionError(f"{line!r} never appeared in {log}")


def test_a_queued_process_starts_only_once_the_first_has_ended(tmp_path):
    first_done = tmp_path / "first-done"
    assert _run(tmp_path, "start", "first", "bash", "-c", f"sleep 2; touch {first_done}").returncode == 0
    # The second looks for the first's file as it starts: it ran after the first only if it is there.
    check = f"[ -f {first_done} ] && echo saw-first || echo ran-too-early"
    queued = _run(tmp_path, "start", "second", "--after", "first", "bash", "-c", check)
    assert queued.returncode == 0 and "after first" in queued.stdout
    done = _run(tmp_path, "wait", "second", "30")
    assert done.returncode == 0 and "saw-first" in done.stdout and "queued after first" in done.stdout


def test_stop_lets_a_process_end_on_its_own_terms_and_never_starts_a_queued_one(tmp_path):
    clean = (
        "import signal, sys, time\n"
        "signal.signal(signal.SIGINT, lambda *_: (print('stopping cleanly', flush=True), sys.exit(0)))\n"
        "print('ready', flush=True)\n"
        "time.sleep(30)\n"
    )
    assert _run(tmp_path, "start", "run", sys.executable, "-c", clean).returncode == 0
    never = tmp_path / "never"
    assert _run(tmp_path, "start", "next", "--after", "run", "touch", str(never)).returncode == 0
    _wait_for_line(tmp_path, "run", "ready")
    assert _run(tmp_path, "stop", "next").returncode == 0
    assert _run(tmp_path, "wait", "next", "30").returncode == 130
    assert _run(tmp_path, "stop", "run").returncode == 0
    stopped = _run(tmp_path, "wait", "run", "30")
    assert stopped.returncode == 0 and "stopping cleanly" in stopped.stdout
    assert not never.exists()
    assert "already ended" in _run(tmp_path, "stop", "run").stdout


def test_queueing_and_stopping_refuse_names_never_started(tmp_path):
    for args, says in (
        (("start", "later", "--after", "never", "true"), "no process named never"),
        (("stop", "never"), "no process named never"),
        (("start", "x", "--after", "a b", "true"), "NAME 'a b'"),
    ):
        result = _run(tmp_path, *args)
        assert result.returncode == 2 and says in result.stderr, result
