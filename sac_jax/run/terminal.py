"""What a training run shows on the terminal: its console on stderr and its progress bar."""

from __future__ import annotations

import numpy as np
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn


def stderr_console() -> Console:
    # soft_wrap: a line longer than the console stays one line; in a log file rich would otherwise
    # break it at 80 columns.
    return Console(stderr=True, soft_wrap=True)


def return_text(value: float) -> str:
    """The progress bar's last evaluation return; a dash until the first evaluation is over (a fused
    run's first rows come some chunks after its start)."""
    return "-" if np.isnan(value) else f"{value:.1f}"


def progress_bar(console: Console) -> Progress:
    """Steps done and to go, the rate, the last evaluation return and the time left."""
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.completed:,.0f}/{task.total:,.0f} steps"),
        TextColumn("{task.fields[rate]:,.0f} steps/s"),
        TextColumn("return {task.fields[last]}"),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
        console=console,
    )
