"""The malloc arena cap that keeps checkpoints from growing host memory (sac_jax/run/host_memory.py)."""

import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PROBE = "from sac_jax.run.host_memory import limit_malloc_arenas; print(limit_malloc_arenas())"


def probe(**env_overrides) -> str:
    env = {k: v for k, v in os.environ.items() if k != "MALLOC_ARENA_MAX"}
    env.update(env_overrides)
    done = subprocess.run(
        [sys.executable, "-c", PROBE], env=env, cwd=ROOT, capture_output=True, text=True, check=True
    )
    return done.stdout.strip()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_the_cap_is_set_on_glibc_unless_the_user_chose_one():
    assert probe() == "True"
    # glibc has already applied the user's own MALLOC_ARENA_MAX at start-up: it is left alone.
    assert probe(MALLOC_ARENA_MAX="8") == "False"


TRIM_PROBE = """
import os
from sac_jax.run.host_memory import release_free_memory

def rss_mb():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20

blocks = [bytearray(100_000) for _ in range(2_000)]  # 200 MB in blocks malloc keeps in its heap
sentinel = bytearray(100_000)  # allocated last, so freeing the others leaves a hole below it
del blocks
held = rss_mb()
released = release_free_memory()
print(released, round(held - rss_mb()))
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc_trim")
def test_freed_blocks_below_the_heaps_top_go_back_to_the_system():
    # What a checkpoint leaves behind: its host copy freed in blocks that free() alone keeps resident.
    done = subprocess.run(
        [sys.executable, "-c", TRIM_PROBE], cwd=ROOT, capture_output=True, text=True, check=True
    )
    released, dropped_mb = done.stdout.split()
    assert released == "True"
    assert int(dropped_mb) > 150, f"RSS fell by only {dropped_mb} MB of the 200 MB freed"
