"""The two disentanglement terms of the paper's Section 4.2, and the measures of it.

Proposition 1 asks of a joint model's decoder G(z_x, z_y) = (U, W) that dU/dz_y = 0 and
dW/dz_x = 0: each agent's actions depend on its own latent only.

* Mutual information (InfoGAN, Chen et al. 2016): auxiliary encoders q(z_x | U) and
  q(z_y | W), diagonal Gaussians, give the variational lower bound
  I(Z; U) >= H(Z) + E[log q(Z | U)], tight when q is the true posterior; the loss adds
  gamma * (-bound_x - bound_y). ``mi_lower_bound`` is one sample's term of it.
* Gradient penalty: the loss adds gamma * (||dU/dz_y||_F^2 + ||dW/dz_x||_F^2). We
  penalise squared Frobenius norms (the paper writes the norm; the zero set is the same)
  because forward mode estimates them without bias: for v ~ N(0, I), E ||J v||^2 =
  ||J||_F^2, one Jacobian-vector product per direction (``random``); ``exact`` sums
  ||J e_i||^2 over the block's basis vectors, one product per latent dimension.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal

import jax
import jax.numpy as jnp

LOG_2PI = float(jnp.log(2 * jnp.pi))


def gaussian_log_density(z, mean, logvar):
    """log N(z; mean, diag(exp(logvar))), summed over the last axis.

    Args:
        z: the points [..., L].
        mean: the Gaussian's means [..., L].
        logvar: its log-variances [..., L].

    Returns:
        The log densities [...], in nats.
    """
    return -0.5 * jnp.sum(jnp.square(z - mean) * jnp.exp(-logvar) + logvar + LOG_2PI, axis=-1)


def standard_normal_entropy(dim: int) -> float:
    """H(N(0, I_dim)) in nats: the prior's entropy, the bound's constant.

    Args:
        dim: the dimension of the standard normal.

    Returns:
        The entropy, in nats.
    """
    return 0.5 * dim * (1.0 + LOG_2PI)


def mi_lower_bound(z, mean, logvar):
    """Per sample: H(Z) + log q(z | v) for z drawn from the standard normal prior and
    q the auxiliary encoder's output for the decoded v. Its expectation is the InfoGAN
    lower bound on I(Z; V).

    Args:
        z: the codes drawn from the prior and decoded, [B, l] (one agent's block, z_x or z_y).
        mean: q's means for the decoded v, [B, l].
        logvar: q's log-variances, [B, l]: q = N(mean, exp(logvar)).

    Returns:
        The bound's term of each sample [B], in nats.
    """
    return standard_normal_entropy(z.shape[-1]) + gaussian_log_density(z, mean, logvar)


def block_tangents(key, batch: int, size: int, block: slice, mode: Literal["exact", "random"], directions: int):
    """Tangents [D, batch, size] nonzero only in ``block`` of the latent: its basis vectors
    (exact, D = block size) or D standard normal directions (random).

    Args:
        key: the PRNG key of the random directions (unused by "exact").
        batch: B, the samples.
        size: L, the size of the whole latent Z.
        block: where in Z the tangents lie (Z_x's or Z_y's slice).
        mode: "exact" (the block's basis vectors) or "random" (standard normal directions).
        directions: D for "random" (unused by "exact").

    Returns:
        The tangents [D, batch, size], the same for every sample with "exact".
    """
    idx = jnp.arange(size)[block]
    if mode == "exact":
        basis = jax.nn.one_hot(idx, size)  # [D, size]
        return jnp.broadcast_to(basis[:, None], (idx.size, batch, size))
    v = jax.random.normal(key, (directions, batch, idx.size))
    return jnp.zeros((directions, batch, size)).at[..., idx].set(v)


def jacobian_sq_norms(f: Callable, z, tangents, mode: Literal["exact", "random"]):
    """For each output of f(z) -> tuple of [B, ...] arrays: per sample [B], the squared
    Frobenius norm of its Jacobian restricted to the tangents' block (exact), or an
    unbiased estimate of it (random): one batched JVP per tangent.

    Args:
        f: the function of z [B, L], such as the decoded actions z -> (U, W).
        z: the latents to differentiate at, [B, L].
        tangents: [D, B, L], from ``block_tangents``.
        mode: how the tangents came: "exact" sums their squared products, "random" averages them.

    Returns:
        One [B] array per output of f.
    """
    def jvp(t):
        return jax.jvp(f, (z,), (t,))[1]

    outs = jax.vmap(jvp)(tangents)
    reduce = jnp.sum if mode == "exact" else jnp.mean
    return tuple(reduce(jnp.sum(jnp.square(o).reshape(o.shape[0], o.shape[1], -1), -1), 0) for o in outs)


def jacobian_norms(f: Callable, z, blocks: tuple[slice, slice]):
    """The Frobenius norms of the four blocks of the Jacobian of f(z) -> (U, W) at each
    sample of z, exactly (one JVP per latent dimension of Z_x and Z_y). One compiled
    function: run eagerly, each of its many small operations would compile by itself.

    Args:
        f: the decoded actions, z [B, L] -> (U, W).
        z: the latents [B, L].
        blocks: the slices of Z_x and Z_y in z.

    Returns:
        {"U/z_x", "U/z_y", "W/z_x", "W/z_y"}: each block's norm per sample, [B].
    """
    b, size = z.shape

    @jax.jit
    def norms(z):
        out: dict[str, jax.Array] = {}
        for name, block in zip(("z_x", "z_y"), blocks):
            u, w = jacobian_sq_norms(f, z, block_tangents(None, b, size, block, "exact", 0), "exact")
            out |= {f"U/{name}": jnp.sqrt(u), f"W/{name}": jnp.sqrt(w)}
        return out
    return norms(z)


def cross_ratios(norms: dict) -> dict:
    """Proposition 1's cross terms relative to the own terms.

    Args:
        norms: the per-sample block norms of ``jacobian_norms``.

    Returns:
        {"U": mean ||dU/dz_y|| / mean ||dU/dz_x||, "W": mean ||dW/dz_x|| / mean ||dW/dz_y||}, scalars.
    """
    return {"U": jnp.mean(norms["U/z_y"]) / jnp.mean(norms["U/z_x"]),
            "W": jnp.mean(norms["W/z_x"]) / jnp.mean(norms["W/z_y"])}
