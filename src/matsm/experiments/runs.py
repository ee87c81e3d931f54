"""The trained models and MADDPG runs an experiment compares, each trained first unless its run is finished."""

from __future__ import annotations

from pathlib import Path

from matsm.config import ConfigError
from matsm.folder import TrainError
from matsm.models.config import RunConfig, load_config
from matsm.models.run import Run
from matsm.models.train import train


def pair(tsm_run: str | Path | Run, single_step_run: str | Path | Run):
    """The models of a comparison, from two finished run folders (or the runs, opened) on the same env.

    Args:
        tsm_run: the TSM's run folder, or its ``Run``.
        single_step_run: the single-step model's.

    Returns:
        (tsm model, params, single-step model, params, the TSM's data).
    """
    tsm_model, tsm_params, data = opened(tsm_run).model_and_params()
    ss_model, ss_params, ss_data = opened(single_step_run).model_and_params()
    if (tsm_model.name, ss_model.name) != ("tsm", "single_step"):
        raise TrainError(f"expected a tsm run and a single_step run, got {tsm_model.name} and {ss_model.name}")
    if data.meta["env"] != ss_data.meta["env"] or data.meta["env_config"] != ss_data.meta["env_config"]:
        raise TrainError("the two runs were trained on different environments")
    return tsm_model, tsm_params, ss_model, ss_params, data


def opened(run: str | Path | Run) -> Run:
    """A run, opened from its folder unless it is one.

    Args:
        run: a run folder, or a ``Run``.

    Returns:
        The ``Run``.
    """
    return run if isinstance(run, Run) else Run.open(run)


def trained(config: str | Path | RunConfig, progress: bool = True) -> str:
    """The run folder of a run config (a file, or the config), trained (or its training
    resumed) unless it is finished.

    Args:
        config: a run config file, or the config.
        progress: whether to show training's progress bar.

    Returns:
        The run folder (the config's ``out``).
    """
    cfg = config if isinstance(config, RunConfig) else load_config(config)
    run = Run(cfg)
    if not (run.config_path.exists() and run.latest() == cfg.train.epochs):
        train(cfg, resume=run.config_path.exists(), progress=progress)
    return cfg.out


def trained_pair(tsm_config: str | Path, single_step_config: str | Path, progress: bool = True):
    """``pair`` of two run configs, each trained first if it is not finished.

    Args:
        tsm_config: the TSM's run config file.
        single_step_config: the single-step model's.
        progress: whether to show training's progress bars.

    Returns:
        ``pair``'s (tsm model, params, single-step model, params, the TSM's data).
    """
    return pair(trained(tsm_config, progress), trained(single_step_config, progress))


def trained_model(config: str | Path, progress: bool = True):
    """(model, params, data) of a run config, trained first unless its run is finished.

    Args:
        config: the run config file.
        progress: whether to show training's progress bar.

    Returns:
        The model, its latest parameters and its data.
    """
    return Run.open(trained(config, progress)).model_and_params()


def maddpg_run(config: str, policy: str, progress: bool = True):
    """The MADDPG run of ``config`` with ``policy`` saved and its replay data flushed past it:
    trained (or resumed) up to the first checkpoint at or after the policy's step, if needed.

    Args:
        config: the MADDPG run config file.
        policy: the policy's name (one of the config's ``names``, or ``final``).
        progress: whether to show training's progress bar.

    Returns:
        The ``MADDPGRun``, opened.

    Raises:
        ConfigError: when the config names no such policy.
    """
    from matsm.baselines.maddpg_run import MADDPGRun
    from matsm.baselines.maddpg_run import load_config as maddpg_config
    from matsm.baselines.maddpg_run import train as train_maddpg

    cfg = maddpg_config(config)
    started = (Path(cfg.out) / "config.json").exists()
    try:
        need = cfg.step_of(policy)
    except ConfigError as err:
        raise ConfigError(f"{config}: {err}") from None
    upto = min(cfg.steps, -(-need // cfg.checkpoint_every) * cfg.checkpoint_every)
    done = MADDPGRun.open(cfg.out).latest() if started else None
    if done is None or done < upto:
        train_maddpg(cfg, resume=started, progress=progress, stop_after=upto - (done or 0))
    return MADDPGRun.open(cfg.out)


def replay_model(config: str, maddpg: str, policy: str, progress: bool = True):
    """(model, params, data) of a model config, its data file first written from the MADDPG
    run's replay data up to ``policy`` if missing, then trained unless its run is finished.

    Args:
        config: the model's run config file (its ``data.file`` the replay data's).
        maddpg: the MADDPG run config file.
        policy: the policy whose env step the replay data stops at.
        progress: whether to show training's progress bars.

    Returns:
        The model, its latest parameters and its data.
    """
    from matsm.baselines.replay import replay_dataset
    from matsm.data import save

    file = Path(load_config(config).data.file)
    if not file.exists():
        save(file, replay_dataset(maddpg_run(maddpg, policy, progress), policy))
    return trained_model(config, progress)


def maddpg_actor(config: str, policy: str, progress: bool = True):
    """A MADDPG run's saved actors as a policy of the planners' episodes (``maddpg_run`` first).

    Args:
        config: the MADDPG run config file.
        policy: the policy's name (one of the config's ``names``, or ``final``).
        progress: whether to show training's progress bar.

    Returns:
        The ``Actor``.
    """
    from matsm.baselines.maddpg import Actor
    from matsm.baselines.maddpg_run import load_policy

    return Actor(*load_policy(maddpg_run(config, policy, progress), policy))
