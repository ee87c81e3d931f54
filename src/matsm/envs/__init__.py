"""Pure-JAX two-agent environments with the JaxMARL ``MultiAgentEnv`` interface."""

from __future__ import annotations

import dataclasses

from matsm.config import from_dict
from matsm.envs.base import Box, MultiAgentEnv
from matsm.envs.box_bumper import BoxBumper
from matsm.envs.config import SAFE_ZONE, BoxBumperConfig, PredatorPreyConfig
from matsm.envs.particle import ParticleEnv, ParticleState
from matsm.envs.predator_prey import PredatorPrey

# name -> (environment class, its default config)
ENVS = {
    "predator_prey": (PredatorPrey, PredatorPreyConfig()),
    "predator_prey_safe_zone": (PredatorPrey, PredatorPreyConfig(safe_zone=SAFE_ZONE)),
    "box_bumper": (BoxBumper, BoxBumperConfig()),
}


# name -> the two-robot task (MuJoCo, stepped on the host: matsm.envs.two_robot, imported when used)
HOST_ENVS = {"two_robot_coop": "coop", "two_robot_push_keep": "push_keep"}


def host_config(name: str, config: dict | None = None):
    """The ``TwoRobotConfig`` of a host env by name, from a config dict (dataset metadata) if given."""
    from matsm.envs.two_robot import TwoRobotConfig

    if name not in HOST_ENVS:
        raise KeyError(f"unknown host environment {name!r}; choose one of {', '.join(HOST_ENVS)}")
    if config is None:
        return TwoRobotConfig(task=HOST_ENVS[name])
    cfg = from_dict(TwoRobotConfig, config, where=f"{name} config")
    if cfg.task != HOST_ENVS[name]:
        raise ValueError(f"{name} config has task {cfg.task!r}, not {HOST_ENVS[name]!r}")
    return cfg


def check_name(name: str) -> None:
    if name not in ENVS:
        raise KeyError(f"unknown environment {name!r}; choose one of {', '.join(ENVS)}")


def make(name: str, **overrides) -> ParticleEnv:
    """An environment by name; keyword arguments override fields of its default config."""
    check_name(name)
    cls, default = ENVS[name]
    return cls(dataclasses.replace(default, **overrides))


def make_from_dict(name: str, config: dict) -> ParticleEnv:
    """An environment from a config written by ``matsm.config.to_dict`` (dataset metadata)."""
    check_name(name)
    cls, default = ENVS[name]
    return cls(from_dict(type(default), config, where=f"{name} config"))


__all__ = ["ENVS", "HOST_ENVS", "Box", "BoxBumper", "MultiAgentEnv", "ParticleEnv", "ParticleState", "PredatorPrey",
           "host_config", "make", "make_from_dict"]
