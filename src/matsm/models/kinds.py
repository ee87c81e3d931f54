"""The trainable models, each as: which windows it learns from, how to initialise it, its loss.

* ``TSMModel``: one TSM for every agent, trained on all agents' windows (the paper's
  predator-prey model: with independent dynamics the conditional model P(X+, U+)
  P(Y+, W+ | X+, U+) factorizes and one set of weights serves predator and prey).
* ``ConditionalTSM``: the conditional model for agents that interact: a TSM for agent x
  and one for agent y that also sees x's past and future steps (joint windows).
* ``JointTSM``: one TSM over both agents' steps side by side, P(X+, U+, Y+, W+ | Z_x, Z_y,
  Z_n), optionally disentangled (``matsm.models.disentangle``).
* ``SingleStepModel``: the single-step MLP baseline (``matsm.baselines.single_step``).

All share the interface the trainer uses: ``horizon`` and ``joint_windows`` (the windows),
``init(key, past, future) -> params`` and ``loss(params, past, future, key) -> (loss, terms)``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

import jax
import jax.numpy as jnp

from matsm.baselines import single_step
from matsm.models import tsm
from matsm.models.disentangle import block_tangents, jacobian_sq_norms, mi_lower_bound
from matsm.models.tsm import TSM, Encoder, TSMConfig


@dataclass(frozen=True)
class TSMBased:
    cfg: TSMConfig
    channels: int

    @property
    def horizon(self) -> int:
        return self.cfg.horizon

    @property
    def module(self) -> TSM:
        return TSM(self.cfg, self.channels)


@dataclass(frozen=True)
class TSMModel(TSMBased):
    joint_windows = False

    def init(self, key, past, future):
        eps = jax.numpy.zeros((past.shape[0], self.cfg.latent))
        return self.module.init(key, past, future, eps)

    def loss(self, params, past, future, key):
        return tsm.loss(self.module, params, past, future, key)


@dataclass(frozen=True)
class ConditionalTSM(TSMBased):
    """params: {"x": TSM params, "y": TSM params}; y's inputs carry x's steps as context."""

    joint_windows = True

    def init(self, key, past, future):
        kx, ky = jax.random.split(key)
        eps = jax.numpy.zeros((past.shape[0], self.cfg.latent))
        x_past, x_future, y_past, y_future, context = self.split(past, future)
        return {"x": self.module.init(kx, x_past, x_future, eps),
                "y": self.module.init(ky, y_past, y_future, eps, context)}

    @staticmethod
    def split(past, future):
        """Joint windows [B, H, 2, C] -> x's past and future, y's past and future, and y's
        context: x's whole window [B, 2H, C]."""
        x_past, y_past = past[:, :, 0], past[:, :, 1]
        x_future, y_future = future[:, :, 0], future[:, :, 1]
        return x_past, x_future, y_past, y_future, jax.numpy.concatenate([x_past, x_future], 1)

    def loss(self, params, past, future, key):
        kx, ky = jax.random.split(key)
        x_past, x_future, y_past, y_future, context = self.split(past, future)
        loss_x, tx = tsm.loss(self.module, params["x"], x_past, x_future, kx)
        loss_y, ty = tsm.loss(self.module, params["y"], y_past, y_future, ky, context)
        return loss_x + loss_y, {"recon_x": tx["recon"], "kl_x": tx["kl"], "recon_y": ty["recon"], "kl_y": ty["kl"]}


@dataclass(frozen=True)
class JointConfig:
    """The joint model's latent layout and disentanglement (the ``[joint]`` table).

    Z = [Z_x, Z_y, Z_n]: Z_x and Z_y have ``tsm.latent`` dimensions each, Z_n (noise, the
    appendix's unconstrained part for stochastic dynamics) ``noise``. ``disentangle``
    picks the term the loss adds, weighted by ``gamma``: "none" (the control),
    "mutual_information" (auxiliary encoders with ``aux_channels``-channel layers, the
    main encoder's depth and dilations: the paper's 16) or "gradient" (squared cross
    Jacobian norms, ``jacobian`` "random" with ``directions`` JVPs per block, or "exact").
    The paper's two-robot values: beta = 0.002, gamma = 0.001.
    """

    noise: int = 0
    disentangle: Literal["none", "mutual_information", "gradient"] = "mutual_information"
    gamma: float = 0.001
    aux_channels: int = 16
    jacobian: Literal["random", "exact"] = "random"
    directions: int = 1

    def __post_init__(self):
        if self.disentangle not in ("none", "mutual_information", "gradient"):
            raise ValueError(f"unknown disentangle {self.disentangle!r}: use none, mutual_information or gradient")
        if self.jacobian not in ("random", "exact"):
            raise ValueError(f"unknown jacobian {self.jacobian!r}: use random or exact")
        if self.noise < 0 or self.aux_channels < 1 or self.directions < 1:
            raise ValueError("noise must be >= 0, aux_channels and directions positive")
        if not 0 <= self.gamma < float("inf"):
            raise ValueError(f"gamma must be a finite number >= 0, got {self.gamma}")


@dataclass(frozen=True)
class JointTSM(TSMBased):
    """params: {"tsm": the TSM over [B, H, 2C] steps, and with mutual information "aux_x",
    "aux_y": the auxiliary encoders}. Agent x's channels come first; each agent's actions
    are its last two channels (U and W)."""

    joint: JointConfig = JointConfig()  # channels: C, per agent
    joint_windows = True

    @property
    def latent(self) -> int:
        return 2 * self.cfg.latent + self.joint.noise

    @property
    def module(self) -> TSM:
        return TSM(replace(self.cfg, latent=self.latent), 2 * self.channels, agents=2)

    @property
    def aux(self) -> Encoder:
        n = len(self.cfg.encoder_channels)
        return Encoder(replace(self.cfg, encoder_channels=(self.joint.aux_channels,) * n))

    @property
    def blocks(self) -> tuple[slice, slice]:
        """Where Z_x and Z_y lie in Z."""
        lat = self.cfg.latent
        return slice(0, lat), slice(lat, 2 * lat)

    def actions(self, params, past, z):
        """(U, W), each [B, H, 2], decoded from flat pasts [B, H, 2C] and z [B, latent]."""
        uw = self.module.apply(params["tsm"], past, z, method=TSM.decode_actions)
        return uw[..., :2], uw[..., 2:]

    def decode(self, params, past, z):
        """past [B, H, 2, C], z [B, latent] -> the decoded future [B, H, 2, C]."""
        b, h = past.shape[:2]
        out = self.module.apply(params["tsm"], past.reshape(b, h, -1), z, method=TSM.decode)
        return out.reshape(b, h, 2, self.channels)

    def init(self, key, past, future):
        k_tsm, kx, ky = jax.random.split(key, 3)
        b, h = past.shape[:2]
        eps = jnp.zeros((b, self.latent))
        params = {"tsm": self.module.init(k_tsm, past.reshape(b, h, -1), future.reshape(b, h, -1), eps)}
        if self.joint.disentangle == "mutual_information":
            u = jnp.zeros((b, h, 2))
            params |= {"aux_x": self.aux.init(kx, u), "aux_y": self.aux.init(ky, u)}
        return params

    def loss(self, params, past, future, key):
        b, h = past.shape[:2]
        k_eps, k_extra = jax.random.split(key)
        flat_past, flat_future = past.reshape(b, h, -1), future.reshape(b, h, -1)
        eps = jax.random.normal(k_eps, (b, self.latent))
        pred, mean, logvar = self.module.apply(params["tsm"], flat_past, flat_future, eps)
        recon = jnp.mean(0.5 * jnp.sum(jnp.square(pred - flat_future), axis=(1, 2)))
        kl = jnp.mean(tsm.kl_standard_normal(mean, logvar))
        terms = {"recon": recon, "kl": kl}
        total = recon + self.cfg.beta * kl
        bx, by = self.blocks
        if self.joint.disentangle == "mutual_information":
            z = jax.random.normal(k_extra, (b, self.latent))  # InfoGAN: codes from the prior
            u, w = self.actions(params, flat_past, z)
            mi_x = jnp.mean(mi_lower_bound(z[:, bx], *self.aux.apply(params["aux_x"], u)))
            mi_y = jnp.mean(mi_lower_bound(z[:, by], *self.aux.apply(params["aux_y"], w)))
            terms |= {"mi_x": mi_x, "mi_y": mi_y}
            total = total - self.joint.gamma * (mi_x + mi_y)
        elif self.joint.disentangle == "gradient":
            z = mean + jnp.exp(0.5 * logvar) * eps

            def f(z):
                return self.actions(params, flat_past, z)

            j = self.joint
            kx, ky = jax.random.split(k_extra)
            du_dzy = jacobian_sq_norms(f, z, block_tangents(ky, b, self.latent, by, j.jacobian, j.directions),
                                       j.jacobian)[0]
            dw_dzx = jacobian_sq_norms(f, z, block_tangents(kx, b, self.latent, bx, j.jacobian, j.directions),
                                       j.jacobian)[1]
            terms |= {"cross_u": jnp.mean(du_dzy), "cross_w": jnp.mean(dw_dzx)}
            total = total + j.gamma * (terms["cross_u"] + terms["cross_w"])
        return total, terms


@dataclass(frozen=True)
class SingleStepModel:
    cfg: single_step.SingleStepConfig
    channels: int
    offset: tuple[int, ...]
    horizon = 1
    joint_windows = False

    @property
    def module(self) -> single_step.MLP:
        return single_step.MLP(self.cfg.hidden, self.channels - 2)

    def init(self, key, past, future):
        return self.module.init(key, past[:, 0])

    def loss(self, params, past, future, key):
        return single_step.loss(self.module, params, past, future, self.offset)
