"""Tables 2, 3 and 4 (Sec. 5.2-5.3 and the appendix): latent MPC against MADDPG in the two-robot domain.

Every cell plays ``episodes`` episodes from the same starts: episode e is the scene of seed
``seed + e`` (``two_robot.TwoRobot``'s starts) with the key ``PRNGKey(seed + e)``, each agent
following its policy, until the object falls or ``max_steps``. A policy is MADDPG's saved
actor (an action per step, no noise) or ours: MPC with Algorithm 1 on a trained model of
both agents, the plan over k segments, the first executed. The first past of our planners
is the arms at rest (``mpc.at_rest``; the scene starts at rest, so it is a past the physics
can produce). The score is the paper's: the return of the scored agent (the paper's reward,
``two_robot``), agent 0 in the cooperative task, the pusher or the keeper in push/keep.

* **Table 2** (cooperative): MADDPG at a budget (a policy its run names: the paper's
  ``short`` and ``long``, or any others) playing both arms, against both arms ours, on the
  mutual-information model trained on the replay data up to the same step. In the cooperative
  task each of our arms plans for itself with the shared cost and the best case over the
  other's samples (the paper's max-max). With ``models_per_budget`` one model config serves
  every budget, and Table 2 is the paper's claim as a curve: MADDPG's return and ours against
  env steps (``table2_curve.png``), paired at each budget.
* **Table 3** (push/keep): MADDPG trained on push/keep against itself; ours as the pusher
  against MADDPG's keeper and as the keeper against MADDPG's pusher, max-min against the
  zero-sum cost; "co-op" is the cooperative short model, "comp" the model of push/keep's data.
* **Table 4** (cooperative ablations): the conditional and gradient-penalty models, and
  each kind without optimisation (``no_optimisation_restarts`` restarts, 0 iterations, the
  best case chosen) and without restarts (N = 1).

Ours, since the paper leaves them open: the planning cost (``two_robot.PushCost``: the
object's distance from the nearest edge, plus ``reach`` times the pushers' hands' distance
to it), the Adam step on the latents, and each arm planning for itself in the cooperative task.

Statistics (``matsm.experiments.stats``): each cell's mean, sd and IQM with bootstrap 95%
intervals; each row against the MADDPG cell of its group paired (episode e of both starts
alike), with Welch's and Student's two-sided t-tests beside it (the paper's kind); the claim
(``claim``): each row of ours against MADDPG decided by the paired interval, and with a
``ceiling`` (a MADDPG policy of more steps, say 3.3M, played as a row of every cooperative
group on the same starts) the headroom it leaves MADDPG and ours' share of it. Gauges of
every planned decision: the cost its first segment predicts against the cost the executed
segment achieves (the real steps, both arms as they moved), and the mean distance between the
predicted and the real object and own hand over that segment.

The package by concern: ``config`` (the tables' config and the paper's numbers), ``cells``
(what each cell plays, and a table's run over its cells), ``play`` (a cell's episodes and
their measures), ``report`` (claims and files) and ``artifacts`` (figures).
"""

from matsm.experiments.two_robot.artifacts import FIGURE4, curve, figure4
from matsm.experiments.two_robot.cells import Cell, cell_key, cells, model_check, model_config, policies, run
from matsm.experiments.two_robot.config import (
    KINDS,
    PAPER,
    TABLES,
    TwoRobotTablesConfig,
    env_steps,
    load,
    moved,
    planner_config,
)
from matsm.experiments.two_robot.play import cell_stats, decision_gauges, play, prior_errors
from matsm.experiments.two_robot.report import claim, markdown, rescore, rows, scored, write

__all__ = ["FIGURE4", "KINDS", "PAPER", "TABLES", "Cell", "TwoRobotTablesConfig", "cell_key", "cell_stats", "cells",
           "claim", "curve", "decision_gauges", "env_steps", "figure4", "load", "markdown", "model_check",
           "model_config", "moved", "planner_config", "play", "policies", "prior_errors", "rescore",
           "rows", "run", "scored", "write"]
