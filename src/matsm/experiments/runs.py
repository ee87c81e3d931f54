"""The trained models an experiment compares, each trained first unless its run is finished."""

from __future__ import annotations

from pathlib import Path

from matsm.models.train import train
from matsm.runs import Run, RunConfig, TrainError, load_config


def pair(tsm_run: str | Path, single_step_run: str | Path):
    """(tsm model, params, single-step model, params, the TSM's data) from two finished run folders."""
    tsm_model, tsm_params, data = Run.open(tsm_run).model_and_params()
    ss_model, ss_params, ss_data = Run.open(single_step_run).model_and_params()
    if (tsm_model.name, ss_model.name) != ("tsm", "single_step"):
        raise TrainError(f"expected a tsm run and a single_step run, got {tsm_model.name} and {ss_model.name}")
    if data.meta["env"] != ss_data.meta["env"] or data.meta["env_config"] != ss_data.meta["env_config"]:
        raise TrainError("the two runs were trained on different environments")
    return tsm_model, tsm_params, ss_model, ss_params, data


def trained(config: str | Path | RunConfig, progress: bool = True) -> str:
    """The run folder of a run config (a file, or the config), trained (or its training
    resumed) unless it is finished."""
    cfg = config if isinstance(config, RunConfig) else load_config(config)
    run = Run(cfg)
    if not (run.config_path.exists() and run.latest() == cfg.train.epochs):
        train(cfg, resume=run.config_path.exists(), progress=progress)
    return cfg.out


def trained_pair(tsm_config: str | Path, single_step_config: str | Path, progress: bool = True):
    """``pair`` of two run configs, each trained first if it is not finished."""
    return pair(trained(tsm_config, progress), trained(single_step_config, progress))


def trained_model(config: str | Path, progress: bool = True):
    """(model, params, data) of a run config, trained first unless its run is finished."""
    return Run.open(trained(config, progress)).model_and_params()
