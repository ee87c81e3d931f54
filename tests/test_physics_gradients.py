"""The physics is differentiable everywhere a planner may start: at rest, against a wall."""

import jax
import jax.numpy as jnp
import numpy as np

from matsm.envs import make


def test_gradients_are_finite_at_rest_and_in_contact_and_match_finite_differences():
    env = make("predator_prey")

    def final(u, pos):
        def body(c, a):
            return env.step_physics(*c, a), None
        (p, _), _ = jax.lax.scan(body, (pos, jnp.zeros_like(pos)), jnp.broadcast_to(u, (8, 2, 2)))
        return jnp.sum(p[0] ** 2)

    for pos in (jnp.array([[-0.5, 0.0], [0.6, 0.3]]), jnp.array([[-0.27, 0.1], [0.6, 0.3]])):  # free, touching
        u = jnp.array([[0.7, 0.2], [0.0, 0.0]])
        g = jax.grad(final)(u, pos)
        assert bool(jnp.all(jnp.isfinite(g)))
        eps = 1e-3
        for i in range(2):
            du = jnp.zeros_like(u).at[0, i].set(eps)
            fd = (final(u + du, pos) - final(u - du, pos)) / (2 * eps)
            np.testing.assert_allclose(g[0, i], fd, rtol=2e-2, atol=1e-4)
        assert bool(jnp.all(jnp.isfinite(jax.grad(final)(jnp.zeros((2, 2)), pos))))
