"""Base class for the project's MuJoCo tasks on MJX, each a port of a Gymnasium v5 task.

A task supplies its model file, frame skip, reset noise, observation and reward; this class gives
the Brax `Env` interface (`reset`, `step`, `observation_size`, `action_size`) plus `reset_to`, and
steps the physics exactly as Gymnasium's `MujocoEnv.do_simulation` does: set ctrl, `frame_skip`
physics steps, then `rne_postconstraint` where contact forces are observed.

Models are read from the XML files that the installed `gymnasium` package ships, so the bodies,
joints, actuators and options are Gymnasium's own, with one exception: the constraint solver's
iteration limits (see `MjxEnv.max_solver_iterations`).
"""

from __future__ import annotations

import contextlib
import io
import os
import re

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import Env, State

with contextlib.redirect_stdout(io.StringIO()):  # mujoco.mjx announces its optional Warp backend
    import mujoco
    from mujoco import mjx

from envs import PHYSICS, mjx_contacts


def gymnasium_asset(xml_file: str) -> str:
    """Path of one of the model files shipped with Gymnasium's MuJoCo environments."""
    import importlib.util

    # Found, not imported: gymnasium.envs.mujoco imports its renderer, and with it GLFW's library,
    # which a task that only reads the model file has no use for.
    package = importlib.util.find_spec("gymnasium.envs.mujoco").submodule_search_locations[0]
    return os.path.join(package, "assets", xml_file)


def load_gymnasium_model(xml_file: str) -> mujoco.MjModel:
    """Gymnasium's model, compiled as Gymnasium compiles it, without MuJoCo's deprecation warning.

    HalfCheetah's file sets `settotalmass`, which MuJoCo 4 compiles with a warning on the terminal
    and in a MUJOCO_LOG.TXT written to the working directory. Scaling the compiled model's masses
    with `mj_setTotalmass` and recomputing its constants, as the warning advises, gives the same
    model to the bit (a test compares every array)."""
    path = gymnasium_asset(xml_file)
    with open(path) as f:
        xml = f.read()
    total_mass = re.search(r'\ssettotalmass="([^"]+)"', xml)
    if total_mass is None:
        return mujoco.MjModel.from_xml_path(path)
    model = mujoco.MjModel.from_xml_string(xml.replace(total_mass.group(0), ""))
    mujoco.mj_setTotalmass(model, float(total_mass.group(1)))
    mujoco.mj_setConst(model, mujoco.MjData(model))
    return model


class MjxEnv(Env):
    xml_file: str = ""
    frame_skip: int = 1
    # Contact forces (cfrc_ext) are only filled in by rne_postconstraint, as in Gymnasium.
    observes_contact_forces: bool = False
    metric_names: tuple[str, ...] = ()
    # Upper limits on the Newton solver's iterations and on its line search's (the XML files keep
    # MuJoCo's 100 and 50). MuJoCo C stops both as soon as they converge, so the limits only cost
    # time; MJX runs the line search as a scan of exactly `ls_iterations` steps, and under vmap
    # runs the Newton loop until the slowest environment has converged. On Ant's visited states
    # (576 of them) 10 and 4 give bit-identical steps to 100 and 50 in float32, as do 10 and 3 on
    # the 480 where they were tried (benchmarks/physics/solver_options.py); fewer Newton iterations do
    # not (6 and 6: relative velocity errors up to 2e-4; 4 and 8: 4e-3), nor 2 line-search steps
    # (1e-7). The step parity tests against Gymnasium hold with 10 and 4 in float64 for every task.
    max_solver_iterations: int = 10
    max_ls_iterations: int = 4

    def __init__(self, physics: str = "jax"):
        if physics not in PHYSICS:
            raise ValueError(f"unknown physics {physics!r}; choose one of {', '.join(PHYSICS)}")
        self.physics = physics
        mjx_contacts.install()
        self.mj_model = load_gymnasium_model(self.xml_file)
        self.configure_model(self.mj_model)
        opt = self.mj_model.opt
        opt.iterations = min(opt.iterations, self.max_solver_iterations)
        opt.ls_iterations = min(opt.ls_iterations, self.max_ls_iterations)
        if physics == "jax":
            self.sys = mjx.put_model(self.mj_model)
        self.init_qpos = np.array(self.mj_model.qpos0)
        self.init_qvel = np.zeros(self.mj_model.nv)
        self.dt = float(self.mj_model.opt.timestep) * self.frame_skip
        ctrl_range = np.array(self.mj_model.actuator_ctrlrange, np.float32)
        self.action_low, self.action_high = ctrl_range[:, 0], ctrl_range[:, 1]
        data = mujoco.MjData(self.mj_model)
        mujoco.mj_forward(self.mj_model, data)
        read = _CData(data)
        self._observation_size = int(self.observation(read).shape[-1])
        if physics == "warp":
            from envs.warp_physics import WarpPhysics

            # The warp state keeps what the observation and the reward were seen to read (traced
            # code branches on the task's settings only, never on the data, so one call sees all).
            self.reward(read, read, jnp.zeros(self.mj_model.nu))
            self.warp = WarpPhysics(
                self.mj_model, self.frame_skip, read.names_read, self.observes_contact_forces
            )

    def render_scene(self):
        """(MuJoCo model, pipeline state -> qpos) for drawing an episode with MuJoCo's renderer."""
        return self.mj_model, lambda data: data.qpos

    # --- what a task defines ---------------------------------------------------------------------

    def configure_model(self, model: mujoco.MjModel) -> None:
        """Adjusts the C model before it is moved to MJX (for options MJX lacks)."""

    def reset_state(self, rng: jax.Array) -> tuple[jax.Array, jax.Array]:
        """(qpos, qvel) of a new episode: the initial state plus the task's reset noise."""
        raise NotImplementedError

    def observation(self, data) -> jax.Array:
        raise NotImplementedError

    def reward(self, before, after, action: jax.Array) -> tuple[jax.Array, jax.Array, dict]:
        """(reward, terminated, metrics) of the transition from `before` to `after`."""
        raise NotImplementedError

    # --- the Env interface -----------------------------------------------------------------------

    def reset(self, rng: jax.Array) -> State:
        return self.reset_to(*self.reset_state(rng))

    def reset_to(self, qpos: jax.Array, qvel: jax.Array) -> State:
        """The state Gymnasium's `set_state(qpos, qvel)` produces: data reset, then mj_forward."""
        if self.physics == "warp":
            data = self.warp.reset({"qpos": jnp.asarray(qpos), "qvel": jnp.asarray(qvel)})
            dtype = data.qpos.dtype
            data = data.replace(qpos=jnp.asarray(qpos, dtype))  # as set, as below
            return self._first_state(data)
        data = mjx.make_data(self.sys)
        dtype = data.qpos.dtype
        data = data.replace(qpos=jnp.asarray(qpos, dtype), qvel=jnp.asarray(qvel, dtype))
        data = mjx.forward(self.sys, data)
        # MJX's kinematics writes the normalised quaternions back into qpos; MuJoCo C (and so
        # Gymnasium's reset) leaves qpos as it was set, and its reset noise makes root quaternions
        # slightly non-unit. The first observation keeps them as set; the first step normalises
        # them in both engines.
        data = data.replace(qpos=jnp.asarray(qpos, dtype))
        return self._first_state(data)

    def _first_state(self, data) -> State:
        zero = jnp.zeros((), data.qpos.dtype)
        metrics = {name: zero for name in self.metric_names}
        return State(
            pipeline_state=data, obs=self.observation(data), reward=zero, done=zero, metrics=metrics, info={}
        )

    def step(self, state: State, action: jax.Array) -> State:
        before = state.pipeline_state
        after = self.simulate(before, action)
        reward, terminated, metrics = self.reward(before, after, action)
        return state.replace(
            pipeline_state=after,
            obs=self.observation(after),
            reward=reward,
            done=terminated.astype(reward.dtype),
            metrics=metrics,
        )

    def simulate(self, data, action: jax.Array):
        data = data.replace(ctrl=jnp.asarray(action, data.ctrl.dtype))
        if self.physics == "warp":
            return self.warp.step(data)
        if jax.config.jax_enable_x64:
            # In float64 MJX's contact data mixes int32 and int64, which a loop carry rejects, so the
            # parity checks (float64) unroll the frame skip.
            for _ in range(self.frame_skip):
                data = mjx.step(self.sys, data)
        else:
            # A loop keeps one copy of the physics step in the program: on a CPU, compiling a
            # batched Ant step takes 49 s instead of 130 s unrolled, and it runs 15% faster.
            data = jax.lax.fori_loop(0, self.frame_skip, lambda _, d: mjx.step(self.sys, d), data)
        if self.observes_contact_forces:
            data = mjx.rne_postconstraint(self.sys, data)
        return data

    @property
    def observation_size(self) -> int:
        return self._observation_size

    @property
    def action_size(self) -> int:
        return int(self.mj_model.nu)

    @property
    def backend(self) -> str:
        return "mjx"

    # --- helpers for tasks -----------------------------------------------------------------------

    def uniform_noise(self, rng: jax.Array, scale: float) -> tuple[jax.Array, jax.Array]:
        key_q, key_v = jax.random.split(rng)
        qpos = self.init_qpos + jax.random.uniform(key_q, (self.mj_model.nq,), minval=-scale, maxval=scale)
        qvel = self.init_qvel + jax.random.uniform(key_v, (self.mj_model.nv,), minval=-scale, maxval=scale)
        return qpos, qvel

    def uniform_qpos_normal_qvel(self, rng: jax.Array, scale: float) -> tuple[jax.Array, jax.Array]:
        key_q, key_v = jax.random.split(rng)
        qpos = self.init_qpos + jax.random.uniform(key_q, (self.mj_model.nq,), minval=-scale, maxval=scale)
        qvel = self.init_qvel + scale * jax.random.normal(key_v, (self.mj_model.nv,))
        return qpos, qvel


class _CData:
    """Lets `observation` and `reward` run once on a C MjData: to learn the observation size, and
    which fields of the physics state they read (`names_read`)."""

    def __init__(self, data):
        self._data = data
        self.names_read: list[str] = []

    def __getattr__(self, name):
        if name not in self.names_read:
            self.names_read.append(name)
        return jnp.asarray(getattr(self._data, name))
