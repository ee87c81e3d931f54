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
``contact_force``) is stiff for ``dt = 0.1``: with explicit, position-first Euler the prey
tunnels through our wall, with velocity-first it does not (tests/test_physics.py). The
contact law is conservative (no work around closed loops), but neither order conserves
energy at this time step: undamped, a step can add energy when a body is squeezed between
two others; with MPE's damping the total never exceeded its start in our tests.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Literal

import jax.numpy as jnp
import numpy as np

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
        if not (self.dt > 0 and 0 <= self.damping <= 1 and self.contact_force >= 0 and self.contact_margin > 0):
            raise ValueError("physics needs dt > 0, damping in [0, 1], contact_force >= 0 and contact_margin > 0")


@dataclass(frozen=True)
class Rect:
    """An immovable axis-aligned box: centre (x, y) and half extents (w/2, h/2)."""

    center: tuple[float, float]
    half: tuple[float, float]

    def __post_init__(self):
        if not all(h > 0 for h in self.half):
            raise ValueError(f"a box's half extents must be positive, got {self.half}")


@dataclass(frozen=True)
class Circle:
    """A round entity. Agents are movable circles; MPE landmarks are immovable ones."""

    size: float = 0.05
    mass: float = 1.0
    accel: float = 5.0  # MPE's default sensitivity
    max_speed: float = math.inf
    movable: bool = True
    collide: bool = True

    def __post_init__(self):
        if not (self.size > 0 and self.mass > 0 and self.accel >= 0 and self.max_speed > 0):
            raise ValueError(f"a circle needs size, mass and max_speed > 0 and accel >= 0, got {self}")


@dataclass(frozen=True)
class Scene:
    """Static geometry: circles (the state's rows, agents first), boxes, and optionally the
    arena's sides, walls at |x| = arena and |y| = arena that meet circles with the same law."""

    circles: tuple[Circle, ...]
    rects: tuple[Rect, ...] = field(default_factory=tuple)
    arena: float | None = None

    def column(self, name: str) -> np.ndarray:
        """One property of every circle, e.g. column("size"): [n] (a constant under jit).

        Args:
            name: a ``Circle`` field.

        Returns:
            Its values, numpy [n], in the circles' order.
        """
        return np.array([getattr(c, name) for c in self.circles])

    @cached_property
    def pairs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Colliding pairs i < j as index arrays (i, j) and their incidence [n, P, 1]:
        +1 at (i, p), -1 at (j, p), so that ``sum(incidence * f_p, 1)`` adds f_p to i and -f_p to j."""
        n = len(self.circles)
        ij = [(i, j) for i in range(n) for j in range(i + 1, n)
              if self.circles[i].collide and self.circles[j].collide]
        i, j = (np.array(x, int) for x in zip(*ij)) if ij else (np.zeros(0, int),) * 2
        incidence = np.zeros((n, len(ij), 1), np.float32)
        incidence[i, np.arange(len(ij))] = 1.0
        incidence[j, np.arange(len(ij))] = -1.0
        return i, j, incidence


def soft_penetration(gap, margin):
    """MPE's softplus penetration ``k log(1 + exp(-gap / k))``: positive even before contact.

    Written out as logaddexp(0, x) = max(x, 0) + log1p(exp(-|x|)), without jnp.logaddexp's
    handling of infinities, which costs time and never applies here.

    Args:
        gap: distances between the surfaces (negative where they overlap), any shape.
        margin: k, the contact margin.

    Returns:
        The penetrations, of ``gap``'s shape.
    """
    x = -gap / margin
    return (jnp.maximum(x, 0.0) + jnp.log1p(jnp.exp(-jnp.abs(x)))) * margin


def circle_forces(scene: Scene, physics: Physics, pos):
    """Contact forces between circles.

    Args:
        scene: the geometry (its colliding ``pairs``).
        physics: the world constants (``contact_force``, ``contact_margin``).
        pos: the circles' positions [n, 2].

    Returns:
        Each circle's contact force from the others [n, 2].
    """
    i, j, incidence = scene.pairs
    if len(i) == 0:
        return jnp.zeros_like(pos)
    size = scene.column("size")
    delta = pos[i] - pos[j]  # [P, 2]: from j to i
    dist = jnp.sqrt(jnp.sum(jnp.square(delta), -1, keepdims=True))
    pen = soft_penetration(dist - (size[i] + size[j])[:, None], physics.contact_margin)
    f = physics.contact_force * delta / jnp.maximum(dist, 1e-12) * pen
    return jnp.sum(incidence.astype(pos.dtype) * f[None], axis=1)


def rect_distance(rects: tuple[Rect, ...], pos):
    """Signed distance from points to boxes and the outward normal there.

    Args:
        rects: the B boxes.
        pos: the points [n, 2].

    Returns:
        The signed distances [n, B] (negative inside) and the outward normals [n, B, 2].
    """
    center = np.array([r.center for r in rects])
    half = np.array([r.half for r in rects])
    d = pos[:, None, :] - center[None]  # [n, B, 2]
    sign = jnp.where(d >= 0, 1.0, -1.0).astype(pos.dtype)
    q = jnp.abs(d) - half  # per-axis distance outside the box faces
    out = jnp.maximum(q, 0.0)
    squared = jnp.sum(jnp.square(out), -1, keepdims=True)
    outside = squared > 0
    out_norm = jnp.sqrt(jnp.where(outside, squared, 1.0))  # 1 where unused: finite gradients inside
    # Inside, the nearest face is the one with the largest (least negative) q.
    x_face = q[..., :1] >= q[..., 1:]
    face = jnp.concatenate([x_face, ~x_face], -1).astype(pos.dtype)
    normal = sign * jnp.where(outside, out / out_norm, face)
    dist = jnp.where(outside, out_norm, jnp.max(q, -1, keepdims=True))
    return dist[..., 0], normal


def rect_forces(scene: Scene, physics: Physics, pos):
    """Contact forces from the boxes on the circles.

    Args:
        scene: the geometry (its ``rects``).
        physics: the world constants (``contact_force``, ``contact_margin``).
        pos: the circles' positions [n, 2].

    Returns:
        Each circle's force from the boxes [n, 2] (zeros without boxes).
    """
    if not scene.rects:
        return jnp.zeros_like(pos)
    dist, normal = rect_distance(scene.rects, pos)
    size = scene.column("size")
    pen = soft_penetration(dist - size[:, None], physics.contact_margin)
    return jnp.sum(physics.contact_force * normal * pen[..., None], axis=1)


def arena_forces(scene: Scene, physics: Physics, pos):
    """Contact forces from the arena's sides: per axis, the circle law against the nearer side.

    The farther side's term, k log(1 + exp(-gap / k)) with a gap of nearly the arena's
    width, is below the smallest float64 and is left out.

    Args:
        scene: the geometry (its ``arena``).
        physics: the world constants (``contact_force``, ``contact_margin``).
        pos: the circles' positions [n, 2].

    Returns:
        Each circle's force from the sides [n, 2] (zeros without an arena).
    """
    if scene.arena is None:
        return jnp.zeros_like(pos)
    size = scene.column("size")[:, None]
    pen = soft_penetration(scene.arena - jnp.abs(pos) - size, physics.contact_margin)
    return -physics.contact_force * jnp.sign(pos) * pen


def arena_distance(scene: Scene, pos):
    """Distance from circle centres to the nearest side of the arena: [n].

    Args:
        scene: the geometry, with an arena.
        pos: the circles' centres [n, 2].

    Returns:
        The distances [n] (negative outside).
    """
    assert scene.arena is not None, "a scene without an arena has no sides"
    return jnp.min(scene.arena - jnp.abs(pos), -1)


def contact_forces(scene: Scene, physics: Physics, pos):
    """All contact forces on the circles: from the other circles, the boxes and the arena's sides.

    Args:
        scene: the geometry.
        physics: the world constants (``contact_force``, ``contact_margin``).
        pos: the circles' positions [n, 2].

    Returns:
        Each circle's contact force [n, 2], zero on circles that do not collide.
    """
    force = circle_forces(scene, physics, pos) + rect_forces(scene, physics, pos) + arena_forces(scene, physics, pos)
    collide = scene.column("collide")
    return force if collide.all() else jnp.where(collide[:, None], force, 0.0)


def step(scene: Scene, physics: Physics, pos, vel, action):
    """One world step.

    Args:
        scene: the geometry and the circles' kinematics.
        physics: the world constants (``dt``, ``damping``, the contact law, ``integration``).
        pos: all circles' positions [n, 2].
        vel: all circles' velocities [n, 2].
        action: the agents' actions [n_agents, 2], for the first circles (the agents), in the
            units of MPE's ``action.u`` before scaling by ``accel``.

    Returns:
        The new positions and velocities, [n, 2] each (unchanged for immovable circles).
    """
    n_agents = action.shape[0]
    accel = scene.column("accel")[:n_agents, None]
    drive = action * accel
    if n_agents < len(scene.circles):
        drive = jnp.concatenate([drive, jnp.zeros((len(scene.circles) - n_agents, 2), pos.dtype)])
    force = drive + contact_forces(scene, physics, pos)
    mass = scene.column("mass")[:, None]
    if physics.integration == "position_first":
        new_pos = pos + vel * physics.dt
    new_vel = vel * (1 - physics.damping) + force / mass * physics.dt
    new_vel = clip_speed(new_vel, scene.column("max_speed"))
    if physics.integration == "velocity_first":
        new_pos = pos + new_vel * physics.dt
    movable = scene.column("movable")
    if movable.all():
        return new_pos, new_vel
    return jnp.where(movable[:, None], new_pos, pos), jnp.where(movable[:, None], new_vel, vel)


def clip_speed(vel, max_speed):
    """Rescale velocities faster than max_speed [n] to exactly max_speed.

    Args:
        vel: the velocities [n, 2].
        max_speed: each one's top speed [n] (inf: unbounded).

    Returns:
        The velocities [n, 2].
    """
    speed = jnp.sqrt(jnp.maximum(jnp.sum(jnp.square(vel), -1, keepdims=True), 1e-30))  # finite gradients at rest
    over = speed > max_speed[:, None]
    return jnp.where(over, vel * (max_speed[:, None] / jnp.where(over, speed, 1.0)), vel)
