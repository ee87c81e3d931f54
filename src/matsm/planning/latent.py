"""Multi-agent latent trajectory optimization: the paper's Algorithm 1 (appendix).

The controlled agent x optimises N restarts of its k segment latents z_x [N, k, l],
initialised from the prior, with Adam; the other agent y (in the paper; with A agents the
A - 1 others, ``matsm.planning.mpc``) is represented by m samples z_y from the prior
(with others: m joint samples, a tuple of every other agent's [m, k, l]). Every pair (i,
j) is rolled out for k segments and scored: loss_ij = the controlled agent's cost (minus
its reward) summed over the predicted steps. The gradient flows through an aggregate over j:

* ``worst``: max_j loss_ij (competitive: y plays against x),
* ``soft_worst``: t log mean_j exp(loss_ij / t), between the mean and the worst case,
* ``mean``: the average over y's samples,
* ``best``: min_j loss_ij (cooperative: y helps).

The returned plan is the restart i with the lowest aggregated loss and, within it, the j
with the highest loss (competitive, max-min) or the lowest (cooperative). With
``prior_weight`` lambda > 0 each restart's objective, for the gradient and for choosing
i, adds lambda * 0.5 ||z_x||^2, minus the log prior up to a constant (not in the paper):
it keeps the latents where the decoder was trained, against plans that exploit it.

With ``optimizer = "cem"`` (not in the paper: the cross-entropy method, a sampling optimiser
as TD-MPC2 and PETS plan) the N restarts are a population instead: each iteration scores
them (the same aggregate over j, forward only: no gradient, so it plans on envs and models
that have none), refits a Gaussian to the ``elites`` best, and draws the next N from it,
the best so far kept as restart 0. Its first population is Adam's starting point (prior
samples, the warm start first), and the plan is chosen from its last as with Adam.

The cost of N agents, in decodings of one agent's k segments: with independent dynamics
(``plan``: the predator-prey TSM, where x's segments do not depend on the others'), x's N
rollouts per iteration, and the others' m (A - 1) once, outside the optimisation loop
(they do not depend on z_x); only the N x m cost matrix couples them. A model of all
agents (``plan_joint``: the joint and conditional models) decodes every pair (z_x^i,
z_y^j) together: N x m decodings of all A agents per iteration, forward, and N
differentiated (``search``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import jax
import jax.numpy as jnp
import optax
from flax import struct
from jaxtyping import Array, Float, Int


@dataclass(frozen=True)
class PlannerConfig:
    restarts: int = 10  # N
    opponent_samples: int = 10  # m
    segments: int = 5  # k (paper, predator-prey: 5)
    iterations: int = 30
    learning_rate: float = 0.1  # Adam on the latents (the paper gives none)
    aggregate: Literal["worst", "soft_worst", "mean", "best"] = "worst"
    temperature: float = 1.0  # of soft_worst, in units of the loss
    prior_weight: float = 0.0  # lambda: each restart's objective adds lambda * 0.5 ||z||^2 (-log prior)
    optimizer: Literal["adam", "cem"] = "adam"  # cem: the restarts a population, refit to its elites
    elites: int = 0  # cem's elites per iteration (0: a tenth of the restarts, at least 2)
    action_residual: float = 0.0  # s > 0: plan a per-step action residual s r beside the latents (mpc.Planner)

    def __post_init__(self):
        if min(self.restarts, self.opponent_samples, self.segments) < 1 or self.iterations < 0:
            raise ValueError("restarts, opponent_samples and segments must be positive, iterations >= 0")
        if self.aggregate not in ("worst", "soft_worst", "mean", "best"):
            raise ValueError(f"unknown aggregate {self.aggregate!r}")
        if not 0 < self.temperature < float("inf") or not 0 < self.learning_rate < float("inf"):
            raise ValueError("temperature and learning_rate must be positive and finite")
        if not self.prior_weight >= 0 or not 0 <= self.action_residual < float("inf"):
            raise ValueError("prior_weight and action_residual must be finite and >= 0")
        if self.optimizer not in ("adam", "cem"):
            raise ValueError(f"unknown optimizer {self.optimizer!r}: use adam or cem")
        if not 0 <= self.elites <= self.restarts:
            raise ValueError(f"elites must be between 0 and restarts ({self.restarts}), got {self.elites}")

    @property
    def cooperative(self) -> bool:
        return self.aggregate == "best"

    @property
    def elite_count(self) -> int:
        return self.elites or min(self.restarts, max(2, self.restarts // 10))


@struct.dataclass
class Plan:
    z_x: Float[Array, "k l"]  # the chosen restart's variables: latents (or raw actions [k H, U])
    x: Float[Array, "T C"]  # its predicted trajectory
    y: Float[Array, "T C"] | tuple  # the chosen sample of the other's trajectory (worst or best case), or the
    # others' (a tuple of [T, C])
    losses: Float[Array, "N m"]  # final loss matrix: N restarts against m samples of the others
    i: Int[Array, ""]  # the chosen restart
    j: Int[Array, ""]  # and the sample it was chosen against


def aggregate(cfg: PlannerConfig, losses):
    """The configured aggregate over the opponent's samples.

    Args:
        cfg: the planner's settings (its ``aggregate`` and ``temperature``).
        losses: loss_ij [..., m], the last axis over the opponent samples j.

    Returns:
        The aggregated losses [...].
    """
    if cfg.aggregate == "worst":
        return jnp.max(losses, -1)
    if cfg.aggregate == "best":
        return jnp.min(losses, -1)
    if cfg.aggregate == "mean":
        return jnp.mean(losses, -1)
    m = losses.shape[-1]
    return cfg.temperature * (jax.nn.logsumexp(losses / cfg.temperature, -1) - jnp.log(m))


def plan(cfg: PlannerConfig, rollout_x: Callable, rollout_y: Callable, cost: Callable, shape: tuple[int, ...],
         key, init=None, others: int | None = None) -> Plan:
    """Algorithm 1 for independent dynamics. Pure and jittable.

    Args:
        cfg: the planner's settings (N, m, iterations, aggregate, optimizer).
        rollout_x: z -> x's trajectory [T, C] (its past already bound).
        rollout_y: likewise for y (with ``others`` agents: from a tuple of their latents to the
            tuple of their trajectories).
        cost: cost(x, y) -> the controlled agent's summed cost.
        shape: the shape of z, standard normal a priori: a TSM's latents (k, l), or the
            single-step baseline's action sequence before its squashing (k * H, U).
        key: the draws of the restarts and samples (and CEM's).
        init: of ``shape``, if given, starts the first restart instead of a prior sample (MPC's
            warm start).
        others: the number of other agents (their samples a tuple; 0: none, no rollout_y), or
            None for one opponent.

    Returns:
        The plan: the chosen restart, its trajectory and the sample it was chosen against, the
        loss matrix [N, m].
    """
    z_x, z_y = initial(cfg, shape, key, init, others)
    ys = jax.vmap(rollout_y)(z_y) if others != 0 else ()  # [m, T, C]: fixed while x optimises (none alone)
    n, m = cfg.restarts, cfg.opponent_samples

    def pairs(z_x):
        xs = jax.vmap(rollout_x)(z_x)
        return (jnp.broadcast_to(xs[:, None], (n, m, *xs.shape[1:])),
                jax.tree.map(lambda y: jnp.broadcast_to(y[None], (n, m, *y.shape[1:])), ys))

    return search(cfg, pairs, cost, z_x, key=jax.random.fold_in(key, 2))


def plan_joint(cfg: PlannerConfig, rollout: Callable, cost: Callable, shape: tuple[int, ...], key,
               init=None, others: int | None = None) -> Plan:
    """Algorithm 1 for a model of all agents (joint or conditional), otherwise as ``plan``.

    Each pair (z_x^i, z_y^j) is decoded together: N x m decodings per iteration.

    Args:
        cfg: the planner's settings.
        rollout: rollout(z_x, z_y) -> (x [T, C], y), one pair decoded together.
        cost: cost(x, y) -> the controlled agent's summed cost.
        shape: the shape of one agent's z: latents (k, l) or raw actions (k * H, U).
        key: the draws of the restarts and samples (and CEM's).
        init: of ``shape``, if given, starts the first restart (MPC's warm start).
        others: the number of other agents (z_y a tuple of theirs), or None for one opponent.

    Returns:
        The plan: the chosen restart, its trajectory and the sample it was chosen against, the
        loss matrix [N, m].
    """
    z_x, z_y = initial(cfg, shape, key, init, others)

    def pairs(z_x):
        return jax.vmap(lambda a: jax.vmap(lambda b: rollout(a, b))(z_y))(z_x)

    return search(cfg, pairs, cost, z_x, lambda z_x, j: jax.vmap(rollout)(z_x, jax.tree.map(lambda z: z[j], z_y)),
                  jax.random.fold_in(key, 2))


def initial(cfg: PlannerConfig, shape, key, init, others: int | None = None):
    """x's N restarts and y's m samples, from the prior.

    Args:
        cfg: the planner's settings (N and m).
        shape: one agent's variables' shape, e.g. (k, l).
        key: the draws: x's from one half, y's from the other.
        init: if given (of ``shape``), replaces the first restart.
        others: the number of other agents: a tuple of their m samples each, the first drawn as
            y's, the i-th from y's key folded with i; None: y alone.

    Returns:
        (z_x [N, *shape], z_y [m, *shape] or a tuple of ``others`` of them).
    """
    kx, ky = jax.random.split(key)
    z_x = jax.random.normal(kx, (cfg.restarts, *shape))
    if init is not None:
        z_x = z_x.at[0].set(init)

    def draw(k):
        return jax.random.normal(k, (cfg.opponent_samples, *shape))
    if others is None:
        return z_x, draw(ky)
    return z_x, tuple(draw(jax.random.fold_in(ky, i) if i else ky) for i in range(others))


def search(cfg: PlannerConfig, pairs: Callable, cost: Callable, z_x, chosen: Callable | None = None,
           key=None) -> Plan:
    """Adam (or CEM, drawing from ``key``) on z_x against the pairs it is rolled out with; then the choice.

    With the worst or best case the gradient of restart i is that of its selected pair
    (i, j_i) alone. So given ``chosen``, each iteration rolls out all N x m pairs forward
    only, to select, and differentiates through the N chosen ones: the same gradients (a tie
    between two samples, of probability zero, would have split them) for about a third of
    differentiating through every pair.

    Args:
        cfg: the planner's settings.
        pairs: pairs(z_x) -> (xs, ys), each [N, m, T, C] (ys a tuple of them with others).
        cost: cost(x, y) -> the controlled agent's summed cost of one pair.
        z_x: the N restarts [N, ...], the optimisation's start.
        chosen: chosen(z_x, j [N]) -> (xs, ys) [N, T, C] each, the pairs (i, j_i) rolled out
            by themselves (``plan_joint``), or None.
        key: CEM's draws (not used by Adam).

    Returns:
        The plan of the restart with the lowest aggregated (and prior-penalised) loss, against
        its worst (or, cooperative, best) sample.
    """
    def loss_matrix(z_x):
        xs, ys = pairs(z_x)
        return jax.vmap(jax.vmap(cost))(xs, ys), xs, ys  # [N, m]

    def prior(z_x):  # [N]
        return cfg.prior_weight * 0.5 * jnp.sum(jnp.square(z_x).reshape(z_x.shape[0], -1), -1)

    def penalized(losses, z_x):  # [N]
        return aggregate(cfg, losses) + prior(z_x)

    def select(losses):  # [N, m] -> each restart's worst or best sample
        return jnp.argmin(losses, -1) if cfg.cooperative else jnp.argmax(losses, -1)

    def objective(z_x):  # restarts are independent: the sum gives each its own gradient
        if chosen is not None and cfg.aggregate in ("worst", "best"):
            j = select(jax.lax.stop_gradient(loss_matrix(z_x)[0]))
            return jnp.sum(jax.vmap(cost)(*chosen(z_x, j)) + prior(z_x))
        return jnp.sum(penalized(loss_matrix(z_x)[0], z_x))

    if cfg.optimizer == "cem":
        z_x = cem(cfg, lambda z: penalized(loss_matrix(z)[0], z), z_x, key)
    else:
        optimizer = optax.adam(cfg.learning_rate)

        def step(carry, _):
            z, state = carry
            updates, state = optimizer.update(jax.grad(objective)(z), state, z)
            return (optax.apply_updates(z, updates), state), None

        (z_x, _), _ = jax.lax.scan(step, (z_x, optimizer.init(z_x)), None, length=cfg.iterations)
    losses, xs, ys = loss_matrix(z_x)
    i = jnp.argmin(penalized(losses, z_x))
    j = select(losses[i])
    return Plan(z_x=z_x[i], x=xs[i, j], y=jax.tree.map(lambda y: y[i, j], ys), losses=losses, i=i, j=j)


MIN_STD = 0.05  # CEM's floor on the refitted spread, so that a population never collapses to a point


def cem(cfg: PlannerConfig, score: Callable, z, key):
    """The cross-entropy method on the population z [N, ...].

    ``cfg.iterations`` times: score the population, refit a diagonal Gaussian to the elites,
    draw N from it with the best so far as row 0.

    Args:
        cfg: the planner's settings (its ``iterations`` and ``elite_count``).
        score: score(z) -> [N], lower is better.
        z: the first population [N, ...].
        key: the draws.

    Returns:
        The last population [N, ...].
    """
    k = cfg.elite_count

    def step(z, key):
        order = jnp.argsort(score(z))
        elite = z[order[:k]]
        mean, std = jnp.mean(elite, 0), jnp.maximum(jnp.std(elite, 0), MIN_STD)
        drawn = mean + std * jax.random.normal(key, z.shape)
        return drawn.at[0].set(elite[0]), None

    return jax.lax.scan(step, z, jax.random.split(key, cfg.iterations))[0]
