"""The malloc arena cap that keeps checkpoints from growing host memory (sac_jax/host_memory.py)."""

import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PROBE = "from sac_jax.host_memory import limit_malloc_arenas; print(limit_malloc_arenas())"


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
