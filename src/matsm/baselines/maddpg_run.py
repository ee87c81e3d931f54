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

import math
import re
import time
import zipfile
from dataclasses import dataclass, field
from functools import cache, partial
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import matsm
from matsm.baselines.maddpg import MADDPG, Buffer, Learner, MADDPGConfig
from matsm.config import ConfigError, load_toml, to_dict
from matsm.folder import Metrics, RunFolder, TrainError, all_finite, diverged
from matsm.io import atomic_path
from matsm.progress import progress_bar

TRANSITION = ("obs", "actions", "rewards", "next_obs", "over", "terminal")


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
        """The env step of a policy's name: one of ``names``, or "final" for ``steps``; any
        other name fails here, in one line."""
        if name != "final" and name not in self.names:
            raise ConfigError(f"no policy named {name!r} (named: {', '.join([*self.names, 'final'])})")
        return self.steps if name == "final" else self.named[self.names.index(name)]


def load_config(path, **overrides) -> MADDPGRunConfig:
    return load_toml(MADDPGRunConfig, path, **overrides)


class MADDPGRun(RunFolder):
    config_type = MADDPGRunConfig

    def policy_step(self, name: str | int | None = None) -> int:
        """The env step of a saved policy: a name of ``named`` or "final" (the run's last
        step), a step, or None for the last saved."""
        if isinstance(name, str):
            try:
                return self.cfg.step_of(name)
            except ConfigError as err:
                raise TrainError(f"{self.out}: {err}") from None
        step = self.latest("policies") if name is None else name
        if step is None or not (self.out / "policies" / str(step)).exists():
            raise TrainError(f"{self.out}: no policy saved at step {step}; train the run further")
        return step


# -- the envs ----------------------------------------------------------------------------------


def make_env(cfg: MADDPGRunConfig, scenes: int | None = None, seed: int | None = None):
    """The env of a run: a JAX env (the registry's, JaxMARL's through its wrapper), or a two-robot
    ``TwoRobot`` of ``scenes`` scenes (default: the run's) whose episodes start from ``seed``
    (default: the run's)."""
    from matsm.envs import config_of, entry, make, names

    try:
        entry(cfg.env)
    except (KeyError, ValueError, ImportError) as err:
        raise TrainError(f"{cfg.env}: {err.args[0]}" if cfg.env.startswith("jaxmarl:") else
                         f"unknown env {cfg.env!r}: choose one of {', '.join(names())} or jaxmarl:NAME") from None
    if entry(cfg.env).host:
        from matsm.envs.two_robot import TwoRobot

        return TwoRobot(config_of(cfg.env, max_steps=cfg.max_steps), scenes=scenes or cfg.scenes,
                        seed=cfg.seed if seed is None else seed)
    return make(cfg.env, max_steps=cfg.max_steps)


def algorithm(cfg: MADDPGRunConfig, env, maddpg: MADDPGConfig | None = None) -> MADDPG:
    spaces = [env.action_space(a) for a in env.agents] if hasattr(env, "action_space") else None
    obs_dims = {env.observation_space(a).shape[0] for a in env.agents} if spaces else {env.spec.obs_dim}
    boxes = {tuple(tuple(float(x) for x in np.broadcast_to(b, s.shape)) for b in (s.low, s.high))
             for s in spaces} if spaces else set()
    if len(boxes) > 1 or len(obs_dims) > 1:
        raise TrainError(f"{cfg.env}: MADDPG here needs every agent to have the same observation and action spaces")
    if spaces:
        low, high = boxes.pop()
    else:
        low, high = (-1.0,) * env.spec.action_dim, (1.0,) * env.spec.action_dim
    return MADDPG(maddpg or cfg.maddpg, len(env.agents), obs_dims.pop(), low, high)


class JaxStepper:
    """``scenes`` copies of a JAX env stepped by a compiled round; its state is a pytree."""

    def __init__(self, env, alg: MADDPG, scenes: int, steps: int):
        self.env, self.alg, self.scenes, self.steps = env, alg, scenes, steps

    def stack(self, d):
        return jnp.stack([d[a] for a in self.env.agents], -1 if jnp.ndim(d[self.env.agents[0]]) == 1 else -2)

    def start(self, key) -> dict:
        obs, state = jax.vmap(self.env.reset)(jax.random.split(key, self.scenes))
        return {"env": state, "obs": self.stack(obs), "returns": jnp.zeros((self.scenes, self.alg.agents))}

    @partial(jax.jit, static_argnums=(0, 4))
    def play(self, actor, carry: dict, key, noise: bool = True):
        """-> (the carry after ``steps`` steps, {TRANSITION..., returns} [steps, scenes, ...])."""
        env, agents = self.env, self.env.agents

        def body(carry, k):
            k_act, k_step, k_reset = jax.random.split(k, 3)
            obs = carry["obs"]
            actions = self.alg.explore(actor, obs, k_act) if noise else self.alg.policy(actor, obs)
            act = {a: actions[:, i] for i, a in enumerate(agents)}
            next_obs, state, rewards, dones, _ = jax.vmap(env.step_env)(
                jax.random.split(k_step, self.scenes), carry["env"], act)
            next_obs, rewards, over = self.stack(next_obs), self.stack(rewards), dones["__all__"]
            reset_obs, reset_state = jax.vmap(env.reset)(jax.random.split(k_reset, self.scenes))
            pick = lambda x, y: jnp.where(over.reshape(over.shape + (1,) * (x.ndim - 1)), x, y)  # noqa: E731
            returns = carry["returns"] + rewards
            out = {"obs": obs, "actions": actions, "rewards": rewards, "next_obs": next_obs, "over": over,
                   "terminal": over & (state.step < env.max_steps), "returns": returns}
            carry = {"env": jax.tree.map(pick, reset_state, state), "obs": pick(self.stack(reset_obs), next_obs),
                     "returns": jnp.where(over[:, None], 0.0, returns)}
            return carry, out

        return jax.lax.scan(body, carry, jax.random.split(key, self.steps))


class HostStepper:
    """A two-robot ``TwoRobot`` of ``scenes`` scenes stepped on the host; the carry is its
    state (``TwoRobot.state``) with the running returns."""

    def __init__(self, env, alg: MADDPG, scenes: int, steps: int):
        self.env, self.alg, self.scenes, self.steps = env, alg, scenes, steps
        self.act = host_actor(alg)

    def start(self, key) -> dict:
        """The scenes as ``TwoRobot`` starts them (its seed decides; ``key`` is not used)."""
        return {"env": self.env.state(), "returns": np.zeros((self.scenes, self.alg.agents))}

    def play(self, actor, carry, key, noise: bool = True):
        env = self.env
        env.set_state(carry["env"])
        returns = np.array(carry["returns"])
        obs = env.obs()
        out = {k: [] for k in (*TRANSITION, "returns")}
        for s in range(self.steps):
            actions = np.asarray(self.act(actor, obs.astype(np.float32), key, s, noise))
            next_obs, rewards, over = env.step(actions)
            returns = returns + rewards
            for k, v in zip(out, (obs, actions, rewards, next_obs, over, env.fell.copy(), returns)):
                out[k].append(v)
            returns = np.where(over[:, None], 0.0, returns)
            obs = env.reset(over)
        trans = {k: np.stack(v).astype(np.float32 if k not in ("over", "terminal") else bool) for k, v in out.items()}
        return {"env": env.state(), "returns": returns}, trans


@cache  # one compilation per algorithm in a process (evaluating many policies)
def host_actor(alg: MADDPG):
    """(actor, obs [B, A, D], key, step, noise) -> actions [B, A, U], jitted."""
    return jax.jit(lambda actor, obs, key, s, noise: alg.explore(actor, obs, jax.random.fold_in(key, s))
                   if noise else alg.policy(actor, obs), static_argnums=4)


def stepper(env, alg: MADDPG, scenes: int, steps: int):
    """The stepper of ``env``: ``steps`` steps of ``scenes`` scenes per ``play``."""
    return (JaxStepper if hasattr(env, "step_env") else HostStepper)(env, alg, scenes, steps)


# -- the replay log and its datasets -------------------------------------------------------------


class ReplayLog:
    """Transitions of the rounds since the last flush, written as ``replay/{first step}.npz``
    ([rounds x steps, scenes, ...] per array of ``TRANSITION``)."""

    def __init__(self, folder: Path):
        self.folder, self.parts = folder / "replay", []

    def discard_from(self, step: int) -> None:
        """Remove the files of steps from ``step`` on (written after the checkpoint resumed from)."""
        for f in self.files():
            if first_step(f) >= step:
                f.unlink()

    def files(self) -> list[Path]:
        return sorted(self.folder.glob("*.npz")) if self.folder.exists() else []

    def read(self, scenes: int, upto: int | None = None, keys: tuple[str, ...] = TRANSITION) -> list[dict]:
        """The arrays ``keys`` of the files up to the one that holds step ``upto`` (None: all),
        checked to follow on from step 0 without a gap or an overlap, each holding the steps its
        name says, before any is used: one line names the fault."""
        parts, expected, files = [], 0, self.files()
        for f, start in zip(files, [first_step(f) for f in files]):  # every name checked first
            if upto is not None and expected >= upto:
                break
            if start > expected:
                raise TrainError(f"{self.folder}: the replay data of steps {expected:,} to {start:,} are missing "
                                 f"(before {f.name}); the run's data are incomplete")
            if start < expected:
                raise TrainError(f"{self.folder}: the replay data of steps {start:,} to {expected:,} are in two "
                                 f"files ({f.name} and the one before it); remove the one that is not this run's")
            try:
                with np.load(f) as z:
                    part = {k: z[k] for k in keys}
                    held = int(z["first"]) if "first" in z.files else start  # files before "first": unchecked
            except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as err:
                raise TrainError(f"{f}: not a readable replay file ({type(err).__name__}: {err})") from None
            if held != start:
                raise TrainError(f"{f}: holds the steps from {held:,}, not from {start:,} (its name): a copied or "
                                 "renamed file; restore the run's own")
            if len({(a.shape[:2] if a.ndim >= 2 else None) for a in part.values()} | {(len(part["over"]), scenes)}) > 1:
                raise TrainError(f"{f}: not this run's replay file (its arrays are not [rounds x steps, {scenes} "
                                 f"scenes, ...]: {', '.join(f'{k} {v.shape}' for k, v in part.items())})")
            parts.append(part)
            expected += part["over"].shape[0] * scenes
        return parts

    def append(self, trans: dict) -> None:
        self.parts.append({k: np.asarray(trans[k]) for k in TRANSITION})

    def flush(self, start: int) -> None:
        if not self.parts:
            return
        self.folder.mkdir(parents=True, exist_ok=True)
        with atomic_path(self.folder / f"{start:010d}.npz") as tmp, open(tmp, "wb") as f:
            np.savez(f, first=np.array(start), **{k: np.concatenate([p[k] for p in self.parts]) for k in TRANSITION})
        self.parts = []


def first_step(f: Path) -> int:
    """The env step a replay file starts at (its name)."""
    if not f.stem.isdigit():
        raise TrainError(f"{f}: not one of the run's replay files (each is named by the env step it starts at); "
                         "move it out of replay/")
    return int(f.stem)


def replay_dataset(run: MADDPGRun, upto: int | str | None = None):
    """A dataset of every transition that the buffer had seen at env step ``upto``
    (a step, a policy's name, or None for all): each scene's stream cut into its episodes,
    ordered by start (then scene); an episode still running at ``upto`` ends there."""
    from matsm.data.dataset import SCHEMA_VERSION, Dataset
    from matsm.envs import config_of, entry

    cfg = run.cfg
    log = ReplayLog(run.out)
    if not log.files():
        raise TrainError(f"{run.out}: no replay data (train the run first, with replay = true)")
    upto = run.policy_step(upto) if isinstance(upto, str) else upto
    if upto is not None and (upto < cfg.scenes or upto % cfg.scenes):
        raise TrainError(f"upto ({upto}) must be a positive multiple of the run's {cfg.scenes} scenes")
    parts = log.read(cfg.scenes, upto)
    arrays = {k: np.concatenate([p[k] for p in parts]) for k in TRANSITION}
    if upto is None and (last := run.latest()) and arrays["over"].shape[0] * cfg.scenes < last:
        raise TrainError(f"{log.folder}: the replay data reach step {arrays['over'].shape[0] * cfg.scenes:,}, not "
                         f"the run's last checkpoint {last:,}: the last files are missing")
    rows = arrays["over"].shape[0] if upto is None else upto // cfg.scenes
    if rows > arrays["over"].shape[0]:
        raise TrainError(f"{run.out}: replay data reach step {arrays['over'].shape[0] * cfg.scenes}, not {upto}")
    arrays = {k: v[:rows] for k, v in arrays.items()}
    spans = []  # (start row, scene, length)
    for b in range(cfg.scenes):
        ends = np.flatnonzero(arrays["over"][:, b]) + 1
        starts = np.concatenate([[0], ends])
        stops = np.concatenate([ends, [rows]])
        spans += [(s, b, e - s) for s, e in zip(starts, stops) if e > s]
    spans.sort()
    lengths = np.array([n for _, _, n in spans], np.int32)
    row = np.concatenate([np.arange(s, s + n) for s, _, n in spans])  # each step's row and scene, in order
    scene = np.repeat([b for _, b, _ in spans], lengths)
    last = np.cumsum(lengths) - 1  # each episode's last step
    obs = np.insert(arrays["obs"][row, scene], last + 1, arrays["next_obs"][row[last], scene[last]], 0)
    dones = np.zeros(row.shape + arrays["rewards"].shape[2:], bool)
    dones[last] = arrays["over"][row[last], scene[last], None]
    env_config = config_of(cfg.env, max_steps=cfg.max_steps)
    env_spec = entry(cfg.env).spec_of(env_config)
    meta = {"schema_version": SCHEMA_VERSION, "matsm_version": matsm.__version__, "env": cfg.env,
            "env_config": to_dict(env_config), "spec": to_dict(env_spec),
            "source": {"kind": "maddpg", "run": str(run.out), "step": rows * cfg.scenes, "seed": cfg.seed,
                       "scenes": cfg.scenes},
            "episodes": len(spans), "steps": int(lengths.max())}
    return Dataset(obs=obs, actions=arrays["actions"][row, scene], rewards=arrays["rewards"][row, scene],
                   dones=dones, lengths=lengths, meta=meta).validate()


# -- training ----------------------------------------------------------------------------------


finite = jax.jit(all_finite)  # the NaN guard's check of the learner, before anything is saved


@cache  # one compilation for every run of the same algorithm in a process
def learn_fn(alg: MADDPG):
    @partial(jax.jit, donate_argnums=(0, 1))  # updated in place: no copy of the buffer per round
    def learn(learner: Learner, buffer: Buffer, trans: dict, key):
        flat = {k: trans[k].reshape((-1, *trans[k].shape[2:])) for k in ("obs", "actions", "rewards", "next_obs",
                                                                         "terminal")}
        buffer = buffer.add(flat)
        learner, losses = alg.learn(learner, buffer, key)
        return learner, buffer, losses
    return learn


def initial_state(cfg: MADDPGRunConfig, alg: MADDPG, play) -> dict:
    """A new run's state (round r >= 1 draws from ``fold_in(root, r)``, the start from r = 0)."""
    k_init, k_env = jax.random.split(jax.random.fold_in(jax.random.PRNGKey(cfg.seed), 0))
    return {"learner": alg.init(k_init), "buffer": Buffer.empty(alg.cfg.buffer, alg.agents, alg.obs_dim,
                                                                alg.action_dim),
            "carry": play.start(k_env), "step": np.array(0, np.int32)}


def train(cfg: MADDPGRunConfig, resume: bool = False, progress: bool = True, stop_after: int | None = None):
    """Train (or resume) the run; returns its folder. ``stop_after``: end this call after that
    many env steps (for tests of resuming)."""

    run = MADDPGRun.start(cfg, resume)
    try:
        return fit(run, resume, progress, stop_after)
    except BaseException:
        if not resume:
            run.abandon()
        raise
    finally:
        run.release()


def fit(run: MADDPGRun, resume: bool, progress: bool, stop_after: int | None) -> MADDPGRun:
    """``train``'s work, in the folder it holds."""
    cfg = run.cfg
    env = make_env(cfg)
    alg = algorithm(cfg, env)
    play, learn = stepper(env, alg, cfg.scenes, alg.cfg.round // cfg.scenes), learn_fn(alg)
    state = initial_state(cfg, alg, play)
    start = run.latest() if resume and run.latest() is not None else 0
    if start:
        state = run.restore(state, start)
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
    metrics, mngr, policies = Metrics(run.out, start, "step"), run.manager(), run.manager("policies", None)
    fresh = lambda: {"returns": [], "critic_loss": [], "actor_loss": [], "steps": 0, "began": time.perf_counter()}  # noqa: E731
    window, flushed = fresh(), start
    try:
        with progress_bar(f"MADDPG {cfg.env}", total=cfg.steps, unit="steps", enabled=progress) as bar:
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
                    metrics.write(record)
                    window = fresh()
                    bar.advance(0, **{k.split("/")[-1]: v for k, v in record.items() if k.startswith("return/")})
                    bad = [k for k, v in record.items() if isinstance(v, float) and not math.isfinite(v)]
                saving = step in cfg.named or step % cfg.checkpoint_every == 0 or step == cfg.steps
                if bad or (saving and not bool(finite(state["learner"]))):
                    raise diverged(f"step {step}", bad or ["the parameters"], mngr.latest_step(), run.ckpt_dir,
                                   "step")
                if step in cfg.named or step % cfg.checkpoint_every == 0 or step == cfg.steps:
                    run.save(policies, step, {"actor": state["learner"].actor, "critic": state["learner"].critic},
                             "policies")
                if step % cfg.checkpoint_every == 0 or step == cfg.steps:
                    log.flush(flushed)
                    flushed = step
                    run.save(mngr, step, state)
                bar.advance(per_round)
    finally:
        metrics.close()
        mngr.close()
        policies.close()
    return run


def summary(step: int, window: dict, env, learning_starts: int) -> dict:
    """A metrics record of the rounds in ``window``: its losses are NaN before learning starts
    (then left out) or when learning diverged (then kept, for the NaN guard)."""
    returns = np.concatenate(window["returns"]) if window["returns"] else np.zeros((0, len(env.agents)))
    record = {"step": step, "episodes": int(returns.shape[0])}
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
    """(the algorithm, the actors' parameters) of a saved policy (``MADDPGRun.policy_step``)."""
    alg = algorithm(run.cfg, make_env(run.cfg, scenes=1))
    step = run.policy_step(name)
    learner = jax.eval_shape(alg.init, jax.random.PRNGKey(0))  # its shapes: restore needs no values
    saved = run.restore({"actor": learner.actor, "critic": learner.critic}, step, "policies")
    return alg, saved["actor"]


def evaluate(run: MADDPGRun, name: str | int | None = None, episodes: int = 20, seed: int = 1) -> np.ndarray:
    """Returns [episodes, A] of the saved actors without noise, on fresh episodes of seed ``seed``
    played to their end (all at once, one scene each)."""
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


__all__ = ["MADDPGRun", "MADDPGRunConfig", "evaluate", "load_config", "load_policy", "replay_dataset", "train"]
