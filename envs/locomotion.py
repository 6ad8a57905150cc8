"""Gymnasium v5 locomotion tasks on MJX: HalfCheetah, Hopper, Walker2d, Ant, Humanoid (and Ant-v4).

Each reproduces its Gymnasium v5 definition with the default options: model file, frame skip,
observation layout, reward terms and weights, healthy ranges and termination, reset noise. The
1,000-step time limit is applied by `envs.wrappers.TimeLimit` (the training loop's episode_length).

Known differences from MuJoCo's C engine (mujoco and mujoco-mjx 4.1.0), measured in
tests/test_gym_parity.py and benchmarks/physics/parity_sweep.py (on 4.2.0 the parity tests pass unchanged
and the sweep's first two action seeds give the same errors to the last digit; RESULTS.md):
- Ant, Humanoid: MJX's plane-capsule contact frame is replaced by C's (`envs.mjx_contacts`); with it
  the first step's accelerations agree with C to ~1e-13 in float64.
- RK4 with free joints (Ant, Humanoid): mujoco-mjx 4.1.0 integrates the root orientation as MuJoCo C
  does (a Runge-Kutta-Munthe-Kaas correction of each stage's angular velocity). mujoco-mjx 3.17.0
  did not, which left ~1e-6 per physics step in the root quaternion; Ant's contacts amplified that to
  observation errors of order 1 within about ten steps. With 4.1.0 Ant follows C to 1e-9 over 50
  steps, which is why the project requires it.
- Humanoid: the XML asks for the PGS solver, which MJX does not have; Newton is used instead. With
  Newton in C as well, one more difference remains, its cause not found: when a foot (a sphere)
  touches the pelvis (a capsule), MJX's contact point and normal agree with C's to rounding in some
  physics steps and differ by up to ~4e-5 in others, which moves accelerations by ~5e-2 in that step.
  On MuJoCo Warp's collision (`physics="warp"`, envs/warp_physics.py) that difference is absent: in
  float32, steps from Gymnasium's state agree to 7e-3 in observations against 5.4e-2 on MJX's JAX
  implementation (tests/test_warp_physics.py).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from envs.mjx_env import MjxEnv


def _ctrl_cost(weight: float, action: jax.Array) -> jax.Array:
    return weight * jnp.sum(jnp.square(action))


class HalfCheetah(MjxEnv):
    xml_file = "half_cheetah.xml"
    frame_skip = 5
    metric_names = ("reward_forward", "reward_ctrl", "x_velocity")

    def reset_state(self, rng):
        return self.uniform_qpos_normal_qvel(rng, 0.1)

    def observation(self, data):
        return jnp.concatenate([data.qpos[1:], data.qvel])

    def reward(self, before, after, action):
        x_velocity = (after.qpos[0] - before.qpos[0]) / self.dt
        ctrl = _ctrl_cost(0.1, action)
        metrics = {"reward_forward": x_velocity, "reward_ctrl": -ctrl, "x_velocity": x_velocity}
        return x_velocity - ctrl, jnp.zeros((), bool), metrics


class _PlanarWalker(MjxEnv):
    """Hopper and Walker2d: planar, root x/z/angle joints, clipped velocities in the observation."""

    frame_skip = 4
    healthy_z_range: tuple[float, float] = (0.0, 0.0)
    healthy_angle_range: tuple[float, float] = (0.0, 0.0)
    metric_names = ("reward_forward", "reward_ctrl", "reward_survive", "x_velocity")

    def reset_state(self, rng):
        return self.uniform_noise(rng, 5e-3)

    def observation(self, data):
        return jnp.concatenate([data.qpos[1:], jnp.clip(data.qvel, -10.0, 10.0)])

    def is_healthy(self, data) -> jax.Array:
        z, angle = data.qpos[1], data.qpos[2]
        (z_low, z_high), (a_low, a_high) = self.healthy_z_range, self.healthy_angle_range
        return (z_low < z) & (z < z_high) & (a_low < angle) & (angle < a_high)

    def reward(self, before, after, action):
        x_velocity = (after.qpos[0] - before.qpos[0]) / self.dt
        healthy = self.is_healthy(after)
        survive = healthy.astype(x_velocity.dtype)
        ctrl = _ctrl_cost(1e-3, action)
        metrics = {
            "reward_forward": x_velocity,
            "reward_ctrl": -ctrl,
            "reward_survive": survive,
            "x_velocity": x_velocity,
        }
        return x_velocity + survive - ctrl, ~healthy, metrics


class Hopper(_PlanarWalker):
    xml_file = "hopper.xml"
    healthy_z_range = (0.7, float("inf"))
    healthy_angle_range = (-0.2, 0.2)

    def is_healthy(self, data):
        state = jnp.concatenate([data.qpos, data.qvel])[2:]
        in_range = jnp.all((-100.0 < state) & (state < 100.0))
        return in_range & super().is_healthy(data)


class Walker2d(_PlanarWalker):
    xml_file = "walker2d_v5.xml"
    healthy_z_range = (0.8, 2.0)
    healthy_angle_range = (-1.0, 1.0)


class Ant(MjxEnv):
    """Gymnasium's Ant-v5.

    `hip_contacts=False` drops the floor contacts of the four hip capsules (`aux_*_geom`, from the
    torso to each hip): 8 of the 25 candidate contacts and 32 of the 108 constraint rows MJX
    builds in every solve, active or not. Beyond float32 rounding (the solver sums fewer rows) it
    changes the physics only in states where a hip is within its contact margin of the floor,
    which random actions never reached (benchmarks/physics/contact_activity.py);
    benchmarks/physics/contact_filter.py measures what it changes and saves. Off by default: Gymnasium
    keeps these contacts.
    """

    xml_file = "ant.xml"
    frame_skip = 5
    observes_contact_forces = True
    contact_cost_weight = 5e-4
    pays_survival_on_termination = False
    HIP_GEOMS = ("aux_1_geom", "aux_2_geom", "aux_3_geom", "aux_4_geom")
    metric_names = (
        "reward_forward",
        "reward_ctrl",
        "reward_contact",
        "reward_survive",
        "x_velocity",
        "y_velocity",
    )
    main_body = 1

    def __init__(self, hip_contacts: bool = True, physics: str = "jax"):
        self.hip_contacts = hip_contacts
        super().__init__(physics)

    def configure_model(self, model):
        if not self.hip_contacts:
            for name in self.HIP_GEOMS:
                model.geom(name).contype = 0
                model.geom(name).conaffinity = 0

    def reset_state(self, rng):
        return self.uniform_qpos_normal_qvel(rng, 0.1)

    def _contact_forces(self, data):
        return jnp.clip(data.cfrc_ext, -1.0, 1.0)

    def observation(self, data):
        if not self.observes_contact_forces:
            return jnp.concatenate([data.qpos[2:], data.qvel])
        forces = self._contact_forces(data)[1:].ravel()
        return jnp.concatenate([data.qpos[2:], data.qvel, forces])

    def reward(self, before, after, action):
        xy_velocity = (after.xpos[self.main_body, :2] - before.xpos[self.main_body, :2]) / self.dt
        state = jnp.concatenate([after.qpos, after.qvel])
        healthy = jnp.all(jnp.isfinite(state)) & (0.2 <= after.qpos[2]) & (after.qpos[2] <= 1.0)
        survive = (healthy | self.pays_survival_on_termination).astype(xy_velocity.dtype)
        ctrl = _ctrl_cost(0.5, action)
        contact = self.contact_cost_weight * jnp.sum(jnp.square(self._contact_forces(after)))
        metrics = {
            "reward_forward": xy_velocity[0],
            "reward_ctrl": -ctrl,
            "reward_contact": -contact,
            "reward_survive": survive,
            "x_velocity": xy_velocity[0],
            "y_velocity": xy_velocity[1],
        }
        return xy_velocity[0] + survive - ctrl - contact, ~healthy, metrics


class AntV4(Ant):
    """Gymnasium's Ant-v4 with its defaults: Ant-v5 without the contact forces, neither observed
    (27 observations, not 105) nor charged (`contact_cost_weight=0`), and with the healthy reward
    paid on the step that ends an episode too (v4 pays it whenever termination is on; v5 fixed
    that). From the same state Gymnasium's two tasks agree to the bit otherwise
    (tests/test_gym_tasks.py). Most published SAC results on Ant ran without informative contact
    forces: Ant-v4 leaves them out by default, and Ant-v3 with mujoco-py 2.0 or later reads them as
    zeros (Gymnasium's Ant documentation), so its contact cost was zero too. The step skips MJX's
    `rne_postconstraint`, which only the forces need."""

    observes_contact_forces = False
    contact_cost_weight = 0.0
    pays_survival_on_termination = True


class Humanoid(MjxEnv):
    xml_file = "humanoid.xml"
    frame_skip = 5
    observes_contact_forces = True
    metric_names = ("reward_forward", "reward_ctrl", "reward_contact", "reward_survive", "x_velocity")

    def configure_model(self, model):
        import mujoco

        # MJX has no PGS solver (humanoid.xml's choice); Newton solves the same problem.
        model.opt.solver = mujoco.mjtSolver.mjSOL_NEWTON

    def reset_state(self, rng):
        return self.uniform_noise(rng, 1e-2)

    def observation(self, data):
        return jnp.concatenate(
            [
                data.qpos[2:],
                data.qvel,
                data.cinert[1:].ravel(),
                data.cvel[1:].ravel(),
                data.qfrc_actuator[6:],
                data.cfrc_ext[1:].ravel(),
            ]
        )

    def _mass_center(self, data):
        mass = jnp.asarray(self.mj_model.body_mass, data.xipos.dtype)
        return (mass @ data.xipos / jnp.sum(mass))[:2]

    def reward(self, before, after, action):
        x_velocity = ((self._mass_center(after) - self._mass_center(before)) / self.dt)[0]
        healthy = (1.0 < after.qpos[2]) & (after.qpos[2] < 2.0)
        survive = 5.0 * healthy.astype(x_velocity.dtype)
        ctrl = _ctrl_cost(0.1, after.ctrl)
        contact = jnp.minimum(5e-7 * jnp.sum(jnp.square(after.cfrc_ext)), 10.0)
        forward = 1.25 * x_velocity
        metrics = {
            "reward_forward": forward,
            "reward_ctrl": -ctrl,
            "reward_contact": -contact,
            "reward_survive": survive,
            "x_velocity": x_velocity,
        }
        return forward + survive - ctrl - contact, ~healthy, metrics
