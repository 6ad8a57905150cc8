"""benchmarks/perf/profile_update.py reads a profiler trace: device kernels only, overlaps counted once."""

import pytest

from benchmarks.perf.profile_update import busy_us, by_kernel, device_lines, kernel_events, summarize


def process(pid, name):
    return dict(ph="M", pid=pid, name="process_name", args=dict(name=name))


def thread(pid, tid, name):
    return dict(ph="M", pid=pid, tid=tid, name="thread_name", args=dict(name=name))


def event(pid, tid, name, ts, dur):
    return dict(ph="X", pid=pid, tid=tid, name=name, ts=ts, dur=dur)


TRACE = dict(
    traceEvents=[
        process(1, "/host:CPU"),
        process(2, "/device:GPU:0"),
        thread(2, 10, "Stream #14(Compute)"),
        thread(2, 11, "Stream #15(Compute)"),
        thread(2, 20, "XLA Ops"),
        thread(2, 30, "XLA Modules"),
        event(1, 1, "PjitFunction(many)", 0.0, 100.0),  # the host's: not a kernel
        event(2, 30, "jit_many", 0.0, 21.0),  # the module around the kernels
        event(2, 10, "gemm", 0.0, 4.0),
        event(2, 11, "fusion_kernel", 2.0, 4.0),  # overlaps the gemm by 2 us, on another stream
        event(2, 10, "gemm", 10.0, 4.0),
        event(2, 10, "loop_kernel", 20.0, 1.0),
        event(2, 20, "dot.3", 0.0, 4.0),
        event(2, 20, "dot.3", 10.0, 4.0),
        event(2, 20, "fusion.7", 2.0, 4.0),
        dict(ph="i", pid=2, tid=10, name="marker", ts=5.0),  # not a complete event
    ]
)


def test_kernels_are_the_stream_lines_events_and_only_the_devices():
    lines = device_lines(TRACE)
    assert sorted(lines) == ["Stream #14(Compute)", "Stream #15(Compute)", "XLA Modules", "XLA Ops"]
    assert sorted(e["name"] for e in kernel_events(lines)) == ["fusion_kernel", "gemm", "gemm", "loop_kernel"]
    # A trace whose device threads carry no stream names: every device event counts.
    unnamed = dict(traceEvents=[e for e in TRACE["traceEvents"] if e.get("name") != "thread_name"])
    assert len(kernel_events(device_lines(unnamed))) == 8


def test_busy_time_counts_overlaps_once_and_kernels_are_ranked_by_total_time():
    events = kernel_events(device_lines(TRACE))
    assert busy_us(events) == pytest.approx(6.0 + 4.0 + 1.0)
    assert [(k["name"], k["count"], k["total_us"]) for k in by_kernel(events)] == [
        ("gemm", 2, 8.0),
        ("fusion_kernel", 1, 4.0),
        ("loop_kernel", 1, 1.0),
    ]


def test_the_summary_is_per_update_and_the_rest_of_the_wall_time_is_idle():
    summary = summarize(TRACE, updates=2, wall_s=40e-6, top=2)
    assert summary["wall_us_per_update"] == 20.0 and summary["busy_us_per_update"] == 5.5
    assert summary["idle_us_per_update"] == 14.5 and summary["events_per_update"] == 2.0
    assert [k["name"] for k in summary["kernels"]] == ["gemm", "fusion_kernel"]
    assert summary["kernels"][0] == dict(name="gemm", per_update=1.0, us_per_update=4.0, share_of_busy=0.7273)
    assert summary["ops"] == [
        dict(name="dot.3", per_update=1.0, us_per_update=4.0),
        dict(name="fusion.7", per_update=0.5, us_per_update=2.0),
    ]
    cpu_only = summarize(dict(traceEvents=TRACE["traceEvents"][:1] + TRACE["traceEvents"][6:7]), 2, 40e-6, 2)
    assert cpu_only == dict(updates=2, wall_us_per_update=20.0, device_events=0)
