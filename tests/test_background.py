"""benchmarks/background.sh: a process that outlives the command starting it, waited on later."""

import os
import subprocess
import tarfile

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
