"""The trainable models, each as: which windows it learns from, how to initialise it, its loss.

* ``TSMModel``: one TSM for every agent, trained on all agents' windows (the paper's
  predator-prey model: with independent dynamics the conditional model P(X+, U+)
  P(Y+, W+ | X+, U+) factorizes and one set of weights serves predator and prey).
* ``ConditionalTSM``: the conditional model for agents that interact: a TSM for agent x
  and one for agent y that also sees x's past and future steps (joint windows).
* ``SingleStepModel``: the single-step MLP baseline (``matsm.baselines.single_step``).

All share the interface the trainer uses: ``horizon`` and ``joint`` (the windows),
``init(key, past, future) -> params`` and ``loss(params, past, future, key) -> (loss, terms)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax

from matsm.baselines import single_step
from matsm.models import tsm
from matsm.models.tsm import TSM, TSMConfig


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
    joint = False

    def init(self, key, past, future):
        eps = jax.numpy.zeros((past.shape[0], self.cfg.latent))
        return self.module.init(key, past, future, eps)

    def loss(self, params, past, future, key):
        return tsm.loss(self.module, params, past, future, key)


@dataclass(frozen=True)
class ConditionalTSM(TSMBased):
    """params: {"x": TSM params, "y": TSM params}; y's inputs carry x's steps as context."""

    joint = True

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
class SingleStepModel:
    cfg: single_step.SingleStepConfig
    channels: int
    offset: tuple[int, ...]
    horizon = 1
    joint = False

    @property
    def module(self) -> single_step.MLP:
        return single_step.MLP(self.cfg.hidden, self.channels - 2)

    def init(self, key, past, future):
        return self.module.init(key, past[:, 0])

    def loss(self, params, past, future, key):
        return single_step.loss(self.module, params, past, future, self.offset)
