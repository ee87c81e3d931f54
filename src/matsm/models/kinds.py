"""The model kinds, one registry (``KINDS``, keyed by a run config's ``model``). Each kind
owns how it is built from a run config and an env spec, its windows (``horizon``,
``joint_windows``), ``init`` and its one ``loss``, and its planning view: the planner's
variables (``plan_shape``) and ``rollout(params, past, *z)``, decoding each segment in
its past's frame (``tsm.chain``).

* ``TSMModel`` ("tsm"): one TSM for every agent, trained on all agents' windows (the
  paper's predator-prey model: with independent dynamics the conditional model P(X+, U+)
  P(Y+, W+ | X+, U+) factorizes and one set of weights serves predator and prey).
  rollout(past [H, C], z [k, l], agent) -> [k H, C] (independent models take the agent whose
  past it is: a model of the true physics, ``matsm.planning.oracle``, needs it).
* ``ConditionalTSM`` ("conditional"): the conditional model for agents that interact: a
  TSM for agent x and one for agent y that also sees x's past and future steps (joint
  windows); with A > 2 agents the chain rule goes on, P(X_0) P(X_1 | X_0) ... P(X_A-1 |
  X_0 ... X_A-2): each agent's TSM sees every earlier agent's steps.
* ``JointTSM`` ("joint"): one TSM over both agents' steps side by side, P(X+, U+, Y+, W+ |
  Z_x, Z_y, Z_n), optionally disentangled (``matsm.models.disentangle``).
* ``SingleStepModel`` ("single_step"): the single-step MLP baseline
  (``matsm.models.single_step``); its planner's variables are the actions themselves.

Models of both agents (``both_agents``) roll out rollout(past [H, A, C], *z [k, l] each, one
per agent) -> [k H, A, C]. Every TSM has ``actions(params, past, z) -> (U, W, ...)``, one per
agent (what ``matsm.planning.oracle`` executes in the true env).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, ClassVar, cast

import jax
import jax.numpy as jnp

from matsm.models import single_step, tsm
from matsm.models.config import KINDS, JointConfig, ModelKind, RunConfig
from matsm.models.disentangle import block_tangents, jacobian_sq_norms, mi_lower_bound
from matsm.models.tsm import TSM, Encoder, TSMConfig

if TYPE_CHECKING:
    from matsm.envs.spec import EnvSpec


def kind(name: str) -> Callable[[type], type]:
    """Register a model class under ``name`` (a run config's ``model``).

    Args:
        name: the registry name.

    Returns:
        The class decorator: it sets the class's ``name``, adds it to ``KINDS`` and returns it.
    """
    def register(cls):
        cls.name = name
        KINDS[name] = cls
        return cls
    return register


def build(cfg: RunConfig, spec: EnvSpec) -> ModelKind:
    """The model of a run config, for data of this spec.

    Args:
        cfg: the run config (its ``model`` picks the kind of ``KINDS``).
        spec: the data's env spec.

    Returns:
        The model kind, built by its class's ``build``.

    Raises:
        ValueError: when the kind models a fixed number of agents and the spec has another.
    """
    cls = KINDS[cfg.model]
    if cls.agents is not None and spec.num_agents != cls.agents:
        raise ValueError(f"the {cfg.model} model is of {cls.agents} agents; this env has {spec.num_agents}")
    return cls.build(cfg, spec)


@dataclass(frozen=True)
class TSMBased:
    cfg: TSMConfig
    channels: int
    offset: tuple[int, ...] = ()  # the position features a segment is offset by (the spec's)
    action_dim: int = 2  # U: an agent's action, the last channels of its step
    both_agents: ClassVar[bool] = True
    agents: ClassVar[int | None] = 2  # the agents it models (None: any number); a class attribute, not a field
    joint_windows: ClassVar[bool]
    name: ClassVar[str]

    @classmethod
    def build(cls, cfg: RunConfig, spec: EnvSpec):
        """The model of a run config's ``tsm`` table, for data of this spec.

        Args:
            cfg: the run config.
            spec: the data's env spec (channels, offset features, action size).

        Returns:
            The model.
        """
        return cls(cfg.tsm, spec.channels, spec.offset_features, spec.action_dim)

    @classmethod
    def windows(cls, cfg: RunConfig) -> tuple[int, bool]:
        """(horizon, joint_windows) of a run config's model, before any data.

        Args:
            cfg: the run config.

        Returns:
            (H of its ``tsm`` table, whether the kind's windows are joint).
        """
        return cfg.tsm.horizon, cls.joint_windows

    @property
    def horizon(self) -> int:
        return self.cfg.horizon

    @property
    def module(self) -> TSM:
        return TSM(self.cfg, self.channels, action_dim=self.action_dim)

    def plan_shape(self, segments: int, replan: int) -> tuple[int, int]:
        """The planner's variables for ``segments`` segments: one latent each.

        Args:
            segments: k, the segments of a plan.
            replan: the steps of each segment (unused: a latent decodes a whole segment).

        Returns:
            (k, l).
        """
        return (segments, self.cfg.latent)


@kind("tsm")
@dataclass(frozen=True)
class TSMModel(TSMBased):
    joint_windows = False
    both_agents = False
    agents = None

    @property
    def takes_residual(self) -> bool:
        """Whether a planner's per-step action residual moves its states too: only where a
        dynamics network follows the decoded actions."""
        return self.cfg.dynamics != "none"

    def rollout(self, params, past, z, agent: int = 0, residual=None):
        """k segments from k latents, for any agent (one TSM serves all).

        Args:
            params: the TSM's parameters.
            past: the agent's past segment [H, C], in the environment's coordinates.
            z: the segments' latents [k, l].
            agent: whose past it is (unused here; a model of the true physics needs it).
            residual: [k H, U], added to the decoded actions (``takes_residual``), or None.

        Returns:
            The predicted steps [k H, C].
        """
        return tsm.rollout(self.module, params, past, z, self.offset, residual=residual)

    def actions(self, params, past, z):
        """Each agent's decoded actions, each from its own past alone.

        Args:
            params: the TSM's parameters.
            past: every agent's past [B, H, A, C], each in its own frame.
            z: the agents' latents side by side [B, A l].

        Returns:
            One [B, H, U] array of decoded actions per agent.
        """
        lat = self.cfg.latent
        return tuple(self.module.apply(params, past[:, :, a], z[:, a * lat:(a + 1) * lat], method=TSM.decode_actions)
                     for a in range(past.shape[2]))

    def init(self, key, past, future):
        """The TSM's initial parameters, shaped by per-agent windows.

        Args:
            key: the initialization's PRNG key.
            past: past segments [B, H, C].
            future: future segments [B, H, C].

        Returns:
            The parameters.
        """
        eps = jax.numpy.zeros((past.shape[0], self.cfg.latent))
        return self.module.init(key, past, future, eps)

    def loss(self, params, past, future, key):
        """The TSM's loss, recon + beta * kl (``tsm.loss``), on per-agent windows.

        Args:
            params: the TSM's parameters.
            past: past segments [B, H, C].
            future: future segments [B, H, C].
            key: the PRNG key of the reparameterization noise.

        Returns:
            (the scalar loss; {"recon", "kl"}, batch means).
        """
        return tsm.loss(self.module, params, past, future, key)


@kind("conditional")
@dataclass(frozen=True)
class ConditionalTSM(TSMBased):
    """params: {"x": agent 0's TSM, "y": agent 1's, then "y2", "y3", ...}: agent i's inputs
    carry the steps of agents 0 .. i - 1 as context, side by side (each in its own frame)."""

    joint_windows = True
    agents = None

    @classmethod
    def build(cls, cfg: RunConfig, spec: EnvSpec):
        """The conditional model of a run config's ``tsm`` table, for data of this spec.

        Args:
            cfg: the run config.
            spec: the data's env spec (channels, offset features, action size, agents).

        Returns:
            The model.

        Raises:
            ValueError: when the spec has fewer than 2 agents.
        """
        if spec.num_agents < 2:
            raise ValueError(f"the conditional model is of 2 or more agents; this env has {spec.num_agents}")
        return super().build(cfg, spec)

    @staticmethod
    def names(agents: int) -> tuple[str, ...]:
        """The keys of the agents' TSMs in the parameters, in agent order.

        Args:
            agents: A, the agents.

        Returns:
            ("x", "y", "y2", ..., "y{A-1}"), A names.
        """
        return ("x", "y", *(f"y{i}" for i in range(2, agents)))

    @staticmethod
    def contexts(past, future):
        """Each agent i >= 1's context: agents 0 .. i - 1's whole windows.

        Args:
            past: the joint windows' past segments [B, H, A, C].
            future: their future segments [B, H, A, C].

        Returns:
            A list of A - 1 contexts, agent i's [B, 2H, i C].
        """
        windows = jnp.concatenate([past, future], 1)
        return [windows[:, :, :i].reshape(*windows.shape[:2], -1) for i in range(1, past.shape[2])]

    def init(self, key, past, future):
        """Every agent's TSM's initial parameters, shaped by joint windows.

        Args:
            key: the initialization's PRNG key (split, one per agent).
            past: past segments [B, H, A, C].
            future: future segments [B, H, A, C].

        Returns:
            {name: the TSM's parameters} for the ``names`` of the A agents.
        """
        n = past.shape[2]
        eps = jnp.zeros((past.shape[0], self.cfg.latent))
        contexts = [None, *self.contexts(past, future)]
        return {name: self.module.init(k, past[:, :, a], future[:, :, a], eps, contexts[a])
                for a, (name, k) in enumerate(zip(self.names(n), jax.random.split(key, n)))}

    def loss(self, params, past, future, key):
        """The sum of the agents' TSM losses, each agent's seeing the earlier agents' windows as context.

        Args:
            params: {name: the TSM's parameters}, as ``init`` gives.
            past: past segments [B, H, A, C].
            future: future segments [B, H, A, C].
            key: the PRNG key of the reparameterization noise (split, one per agent).

        Returns:
            (the scalar loss; {"recon_x", "kl_x", "recon_y", "kl_y", ...}, batch means).
        """
        n = past.shape[2]
        contexts = [None, *self.contexts(past, future)]
        losses, terms = [], dict[str, jax.Array]()
        for a, (name, k) in enumerate(zip(self.names(n), jax.random.split(key, n))):
            loss, t = tsm.loss(self.module, params[name], past[:, :, a], future[:, :, a], k, contexts[a])
            losses.append(loss)
            terms |= {f"recon_{name}": t["recon"], f"kl_{name}": t["kl"]}
        return sum(losses[1:], losses[0]), terms

    def rollout(self, params, past, *z):
        """Agent 0's segments from its latents alone, then each next agent's from its own and
        the earlier agents' steps.

        Args:
            params: {name: the TSM's parameters}, as ``init`` gives.
            past: every agent's past segment [H, A, C], in the environment's coordinates.
            *z: one agent's latents [k, l] each, in agent order.

        Returns:
            The predicted steps [k H, A, C].
        """
        module, h, names = self.module, self.horizon, self.names(len(z))
        trajs, windows = [], list[jax.Array]()
        for a, z_a in enumerate(z):
            context = jnp.concatenate(windows, -1) if windows else None
            trajs.append(tsm.rollout(module, params[names[a]], past[:, a], z_a, self.offset, context))
            seq = jnp.concatenate([past[:, a], trajs[-1]])
            w = jnp.stack([seq[i * h:(i + 2) * h] for i in range(z_a.shape[0])])  # [k, 2H, C]
            windows.append(w - tsm.offset_frame(w[:, :1], self.offset))  # in its frame, as in training
        return jnp.stack(trajs, 1)

    def actions(self, params, past, z):
        """Each agent's decoded actions, each agent's decoder seeing the earlier agents' decoded windows.

        Args:
            params: {name: the TSM's parameters}, as ``init`` gives.
            past: every agent's past [B, H, A, C], each in its own frame.
            z: the agents' latents side by side [B, A l].

        Returns:
            One [B, H, U] array of decoded actions per agent.
        """
        module, lat = self.module, self.cfg.latent
        windows, actions = list[jax.Array](), []
        for a, name in enumerate(self.names(past.shape[2])):
            context = jnp.concatenate(windows, -1) if windows else None
            x = cast(jax.Array, module.apply(params[name], past[:, :, a], z[:, a * lat:(a + 1) * lat], context,
                                             method=TSM.decode))
            windows.append(jnp.concatenate([past[:, :, a], x], 1))  # [B, 2H, C]
            actions.append(x[..., -self.action_dim:])
        return tuple(actions)


@kind("joint")
@dataclass(frozen=True)
class JointTSM(TSMBased):
    """params: {"tsm": the TSM over [B, H, 2C] steps, and with mutual information "aux_x",
    "aux_y": the auxiliary encoders}. Agent x's channels come first; each agent's actions
    are its last two channels (U and W)."""

    joint: JointConfig = JointConfig()  # channels: C, per agent
    joint_windows = True

    @classmethod
    def build(cls, cfg: RunConfig, spec: EnvSpec):
        """The joint model of a run config's ``tsm`` and ``joint`` tables, for data of this spec.

        Args:
            cfg: the run config.
            spec: the data's env spec (channels, offset features, action size).

        Returns:
            The model.
        """
        return cls(cfg.tsm, spec.channels, spec.offset_features, spec.action_dim, cfg.joint)

    @property
    def latent(self) -> int:
        return 2 * self.cfg.latent + self.joint.noise

    @property
    def module(self) -> TSM:
        return TSM(replace(self.cfg, latent=self.latent), 2 * self.channels, agents=2, action_dim=self.action_dim)

    @property
    def aux(self) -> Encoder:
        n = len(self.cfg.encoder_channels)
        return Encoder(replace(self.cfg, encoder_channels=(self.joint.aux_channels,) * n))

    @property
    def blocks(self) -> tuple[slice, slice]:
        """Where Z_x and Z_y lie in Z."""
        lat = self.cfg.latent
        return slice(0, lat), slice(lat, 2 * lat)

    def flat_actions(self, params, past, z):
        """(U, W), both agents' decoded actions.

        Args:
            params: {"tsm": ..., and with mutual information "aux_x", "aux_y"}.
            past: the flat pasts [B, H, 2C], agent x's channels first.
            z: the whole latents [B, latent]: [Z_x, Z_y, Z_n].

        Returns:
            (U, W), each [B, H, U].
        """
        uw = cast(jax.Array, self.module.apply(params["tsm"], past, z, method=TSM.decode_actions))
        return uw[..., :self.action_dim], uw[..., self.action_dim:]

    def actions(self, params, past, z):
        """(U, W), both agents' decoded actions, with Z_n held at its prior mean, 0.

        Args:
            params: {"tsm": ..., and with mutual information "aux_x", "aux_y"}.
            past: both agents' pasts [B, H, 2, C], each in its own frame.
            z: ``[z_x, z_y]`` side by side, [B, 2l].

        Returns:
            (U, W), each [B, H, U].
        """
        z = jnp.concatenate([z, jnp.zeros((z.shape[0], self.joint.noise))], -1)
        out = self.decode(params, past, z)
        return out[:, :, 0, -self.action_dim:], out[:, :, 1, -self.action_dim:]

    def rollout(self, params, past, z_x, z_y):
        """Segment i decodes [z_x_i, z_y_i, Z_n = 0 (its prior mean)] for both agents at once.

        Args:
            params: {"tsm": ..., and with mutual information "aux_x", "aux_y"}.
            past: both agents' past segment [H, 2, C], in the environment's coordinates.
            z_x: agent x's latents [k, l].
            z_y: agent y's latents [k, l].

        Returns:
            The predicted steps [k H, 2, C].
        """
        z = jnp.concatenate([z_x, z_y, jnp.zeros((z_x.shape[0], self.joint.noise))], -1)
        return tsm.chain(lambda p, z_i: self.decode(params, p[None], z_i[None])[0], past, z, self.offset,
                         self.cfg.unrolled)

    def decode(self, params, past, z):
        """The joint TSM's decoded future of both agents.

        Args:
            params: {"tsm": ..., and with mutual information "aux_x", "aux_y"}.
            past: both agents' pasts [B, H, 2, C].
            z: the whole latents [B, latent]: [Z_x, Z_y, Z_n].

        Returns:
            The decoded future [B, H, 2, C].
        """
        b, h = past.shape[:2]
        out = cast(jax.Array, self.module.apply(params["tsm"], past.reshape(b, h, -1), z, method=TSM.decode))
        return out.reshape(b, h, 2, self.channels)

    def init(self, key, past, future):
        """The joint TSM's initial parameters and, with mutual information, the auxiliary encoders'.

        Args:
            key: the initialization's PRNG key.
            past: past segments [B, H, 2, C].
            future: future segments [B, H, 2, C].

        Returns:
            {"tsm": ...}, with mutual information also "aux_x" and "aux_y".
        """
        k_tsm, kx, ky = jax.random.split(key, 3)
        b, h = past.shape[:2]
        eps = jnp.zeros((b, self.latent))
        params = {"tsm": self.module.init(k_tsm, past.reshape(b, h, -1), future.reshape(b, h, -1), eps)}
        if self.joint.disentangle == "mutual_information":
            u = jnp.zeros((b, h, self.action_dim))
            params |= {"aux_x": self.aux.init(kx, u), "aux_y": self.aux.init(ky, u)}
        return params

    def loss(self, params, past, future, key):
        """The joint ELBO, recon + beta * kl, and the disentanglement term: minus gamma times the
        mutual information bounds (codes drawn from the prior), or plus gamma times the squared cross
        Jacobian norms (at the posterior sample).

        Args:
            params: {"tsm": ..., and with mutual information "aux_x", "aux_y"}.
            past: past segments [B, H, 2, C].
            future: future segments [B, H, 2, C].
            key: the PRNG key of the reparameterization noise, the prior codes and the random tangents.

        Returns:
            (the scalar loss; {"recon", "kl"} and "mi_x", "mi_y" or "cross_u", "cross_w": batch means).
        """
        b, h = past.shape[:2]
        k_eps, k_extra = jax.random.split(key)
        flat_past, flat_future = past.reshape(b, h, -1), future.reshape(b, h, -1)
        eps = jax.random.normal(k_eps, (b, self.latent))
        terms, z = tsm.elbo_terms(self.module, params["tsm"], flat_past, flat_future, eps)
        total = terms["recon"] + self.cfg.beta * terms["kl"]
        bx, by = self.blocks
        if self.joint.disentangle == "mutual_information":
            z = jax.random.normal(k_extra, (b, self.latent))  # InfoGAN: codes from the prior
            u, w = self.flat_actions(params, flat_past, z)
            mi_x = jnp.mean(mi_lower_bound(z[:, bx], *self.aux.apply(params["aux_x"], u)))
            mi_y = jnp.mean(mi_lower_bound(z[:, by], *self.aux.apply(params["aux_y"], w)))
            terms |= {"mi_x": mi_x, "mi_y": mi_y}
            total = total - self.joint.gamma * (mi_x + mi_y)
        elif self.joint.disentangle == "gradient":  # at the posterior sample z
            def f(z):
                return self.flat_actions(params, flat_past, z)

            j = self.joint
            kx, ky = jax.random.split(k_extra)
            du_dzy = jacobian_sq_norms(f, z, block_tangents(ky, b, self.latent, by, j.jacobian, j.directions),
                                       j.jacobian)[0]
            dw_dzx = jacobian_sq_norms(f, z, block_tangents(kx, b, self.latent, bx, j.jacobian, j.directions),
                                       j.jacobian)[1]
            terms |= {"cross_u": jnp.mean(du_dzy), "cross_w": jnp.mean(dw_dzx)}
            total = total + j.gamma * (terms["cross_u"] + terms["cross_w"])
        return total, terms


@kind("single_step")
@dataclass(frozen=True)
class SingleStepModel:
    cfg: single_step.SingleStepConfig
    channels: int
    offset: tuple[int, ...]
    action_dim: int = 2
    horizon = 1
    raw_actions = True  # its plans' variables are the actions (through tanh)
    joint_windows = False
    both_agents = False
    agents = None

    @classmethod
    def build(cls, cfg: RunConfig, spec: EnvSpec):
        """The single-step model of a run config's ``single_step`` table, for data of this spec.

        Args:
            cfg: the run config.
            spec: the data's env spec (channels, offset features, action size).

        Returns:
            The model.
        """
        return cls(cfg.single_step, spec.channels, spec.offset_features, spec.action_dim)

    @classmethod
    def windows(cls, cfg: RunConfig) -> tuple[int, bool]:
        """(horizon, joint_windows) of the single-step model: windows of one step, per agent.

        Args:
            cfg: the run config (unused).

        Returns:
            (1, False).
        """
        return 1, False

    def plan_shape(self, segments: int, replan: int) -> tuple[int, int]:
        """The planner's variables: the segments' replan * segments actions (through tanh).

        Args:
            segments: k, the segments of a plan.
            replan: the steps of each segment.

        Returns:
            (k * replan, U).
        """
        return (segments * replan, self.action_dim)

    def rollout(self, params, past, z, agent: int = 0):
        """past [H, C], z [k H, U] -> [k H, C], for any agent: as a TSM's, step h is the state before action
        h, and action h, with actions tanh(z) (in [-1, 1]). Like the TSM it sees only the
        past, so the current state is predicted too: the past's last step, then its action,
        then the planned ones.

        Args:
            params: the MLP's parameters.
            past: the agent's past segment [H, C] (only its last step is read), in the environment's coordinates.
            z: the planned actions before tanh [k H, U].
            agent: whose past it is (unused).

        Returns:
            The predicted steps [k H, C].
        """
        f = self.channels - self.action_dim
        u = jnp.tanh(z)
        x = single_step.rollout(self.module, params, past[-1, :f], jnp.concatenate([past[-1:, f:], u]), self.offset)
        return jnp.concatenate([x[:-1], u], -1)

    @property
    def module(self) -> single_step.MLP:
        return single_step.MLP(self.cfg.hidden, self.channels - self.action_dim)

    def init(self, key, past, future):
        """The MLP's initial parameters, shaped by windows of one step.

        Args:
            key: the initialization's PRNG key.
            past: past steps [B, 1, C].
            future: future steps [B, 1, C] (unused).

        Returns:
            The parameters.
        """
        return self.module.init(key, past[:, 0])

    def loss(self, params, past, future, key):
        """The single-step loss (``single_step.loss``) on windows of one step.

        Args:
            params: the MLP's parameters.
            past: past steps [B, 1, C].
            future: future steps [B, 1, C].
            key: unused (the loss draws no noise).

        Returns:
            (the scalar loss; {"mse"}).
        """
        return single_step.loss(self.module, params, past, future, self.offset)
