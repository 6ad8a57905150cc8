"""Contact generation that matches MuJoCo's C engine where MJX's differs.

Plane-capsule contacts: both engines return one contact per capsule end, with the plane normal as the
first axis of the contact frame and the capsule axis, projected onto the plane, as the second. MuJoCo
C (`mjc_PlaneCapsule` + `mju_makeFrame`) falls back to a default tangent only when the *unprojected*
axis is degenerate, so it always uses the projected capsule axis; MJX (3.17 and 4.1) falls back to
(0, 1, 0) or (0, 0, 1) whenever the *projected* axis is shorter than 0.5, i.e. whenever the capsule
is tilted more than 60 degrees from the plane. With the pyramidal friction cone (MuJoCo's default)
the friction pyramid's orientation changes the contact forces, so steep legs (Ant's ankles,
Humanoid's shins) get different dynamics in MJX than in C. `install()` swaps in a plane-capsule
routine with C's rule.

This uses MJX's private collision table (`mujoco.mjx._src.collision_driver`), replaced process-wide;
it is installed by the project's MJX environments and leaves every other geometry pair untouched.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from mujoco.mjx._src import collision_driver, collision_primitive
from mujoco.mjx._src.types import GeomType

_installed = False


@collision_primitive.collider(ncon=2)
def plane_capsule(plane, cap):
    """Two contacts (one per capsule end) with MuJoCo C's contact frame."""
    normal, axis = plane.mat[:, 2], cap.mat[:, 2]
    tangent = axis - normal * jnp.dot(normal, axis)
    tangent_norm = jnp.linalg.norm(tangent)
    # A capsule exactly perpendicular to the plane has no projected axis; C's mju_normalize3 then
    # returns (1, 0, 0) before re-orthogonalising. Any unit vector orthogonal to the normal would do.
    fallback = jnp.where(jnp.abs(normal[0]) < 0.9, jnp.array([1.0, 0.0, 0.0]), jnp.array([0.0, 1.0, 0.0]))
    fallback = fallback - normal * jnp.dot(normal, fallback)
    tangent = jnp.where(
        tangent_norm > 1e-12, tangent / jnp.maximum(tangent_norm, 1e-12), fallback / jnp.linalg.norm(fallback)
    )
    frame = jnp.stack([normal, tangent, jnp.cross(normal, tangent)])[None]
    segment = axis * cap.size[1]
    contacts = []
    for end in (cap.pos + segment, cap.pos - segment):
        # Sphere at the capsule end against the plane: depth along the normal, point midway.
        dist = jnp.dot(end - plane.pos, normal) - cap.size[0]
        pos = end - normal * (cap.size[0] + 0.5 * dist)
        contacts.append((dist[None], pos[None], frame))
    return jax.tree.map(lambda *x: jnp.concatenate(x), *contacts)


def install() -> None:
    """Makes every MJX model in this process use `plane_capsule` for plane-capsule pairs."""
    global _installed
    if not _installed:
        collision_driver._COLLISION_FUNC[(GeomType.PLANE, GeomType.CAPSULE)] = plane_capsule
        _installed = True
