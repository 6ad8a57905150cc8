"""Host memory: keep glibc's malloc from holding on to what each checkpoint frees.

A checkpoint copies the whole carry, replay buffer included, to host memory, from several threads.
glibc gives threads malloc arenas of their own (up to 8 per core) and keeps the blocks freed in
them, so host memory rose checkpoint after checkpoint: by 71 MB over 8 checkpoints on a CPU, and by
561 MB from the first to the last of 7 checkpoints on an H200's host (`benchmarks/RESULTS.md`). Two
arenas stopped it on the CPU. `MALLOC_ARENA_MAX` sets that cap for a whole process, but glibc reads
it only at start-up; `mallopt` sets it from inside, as long as it runs before the threads that
would make new arenas.
"""

from __future__ import annotations

import ctypes
import os
import sys

M_ARENA_MAX = -8  # mallopt's parameter number in glibc's malloc.h
ARENAS = 2


def limit_malloc_arenas(arenas: int = ARENAS) -> bool:
    """Caps glibc's malloc arenas at `arenas` for the rest of this process; True if it did.

    Does nothing where the user chose for themselves (`MALLOC_ARENA_MAX` in the environment, which
    glibc has already applied) or where the C library is not glibc (no `mallopt`)."""
    if "MALLOC_ARENA_MAX" in os.environ or not sys.platform.startswith("linux"):
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return mallopt(M_ARENA_MAX, arenas) == 1
