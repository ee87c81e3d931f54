"""Planning on the true physics: the ceiling that a learned model's planner can reach.

``TruePhysics`` is a model kind for ``mpc.Planner`` (the interface of
``matsm.models.kinds``' independent models, ``rollout(params, past, z, agent)``) whose
states come from the particle domain's own physics instead of a network: each agent alone
with the walls and the arena's sides, with its own circle's mass, acceleration and
speed (the agents' rare contacts with each other are left out: with them the agents'
futures would not factorize, and Algorithm 1 would roll out N x m pairs). The same planner,
objective and budget as the learned models then give the best that this planner does
with perfect dynamics, in one of two search spaces:

* ``prior=None`` (``oracle_actions``): over the k H actions through tanh, as the
  single-step baseline's planner;
* ``prior`` a trained TSM (``oracle_prior``): over its segment latents, the actions
  decoded by its action decoder (clipped), their states from the true physics: the TSM's
  action prior with perfect dynamics. Its gap to ``oracle_actions`` is what the latent
  search space costs or gives; ours' gap to it, what the learned dynamics cost.

Features are the predator-prey model features: position, velocity, and the vector to the
wall's middle.

``JointPhysics`` is the same for models of both agents (``rollout(params, past, z_x, z_y)``:
box bumper's conditional and joint models): both agents step together in the env's whole
scene, contacts with each other included (box bumper's blocking is a contact), each pair of
x's plan and y's sample rolled out jointly, as a joint model's is; over raw actions, or over
the latents of a trained model of both agents, whose decoded actions (U, W) the physics
follows. Features are the env's observations' first ``model_features``.

``EnvPhysics`` is the ceiling of any JAX env (``matsm evaluate``'s ``oracle_actions`` and
``oracle_prior``, JaxMARL's included): the env's own ``step_env`` from its true state at the
decision (``needs_state``: the episode hands it to the planner), all agents stepping together
as in the episode, each pair of a plan and the others' sample rolled out jointly; over raw
actions, or over the latents of a trained model of the env (any kind with ``actions``),
decoded segment by segment from the executed past and stepped in the env. The env steps
with one fixed key: a stochastic env's ceiling is planned on one draw of its noise.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp

from matsm.envs import physics
from matsm.envs.particle import ParticleEnv, ParticleState
from matsm.envs.predator_prey import PredatorPrey
from matsm.models import tsm
from matsm.models.kinds import TSMModel

CEILINGS = ("oracle_actions", "oracle_prior")  # the two search spaces, as the tables name their columns


@dataclass(frozen=True)
class Oracle:
    """What the oracles share: the search space, a prior's latents or raw actions."""

    env: ParticleEnv
    prior: Any = None  # plan over this model's (a ModelKind's) latents and decoded actions; None: raw actions
    steps: int = 10  # H, for raw actions (a prior's is its own)
    needs_state = False  # plans from the past alone

    @property
    def action_dim(self) -> int:
        return 2  # the particles' accelerations

    @property
    def name(self) -> str:
        return "oracle_prior" if self.prior else "oracle_actions"

    @property
    def raw_actions(self) -> bool:
        """Whether the plan's variables are the actions (through tanh), not a prior's latents."""
        return self.prior is None

    @property
    def horizon(self) -> int:
        return self.prior.horizon if self.prior else self.steps

    def plan_shape(self, segments: int, replan: int) -> tuple[int, int]:
        """The shape of one agent's plan variables: the prior's, or raw actions.

        Args:
            segments: the k segments planned.
            replan: the steps H of a segment.

        Returns:
            The prior's ``plan_shape``, or raw actions [k H, U] without a prior.
        """
        return self.prior.plan_shape(segments, replan) if self.prior else (segments * replan, self.action_dim)


@dataclass(frozen=True)
class TruePhysics(Oracle):
    env: PredatorPrey
    prior: TSMModel | None = None  # a TSM of independent agents
    both_agents = False

    def features(self, pos, vel):
        """Predator-prey model features: position, velocity, and the vector to the wall's middle.

        Args:
            pos: positions [..., 2].
            vel: velocities [..., 2].

        Returns:
            The features [..., 6].
        """
        return jnp.concatenate([pos, vel, jnp.asarray(self.env.config.wall.center) - pos], -1)

    def simulate(self, agent: int, pos, vel, actions):
        """The agent's states after each of ``actions``, stepped alone with the walls and the arena.

        Args:
            agent: the agent's index (its circle in the scene).
            pos: its position [2] before the first action.
            vel: its velocity [2].
            actions: accelerations [T, 2].

        Returns:
            (positions [T, 2], velocities [T, 2]).
        """
        scene = physics.Scene(circles=(self.env.scene.circles[agent],), rects=self.env.scene.rects,
                              arena=self.env.scene.arena)

        def body(carry, u):
            p, v = physics.step(scene, self.env.physics, carry[0][None], carry[1][None], u[None])
            return (p[0], v[0]), (p[0], v[0])
        return jax.lax.scan(body, (pos, vel), actions)[1]

    def rollout(self, params, past, z, agent: int = 0):
        """The predicted steps of ``agent``'s plan on the true physics.

        Step h is the state before action h, and action h; step 0 is the current state, the past's
        last state moved by its action, as a learned model would predict it.

        Args:
            params: the prior's parameters (not used without a prior).
            past: the agent's past [H, C] (features, then the action taken).
            z: raw actions [k H, 2] (through tanh), or the prior's latents [k, l].
            agent: the agent's index.

        Returns:
            The steps [k H, C].
        """
        def follow(past, u):  # the steps of actions u [T, 2] after past
            ps, vs = self.simulate(agent, past[-1, :2], past[-1, 2:4], jnp.concatenate([past[-1:, -2:], u[:-1]]))
            return jnp.concatenate([self.features(ps, vs), u], -1)

        if self.prior is None:
            return follow(past, jnp.tanh(z))
        module, offset = self.prior.module, self.prior.offset

        def segment(past, z_i):
            u = module.apply(params, (past - tsm.offset_frame(past[0], offset))[None], z_i[None],
                             method=tsm.TSM.decode_actions)[0]
            seg = follow(past, jnp.clip(u, -1.0, 1.0))
            return seg, seg

        return jax.lax.scan(segment, past, z)[1].reshape(-1, past.shape[-1])


@dataclass(frozen=True)
class JointPhysics(Oracle):
    """prior: a trained model of both agents (its ``actions``)."""

    both_agents = True

    def features(self, pos, vel):
        """Both agents' model features [2, F] at positions and velocities [2, 2].

        Args:
            pos: both agents' positions [2, 2].
            vel: their velocities [2, 2].

        Returns:
            The env's observations' first ``model_features`` [2, F].
        """
        state = ParticleState(p_pos=pos, p_vel=vel, done=jnp.array(False), step=jnp.array(0, jnp.int32))
        obs = self.env.get_obs(state)
        return jnp.stack([obs[a] for a in self.env.agents])[:, :self.env.model_features]

    def follow(self, past, actions):
        """The steps of both agents' actions after ``past``, stepped together in the env's scene.

        Step t is the state before action t, and action t; step 0 the past's last state moved by its action.

        Args:
            past: both agents' past [H, 2, C].
            actions: both agents' actions [T, 2, 2].

        Returns:
            The steps [T, 2, C].
        """
        def body(carry, u):
            pos, vel = self.env.step_physics(carry[0], carry[1], u)
            return (pos, vel), self.features(pos, vel)

        start = (past[-1, :, :2], past[-1, :, 2:4])
        taken = jnp.concatenate([past[-1:, :, -2:], actions[:-1]])
        return jnp.concatenate([jax.lax.scan(body, start, taken)[1], actions], -1)

    def rollout(self, params, past, z_x, z_y):
        """A pair of x's plan and y's sample, rolled out jointly on the true physics.

        Args:
            params: the prior's parameters (not used without a prior).
            past: both agents' past [H, 2, C].
            z_x: x's raw actions [k H, 2] (through tanh), or its prior latents [k, l].
            z_y: y's, likewise.

        Returns:
            The steps [k H, 2, C].
        """
        if self.prior is None:
            return self.follow(past, jnp.tanh(jnp.stack([z_x, z_y], 1)))
        offset = self.prior.offset

        def segment(past, z_i):
            frame = past - tsm.offset_frame(past[0], offset)
            u, w = self.prior.actions(params, frame[None], z_i[None])
            seg = self.follow(past, jnp.clip(jnp.stack([u[0], w[0]], 1), -1.0, 1.0))
            return seg, seg

        z = jnp.concatenate([z_x, z_y], -1)
        return jax.lax.scan(segment, past, z)[1].reshape(-1, *past.shape[1:])


@dataclass(frozen=True)
class EnvPhysics(Oracle):
    """env: a JAX ``MultiAgentEnv``; prior: a trained model of it with ``actions`` (its
    latents decoded, clipped, and stepped in the env), or None (raw actions through tanh)."""

    env: Any
    both_agents = True
    needs_state = True

    @property
    def action_dim(self) -> int:
        return self.env.spec.action_dim

    @property
    def takes_residual(self) -> bool:
        return self.prior is not None

    def follow(self, state, actions):
        """Every agent's steps as the env plays ``actions`` from ``state``, with one fixed key.

        Args:
            state: the env's state before the first action.
            actions: every agent's actions [T, A, U].

        Returns:
            (the steps [T, A, C]: features before action t, and action t; the state after them).
        """
        env, f = self.env, self.env.spec.model_features

        def features(obs):
            return jnp.stack([obs[a] for a in env.agents])[:, :f]

        def body(carry, u):
            s, now = carry
            obs, s, *_ = env.step_env(jax.random.PRNGKey(0), s, dict(zip(env.agents, u)))  # one fixed key
            return (s, features(obs)), jnp.concatenate([now, u], -1)

        (state, _), steps = jax.lax.scan(body, (state, features(env.get_obs(state))), actions)
        return steps, state

    def rollout(self, params, past, *z, state, residual=None):
        """Every agent's plan played in the env from its true state at the decision.

        Args:
            params: the prior's parameters (not used without a prior).
            past: every agent's past [H, A, C], the prior's context (not used without a prior).
            *z: one per agent in agent order: raw actions [k H, U] (through tanh), or a prior's latents [k, l].
            state: the env's at the decision; step 0 is that state.
            residual: [k H, A, U], added to a prior's decoded actions, or None.

        Returns:
            The steps [k H, A, C].
        """
        if self.prior is None:
            return self.follow(state, jnp.tanh(jnp.stack(z, 1)))[0]
        offset, zs = self.prior.offset, jnp.stack(z, 1)  # [k, A, l]
        du = jnp.zeros((zs.shape[0], self.horizon, *zs.shape[1:2], self.action_dim)) if residual is None else \
            residual.reshape(zs.shape[0], self.horizon, *residual.shape[1:])

        def segment(carry, xs):  # z_i [A, l], du_i [H, A, U]
            (state, past), (z_i, du_i) = carry, xs
            frame = past - tsm.offset_frame(past[0], offset)
            u = jnp.stack([a[0] for a in self.prior.actions(params, frame[None], z_i.reshape(1, -1))], 1)
            seg, state = self.follow(state, jnp.clip(u + du_i, -1.0, 1.0))
            return (state, seg), seg

        return jax.lax.scan(segment, (state, past), (zs, du))[1].reshape(-1, *past.shape[1:])
