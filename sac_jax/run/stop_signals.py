"""SIGINT and SIGTERM as a request to stop after the current chunk (sac_jax.run): the first signal
is recorded, a second raises KeyboardInterrupt at once."""

from __future__ import annotations

import contextlib
import signal
import time
from collections.abc import Iterator


class StopRequest:
    """Set by SIGINT/SIGTERM; a second signal raises KeyboardInterrupt at once."""

    def __init__(self):
        self.signal_name: str | None = None

    def __call__(self, signum, frame) -> None:
        if self.signal_name is not None:
            raise KeyboardInterrupt
        self.signal_name = signal.Signals(signum).name


@contextlib.contextmanager
def stop_on_signals() -> Iterator[StopRequest]:
    request = StopRequest()
    try:
        previous = {s: signal.signal(s, request) for s in (signal.SIGINT, signal.SIGTERM)}
    except ValueError:  # not the main thread: leave signals alone
        yield request
        return
    try:
        yield request
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


def stopped_compile(stop_request: StopRequest, wait_s: float = 1.0) -> bool:
    """After a JaxRuntimeError: whether a stop signal came with it. The error can reach Python
    before the signal's handler has run, so this gives the handler up to `wait_s` to run."""
    deadline = time.monotonic() + wait_s
    while stop_request.signal_name is None and time.monotonic() < deadline:
        time.sleep(0.02)
    return stop_request.signal_name is not None
