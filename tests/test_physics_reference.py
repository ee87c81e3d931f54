"""Our particle core against the reference MPE implementation (mpe2), step by step.

The scene is simple_tag with one predator, one prey and one obstacle, all circles.
Episodes start in a small square so that agents hit each other and the obstacle often.
mpe2 integrates position first; for our default order we give mpe2's World the
integration step of the original OpenAI MPE (copied below), everything else unchanged.
"""

import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from matsm.envs import physics
from matsm.envs.physics import Circle, Physics, Scene

mpe2_tag = pytest.importorskip("mpe2.simple_tag.simple_tag")

EPISODES, STEPS = 200, 50


def openai_integrate_state(self, p_force):
    """multiagent/core.py of openai/multiagent-particle-envs: velocity first."""
    for i, entity in enumerate(self.entities):
        if not entity.movable:
            continue
        entity.state.p_vel = entity.state.p_vel * (1 - self.damping)
        if p_force[i] is not None:
            entity.state.p_vel += (p_force[i] / entity.mass) * self.dt
        if entity.max_speed is not None:
            speed = np.sqrt(np.square(entity.state.p_vel[0]) + np.square(entity.state.p_vel[1]))
            if speed > entity.max_speed:
                entity.state.p_vel = entity.state.p_vel / speed * entity.max_speed
        entity.state.p_pos += entity.state.p_vel * self.dt


def reference_world(integration):
    world = mpe2_tag.Scenario().make_world(num_good=1, num_adversaries=1, num_obstacles=1)
    if integration == "velocity_first":
        world.integrate_state = types.MethodType(openai_integrate_state, world)
    return world


def scene_of(world) -> Scene:
    return Scene(circles=tuple(
        Circle(size=e.size, mass=e.mass, accel=getattr(e, "accel", None) or 0.0,
               max_speed=e.max_speed if e.max_speed is not None else np.inf,
               movable=e.movable, collide=e.collide)
        for e in world.entities))


def random_episodes(seed):
    rng = np.random.default_rng(seed)
    pos0 = rng.uniform(-0.4, 0.4, (EPISODES, 3, 2))
    vel0 = np.concatenate([rng.uniform(-1, 1, (EPISODES, 2, 2)), np.zeros((EPISODES, 1, 2))], 1)
    actions = rng.uniform(-1, 1, (EPISODES, STEPS, 2, 2))
    return pos0, vel0, actions


def run_reference(world, pos0, vel0, actions):
    out = np.zeros((EPISODES, STEPS, 3, 2, 2))
    for e in range(EPISODES):
        for i, ent in enumerate(world.entities):
            ent.state.p_pos, ent.state.p_vel = pos0[e, i].copy(), vel0[e, i].copy()
        for t in range(STEPS):
            for i, agent in enumerate(world.agents):
                agent.action.u = actions[e, t, i] * agent.accel  # what SimpleEnv._set_action does
                agent.action.c = np.zeros(world.dim_c)
            world.step()
            for i, ent in enumerate(world.entities):
                out[e, t, i] = ent.state.p_pos, ent.state.p_vel
    return out


def run_ours(scene, phys, pos0, vel0, actions):
    def episode(pos, vel, acts):
        def body(carry, a):
            p, v = physics.step(scene, phys, *carry, a)
            return (p, v), jnp.stack([p, v], axis=1)
        return jax.lax.scan(body, (pos, vel), acts)[1]
    return np.asarray(jax.jit(jax.vmap(episode))(pos0, vel0, actions))


def contact_steps(scene, out):
    """How many recorded states have two circles within contact distance."""
    pos = out[:, :, :, 0]
    size = np.array([c.size for c in scene.circles])
    gap = np.linalg.norm(pos[:, :, :, None] - pos[:, :, None], axis=-1) - size[:, None] - size[None]
    return int(np.sum(np.any((gap < 0) & ~np.eye(3, dtype=bool), axis=(-1, -2))))


@pytest.mark.parametrize("integration", ["velocity_first", "position_first"])
def test_matches_mpe2_float64(integration):
    world = reference_world(integration)
    scene = scene_of(world)
    phys = Physics(dt=world.dt, damping=world.damping, contact_force=world.contact_force,
                   contact_margin=world.contact_margin, integration=integration)
    pos0, vel0, actions = random_episodes(seed=1 if integration == "velocity_first" else 2)
    ref = run_reference(world, pos0, vel0, actions)
    with jax.enable_x64(True):
        ours = run_ours(scene, phys, pos0, vel0, actions)
    assert ours.dtype == np.float64
    assert contact_steps(scene, ref) > EPISODES * STEPS // 20, "the episodes should exercise contacts"
    np.testing.assert_allclose(ours, ref, atol=1e-5, rtol=0)


def test_matches_mpe2_float32_short_horizon():
    """In float32 (our default) the first 10 steps agree to 1e-5 as well."""
    world = reference_world("position_first")
    phys = Physics(integration="position_first")
    pos0, vel0, actions = random_episodes(seed=3)
    ref = run_reference(world, pos0, vel0, actions)
    ours = run_ours(scene_of(world), phys, *(np.float32(a) for a in (pos0, vel0, actions)))
    np.testing.assert_allclose(ours[:, :10], ref[:, :10], atol=1e-5, rtol=0)
