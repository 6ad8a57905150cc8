"""MuJoCo Warp (MJX's `impl="warp"`) as the physics of a project task, behind the same env interface.

    env = envs.make("ant", physics="warp")       # pip install -e ".[warp]"

MJX's JAX implementation runs its constraint solver as loops of many small kernels whose exit
conditions go back to the host; MuJoCo Warp runs each solver iteration as a few kernels for all
worlds at once. Both run inside the same `jit`, `vmap` and `scan`.

Two things keep the training loop unchanged:
- The state. Warp's `Data` keeps its contacts in one pool shared by all worlds (`naconmax` entries
  with no world axis), which the loop's leaf-by-leaf resets and reshapes cannot take. The env state
  (`PhysicsState`) therefore holds only per-world arrays: what the next step starts from (qpos,
  qvel, act, ctrl, time and the solver's warm start) and the fields the task's observation and
  reward read after a step (Ant's `xpos` and `cfrc_ext`, for example). Each env step builds Warp's
  data from it, runs the frame skip's physics steps and reads those fields back: `mj_step` begins
  with a forward pass that recomputes everything else from the state, in C as here.
- The number of worlds. The contact pool is sized for every world of one call, so the step must
  know how many it runs. The env's functions are written for one world; `_for_all_worlds` lets
  `jax.vmap` (nested or not) tell the physics how many worlds its batch holds.

Contact forces (`cfrc_ext`, observed by Ant and Humanoid) come from `rne_postconstraint` after the
step, as in Gymnasium. MJX ships no Warp wrapper for it; MJX's own generator of those wrappers
(`mujoco.mjx.codegen.generate_warp_shim`) writes one on first use, into a cache directory, so that
it stays MJX's code, made for the installed version.
"""

from __future__ import annotations

import contextlib
import functools
import importlib.util
import io
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np

with contextlib.redirect_stdout(io.StringIO()):
    import mujoco
    from mujoco import mjx

# What a step starts from. Every other field of MuJoCo's data is recomputed by the step's forward
# pass before it is read (qacc_warmstart only seeds the solver, as in C).
STATE_FIELDS = ("qpos", "qvel", "act", "ctrl", "time", "qacc_warmstart")

# Contacts allocated per world, and constraint rows per world. In MuJoCo C, over 20 episodes of 300
# env steps of random controls each, the most seen at once were 5 contacts and 24 rows (Ant), 12
# and 49 (Humanoid), 8 and 32 (Walker2d): the budgets leave five times that.
CONTACTS_PER_WORLD = 64
CONSTRAINTS_PER_WORLD = 256

# Warp prints a warning from inside its kernels whenever a world overflows a budget, once per env
# step. The solver's and line search's iteration caps (`MjxEnv.max_solver_iterations`) are reached
# on purpose, as on the JAX implementation, and often (HalfCheetah and Walker2d under random
# controls): their warnings would fill a training run's terminal. Those two are left out; the
# contact and constraint budgets' warnings stay, since a world over them drops contacts.
ITERATION_LIMIT_FLAGS = 512 | 1024  # mujoco_warp's OverflowType.ITERATIONS | LS_ITERATIONS


class MissingWarpError(ImportError):
    pass


def require_warp() -> None:
    if importlib.util.find_spec("warp") is None:
        raise MissingWarpError(
            "physics 'warp' needs warp-lang, which is not installed; run pip install -e '.[warp]' "
            "or use the default physics 'jax'"
        )
    import warp

    # Warp logs its start and every kernel module it loads; a training run's terminal has no use
    # for them, only for its warnings.
    warp.config.log_level = warp.LOG_WARNING


@jax.tree_util.register_pytree_with_keys_class
class PhysicsState:
    """Named per-world arrays with attribute access, as a task's observation and reward read MJX's
    `Data` (`state.qpos`, `state.cfrc_ext`); `replace` as on `Data`."""

    def __init__(self, fields: dict):
        object.__setattr__(self, "_fields", dict(fields))

    def __getattr__(self, name):
        try:
            return self._fields[name]
        except KeyError:
            raise AttributeError(
                f"the warp physics state holds {sorted(self._fields)}, not {name!r}"
            ) from None

    def __setattr__(self, name, value):
        raise AttributeError("PhysicsState is immutable; use replace()")

    def replace(self, **changes) -> PhysicsState:
        unknown = set(changes) - set(self._fields)
        if unknown:
            raise ValueError(f"unknown fields {sorted(unknown)}")
        return PhysicsState({**self._fields, **changes})

    def names(self) -> tuple[str, ...]:
        return tuple(self._fields)

    @classmethod
    def from_c(cls, mj_data, like: PhysicsState) -> PhysicsState:
        """A C `MjData`'s fields as a state with the fields and dtypes of `like` (parity checks)."""
        return cls(
            {n: jnp.asarray(np.asarray(getattr(mj_data, n)), getattr(like, n).dtype) for n in like.names()}
        )

    def tree_flatten_with_keys(self):
        names = tuple(sorted(self._fields))
        return [(jax.tree_util.GetAttrKey(n), self._fields[n]) for n in names], names

    @classmethod
    def tree_unflatten(cls, names, children):
        return cls(dict(zip(names, children, strict=True)))

    def __repr__(self):
        shapes = ", ".join(f"{n}={getattr(v, 'shape', v)}" for n, v in sorted(self._fields.items()))
        return f"PhysicsState({shapes})"


def _for_all_worlds(batched_fn):
    """A one-world function from `batched_fn(tree) -> tree`, whose leaves have the worlds first.

    Called on one world, it runs `batched_fn` on a batch of one. Under `jax.vmap` (nested or not),
    the batching rule flattens the mapped axes into the worlds' axis and calls it again, so that
    `batched_fn` always sees every world of the call and can size the contact pool for them."""

    @jax.custom_batching.custom_vmap
    def batched(tree):
        return batched_fn(tree)

    @batched.def_vmap
    def _(axis_size, in_batched, tree):
        (batched_leaves,) = in_batched
        tree = jax.tree.map(
            lambda x, b: x if b else jnp.broadcast_to(x, (axis_size, *x.shape)), tree, batched_leaves
        )
        flat = jax.tree.map(lambda x: x.reshape(axis_size * x.shape[1], *x.shape[2:]), tree)
        out = batched(flat)  # custom_vmap again: an outer vmap folds its axis in the same way
        out = jax.tree.map(lambda x: x.reshape(axis_size, x.shape[0] // axis_size, *x.shape[1:]), out)
        return out, jax.tree.map(lambda _: True, out)

    def one_world(tree):
        out = batched(jax.tree.map(lambda x: x[None], tree))
        return jax.tree.map(lambda x: x[0], out)

    return one_world


def _without_iteration_warnings(model):
    option = model.opt._impl
    quieter = option.replace(warn_overflow=option.warn_overflow & ~ITERATION_LIMIT_FLAGS)
    return model.replace(opt=model.opt.replace(_impl=quieter))


def _field(data, name: str):
    """A field of MJX's warp `Data`: most are public, some (cfrc_ext, cinert) sit in `_impl`."""
    try:
        return getattr(data, name)
    except AttributeError:
        return getattr(data._impl, name)


class WarpPhysics:
    """One project task's physics on MuJoCo Warp, for one world (vmappable): `reset({"qpos": ...,
    "qvel": ...})` gives its first `PhysicsState`, `step(state)` the next after the frame skip (with
    the state's ctrl); each holds `STATE_FIELDS` plus the task's `read_fields`."""

    def __init__(self, mj_model: mujoco.MjModel, frame_skip: int, read_fields, contact_forces: bool):
        require_warp()
        self.mj_model = mj_model
        self.model = _without_iteration_warnings(mjx.put_model(mj_model, impl="warp"))
        self.frame_skip = frame_skip
        self.contact_forces = contact_forces
        self.fields = tuple(dict.fromkeys((*STATE_FIELDS, *read_fields)))
        self._rne_postconstraint = rne_postconstraint() if contact_forces else None
        self.reset = _for_all_worlds(self._reset_worlds)
        self.step = _for_all_worlds(self._step_worlds)

    def _data(self, worlds: int):
        return mjx.make_data(
            self.mj_model,
            impl="warp",
            naconmax=CONTACTS_PER_WORLD * worlds,
            njmax=CONSTRAINTS_PER_WORLD,
        )

    def _read(self, data) -> PhysicsState:
        return PhysicsState({name: _field(data, name) for name in self.fields})

    def _reset_worlds(self, start: dict) -> PhysicsState:
        """Gymnasium's `set_state`: data reset, qpos and qvel set, then a forward pass."""
        data = self._data(start["qpos"].shape[0])

        def one(qpos, qvel):
            d = data.replace(qpos=qpos.astype(data.qpos.dtype), qvel=qvel.astype(data.qvel.dtype))
            return self._read(mjx.forward(self.model, d))

        return jax.vmap(one)(start["qpos"], start["qvel"])

    def _step_worlds(self, state: PhysicsState) -> PhysicsState:
        data = self._data(state.qpos.shape[0])

        def one(s: PhysicsState):
            d = data.replace(**{name: getattr(s, name) for name in STATE_FIELDS})
            d = jax.lax.fori_loop(0, self.frame_skip, lambda _, x: mjx.step(self.model, x), d)
            if self.contact_forces:
                d = self._rne_postconstraint(self.model, d)
            return self._read(d)

        return jax.vmap(one)(state)


# --- rne_postconstraint, wrapped for Warp by MJX's own generator ---------------------------------


def shim_dir() -> str:
    """Where the generated wrappers live: one directory per installed mujoco-mjx, whose generator
    and MuJoCo Warp copy they are made from."""
    from importlib.metadata import version

    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "sac-jax", f"mjx-warp-shims-{version('mujoco-mjx')}")


@functools.cache
def rne_postconstraint():
    """MJX's warp-implementation `rne_postconstraint(m, d)`, generated on first use."""
    path = os.path.join(shim_dir(), "smooth.py")
    if not os.path.exists(path):
        _generate(path)
    spec = importlib.util.spec_from_file_location("sac_jax_mjx_warp_smooth", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.rne_postconstraint


def _generate(path: str) -> None:
    """Runs `mujoco.mjx.codegen.generate_warp_shim` for MuJoCo Warp's `rne_postconstraint`.

    The generator wants the MJX warp types beside its output and ends by formatting the file with
    `pyink`, which is not needed to run it (and not installed): the file is written first, so its
    presence and its function, not the generator's exit status, say whether it worked. It is written
    to a temporary directory and moved into place, so a cut-off run leaves nothing half-written."""
    import shutil
    import tempfile

    mjx_dir = os.path.dirname(mjx.__file__)
    target = os.path.dirname(path)
    os.makedirs(target, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=target) as tmp:
        shutil.copy(os.path.join(mjx_dir, "warp", "types.py"), tmp)
        warp_src = os.path.join(mjx_dir, "third_party", "mujoco_warp", "_src")
        result = subprocess.run(
            [
                sys.executable,
                "-m",
                "mujoco.mjx.codegen.generate_warp_shim",
                f"--mjwarp_function={os.path.join(warp_src, 'smooth.py')}:rne_postconstraint",
                f"--mjwarp_types={os.path.join(warp_src, 'types.py')}",
                f"--mjx_warp_output_path={tmp}",
            ],
            capture_output=True,
            text=True,
        )
        written = os.path.join(tmp, "smooth.py")
        if not os.path.exists(written) or "def rne_postconstraint(" not in open(written).read():
            last = (result.stderr.strip().splitlines() or ["no output"])[-1]
            raise RuntimeError(f"MJX's generator did not write rne_postconstraint for warp: {last}")
        os.replace(written, path)
