"""The disentanglement terms against closed forms, and on a toy whose true generator is disentangled."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from matsm.models.config import JointConfig
from matsm.models.disentangle import block_tangents, cross_ratios, jacobian_norms, jacobian_sq_norms, mi_lower_bound
from matsm.models.kinds import JointTSM
from matsm.models.tsm import TSMConfig


def linear_gaussian(key, a, sigma, n):
    """z ~ N(0, I), v = A z + sigma * eps; and the exact posterior's mean and log-variance
    when A's columns are orthogonal (then the posterior is diagonal)."""
    kz, ke = jax.random.split(key)
    z = jax.random.normal(kz, (n, a.shape[1]))
    v = z @ a.T + sigma * jax.random.normal(ke, (n, a.shape[0]))
    precision = 1.0 + jnp.sum(a * a, 0) / sigma ** 2  # diagonal of I + A^T A / sigma^2
    mean = (v @ a) / sigma ** 2 / precision
    return z, v, mean, jnp.broadcast_to(-jnp.log(precision), z.shape)


def test_mi_bound_is_tight_at_the_true_posterior_and_below_it_elsewhere():
    q, _ = np.linalg.qr(np.random.default_rng(0).normal(size=(6, 3)))
    a = jnp.asarray(q * np.array([2.0, 1.0, 0.3]))  # orthogonal columns of different lengths
    sigma = 0.5
    exact = 0.5 * np.sum(np.log(1 + np.sum(np.asarray(a) ** 2, 0) / sigma ** 2))  # I(Z; V) in nats
    z, v, mean, logvar = linear_gaussian(jax.random.PRNGKey(0), a, sigma, 200_000)
    tight = float(jnp.mean(mi_lower_bound(z, mean, logvar)))
    assert tight == pytest.approx(exact, abs=0.02)
    assert float(jnp.mean(mi_lower_bound(z, 0.7 * mean, logvar))) < exact - 0.1  # a worse q: a looser bound
    assert float(jnp.mean(mi_lower_bound(z, mean, logvar + 0.5))) < exact - 0.05

    # an auxiliary encoder trained on the bound (linear, as the true posterior is) approaches I from below
    params = {"w": jnp.zeros((6, 3)), "logvar": jnp.zeros(3)}
    opt = optax.adam(0.05)
    state = opt.init(params)

    @jax.jit
    def step(params, state, key):
        z, v, _, _ = linear_gaussian(key, a, sigma, 4096)
        loss, g = jax.value_and_grad(lambda p: -jnp.mean(mi_lower_bound(z, v @ p["w"], p["logvar"])))(params)
        updates, state = opt.update(g, state)
        return optax.apply_updates(params, updates), state

    for i in range(400):
        params, state = step(params, state, jax.random.PRNGKey(i + 1))
    learned = float(jnp.mean(mi_lower_bound(z, v @ params["w"], params["logvar"])))
    assert exact - 0.05 < learned < exact + 0.02


def test_jvp_estimate_matches_exact_jacobian():
    """The random-direction estimate converges to the exact squared Frobenius norm, and the
    exact mode equals jax.jacfwd's, per sample and per block."""
    k = jax.random.split(jax.random.PRNGKey(0), 3)
    w1, w2 = jax.random.normal(k[0], (7, 9)), jax.random.normal(k[1], (9, 5))

    def f(z):  # [B, 7] -> ([B, 5], [B, 2, 3])
        h = jnp.tanh(z @ w1) @ w2
        return h, jnp.sin(z[:, :6]).reshape(-1, 2, 3) * h[:, :1, None]

    z = jax.random.normal(k[2], (4, 7))
    block = slice(2, 5)
    full = [jax.vmap(jax.jacfwd(lambda x: tuple(o[0] for o in f(x[None]))))(z)[i] for i in (0, 1)]
    want = [np.sum(np.asarray(j)[..., block].reshape(4, -1) ** 2, -1) for j in full]
    exact = jacobian_sq_norms(f, z, block_tangents(None, 4, 7, block, "exact", 0), "exact")
    for got, w in zip(exact, want):
        np.testing.assert_allclose(got, w, rtol=1e-5)
    estimate = jacobian_sq_norms(f, z, block_tangents(jax.random.PRNGKey(1), 4, 7, block, "random", 20000),
                                 "random")
    for got, w in zip(estimate, want):
        np.testing.assert_allclose(got, w, rtol=0.05)
    one = jacobian_sq_norms(f, z, block_tangents(jax.random.PRNGKey(2), 4, 7, block, "random", 1), "random")
    assert not np.allclose(one[0], want[0], rtol=0.05)  # a single direction is an estimate, not the value


H = 4
TOY = TSMConfig(horizon=H, latent=2, kernel=2, encoder_channels=(16,), encoder_dilations=(1,),
                decoder_channels=(16, 16), decoder_dilations=(1, 3), beta=0.05)


def toy_windows(key, n):
    """Two agents that ignore each other, each step [position (2), action (2)]: one constant
    action per segment, uniform in [-1, 1]^2, which the positions integrate. The true
    generator is disentangled: each agent's actions are a function of its own two numbers."""
    k_start, k_act = jax.random.split(key)
    start = jax.random.uniform(k_start, (n, 2, 2), minval=-1, maxval=1)
    acts = jnp.repeat(jax.random.uniform(k_act, (n, 2, 2, 2), minval=-1, maxval=1), H, axis=1)  # [n, 2H, 2, 2]
    pos = start[:, None] + 0.1 * (jnp.cumsum(acts, 1) - acts)
    steps = jnp.concatenate([pos, acts], -1)
    return steps[:, :H], steps[:, H:]


def trained_toy(disentangle: str, steps: int = 700):
    model = JointTSM(TOY, 4, joint=JointConfig(disentangle=disentangle, gamma=1.0))
    past, future = toy_windows(jax.random.PRNGKey(0), 2)
    params = model.init(jax.random.PRNGKey(1), past, future)
    opt = optax.adam(3e-3)

    @jax.jit
    def run(params):
        def step(carry, key):
            params, state = carry
            k_data, k_loss = jax.random.split(key)
            g = jax.grad(lambda p: model.loss(p, *toy_windows(k_data, 128), k_loss)[0])(params)
            updates, state = opt.update(g, state)
            return (optax.apply_updates(params, updates), state), None
        return jax.lax.scan(step, (params, opt.init(params)), jax.random.split(jax.random.PRNGKey(2), steps))[0][0]

    params = run(params)
    past, _ = toy_windows(jax.random.PRNGKey(99), 512)
    z = jax.random.normal(jax.random.PRNGKey(5), (512, model.latent))

    def decoded_actions(z):
        return model.actions(params, past.reshape(512, H, -1), z)

    return {k: float(v) for k, v in cross_ratios(jacobian_norms(decoded_actions, z, model.blocks)).items()}


@pytest.mark.optimized  # its time is training: 57 -> 38 s
def test_disentangled_models_have_small_cross_terms_and_the_control_does_not():
    """Proposition 1 on a toy: with either term the cross Jacobians (dU/dz_y, dW/dz_x) are
    small against the own ones; without, the VAE's latent basis is an arbitrary rotation
    that mixes the agents."""
    plain = trained_toy("none")
    mi = trained_toy("mutual_information")
    grad = trained_toy("gradient")
    for ratios in (mi, grad):
        assert max(ratios.values()) < 0.1, ratios
    assert min(plain.values()) > 0.3, plain
    assert min(plain.values()) > 5 * max(mi.values()) and min(plain.values()) > 5 * max(grad.values())
