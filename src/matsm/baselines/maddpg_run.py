"""Training MADDPG in any env of the interface, as a run folder like the TSM's.

The env is stepped in rounds of ``maddpg.round`` transitions: ``scenes`` episodes at once,
``round / scenes`` steps each, then one learning phase (``MADDPG.learn``). Two steppers play
the rounds: ``JaxStepper`` for JAX envs with the JaxMARL interface (ours, or any of JaxMARL's
through the registry's wrapper, ``jaxmarl:NAME``: actions in [-1, 1], observations padded to one
size), one compiled function per round, and ``HostStepper`` for the two-robot
tasks, a Python loop over ``TwoRobot``'s batched MuJoCo steps around a jitted actor. With
several scenes the updates see the same number of transitions per update as the paper's
single scene, but consecutive transitions come from ``scenes`` episodes, each of which
gets 1 / ``scenes`` of the updates that one scene would get while it runs.

Round r's randomness is ``fold_in(PRNGKey(seed), r)``, and a two-robot scene's n-th episode
starts from ``(seed, scene, n)``, so a checkpoint (learner, buffer, the env's state and
clocks, the step) holds every RNG, and a run killed at any moment resumes bit for bit.

The run folder (``MADDPGRun``):

* ``config.json``, ``metrics.jsonl`` and ``tb/``: per ``log_every`` env steps, the mean
  return per agent of the episodes that ended, the losses and the speed;
* ``checkpoints/``: everything, every ``checkpoint_every`` env steps (the last two kept);
* ``policies/``: the actors and critics at each ``named`` step and checkpoint (all kept);
* ``replay/``: every transition, one file per checkpoint interval, written before the
  checkpoint; ``replay_dataset(run, upto)`` makes of it a dataset (schema 3, source
  ``maddpg``) of exactly the transitions the buffer had seen at ``upto``.

Episodes end where the env says (dones); only a terminal end stops the critic's
bootstrap: the two-robot object falling, or for a JAX env an end before ``max_steps``.
The particle tasks and JaxMARL's MPE end only at their time limit, across which the
original MADDPG bootstraps too.
"""

from __future__ import annotations

import contextlib
import math
import re
import time
from dataclasses import dataclass, field
from functools import cache, partial
from typing import Any

import jax
import numpy as np

from matsm.baselines.maddpg import MADDPG, Buffer, Learner, MADDPGConfig
from matsm.baselines.replay import ReplayLog
from matsm.baselines.steppers import algorithm, make_env, stepper
from matsm.config import ConfigError, load_toml
from matsm.folder import Loop, RunFolder, TrainError, all_finite, training
from matsm.progress import progress_bar


@dataclass(frozen=True)
class MADDPGRunConfig:
    out: str = "runs/maddpg"
    env: str = "two_robot_coop"  # a particle env, a two-robot task, or jaxmarl:NAME (needs jaxmarl)
    max_steps: int = 2000  # paper: episodes of at most 2000 steps
    steps: int = 3_300_000  # env steps to train for; paper: 5000 episodes, "almost 3.3M" steps
    scenes: int = 20  # ours: episodes played at once (the paper played one; see the module's docstring)
    seed: int = 0
    checkpoint_every: int = 100_000  # env steps
    log_every: int = 10_000  # env steps
    named: tuple[int, ...] = (650_000, 3_300_000)  # paper: the "short" and "long" checkpoints
    names: tuple[str, ...] = ("short", "long")
    replay: bool = True  # keep every transition in replay/ (the TSM's dataset)
    maddpg: MADDPGConfig = field(default_factory=MADDPGConfig)

    def __post_init__(self):
        r = self.maddpg.round
        if min(self.max_steps, self.steps, self.scenes) < 1 or not 0 <= self.seed < 2 ** 32:
            raise ValueError("max_steps, steps and scenes must be positive and the seed in [0, 2**32)")
        if r % self.scenes:
            raise ValueError(f"maddpg.round ({r}) must be a multiple of scenes ({self.scenes})")
        bad = [f"{k} ({v})" for k, v in (("steps", self.steps), ("checkpoint_every", self.checkpoint_every),
                                         ("log_every", self.log_every), *(("named", n) for n in self.named))
               if v < 1 or v % r]
        if bad:
            raise ValueError(f"{', '.join(bad)} must be positive multiples of maddpg.round ({r})")
        if len(self.names) != len(self.named) or len(set(self.names)) != len(self.names) or "final" in self.names:
            raise ValueError(f"names {self.names} must be distinct, one for each of named {self.named}, "
                             "and not 'final' (the run's last step)")
        if not re.fullmatch(r"(jaxmarl:\w+|\w+)", self.env):
            raise ValueError(f"env {self.env!r}: a matsm env name or jaxmarl:NAME")


    def step_of(self, name: str) -> int:
        """The env step of a policy's name; any other name fails here, in one line.

        Args:
            name: one of ``names``, or "final" for ``steps``.

        Returns:
            The env step it was saved at.

        Raises:
            ConfigError: when ``name`` is neither one of ``names`` nor "final".
        """
        if name != "final" and name not in self.names:
            raise ConfigError(f"no policy named {name!r} (named: {', '.join([*self.names, 'final'])})")
        return self.steps if name == "final" else self.named[self.names.index(name)]


def load_config(path, **overrides) -> MADDPGRunConfig:
    """A run's config from a TOML file (``matsm.config.load_toml``).

    Args:
        path: the TOML file.
        **overrides: top-level fields to replace; those that are None are left as the file sets them.

    Returns:
        The config.
    """
    return load_toml(MADDPGRunConfig, path, **overrides)


class MADDPGRun(RunFolder):
    config_type = MADDPGRunConfig

    def policy_step(self, name: str | int | None = None) -> int:
        """The env step of a saved policy.

        Args:
            name: a name of ``named`` or "final" (the run's last step), a step, or None for the last saved.

        Returns:
            The step, whose policy is in ``policies/``.
        """
        if isinstance(name, str):
            try:
                return self.cfg.step_of(name)
            except ConfigError as err:
                raise TrainError(f"{self.out}: {err}") from None
        step = self.latest("policies") if name is None else name
        if step is None or not (self.out / "policies" / str(step)).exists():
            raise TrainError(f"{self.out}: no policy saved at step {step}; train the run further")
        return step


# -- training ----------------------------------------------------------------------------------


finite = jax.jit(all_finite)  # the NaN guard's check of the learner, before anything is saved


@cache  # one compilation for every run of the same algorithm in a process
def learn_fn(alg: MADDPG):
    """A round's learning, jitted once per algorithm: the transitions added to the buffer, then a phase.

    Args:
        alg: the algorithm.

    Returns:
        learn(learner, buffer, transitions [steps, scenes, ...], key) -> (learner, buffer, losses),
        updating the learner and buffer in place (their arguments donated).
    """
    @partial(jax.jit, donate_argnums=(0, 1))  # updated in place: no copy of the buffer per round
    def learn(learner: Learner, buffer: Buffer, trans: dict, key):
        flat = {k: trans[k].reshape((-1, *trans[k].shape[2:])) for k in ("obs", "actions", "rewards", "next_obs",
                                                                         "terminal")}
        buffer = buffer.add(flat)
        learner, losses = alg.learn(learner, buffer, key)
        return learner, buffer, losses
    return learn


def initial_state(cfg: MADDPGRunConfig, alg: MADDPG, play) -> dict:
    """A new run's state (round r >= 1 draws from ``fold_in(root, r)``, the start from r = 0).

    Args:
        cfg: the run's config (its seed).
        alg: the algorithm.
        play: the stepper (its ``start``).

    Returns:
        {"learner", "buffer" (empty), "carry" (the scenes' start), "step" (0)}.
    """
    k_init, k_env = jax.random.split(jax.random.fold_in(jax.random.PRNGKey(cfg.seed), 0))
    return {"learner": alg.init(k_init), "buffer": Buffer.empty(alg.cfg.buffer, alg.agents, alg.obs_dim,
                                                                alg.action_dim),
            "carry": play.start(k_env), "step": np.array(0, np.int32)}


def train(cfg: MADDPGRunConfig, resume: bool = False, progress: bool = True, stop_after: int | None = None):
    """Train (or resume) the run.

    Args:
        cfg: the run's config (its folder ``out``).
        resume: go on from the folder's last checkpoint rather than start it.
        progress: show a progress bar.
        stop_after: end this call after that many env steps (for tests of resuming), or None.

    Returns:
        The run's folder.
    """
    return training(MADDPGRun, cfg, resume, lambda run: fit(run, resume, progress, stop_after))


def fit(run: MADDPGRun, resume: bool, progress: bool, stop_after: int | None) -> MADDPGRun:
    """``train``'s work, in the folder it holds.

    Args:
        run: the run's folder.
        resume: go on from its last checkpoint (after checking its policies and replay data).
        progress: show a progress bar.
        stop_after: end after that many env steps, or None.

    Returns:
        ``run``.
    """
    cfg = run.cfg
    env = make_env(cfg)
    alg = algorithm(cfg, env)
    play, learn = stepper(env, alg, cfg.scenes, alg.cfg.round // cfg.scenes), learn_fn(alg)
    loop = Loop(run, resume, "step", cfg.checkpoint_every, cfg.steps)
    start = loop.start
    state = loop.restored(initial_state(cfg, alg, play))
    if start:
        every = set(range(cfg.checkpoint_every, start + 1, cfg.checkpoint_every))
        saved = {s for s in cfg.named if s <= start} | every | ({cfg.steps} if start >= cfg.steps else set())
        kept = set(run.manager("policies", None).all_steps()) if (run.out / "policies").exists() else set()
        if missing := sorted(saved - kept):
            raise TrainError(f"{run.out}/policies: the policies of steps {', '.join(f'{s:,}' for s in missing)} are "
                             "missing; restore them, or train the run again")
        for s in sorted(saved):
            run.verify(s, "policies")
    log = ReplayLog(run.out)
    log.discard_from(start)
    if cfg.replay and start:  # the replay log must reach the checkpoint it goes on from
        reached = sum(len(p["over"]) for p in log.read(cfg.scenes, start, keys=("over",))) * cfg.scenes
        if reached < start:
            raise TrainError(f"{log.folder}: the replay data reach step {reached:,}, not the checkpoint's {start:,}; "
                             "the run's data are incomplete")
    root, per_round = jax.random.PRNGKey(cfg.seed), alg.cfg.round
    end = cfg.steps if stop_after is None else min(cfg.steps, start + stop_after)
    def fresh() -> dict[str, Any]:
        return {"returns": [], "critic_loss": [], "actor_loss": [], "steps": 0, "began": time.perf_counter()}

    window, flushed = fresh(), start
    with loop, contextlib.closing(run.manager("policies", None)) as policies, \
            progress_bar(f"MADDPG {cfg.env}", total=cfg.steps, unit="steps", enabled=progress) as bar:
        bar.advance(start)
        for step in range(start + per_round, end + 1, per_round):
            k_play, k_learn = jax.random.split(jax.random.fold_in(root, step // per_round))
            carry, trans = play.play(state["learner"].actor, state["carry"], k_play)
            learner, buffer, losses = learn(state["learner"], state["buffer"], trans, k_learn)
            state = {"learner": learner, "buffer": buffer, "carry": carry, "step": np.array(step, np.int32)}
            if cfg.replay:
                log.append(trans)
            over, window["steps"] = np.asarray(trans["over"]), window["steps"] + per_round
            window["returns"].append(np.asarray(trans["returns"])[over])
            for k in ("critic_loss", "actor_loss"):
                window[k].append(np.asarray(losses[k]))
            bad = []
            if step % cfg.log_every == 0 or step == cfg.steps:
                record = summary(step, window, env, alg.cfg.learning_starts)
                loop.metrics.write(record)
                window = fresh()
                bar.advance(0, **{k.split("/")[-1]: v for k, v in record.items() if k.startswith("return/")})
                bad = [k for k, v in record.items() if isinstance(v, float) and not math.isfinite(v)]
            saving = step in cfg.named or loop.due(step)
            loop.guard(step, bad or (["the parameters"] if saving and not bool(finite(state["learner"])) else []))
            if saving:
                run.save(policies, step, {"actor": state["learner"].actor, "critic": state["learner"].critic},
                         "policies")
            if loop.due(step):
                log.flush(flushed)
                flushed = step
                loop.checkpoint(step, state)
            bar.advance(per_round)
    return run


def summary(step: int, window: dict, env, learning_starts: int) -> dict:
    """A metrics record of the rounds in ``window``.

    Its losses are NaN before learning starts (then left out) or when learning diverged (then
    kept, for the NaN guard).

    Args:
        step: the env step the record is of.
        window: the rounds' ended episodes' "returns", their "critic_loss" and "actor_loss" [A]
            each, "steps" and the time they "began".
        env: the env (its agents name the record's keys).
        learning_starts: the step before which NaN losses are expected.

    Returns:
        {"step", "episodes", "return/AGENT", "critic_loss/AGENT", "actor_loss/AGENT", "steps_per_second"}.
    """
    returns = np.concatenate(window["returns"]) if window["returns"] else np.zeros((0, len(env.agents)))
    record: dict[str, float] = {"step": step, "episodes": int(returns.shape[0])}
    for i, a in enumerate(env.agents):
        if len(returns):
            record[f"return/{a}"] = float(returns[:, i].mean())
        for k in ("critic_loss", "actor_loss"):
            v = np.stack(window[k])[:, i]
            if np.isfinite(v).any():
                record[f"{k}/{a}"] = float(np.nanmean(v))
            elif step >= learning_starts:
                record[f"{k}/{a}"] = float(np.mean(v))
    record["steps_per_second"] = round(window["steps"] / (time.perf_counter() - window["began"]), 1)
    return record


def load_policy(run: MADDPGRun, name: str | int | None = None):
    """A saved policy.

    Args:
        run: the run's folder.
        name: as ``MADDPGRun.policy_step``: a name, a step, or None for the last saved.

    Returns:
        (the algorithm, the actors' parameters, stacked on axis 0).
    """
    alg = algorithm(run.cfg, make_env(run.cfg, scenes=1))
    step = run.policy_step(name)
    learner = jax.eval_shape(alg.init, jax.random.PRNGKey(0))  # its shapes: restore needs no values
    saved = run.restore({"actor": learner.actor, "critic": learner.critic}, step, "policies")
    return alg, saved["actor"]


def evaluate(run: MADDPGRun, name: str | int | None = None, episodes: int = 20, seed: int = 1) -> np.ndarray:
    """Returns [episodes, A] of the saved actors without noise, on fresh episodes of seed ``seed``
    played to their end (all at once, one scene each).

    Args:
        run: the run's folder.
        name: the policy (as ``MADDPGRun.policy_step``).
        episodes: how many.
        seed: the episodes' seed.

    Returns:
        Every episode's return per agent [episodes, A].
    """
    alg, actor = load_policy(run, name)
    play = stepper(make_env(run.cfg, scenes=episodes, seed=seed), alg, episodes, 1)
    carry = play.start(jax.random.PRNGKey(seed))
    total, live = np.zeros((episodes, alg.agents)), np.ones(episodes, bool)
    for t in range(run.cfg.max_steps):
        carry, trans = play.play(actor, carry, jax.random.fold_in(jax.random.PRNGKey(seed), t), noise=False)
        total += np.asarray(trans["rewards"][0]) * live[:, None]
        live &= ~np.asarray(trans["over"][0])
        if not live.any():
            break
    return total


__all__ = ["MADDPGRun", "MADDPGRunConfig", "evaluate", "load_config", "load_policy", "train"]
