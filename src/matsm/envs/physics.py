"""Particle physics of the Multi-Agent Particle Environment (MPE), in pure JAX.

One core serves every particle scenario. It follows the reference implementation
(`mpe2._mpe_utils.core.World`, itself the OpenAI MPE) term by term:

* an agent's force is its action times its ``accel`` (MPE's "sensitivity");
* every pair of colliding entities pushes apart with the soft contact law
  ``f = contact_force * n * k * logaddexp(0, -(d - d_min) / k)``, ``k = contact_margin``,
  where ``d`` is the distance between the circles' centres, ``d_min`` the sum of their
  radii and ``n`` the unit vector from one to the other;
* velocity is damped by ``(1 - damping)`` each step, forces act through ``dt / mass``,
  and speed is clipped to ``max_speed``.

Walls and boxes (which MPE lacks) are axis-aligned immovable rectangles. A circle meets
a box with the same law, ``d`` being the signed distance from the circle's centre to the
box (negative inside) and ``n`` the outward normal there; outside the box this is exactly
the circle law against the box's nearest point, and inside it keeps pushing outwards
instead of dividing by zero.

The integration order is a parameter (``Physics.integration``):

* ``"velocity_first"`` (default): the original OpenAI MPE that the paper ran on,
  semi-implicit Euler: ``v <- clip(v (1 - damping) + f dt / m)``, then ``x <- x + v dt``.
* ``"position_first"``: mpe2 and JaxMARL: ``x <- x + v dt`` with the old velocity, then
  the velocity update. Positions lag one step behind the forces.

Both orders are tested step by step against mpe2 (tests/test_physics_reference.py).
Velocity-first is the default because the contact (stiffness up to
``contact_force``) is stiff for ``dt = 0.1``: explicit, position-first Euler lets the prey
tunnel through our wall and lets coasting agents gain kinetic energy in contacts, while
velocity-first does neither (tests/test_physics.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import jax.numpy as jnp

Integration = Literal["velocity_first", "position_first"]


@dataclass(frozen=True)
class Physics:
    """World constants; defaults are MPE's."""

    dt: float = 0.1
    damping: float = 0.25
    contact_force: float = 1e2
    contact_margin: float = 1e-3
    integration: Integration = "velocity_first"

    def __post_init__(self):
        if self.integration not in ("velocity_first", "position_first"):
            raise ValueError(f"unknown integration order {self.integration!r}")


@dataclass(frozen=True)
class Rect:
    """An immovable axis-aligned box: centre (x, y) and half extents (w/2, h/2)."""

    center: tuple[float, float]
    half: tuple[float, float]


@dataclass(frozen=True)
class Circle:
    """A round entity. Agents are movable circles; MPE landmarks are immovable ones."""

    size: float = 0.05
    mass: float = 1.0
    accel: float = 5.0  # MPE's default sensitivity
    max_speed: float = math.inf
    movable: bool = True
    collide: bool = True


@dataclass(frozen=True)
class Scene:
    """Static geometry: circles (the state's rows, agents first) and boxes."""

    circles: tuple[Circle, ...]
    rects: tuple[Rect, ...] = field(default_factory=tuple)

    def column(self, name: str, dtype=jnp.float32) -> jnp.ndarray:
        return jnp.asarray([getattr(c, name) for c in self.circles], dtype)


def soft_penetration(gap, margin):
    """MPE's softplus penetration ``k log(1 + exp(-gap / k))``: positive even before contact."""
    return jnp.logaddexp(0.0, -gap / margin) * margin


def circle_forces(scene: Scene, physics: Physics, pos):
    """Contact forces between circles. pos: [n, 2] -> [n, 2]."""
    n = len(scene.circles)
    size = scene.column("size", pos.dtype)
    collide = scene.column("collide", bool)
    delta = pos[:, None, :] - pos[None, :, :]  # [n, n, 2]: from b to a
    pair = collide[:, None] & collide[None, :] & ~jnp.eye(n, dtype=bool)
    dist = jnp.sqrt(jnp.sum(jnp.square(jnp.where(pair[..., None], delta, 1.0)), -1))
    pen = soft_penetration(dist - (size[:, None] + size[None, :]), physics.contact_margin)
    force = physics.contact_force * delta / dist[..., None] * pen[..., None]
    return jnp.sum(jnp.where(pair[..., None], force, 0.0), axis=1)


def rect_distance(rects: tuple[Rect, ...], pos):
    """Signed distance from points to boxes and the outward normal there.

    pos: [n, 2] -> (distance [n, B], normal [n, B, 2]).
    """
    center = jnp.asarray([r.center for r in rects], pos.dtype)
    half = jnp.asarray([r.half for r in rects], pos.dtype)
    d = pos[:, None, :] - center[None]  # [n, B, 2]
    q = jnp.abs(d) - half  # per-axis distance outside the box faces
    sign = jnp.where(d >= 0, 1.0, -1.0).astype(pos.dtype)
    out = jnp.maximum(q, 0.0)
    out_norm = jnp.sqrt(jnp.sum(jnp.square(out), -1))
    outside = out_norm > 0
    inside_dist = jnp.max(q, -1)  # <= 0 inside: minus the depth below the nearest face
    nearest_face = _argmax_one_hot(q)
    normal = jnp.where(
        outside[..., None],
        out / jnp.where(outside, out_norm, 1.0)[..., None] * sign,
        nearest_face * sign,
    )
    return jnp.where(outside, out_norm, inside_dist), normal


def _argmax_one_hot(q):
    """One-hot of the last axis' argmax, as the dtype of q."""
    return (jnp.arange(q.shape[-1]) == jnp.argmax(q, -1)[..., None]).astype(q.dtype)


def rect_forces(scene: Scene, physics: Physics, pos):
    """Contact forces from the boxes on the circles. pos: [n, 2] -> [n, 2]."""
    if not scene.rects:
        return jnp.zeros_like(pos)
    dist, normal = rect_distance(scene.rects, pos)
    size = scene.column("size", pos.dtype)
    pen = soft_penetration(dist - size[:, None], physics.contact_margin)
    force = jnp.sum(physics.contact_force * normal * pen[..., None], axis=1)
    return jnp.where(scene.column("collide", bool)[:, None], force, 0.0)


def contact_forces(scene: Scene, physics: Physics, pos):
    return circle_forces(scene, physics, pos) + rect_forces(scene, physics, pos)


def step(scene: Scene, physics: Physics, pos, vel, action):
    """One world step.

    pos, vel: [n, 2] for all circles; action: [n_agents, 2] for the first circles
    (the agents), in the units of MPE's ``action.u`` before scaling by ``accel``.
    Returns the new (pos, vel).
    """
    n_agents = action.shape[0]
    movable = scene.column("movable", bool)[:, None]
    accel = scene.column("accel", pos.dtype)[:n_agents, None]
    drive = jnp.zeros_like(pos).at[:n_agents].set(action * accel)
    force = drive + contact_forces(scene, physics, pos)
    if physics.integration == "position_first":
        new_pos = pos + vel * physics.dt
    new_vel = vel * (1 - physics.damping) + force / scene.column("mass", pos.dtype)[:, None] * physics.dt
    new_vel = clip_speed(new_vel, scene.column("max_speed", pos.dtype))
    if physics.integration == "velocity_first":
        new_pos = pos + new_vel * physics.dt
    return jnp.where(movable, new_pos, pos), jnp.where(movable, new_vel, vel)


def clip_speed(vel, max_speed):
    """Rescale velocities faster than max_speed [n] to exactly max_speed."""
    speed = jnp.sqrt(jnp.sum(jnp.square(vel), -1))
    over = speed > max_speed
    scale = jnp.where(over, max_speed / jnp.where(over, speed, 1.0), 1.0)
    return vel * scale[:, None]
