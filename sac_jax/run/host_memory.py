"""Host memory: keep glibc's malloc from holding on to what each checkpoint frees.

A checkpoint copies the whole carry, replay buffer included, to host memory, from several threads.
glibc gives threads malloc arenas of their own (up to 8 per core) and keeps the blocks freed in
them, so host memory rose checkpoint after checkpoint: by 71 MB over 8 checkpoints on a CPU, and by
561 MB from the first to the last of 7 checkpoints on an H200's host (`benchmarks/RESULTS.md`). Two
arenas stopped it on the CPU. `MALLOC_ARENA_MAX` sets that cap for a whole process, but glibc reads
it only at start-up; `mallopt` sets it from inside, as long as it runs before the threads that
would make new arenas.

Within the arenas that remain, freed blocks below the top of a heap stay resident until something
else reuses them. `release_free_memory` (glibc's `malloc_trim`) hands them back to the system; the
run calls it after every checkpoint, when the host copy of the carry has just been freed.
"""

from __future__ import annotations

import ctypes
import os
import sys

M_ARENA_MAX = -8  # mallopt's parameter number in glibc's malloc.h
ARENAS = 2


def _glibc(name: str):
    """The C library's function `name` on Linux, or None where it has none (not glibc, not Linux)."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        return getattr(ctypes.CDLL(None), name)
    except (OSError, AttributeError):
        return None


def limit_malloc_arenas(arenas: int = ARENAS) -> bool:
    """Caps glibc's malloc arenas at `arenas` for the rest of this process; True if it did.

    Does nothing where the user chose for themselves (`MALLOC_ARENA_MAX` in the environment, which
    glibc has already applied) or where the C library is not glibc (no `mallopt`)."""
    mallopt = None if "MALLOC_ARENA_MAX" in os.environ else _glibc("mallopt")
    if mallopt is None:
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return mallopt(M_ARENA_MAX, arenas) == 1


def release_free_memory() -> bool:
    """Returns the pages of freed malloc blocks to the system (glibc's `malloc_trim(0)`); True if
    glibc released any. A no-op returning False where the C library has no `malloc_trim`."""
    malloc_trim = _glibc("malloc_trim")
    if malloc_trim is None:
        return False
    malloc_trim.argtypes, malloc_trim.restype = [ctypes.c_size_t], ctypes.c_int
    return malloc_trim(0) == 1
