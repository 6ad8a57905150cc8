"""A run directory written by an earlier layout of the package resumes under this one.

`tests/data/run_before_layout/` holds a Pendulum run stopped after its first chunk, made by
`make.py` there at the commit before `sac_jax/` moved into subpackages, with what its uninterrupted
run wrote. Resumed now, it must write the same progress rows and end in the same loop state, bit
for bit on the CPU model that made it. Float results of XLA's CPU code depend on the CPU's vector
instructions (and training amplifies a difference in the last bit), so on another CPU the test
checks what does not depend on them: the rows written before the stop are kept as they were, the
later ones have the same columns and finite values, and the state has the same structure.
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil

import jax
import numpy as np
from rich.console import Console

from sac_jax import run

HERE = os.path.dirname(os.path.abspath(__file__))
DATA = os.path.join(HERE, "data", "run_before_layout")

# make.py's helpers (the CPU's fingerprint, the digests, the rows), loaded from its path: the data
# directory is not a package.
_spec = importlib.util.spec_from_file_location("make_old_run", os.path.join(DATA, "make.py"))
make_old_run = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(make_old_run)


def test_a_run_dir_of_the_earlier_layout_resumes_to_the_same_rows_and_state(tmp_path):
    with open(os.path.join(DATA, "expected.json")) as f:
        expected = json.load(f)
    run_dir = tmp_path / "run"
    shutil.copytree(os.path.join(DATA, "run"), run_dir)
    result = run.resume(str(run_dir), console=Console(stderr=True, quiet=True))
    assert result.stopped_by is None
    assert [int(s) for s in result.env_steps] == expected["env_steps"]
    rows = make_old_run.progress_rows(str(run_dir))
    assert len(jax.tree.leaves(result.carry)) == len(expected["leaves"])
    if make_old_run.cpu_model() == expected["cpu"] and jax.__version__ == expected["jax"]:
        assert rows == expected["rows"]
        assert make_old_run.leaf_digests(result.carry) == expected["leaves"]
    else:

        def before_stop(table):
            return [r for r in table if int(r["env_steps"]) <= 1500]

        assert before_stop(rows) == before_stop(expected["rows"])
        assert [list(r) for r in rows] == [list(r) for r in expected["rows"]]
        later = [float(v) for r in rows if int(r["env_steps"]) > 1500 for v in r.values() if v]
        assert later and np.isfinite(later).all()
