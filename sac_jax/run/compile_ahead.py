"""The first training chunk's program compiled on a thread of its own beside what comes before it.

The chunk's compile needs only the carry's shapes and shardings (`sharding.placed_shapes`), so it
can begin before the initial state exists and overlap the programs that come first: the initial
state's (on an H200, 92 s of set-up for the Ant study's 16 agents, against 175 s of the chunk's
compile) and, in a run that evaluates apart from training (config.fused_eval off), the warm-up
(prefill) and the first evaluation too (on an H200 the warm-up with its evaluation and the first
chunk each took about 95 s to compile for Brax's Ant at 4,096 envs, `benchmarks/RESULTS.md`, the
soak).

JAX keeps a program compiled from the same lowered module with the same shardings, so the chunk's
first call finds the program this thread compiled and does not compile again, as long as it waits
for the thread first (`wait`). Anything that goes wrong here is left for that call to meet and
report: it compiles the chunk itself, as it would have without this module.

SAC_JAX_COMPILE_AHEAD=0 turns it off (one compile at a time, as before).
"""

from __future__ import annotations

import os
import threading

import jax

SWITCH = "SAC_JAX_COMPILE_AHEAD"


def enabled() -> bool:
    return os.environ.get(SWITCH, "1").strip().lower() not in ("0", "off", "false", "no")


def abstract(tree):
    """Shapes, dtypes, weak types and (for arrays committed to their devices) shardings of `tree`'s
    arrays: what a lowering needs, held apart from the arrays, which the warm-up donates. A jitted
    function lowers an uncommitted array (one that may move, such as a single-device program's
    output) as having no sharding, so its spec must have none either, or the call compiles anew."""

    def spec(x):
        if not isinstance(x, jax.Array):
            return x
        sharding = x.sharding if x.committed else None
        return jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=sharding, weak_type=x.weak_type)

    return jax.tree.map(spec, tree)


class CompileAhead:
    """Lowers and compiles `function` for `args` (abstract values) on a background thread."""

    def __init__(self, function, *args):
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._compile, args=(function, args), daemon=True)
        self._thread.start()

    def _compile(self, function, args) -> None:
        try:
            function.lower(*args).compile()
        except BaseException as e:  # noqa: BLE001 - the function's own first call compiles again and reports
            self.error = e

    def wait(self) -> None:
        """Returns once the compile has ended. Joins in short steps, so that the main thread's
        signal handlers (a stop request) still run while it waits."""
        while self._thread.is_alive():
            self._thread.join(0.2)


def start(function, *args) -> CompileAhead | None:
    """A `CompileAhead` of `function` for the arrays `args`, or None where the switch is off or
    the function cannot be lowered ahead (a Python wrapper around a jitted one, say)."""
    if not enabled() or not hasattr(function, "lower"):
        return None
    return CompileAhead(function, *abstract(args))
