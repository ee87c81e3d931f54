"""Planning on the true physics: where is Table 1's ceiling, and is the TSM's action prior
or its dynamics what holds ours back?

Two oracle predators plan with Algorithm 1 (the table's planner config) on the true
single-agent physics of the predator-prey scene (each agent alone with the wall and the
arena's sides; the agents' rare contacts are left out; the prey's samples move with the
predator's kinematics, a little slower than the prey), from the table's validation starts:

* ``oracle_actions``: over tanh-squashed action sequences, as the single-step planner;
* ``oracle_prior``: over a trained TSM's latents, its decoded actions (clipped), their
  states from the true physics: the TSM's action prior with perfect dynamics.

Usage: scripts/oracle_planning.py CONFIG TSM_RUN [--seed 100] [--rollouts 20]
"""

from __future__ import annotations

import argparse
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from matsm.data.exploration import policy_of
from matsm.envs import physics
from matsm.envs.physics import Scene
from matsm.envs.predator_prey import Evader
from matsm.experiments import table1
from matsm.models import tsm
from matsm.planning.mpc import Planner, episode
from matsm.runs import Run


@dataclasses.dataclass(frozen=True)
class Oracle:
    env: object
    model: object  # a TSMModel, or None for raw actions
    params: object
    horizon: int = 10
    both_agents = False

    def plan_shape(self, segments, replan):
        return (segments, self.model.cfg.latent) if self.model else (segments * replan, 2)

    def features(self, pos, vel):
        return jnp.concatenate([pos, vel, jnp.asarray(self.env.config.wall.center) - pos], -1)

    def simulate(self, agent_circle, pos, vel, actions):
        scene = Scene(circles=(agent_circle,), rects=self.env.scene.rects, arena=self.env.scene.arena)

        def body(carry, u):
            p, v = physics.step(scene, self.env.physics, carry[0][None], carry[1][None], u[None])
            return (p[0], v[0]), (p[0], v[0])
        return jax.lax.scan(body, (pos, vel), actions)[1]

    def rollout(self, params, past, z):
        """past [H, C] (features then action) -> [k H, C], states from the true physics."""
        circle = self.env.scene.circles[0]  # the predator's; the prey's samples move as it would
        pos, vel = past[-1, :2], past[-1, 2:4]
        p1, v1 = self.simulate(circle, pos, vel, past[-1:, -2:])  # the current state
        if self.model is None:
            u = jnp.tanh(z)
            ps, vs = self.simulate(circle, p1[0], v1[0], u[:-1])
            states = jnp.concatenate([p1, ps]), jnp.concatenate([v1, vs])
            return jnp.concatenate([self.features(*states), u], -1)

        def segment(carry, z_i):
            past, = carry
            frame = tsm.offset_frame(past[0], (0, 1))
            u = self.model.module.apply(params, (past - frame)[None], z_i[None],
                                        method=tsm.TSM.decode_actions)[0]
            ps, vs = self.simulate(circle, past[-1, :2], past[-1, 2:4], jnp.concatenate([past[-1:, -2:], u[:-1]]))
            seg = jnp.concatenate([self.features(ps, vs), u], -1)
            return (seg,), seg

        return jax.lax.scan(segment, (past,), z)[1].reshape(-1, past.shape[-1])


def main():
    p = argparse.ArgumentParser()
    p.add_argument("config")
    p.add_argument("tsm_run")
    p.add_argument("--seed", type=int, default=100)
    p.add_argument("--rollouts", type=int, default=20)
    args = p.parse_args()
    cfg = table1.load(args.config, seed=args.seed, rollouts=args.rollouts)
    model, params, data = Run.open(args.tsm_run).model_and_params()
    env = table1.table_env(data.meta, "random", cfg.steps)
    explore = policy_of(data.meta)

    base = jax.random.PRNGKey(cfg.seed)
    for name, oracle in (("oracle_actions", Oracle(env, None, None)), ("oracle_prior", Oracle(env, model, params))):
        predator = Planner(oracle, oracle.params, env.cost, cfg.planner)
        run = jax.jit(jax.vmap(lambda k, s: episode(env, (predator, Evader(env)), k, s, cfg.warmup, explore)))
        for r, row in enumerate(table1.ROWS):
            k_start, k_run = jax.random.split(jax.random.fold_in(base, r))
            starts = table1.table_env(data.meta, row, cfg.steps)
            states = jax.vmap(lambda k: starts.reset(k)[1])(jax.random.split(k_start, cfg.rollouts))
            ep = run(jax.random.split(k_run, cfg.rollouts), states)
            metric = np.asarray(jax.vmap(lambda q: table1.distance_outside_safe_zone(env, q))(ep.pos))
            kept = metric[~np.isnan(metric)]
            mag = float(jnp.mean(jnp.linalg.norm(ep.actions[:, :, 0], axis=-1)))
            print(f"{name} {row}: {kept.mean():.4f} ({kept.std(ddof=1):.4f}), n = {len(kept)}, "
                  f"action magnitude {mag:.2f}", flush=True)


if __name__ == "__main__":
    main()
