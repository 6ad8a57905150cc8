"""Output paths that never replace an existing file."""

from __future__ import annotations

import os


def free_path(path: str) -> str:
    """`path`, or path-2, path-3, ... (before the extension) if it exists."""
    stem, ext = os.path.splitext(path)
    candidate, i = path, 2
    while os.path.exists(candidate):
        candidate, i = f"{stem}-{i}{ext}", i + 1
    return candidate
