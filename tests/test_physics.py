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


def coasting_energy(integration, damping, runs=16):
    """Kinetic energy [runs, steps] and initial energy [runs] of agents coasting (no
    action) from random starts at speed 0.9, bouncing off walls, sides and each other."""
    env = make("predator_prey", physics=Physics(integration=integration, damping=damping))
    rng = np.random.default_rng(2)
    mass = np.asarray(env.scene.column("mass"))
    ke, ke0, contacts = [], [], 0
    for _ in range(runs):
        pos = env.initial_positions(jax.random.PRNGKey(rng.integers(1 << 30)))
        direction = rng.normal(size=(2, 2))
        vel = 0.9 * direction / np.linalg.norm(direction, axis=-1, keepdims=True)
        p, v = rollout(env, pos, jnp.asarray(vel, jnp.float32), jnp.zeros((2, 2)), 60)
        ke.append(0.5 * np.sum(mass[:, None] * np.asarray(v) ** 2, axis=(1, 2)))
        ke0.append(0.5 * np.sum(mass[:, None] * vel ** 2))
        contacts += int(np.sum(np.asarray(jax.vmap(env.clearance)(p)) < 0))
    return np.array(ke), np.array(ke0), contacts


def test_contacts_create_no_energy_with_mpe_damping():
    """With MPE's damping and our (velocity-first) order, no contact ever adds kinetic
    energy. Position-first integration does add energy in these same runs."""
    ke, ke0, contacts = coasting_energy("velocity_first", 0.25)
    assert contacts > 20
    assert np.all(ke <= ke0[:, None] * (1 + 1e-6))
    ke, ke0, _ = coasting_energy("position_first", 0.25)
    assert np.any(ke > ke0[:, None] * 1.01)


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
