"""Box contacts and conservation properties of the particle core."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from matsm.envs import make, physics
from matsm.envs.physics import Circle, Physics, Rect, Scene

ORDERS = ["velocity_first", "position_first"]


def rollout(env, pos, vel, action, steps):
    """Positions and velocities [steps, n, 2] under a constant action [n_agents, 2]."""
    def body(c, _):
        c = env.step_physics(*c, action)
        return c, c
    return jax.lax.scan(body, (pos, vel), None, length=steps)[1]


@pytest.mark.parametrize(("name", "integration"), [
    ("predator_prey", "velocity_first"), ("box_bumper", "velocity_first"), ("box_bumper", "position_first")])
def test_no_tunnelling_through_the_wall_at_max_speed(name, integration):
    """Each agent, launched at its max speed and pushing at full force into the wall from
    many angles, never gets its centre to the wall's midline, and crosses that line only
    around the wall's ends (sliding along it is allowed). With position-first integration
    the prey does tunnel through the predator-prey wall (test below)."""
    env = make(name, physics=Physics(integration=integration))
    wall = env.config.wall
    across = 0 if name == "predator_prey" else 1  # the axis along which the wall is thin
    c, h = np.array(wall.center), np.array(wall.half)
    angles = jnp.linspace(-1.2, 1.2, 49)
    for agent in range(2):
        def launch(a):
            d = jnp.array([jnp.cos(a), jnp.sin(a)])
            if across == 1:  # box bumper: come down from above
                d = jnp.array([jnp.sin(a), -jnp.cos(a)])
            start = jnp.asarray(c) - d * (h[across] + 0.3) / jnp.abs(d[across])
            parked = jnp.array([[0.8, 0.8], [-0.8, 0.8]])
            pos = parked.at[agent].set(start)
            vel = jnp.zeros((2, 2)).at[agent].set(d * env.scene.circles[agent].max_speed)
            act = jnp.zeros((2, 2)).at[agent].set(d)
            p, _ = rollout(env, pos, vel, act, 80)
            depth = -physics.rect_distance((wall,), p[:, agent])[0][:, 0]
            side = jnp.sign(p[:, agent, across] - c[across])
            beside = jnp.abs(p[:, agent, 1 - across] - c[1 - across]) < h[1 - across]
            crossed = (side[1:] != side[:-1]) & (beside[1:] | beside[:-1])
            return depth, jnp.any(crossed)
        depth, crossed = jax.vmap(launch)(angles)
        radius = env.scene.circles[agent].size
        assert float(depth.max()) > -radius, "the agents must reach the wall"
        assert float(depth.max()) < h[across], f"agent {agent}'s centre reached the midline"
        assert not bool(crossed.any()), f"agent {agent} passed through the wall"


def test_position_first_lets_the_fast_prey_tunnel():
    """Why velocity-first is our default: explicit (position-first) Euler is unstable for the
    stiff contact at the prey's speed, and the prey ends up inside or beyond the wall."""
    wall = make("predator_prey").config.wall
    crossed = {}
    for order in ORDERS:
        env = make("predator_prey", physics=Physics(integration=order))
        d = jnp.array([np.cos(-0.2), np.sin(-0.2)])
        pos = jnp.array([[0.8, 0.8], [-0.5, 0.06]])
        p, _ = rollout(env, pos, jnp.zeros((2, 2)).at[1].set(1.3 * d), jnp.zeros((2, 2)).at[1].set(d), 20)
        crossed[order] = bool(jnp.any(p[:, 1, 0] > wall.center[0]))
    assert crossed == {"velocity_first": False, "position_first": True}


def test_circle_forces_are_equal_and_opposite():
    rng = np.random.default_rng(0)
    scene = Scene(circles=tuple(Circle(size=s) for s in rng.uniform(0.05, 0.3, 5)))
    for _ in range(20):
        pos = jnp.asarray(rng.uniform(-0.3, 0.3, (5, 2)))
        f = physics.circle_forces(scene, Physics(), pos)
        assert float(jnp.abs(f).max()) > 1.0, "the circles should overlap"
        np.testing.assert_allclose(np.sum(f, 0), 0.0, atol=1e-3 * float(jnp.abs(f).max()))


def test_box_forces_mirror_the_geometry_and_push_outwards():
    wall = Rect((0.3, -0.2), (0.2, 0.5))
    scene = Scene(circles=(Circle(size=0.1),) * 64, rects=(wall,))
    rng = np.random.default_rng(1)
    pos = rng.uniform(-0.3, 0.9, (64, 2))
    mirror = np.array([2 * wall.center[0], 0.0]) + pos * np.array([-1.0, 1.0])
    f = np.asarray(physics.rect_forces(scene, Physics(), jnp.asarray(pos)))
    f_mirror = np.asarray(physics.rect_forces(scene, Physics(), jnp.asarray(mirror)))
    np.testing.assert_allclose(f_mirror, f * np.array([-1.0, 1.0]), rtol=1e-4, atol=1e-4)
    # The force points away from the box centre along the normal: positive work outwards.
    away = np.sum(f * (pos - np.array(wall.center)), -1)
    touching = np.linalg.norm(f, axis=-1) > 1e-3
    assert touching.sum() > 10 and np.all(away[touching] > 0)


def contact_potential(env, pos):
    """The potential energy of the soft contacts, pos [S, n, 2] -> [S] (float64, numpy).

    Each contact's force is contact_force * k * softplus(-gap / k) along the normal, the
    gradient of U(gap) = contact_force * k^2 * -Li2(-exp(-gap / k)); Li2(x) = spence(1 - x).
    """
    from scipy.special import spence

    k, cf = env.physics.contact_margin, env.physics.contact_force
    size = env.scene.column("size")
    i, j, _ = env.scene.pairs
    s = pos.shape[0]
    to_rects = np.asarray(physics.rect_distance(env.scene.rects, jnp.asarray(pos.reshape(-1, 2)))[0])
    gaps = np.concatenate([
        np.linalg.norm(pos[:, i] - pos[:, j], axis=-1) - size[i] - size[j],
        (to_rects.reshape(s, len(size), -1) - size[None, :, None]).reshape(s, -1),
        (env.arena - np.abs(pos) - size[None, :, None]).reshape(s, -1)], 1)
    return cf * k * k * np.sum(-spence(1 + np.exp(-gaps / k)), 1)


def test_contact_law_is_conservative():
    """No energy from the law itself: the work of the contact force around closed loops that
    run through the wall's face and corner, into it, and into the arena's side, is zero."""
    env = make("predator_prey")
    wall = env.config.wall
    corner = np.array(wall.center) + np.array(wall.half)
    loops = [(corner, 0.06), (np.array([wall.center[0] - wall.half[0], 0.1]), 0.05),
             (np.array([wall.center[0], 0.2]), 0.15), (np.array([0.95, -0.3]), 0.04)]
    theta = np.linspace(0, 2 * np.pi, 20001)
    for centre, radius in loops:
        path = centre + radius * np.stack([np.cos(theta), 0.6 * np.sin(theta)], -1)
        pos = np.stack([path, np.broadcast_to([-0.8, -0.8], path.shape)], 1)  # the prey parked away
        with jax.enable_x64(True):
            f = np.asarray(jax.vmap(lambda p: physics.contact_forces(env.scene, env.physics, p))(jnp.asarray(pos)))
        dl = np.diff(path, axis=0)
        work = 0.5 * (f[1:, 0] + f[:-1, 0]) * dl
        assert np.abs(work).sum() > 1e-3, "the loop must meet the contact"
        assert abs(work.sum()) < 1e-3 * np.abs(work).sum()  # quadrature error at the normal's kinks


def test_damped_energy_never_exceeds_the_start():
    """Coasting agents (no action) bouncing off the wall, the sides and each other, with MPE's
    damping and our order: kinetic plus contact energy never exceeds its starting value.
    (The time stepping itself is not energy-conserving at dt = 0.1: undamped, a step can
    add energy in a squeeze between two bodies. That is MPE's, and mpe2's.)"""
    env = make("predator_prey")
    runs = 100
    pos = jax.vmap(env.initial_positions)(jax.random.split(jax.random.PRNGKey(0), runs))
    direction = np.random.default_rng(2).normal(size=(runs, 2, 2))
    vel = jnp.asarray(0.9 * direction / np.linalg.norm(direction, axis=-1, keepdims=True), jnp.float32)
    p, v = jax.jit(jax.vmap(lambda x, y: rollout(env, x, y, jnp.zeros((2, 2)), 60)))(pos, vel)
    p = np.concatenate([np.asarray(pos)[:, None], np.asarray(p)], 1).astype(np.float64)  # [runs, 61, 2, 2]
    v = np.concatenate([np.asarray(vel)[:, None], np.asarray(v)], 1).astype(np.float64)
    kinetic = 0.5 * np.sum(env.scene.column("mass")[:, None] * v ** 2, (2, 3))
    energy = kinetic + contact_potential(env, p.reshape(-1, 2, 2)).reshape(runs, -1)
    assert np.all(energy[:, 1:] <= energy[:, :1])
    contacts = int(np.sum(np.asarray(jax.vmap(env.clearance)(jnp.asarray(p.reshape(-1, 2, 2), jnp.float32))) < 0))
    assert contacts > 100


def test_head_on_bounce_without_damping_returns_at_most_the_incoming_speed():
    """A face-on bounce off the wall, undamped, in the velocity-first order: the soft
    contact is a spring, and the agent leaves no faster than it came."""
    env = make("predator_prey", physics=Physics(damping=0.0))
    wall = env.config.wall
    for speed in (0.2, 0.5, 1.0):
        pos = jnp.array([[wall.center[0] - wall.half[0] - 0.3, 0.0], [0.8, 0.8]])
        vel = jnp.array([[speed, 0.0], [0.0, 0.0]])
        p, v = rollout(env, pos, vel, jnp.zeros((2, 2)), 20)
        assert float(v[:, 0, 0].min()) < 0, "the agent bounced back"
        assert float(jnp.abs(v[:, 0, 0]).max()) <= speed * (1 + 1e-5)
