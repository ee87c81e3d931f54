"""The ``matsm`` command line: a thin layer over the library."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

from matsm.config import ConfigError
from matsm.data.dataset import DatasetError
from matsm.envs import entry, known, names, plugin
from matsm.experiments.reproduce import EXPERIMENTS
from matsm.folder import TrainError
from matsm.io import TooLarge, fits, said


class UserError(Exception):
    """A mistake in the command line: printed as one line, exit status 2."""


class Failed(Exception):
    """Work that ended with some of its parts failed (each already said): one line, exit status 1."""


class Parser(argparse.ArgumentParser):
    """argparse, with its errors as one line (``matsm COMMAND: error: ...``) and no usage block."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def env_name(text: str) -> str:
    try:
        entry(text)
    except (KeyError, ValueError, ImportError) as e:  # unknown, or a JaxMARL env that matsm cannot plan in
        raise argparse.ArgumentTypeError(e.args[0] if e.args else str(e)) from None
    return text


def nonempty(text: str) -> str:
    """An output path: an empty one would land beside the inputs or in the working folder."""
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a path, got an empty one")
    return text


def policies(text: str) -> str:
    """Comma-separated prey policies, none empty."""
    if not all(p.strip() for p in text.split(",")):
        raise argparse.ArgumentTypeError(f"expected policies separated by commas, got {text!r}")
    return text


def positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def seed(text: str) -> int:
    """A seed for jax.random.PRNGKey, which keeps 32 bits: larger ones would alias."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer seed, got {text!r}") from None
    if not 0 <= value < 2 ** 32:
        raise argparse.ArgumentTypeError(f"seeds lie in [0, 2**32), got {value}")
    return value


def writable(path: Path, folder: bool = True) -> Path:
    """Fail before the work, not after it, when an output path cannot be written: an existing
    file where a folder (``folder``) is to be, a folder where a file is, or no permission."""
    path = Path(path)
    if folder and path.exists() and not path.is_dir():
        raise UserError(f"{path} is a file; the output is a folder")
    if not folder and path.is_dir():
        raise UserError(f"{path} is a folder; give a file name such as {path / 'data.npz'}")
    for parent in [path, *path.parents]:
        if parent.exists():
            if parent != path and not parent.is_dir():
                raise UserError(f"cannot write {path}: {parent} is a file")
            if not os.access(parent if parent.is_dir() else parent.parent, os.W_OK):
                raise UserError(f"cannot write {path}: {parent} is not writable")
            return path
    return path


def cmd_collect(args) -> None:
    from matsm.data import collect, collect_host, save

    writable(Path(args.out), folder=False)
    started = time.perf_counter()
    if entry(args.env).host:
        data = collect_host(args.env, args.episodes, args.steps or 2000, args.seed, progress=not args.quiet)
    else:
        data = collect(args.env, args.episodes, args.steps or 50, args.seed, progress=not args.quiet)
    path = save(args.out, data)
    print(f"wrote {path}: {data.episodes} episodes x {data.steps} steps x {len(data.agents)} agents "
          f"({path.stat().st_size / 1e6:.1f} MB) in {time.perf_counter() - started:.1f} s")


def cmd_plot(args) -> None:
    from matsm.data import collect, load
    from matsm.envs import make_from_dict
    from matsm.plot import plot_data

    jax_envs = names(host=False)
    named = args.target in jax_envs
    out = Path(args.out) if args.out else Path(f"{args.target}.png") if named else Path(args.target).with_suffix(".png")
    if out.suffix.lower() != ".png":
        raise UserError(f"--out {out}: plot writes a PNG; name a .png file")
    if named:
        data = collect(args.target, args.episodes, 50, args.seed, progress=False)
        title = f"{args.target}: {args.episodes} exploration episodes, seed {args.seed}"
    elif Path(args.target).exists():
        data = load(args.target)
        title = f"{Path(args.target).name}: {data.meta['env']}, {data.episodes} episodes, {describe(data.source)}"
    else:
        raise UserError(f"{args.target!r} is neither an environment ({', '.join(jax_envs)}) nor a dataset file")
    if not known(data.meta["env"]):  # a file-source dataset may name any env: plot needs its geometry
        raise UserError(f"{args.target}: its environment {data.meta['env']!r} is not registered here; plot draws "
                        "the datasets of registered environments")
    env = make_from_dict(data.meta["env"], data.meta["env_config"])
    try:
        print(f"wrote {plot_data(env, data.grid().obs, title, out, shown=args.show)}")
    except ValueError as e:
        raise UserError(str(e)) from None


def describe(source: dict) -> str:
    """A dataset's source in words: its kind and the rest of its fields."""
    return f"{source['kind']} " + ", ".join(f"{k} {v}" for k, v in source.items() if k != "kind")


def cmd_info(args) -> None:
    from matsm.data import load

    data = load(args.dataset)
    m = data.meta
    print(f"{args.dataset}: {m['env']}, {data.episodes} episodes x {data.steps} steps, agents {', '.join(data.agents)}")
    print(f"  {describe(data.source)}, matsm {m['matsm_version']}, schema {m['schema_version']}")
    for i, agent in enumerate(data.agents):
        print(f"  {agent}: mean reward per step {data.rewards[..., i].mean():+.4f}")


def cmd_demo(args) -> None:
    from matsm.experiments import demo

    out = writable(Path(args.out))
    try:  # before the work
        cfg = demo.DemoConfig(out=str(out), episodes=args.episodes, epochs=args.epochs, held_out=args.held_out,
                              rollouts=args.rollouts, prey=tuple(args.prey.split(",")), starts=args.starts,
                              restarts=args.restarts, opponents=args.opponents, iterations=args.iterations,
                              seed=args.seed)
    except ValueError as e:
        raise UserError(str(e)) from None
    demo.run(cfg)


def cmd_train(args) -> None:
    from matsm.models.config import load_config
    from matsm.models.train import train

    overrides = {"out": args.out} if args.out else {}
    cfg = load_config(args.config, **overrides)
    train(cfg, resume=args.resume, progress=not args.quiet)
    print(f"trained {cfg.model} in {cfg.out} ({cfg.train.epochs} epochs)")


def cmd_maddpg(args) -> None:
    from matsm.baselines.maddpg_run import load_config, train

    overrides = {"out": args.out} if args.out else {}
    cfg = load_config(args.config, **overrides)
    train(cfg, resume=args.resume, progress=not args.quiet)
    print(f"trained MADDPG on {cfg.env} in {cfg.out} ({cfg.steps} env steps)")


def cmd_maddpg_data(args) -> None:
    from matsm.baselines.maddpg_run import MADDPGRun
    from matsm.baselines.replay import replay_dataset
    from matsm.data import save

    upto = int(args.upto) if args.upto and args.upto.lstrip("-").isdigit() else args.upto
    out = writable(args.out, folder=False)
    data = replay_dataset(MADDPGRun.open(args.folder), upto)
    save(out, data)
    print(f"wrote {args.out}: {data.episodes} episodes, {int(data.lengths.sum())} steps of {args.folder}")


def cmd_eval_model(args) -> None:
    from matsm.experiments import prediction

    out = writable(Path(args.out) if args.out else Path(args.tsm) / "eval")
    result = prediction.prediction_error(args.tsm, args.single_step, args.episodes, args.samples, args.seed)
    paths = prediction.write(result, out)
    print(prediction.markdown(result))
    print("wrote " + ", ".join(str(p) for p in paths))


def cmd_reproduce(args) -> None:
    exp = EXPERIMENTS[args.experiment]
    for option in ("rollouts", "starts", "prey"):
        if option not in exp.options and getattr(args, option) is not None:
            raise UserError(f"--{option} does not apply to {args.experiment}")
    chosen = {o: getattr(args, o) for o in exp.options}
    if chosen.get("prey"):
        chosen["prey"] = tuple(chosen["prey"].split(","))
    cfg = exp.load(args.config or exp.config, out=args.out, seed=args.seed, **chosen)
    writable(Path(cfg.out))
    result = exp.run(cfg, progress=not args.quiet)
    paths = exp.write(result, cfg.out)
    print(exp.markdown(result))
    print("wrote " + ", ".join(str(p) for p in paths))


def cmd_render(args) -> None:

    import jax

    from matsm.envs import config_of
    from matsm.envs.exploration import HeldTorques
    from matsm.envs.render import FRAME_BYTES, frames, write_strip, write_video
    from matsm.envs.two_robot import TwoRobotHost
    from matsm.planning.episode import host_episode

    policy = HeldTorques(scale=1.0 if args.policy == "explore" else 0.0)
    if args.steps % policy.hold:
        raise UserError(f"--steps must be a multiple of the policy's {policy.hold}-step holds, got {args.steps}")
    fits((args.steps + 1) * FRAME_BYTES, f"{args.steps + 1:,} frames")
    out = Path(args.out or f"runs/render/{args.env}.mp4")
    if out.suffix not in ("", ".mp4"):
        raise UserError(f"--out names the MP4 (the GIF and PNG go beside it), not a {out.suffix} file")
    out = writable(out / f"{args.env}.mp4" if out.is_dir() else out, folder=False)  # a folder: the video inside it
    host = TwoRobotHost(config_of(args.env, max_steps=args.steps), seed=args.seed)
    host_episode(host, (policy, policy), jax.random.PRNGKey(args.seed))
    images = frames(host.env.model, host.trace, camera=args.camera)
    paths = [*write_video(images, out), write_strip(images, out)]
    early = f" (the episode ended at step {len(images) - 1}: the object fell)" if len(images) <= args.steps else ""
    print(f"wrote {', '.join(map(str, paths))}: {len(images)} frames of {args.env}, policy {args.policy}{early}")


def cmd_eval_disentanglement(args) -> None:
    from matsm.experiments import disentanglement

    out = writable(Path(args.out))
    result = disentanglement.evaluate_runs(args.runs, progress=not args.quiet, episodes=args.episodes,
                                           samples=args.samples, segments=args.segments, seed=args.seed)
    paths = disentanglement.write(result, out)
    print(disentanglement.markdown(result))
    print("wrote " + ", ".join(str(p) for p in paths))


def scores_checked(node, path, depth: int = 0) -> None:
    """Every ``values`` and ``scores`` list of a results JSON holds numbers below
    ``stats.LARGEST`` in size, or NaN (an episode whose measure is undefined, as Table 1's
    distance where the prey never left its safe zone: the statistics leave it out), and
    nothing is nested deeper than a table's (64)."""
    from matsm.experiments.stats import LARGEST

    if depth > 64:
        raise RecursionError
    if isinstance(node, dict):
        for k, v in node.items():
            if k in ("values", "scores") and isinstance(v, list) and not all(
                    isinstance(x, (int, float)) and not isinstance(x, bool) and (math.isnan(x) or abs(x) < LARGEST)
                    for x in v):
                raise ValueError(f"{path}: its {k} must be numbers below {LARGEST:g} in size, or NaN")
            scores_checked(v, path, depth + 1)
    elif isinstance(node, list):
        for v in node:
            scores_checked(v, path, depth + 1)


def cmd_rescore(args) -> None:
    from matsm.experiments import box_bumper, evaluate, table1, two_robot

    path = Path(args.table)
    if not path.is_file():
        raise UserError(f"no table at {path}")
    try:
        raw = json.loads(path.read_text())
        scores_checked(raw, path)
        kind = next((m for key, m in (("headline_prey", table1), ("figure5", box_bumper), ("team", evaluate))
                     if key in raw), None) if isinstance(raw, dict) else None
        result = kind.rescore(raw) if kind else two_robot.rescore(path)
    except RecursionError:
        raise UserError(f"{path}: nested deeper than any table's JSON") from None
    except (ValueError, UnicodeDecodeError, KeyError, TypeError) as e:
        what = f"{path}: not a Table 1, box bumper, evaluate or two-robot table's JSON ({type(e).__name__}: {e})"
        raise UserError(what if not str(e).startswith(str(path)) else str(e)) from None
    kind = kind or two_robot
    out = writable(Path(args.out) if args.out else path.parent)
    paths = kind.write(result, out)
    print(kind.markdown(result))
    print("wrote " + ", ".join(str(p) for p in paths))


def cmd_sweep(args) -> None:
    from matsm.experiments import sweep

    cfg = sweep.load(args.config)
    writable(Path(cfg.out))
    if args.ray:
        try:
            import ray  # noqa: F401
        except ImportError:
            raise UserError("--ray needs Ray: pip install 'matsm[ray]'") from None
    from matsm.experiments.cluster import ClusterError

    try:
        result = sweep.summarize(cfg) if args.summary else sweep.run(cfg, args.ray, progress=not args.quiet)
    except ClusterError as e:
        raise UserError(str(e)) from None
    except Exception as e:  # Ray's own (its package is imported only with --ray)
        if not type(e).__module__.startswith("ray"):
            raise
        raise UserError(f"Ray: {type(e).__name__}: {(str(e).strip().splitlines() or [''])[0]}") from None
    paths = sweep.write(result, cfg.results_dir)
    sweep.commit(cfg, cfg.results_dir, f"summary of {len(result['points'])} points")
    print(sweep.markdown(result))
    print("wrote " + ", ".join(str(p) for p in paths))
    if result.get("failed"):
        raise Failed(f"{len(result['failed'])} points failed: {', '.join(result['failed'])}; the others are kept "
                     "(run again to retry them)")


def cmd_evaluate(args) -> None:
    from matsm.experiments import evaluate

    cfg = evaluate.load(args.config, out=args.out, rollouts=args.rollouts, seed=args.seed)
    writable(Path(cfg.out))
    try:
        result = evaluate.run(cfg, progress=not args.quiet)
    except ValueError as e:
        raise UserError(str(e)) from None
    paths = evaluate.write(result, cfg.out)
    print(evaluate.markdown(result))
    print("wrote " + ", ".join(str(p) for p in paths))


def cmd_gap(args) -> None:
    from matsm.experiments import gap

    pairs = [tuple(p) for p in args.versus or []]
    if not args.results and not pairs:
        raise UserError("name a results file, or --versus BASE OTHER")
    for path in [*args.results, *(p for pair in pairs for p in pair)]:
        if not Path(path).is_file():
            raise UserError(f"no results file at {path}")
    try:
        result = gap.page(args.results, pairs)
    except (ValueError, UnicodeDecodeError) as e:
        raise UserError(str(e)) from None
    paths = gap.write(result, writable(Path(args.out)))
    print(gap.markdown(result))
    print("wrote " + ", ".join(str(p) for p in paths))


def cmd_holds(args) -> None:
    from matsm.experiments import holds

    try:
        result = holds.run(args.root)
    except (OSError, KeyError, ValueError) as e:
        raise UserError(f"the committed results under {args.root} are incomplete ({type(e).__name__}: {e})") from None
    paths = holds.write(result, writable(Path(args.out)))
    print(holds.markdown(result))
    print("wrote " + ", ".join(str(p) for p in paths))


def parser() -> argparse.ArgumentParser:
    p = Parser(prog="matsm", description="Multi-agent model-based RL with Temporal Segment Models.")
    p.add_argument("--plugin", action="append", default=[], metavar="MODULE",
                   help="import MODULE first, which registers envs of your own (docs/add_your_environment.md; "
                        "an installed package's matsm.envs entry points are loaded without it); repeatable")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    c = sub.add_parser("collect", help="collect an exploration dataset",
                       description="Run the paper's exploration policy and write a dataset file (.npz).")
    c.add_argument("env", type=env_name, metavar="ENV", help=f"one of: {', '.join(names())}, or jaxmarl:NAME")
    c.add_argument("--episodes", type=positive, default=30000, help="number of episodes (default: 30000, the paper's)")
    c.add_argument("--steps", type=positive, help="steps per episode, at most for the two-robot tasks (default: 50; "
                                                  "two-robot: 2000, the paper's)")
    c.add_argument("--seed", type=seed, default=0, help="random seed (default: 0)")
    c.add_argument("--out", type=nonempty, required=True, help="dataset file to write, e.g. data/predator_prey.npz")
    c.add_argument("--quiet", action="store_true", help="no progress bar")
    c.set_defaults(run=cmd_collect)

    c = sub.add_parser("plot", help="draw an environment or a dataset to PNG",
                       description="Draw the arena with sample trajectories (dots every 10 steps) and where "
                                   "the agents went. TARGET is an environment name (fresh exploration "
                                   "episodes) or a dataset file.")
    c.add_argument("target", metavar="ENV|DATASET")
    c.add_argument("--out", type=nonempty, help="PNG to write (default: next to the dataset, or ENV.png)")
    c.add_argument("--show", type=positive, default=4, help="episodes to draw (default: 4)")
    c.add_argument("--episodes", type=positive, default=200, help="episodes to collect for an ENV (default: 200)")
    c.add_argument("--seed", type=seed, default=0, help="seed for an ENV (default: 0)")
    c.set_defaults(run=cmd_plot)

    c = sub.add_parser("info", help="describe a dataset file", description="Validate a dataset and summarize it.")
    c.add_argument("dataset")
    c.set_defaults(run=cmd_info)

    def trainer(name: str, what: str, description: str, example: str, run) -> None:
        """A training command: a run config, resumable, in its folder."""
        c = sub.add_parser(name, help=f"train {what} from a config file", description=description)
        c.add_argument("config", help=f"TOML config, e.g. {example}")
        c.add_argument("--resume", action="store_true", help="continue the run in the config's out folder")
        c.add_argument("--out", type=nonempty, help="run folder (default: the config's out)")
        c.add_argument("--quiet", action="store_true", help="no progress bar")
        c.set_defaults(run=run)

    trainer("train", "a model", "Train the model a TOML config describes (see configs/). The run folder "
                                "(config's out) gets the data, Orbax checkpoints, metrics.jsonl and "
                                "TensorBoard events. A run killed at any moment continues with --resume "
                                "and ends with the parameters of an uninterrupted run.",
            "configs/small_tsm.toml", cmd_train)
    trainer("maddpg", "MADDPG", "Train MADDPG as a TOML config describes (configs/maddpg_*.toml). The run "
                                "folder gets Orbax checkpoints (with the replay buffer and the env's state), "
                                "the policies at the named steps, every transition in replay/, metrics.jsonl "
                                "and TensorBoard events. A run killed at any moment continues with --resume "
                                "exactly as if it had not stopped.",
            "configs/maddpg_two_robot_coop.toml", cmd_maddpg)

    c = sub.add_parser("maddpg-data", help="a MADDPG run's replay data as a dataset",
                       description="Write the transitions a MADDPG run's buffer had seen by an env step as a "
                                   "dataset (episodes cut at their ends; source maddpg), for training models.")
    c.add_argument("folder", metavar="RUN", type=Path, help="MADDPG run folder")
    c.add_argument("--upto", help="env step, or a named policy (short, long); default: all")
    c.add_argument("--out", type=lambda t: Path(nonempty(t)), required=True, help="dataset file (.npz)")
    c.set_defaults(run=cmd_maddpg_data)

    c = sub.add_parser("eval-model", help="open-loop prediction error: TSM against single step",
                       description="Predict 50 steps open loop in the states with a trained TSM and a trained "
                                   "single-step model on held-out episodes (the single-step model given the true "
                                   "actions, the TSM latents from its encoder of the true future, or the best "
                                   "of N prior samples per segment); write the per-step position error as a "
                                   "table (markdown, CSV, JSON) and a plot, with the held-out ELBO terms.")
    c.add_argument("tsm", help="run folder of a tsm model")
    c.add_argument("single_step", help="run folder of a single_step model")
    c.add_argument("--episodes", type=positive, default=200, help="held-out episodes (default: 200)")
    c.add_argument("--samples", type=positive, default=32, help="prior samples for best-of-N (default: 32)")
    c.add_argument("--seed", type=seed, default=12345, help="seed of the held-out episodes (default: 12345)")
    c.add_argument("--out", type=nonempty, help="output folder (default: TSM_RUN/eval)")
    c.set_defaults(run=cmd_eval_model)

    c = sub.add_parser("reproduce", help="reproduce a table or figure of the paper",
                       description="table1: the paper's Table 1 (MPC in safe-zone predator-prey: ours, the "
                                   "single-step baseline and the exploration policy as the predator, from two "
                                   "starts, against each prey policy of the config, beside two predators that "
                                   "plan on the true physics, its ceilings) with paired statistics, and its "
                                   "Figure 3; writes table1.{md,csv,json,png} and figure3_{chase,safe_zone}.png. "
                                   "box-bumper: the appendix's Figure 5, quantified: x plans max-min on the "
                                   "conditional and on the mutual-information model against a blocking planner; "
                                   "how often each model's worst case predicts x reaching the goal, against how "
                                   "often it does (McNemar); writes box_bumper.{md,json} and figure5.png. "
                                   "maddpg: MADDPG checked on simple spread (JaxMARL), in predator-prey (its "
                                   "predator against the random one) and over the two-robot budget (its learning "
                                   "curve beside the paper's figures); writes maddpg_checks.{md,csv,json} and "
                                   "maddpg_two_robot_curve.png. table2, table3, table4: the two-robot tables "
                                   "(cooperative: MADDPG against ours at the short and long budgets; push/keep; "
                                   "the ablations) with t-tests and the planner's gauges; writes TABLE.{md,csv,json}. "
                                   "The config names the run configs; each is trained first unless its run is "
                                   "finished.")
    c.add_argument("experiment", choices=list(EXPERIMENTS), help="which one")
    c.add_argument("--config", help="experiment config (default: configs/table1.toml, the paper's models, "
                                    "configs/box_bumper.toml, "
                                    "configs/maddpg_checks.toml or configs/two_robot_tables.toml; "
                                    "configs/table1_medium.toml trains in ~30 min on 2 cores, "
                                    "configs/two_robot_tables_medium.toml in a few hours)")
    c.add_argument("--out", type=nonempty, help="output folder (default: the config's out)")
    c.add_argument("--rollouts", type=positive, help="table1: rollouts per cell (default: the config's, 20)")
    c.add_argument("--prey", type=policies,
                   help="table1: prey policies, comma-separated, the first the headline (default: the "
                        "config's; planner, evader, exploration, mirror)")
    c.add_argument("--starts", type=positive, help="box-bumper: start states (default: the config's, 40)")
    c.add_argument("--seed", type=seed, help="seed of the starts and episodes (default: the config's)")
    c.add_argument("--quiet", action="store_true", help="no progress bars")
    c.set_defaults(run=cmd_reproduce)

    c = sub.add_parser("render", help="an MP4, GIF and PNG strip of a two-robot episode",
                       description="Play an episode of a two-robot task with a policy and render it headless "
                                   "(MuJoCo with EGL): OUT.mp4 at the env's real time, OUT.gif, and OUT.png, six "
                                   "frames side by side.")
    c.add_argument("env", choices=names(host=True), metavar="ENV", help=f"one of: {', '.join(names(host=True))}")
    c.add_argument("--policy", choices=["explore", "rest"], default="explore",
                   help="explore: random torques held 5 steps (the data's policy); rest: zero torques")
    c.add_argument("--steps", type=positive, default=500, help="env steps (default: 500, 10 s)")
    c.add_argument("--seed", type=seed, default=0, help="seed of the start and the policy (default: 0)")
    c.add_argument("--camera", choices=["view", "top"], default="view", help="oblique (view) or from above (top)")
    c.add_argument("--out", type=nonempty,
                   help="the MP4 to write; the GIF and PNG go beside it (default: runs/render/ENV.mp4)")
    c.set_defaults(run=cmd_render)

    c = sub.add_parser("eval-disentanglement", help="measure how disentangled two-agent models are",
                       description="For each run of a joint or conditional model, on held-out exploration "
                                   "episodes: Proposition 1's cross terms (mean ||dU/dz_y|| / ||dU/dz_x|| and "
                                   "||dW/dz_x|| / ||dW/dz_y||, exact Jacobians at prior latents), the freeze "
                                   "experiment (one agent's latents fixed, the other's sampled: the spread of "
                                   "each agent's predicted actions and positions) and the held-out "
                                   "reconstruction. Writes disentanglement.{md,json} and freeze.png (Figure 6).")
    c.add_argument("runs", nargs="+", metavar="RUN", help="run folders of joint or conditional models")
    c.add_argument("--out", type=nonempty, default="runs/disentanglement",
                   help="output folder (default: runs/disentanglement)")
    c.add_argument("--episodes", type=positive, default=200, help="held-out episodes (default: 200)")
    c.add_argument("--samples", type=positive, default=32, help="prior draws per frozen latent (default: 32)")
    c.add_argument("--segments", type=positive, default=3, help="segments decoded in the freeze (default: 3)")
    c.add_argument("--seed", type=seed, default=4321, help="seed of the held-out episodes (default: 4321)")
    c.add_argument("--quiet", action="store_true", help="no progress bar")
    c.set_defaults(run=cmd_eval_disentanglement)

    c = sub.add_parser("rescore", help="a table scored again from its JSON, with today's statistics",
                       description="Reads a table written by matsm reproduce table1, box-bumper or "
                                   "table2/table3/table4, or by matsm evaluate (its JSON) and writes it again "
                                   "from its cells' values: the statistics, the paired comparisons and the "
                                   "claims. Plays nothing.")
    c.add_argument("table", help="a table's JSON, e.g. docs/results/table1_medium_planner/table1.json")
    c.add_argument("--out", type=nonempty, help="output folder (default: the JSON's folder)")
    c.set_defaults(run=cmd_rescore)

    c = sub.add_parser("sweep", help="an experiment over a grid of budgets or settings",
                       description="Plays the sweep config's experiment (table1 or box-bumper) at every point "
                                   "of its grid (fields of the experiment config, or of its run configs: tsm.*, "
                                   "single_step.*, box bumper's conditional.* and disentangled.*, models.* for "
                                   "all), training each distinct model once; a "
                                   "finished point is kept (results/POINT, committed with commit = true) and not "
                                   "played again. Writes sweep.{json,md,png} beside the points' results.")
    c.add_argument("config", help="sweep config (TOML), e.g. configs/sweep_table1_budget.toml")
    c.add_argument("--ray", metavar="ADDRESS", help="run the sweep as a Ray task graph: 'local' (a new Ray "
                                                   "instance on this machine), 'auto' (the cluster started here or "
                                                   "in RAY_ADDRESS), or a head's HOST:PORT or ray://HOST:PORT")
    c.add_argument("--summary", action="store_true", help="summarise the finished points only; play none")
    c.add_argument("--quiet", action="store_true", help="no progress bars")
    c.set_defaults(run=cmd_sweep)

    c = sub.add_parser("evaluate", help="MPC on any registered JAX env, every agent planning, against baselines",
                       description="Trains the config's models unless their runs are finished, then plays ours "
                                   "(every agent of the first team plans on the model), the single-step planner, "
                                   "the exploration policy and a MADDPG policy on the same starts and keys, and "
                                   "compares each with ours, paired. Writes evaluate.{json,md,csv}.")
    c.add_argument("config", help="evaluation config (TOML), e.g. configs/evaluate_spread_small.toml")
    c.add_argument("--out", type=nonempty, help="output folder (default: the config's out)")
    c.add_argument("--rollouts", type=positive, help="rollouts per column (default: the config's)")
    c.add_argument("--seed", type=seed, help="seed of the starts and episodes (default: the config's)")
    c.add_argument("--quiet", action="store_true", help="no progress bars")
    c.set_defaults(run=cmd_evaluate)

    c = sub.add_parser("gap", help="the gap between ours and the ceilings, decomposed, from results files",
                       description="Reads results files with both ceilings (Table 1's table1.json, box bumper's "
                                   "box_bumper.json, evaluate.json) and writes gap.{json,md,csv}: per domain, what "
                                   "the latent space, ours' model and the single-step model each cost against the "
                                   "ceilings, as paired differences. Plays nothing.")
    c.add_argument("results", nargs="*", help="results files, e.g. docs/results/table1_medium_planner/table1.json")
    c.add_argument("--versus", nargs=2, action="append", metavar=("BASE", "OTHER"),
                   help="two evaluate.json of the same starts and keys (another optimiser or recipe): each column's "
                        "gain in OTHER, paired; repeatable")
    c.add_argument("--out", type=nonempty, default="docs/results/gap", help="output folder (default: docs/results/gap)")
    c.set_defaults(run=cmd_gap)

    c = sub.add_parser("holds", help="README What holds' claims decided, and corrected for multiplicity (Holm)",
                       description="Reads the committed results of every claim in README's What holds, decides each "
                                   "by the one rule, corrects the family by Holm's step-down procedure on the paired "
                                   "t-test's p, and writes holds.{json,md,csv}. Plays nothing.")
    c.add_argument("--root", default=".", help="the repository whose docs/ hold the results (default: .)")
    c.add_argument("--out", type=nonempty, default="docs/results/holds",
                   help="output folder (default: docs/results/holds)")
    c.set_defaults(run=cmd_holds)

    c = sub.add_parser("demo", help="the main job on a small default",
                       description="The pipeline on a small budget: collect a predator-prey exploration "
                                   "dataset and draw it, train a TSM and the single-step baseline on it, "
                                   "compare their open-loop prediction errors, and run a reduced Table 1 "
                                   "(MPC with both models and the exploration policy in safe-zone "
                                   "predator-prey) with its Figure 3; then train the conditional and the "
                                   "mutual-information model on box-bumper data, run the box-bumper experiment "
                                   "(Figure 5) and measure both models' disentanglement (Figure 6); last, "
                                   "train MADDPG and a joint model on its replay data in the two-robot task and "
                                   "play a small Table 2 (configs/two_robot_tables_small.toml). It ends with one "
                                   "screen and OUT/index.md. Run again, it reuses the trained runs.")
    c.add_argument("--out", type=nonempty, default="runs/demo", help="output folder (default: runs/demo)")
    c.add_argument("--episodes", type=positive, default=1000, help="episodes (default: 1000)")
    c.add_argument("--epochs", type=positive, default=10, help="training epochs of each model (default: 10)")
    c.add_argument("--held-out", type=positive, default=200, help="held-out episodes to evaluate (default: 200)")
    c.add_argument("--rollouts", type=positive, default=10, help="Table 1 rollouts per cell (default: 10)")
    c.add_argument("--prey", type=policies, default="evader",
                   help="Table 1's prey policies, comma-separated, the first the "
                        "headline (default: evader, the cheapest; also planner, "
                        "exploration, mirror)")
    c.add_argument("--starts", type=positive, default=10, help="box-bumper start states (default: 10)")
    c.add_argument("--restarts", type=positive, default=10, help="planner restarts N of Table 1 and box bumper "
                                                                  "(default: 10)")
    c.add_argument("--opponents", type=positive, default=10, help="planner opponent samples m (default: 10)")
    c.add_argument("--iterations", type=positive, default=30, help="planner iterations (default: 30)")
    c.add_argument("--seed", type=seed, default=0, help="random seed (default: 0)")
    c.set_defaults(run=cmd_demo)
    return p


def load_plugins(argv: list[str]) -> None:
    """Import the ``--plugin`` modules before the command line is parsed: their envs are names
    that its arguments check."""
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--plugin", action="append", default=[])
    for module in pre.parse_known_args(argv)[0].plugin:
        try:
            plugin(module)
        except ImportError as e:
            print(f"matsm: error: {e}", file=sys.stderr)
            sys.exit(2)


def main(argv: list[str] | None = None) -> int:
    load_plugins(sys.argv[1:] if argv is None else argv)
    args = parser().parse_args(argv)
    try:
        args.run(args)
    except (UserError, DatasetError, ConfigError, TrainError, TooLarge, OSError) as e:
        print(f"matsm {args.command}: error: {said(e) if isinstance(e, OSError) else e}", file=sys.stderr)
        return 2
    except Failed as e:
        print(f"matsm {args.command}: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"matsm {args.command}: interrupted", file=sys.stderr)
        return 130
    except Exception as e:  # XLA's out-of-memory (JaxRuntimeError) for a request no estimate caught first
        lines = str(e).strip().splitlines()
        if not lines or not any(m in lines[0] for m in ("RESOURCE_EXHAUSTED", "Out of memory")):
            raise
        print(f"matsm {args.command}: error: out of memory ({lines[0][-120:]}); ask for less (fewer samples, "
              "episodes, rollouts or a smaller batch)", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
