"""The main job on a small budget (``matsm demo``): collect a predator-prey exploration dataset
and draw it, train a TSM and the single-step baseline on it, compare their open-loop prediction
errors and run a reduced Table 1 with its Figure 3; train the conditional and the
mutual-information model on box-bumper data, run the box-bumper experiment (Figure 5) and
measure both models' disentanglement (Figure 6); train MADDPG and a joint model on its replay
data in the two-robot task and play a small Table 2 (configs/two_robot_tables_small.toml). It
ends with one screen and OUT/index.md; run again, it reuses the trained runs."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from matsm.config import ConfigError
from matsm.data import collect, load, save
from matsm.envs import entry, make_from_dict
from matsm.experiments import box_bumper, disentanglement, prediction, story, table1, two_robot
from matsm.experiments.runs import pair
from matsm.io import shown
from matsm.models.config import DataConfig, JointConfig, RunConfig, TrainConfig
from matsm.models.run import Run
from matsm.models.train import train
from matsm.models.tsm import TSMConfig
from matsm.planning import PlannerConfig
from matsm.plot import plot_data


@dataclass(frozen=True)
class DemoConfig:
    """The demo's budget (the command line's defaults: a few minutes on 2 cores)."""

    out: str = "runs/demo"
    episodes: int = 1000  # exploration episodes of each particle domain
    epochs: int = 10  # of every model
    held_out: int = 200  # episodes the prediction errors and disentanglement are measured on
    rollouts: int = 10  # Table 1's per cell
    prey: tuple[str, ...] = ("evader",)  # Table 1's prey policies, the first the headline
    starts: int = 10  # box bumper's
    restarts: int = 10  # the planners' N
    opponents: int = 10  # and m
    iterations: int = 30
    seed: int = 0

    def __post_init__(self):
        _ = self.table1, self.box_bumper  # every setting checked before the work

    @property
    def planner(self) -> PlannerConfig:
        return PlannerConfig(restarts=self.restarts, opponent_samples=self.opponents, iterations=self.iterations)

    @property
    def table1(self) -> table1.Table1Config:
        return table1.Table1Config(out=str(Path(self.out) / "table1"), rollouts=self.rollouts, seed=self.seed,
                                   planner=self.planner, prey=self.prey)

    @property
    def box_bumper(self) -> box_bumper.BoxBumperExperiment:
        return box_bumper.BoxBumperExperiment(out=str(Path(self.out) / "box_bumper"), starts=self.starts,
                                              seed=self.seed, planner=self.planner)


def run(cfg: DemoConfig) -> None:
    """The whole pipeline, printing each table and the closing screen; every table and figure is
    written under ``cfg.out``, with OUT/index.md.

    Args:
        cfg: the demo's budget.

    Raises:
        ConfigError: when a config of the two-robot part cannot be read (run outside the repository's root).
    """
    out = Path(cfg.out)
    table_cfg, bumper_cfg = cfg.table1, cfg.box_bumper
    try:  # every config file the two-robot part reads, found before any work
        robot_cfg = two_robot.moved("configs/two_robot_tables_small.toml", out / "two_robot")
    except ValueError as e:
        raise ConfigError(f"{e}; run matsm demo from the repository's root (it reads its configs/)") from None

    def dataset(env_name: str, path: Path) -> Path:
        """The domain's exploration data, collected once: every model of it trains on the file."""
        if not path.exists():
            path.parent.mkdir(parents=True, exist_ok=True)
            policy = dataclasses.replace(entry(env_name).explore, random_coast=True)
            save(path, collect(env_name, cfg.episodes, 50, cfg.seed, policy=policy))
        return path

    env_name = "predator_prey"
    path = dataset(env_name, out / f"{env_name}.npz")
    data = load(path)
    env = make_from_dict(env_name, data.meta["env_config"])
    png = plot_data(env, data.grid().obs, f"{env_name}: {cfg.episodes} exploration episodes, seed {cfg.seed}",
                    out / f"{env_name}.png")
    print(f"wrote {path} and {png}")
    fit = TrainConfig(epochs=cfg.epochs, batch_size=256, checkpoint_every=5, seed=cfg.seed)
    ours = TSMConfig(dynamics="steps")  # the recipe of configs/table1_medium.toml, on random-coast data
    runs = {}
    for model in ("tsm", "single_step"):
        rc = RunConfig(out=str(out / model), model=model, tsm=ours, train=fit,
                       data=DataConfig(env_name, file=str(path)))
        train(rc, resume=(out / model / "config.json").exists())
        runs[model] = rc.out
    result = prediction.prediction_error(runs["tsm"], runs["single_step"], episodes=cfg.held_out,
                                         seed=cfg.seed + 12345)
    paths = prediction.write(result, out / "eval")
    print(prediction.markdown(result))
    print("wrote " + ", ".join(str(p) for p in paths))
    parts = [story.prediction(result, [png, *paths])]
    result = table1.run_models(table_cfg, pair(runs["tsm"], runs["single_step"]))
    paths = table1.write(result, table_cfg.out)
    print(table1.markdown(result))
    print("wrote " + ", ".join(str(p) for p in paths))
    parts.append(story.table1(result, paths))

    # box bumper: the conditional and the mutual-information model (configs/medium_box_bumper_rc_*.toml, smaller;
    # their chains rolled: the demo's planners compile for a few decisions each)
    bumper = {"conditional": ("conditional", JointConfig()),
              "disentangled": ("joint", JointConfig(disentangle="mutual_information", gamma=1.0))}
    bumper_data = dataset("box_bumper", out / "box_bumper" / "box_bumper.npz")
    for name, (model, joint) in bumper.items():
        rc = RunConfig(out=str(out / "box_bumper" / name), model=model,
                       tsm=TSMConfig(dynamics="segment", unroll=False), joint=joint, train=fit,
                       data=DataConfig("box_bumper", file=str(bumper_data)))
        train(rc, resume=Path(rc.out, "config.json").exists())
    folders = [str(out / "box_bumper" / name) for name in bumper]
    models = {name: Run.open(f).model_and_params() for name, f in zip(bumper, folders)}
    result = box_bumper.run_models(bumper_cfg, models)
    paths = box_bumper.write(result, bumper_cfg.out)
    print(box_bumper.markdown(result))
    parts.append(story.box_bumper(result, paths))
    result = disentanglement.evaluate_runs(folders, episodes=cfg.held_out, seed=cfg.seed + 4321)
    more = disentanglement.write(result, out / "box_bumper")
    print(disentanglement.markdown(result))
    print("wrote " + ", ".join(str(p) for p in paths + more))
    parts.append(story.disentanglement(result, more))

    # two-robot: Table 2 on a MADDPG run and a model of seconds (configs/two_robot_tables_small.toml)
    result, episodes = two_robot.run(robot_cfg, "table2")
    paths = two_robot.write(result, robot_cfg.out, episodes)
    print(two_robot.markdown(result))
    print("wrote " + ", ".join(shown(p) for p in paths))
    parts.append(story.table2(result, [p for p in paths if p.suffix != ".npz"]))
    story.index(out, parts)
    print("\n" + story.screen(out, parts))
