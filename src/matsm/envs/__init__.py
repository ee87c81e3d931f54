"""Pure-JAX two-agent environments with the JaxMARL ``MultiAgentEnv`` interface."""

from __future__ import annotations

from matsm.envs.base import Box, MultiAgentEnv
from matsm.envs.box_bumper import BoxBumper, box_bumper
from matsm.envs.particle import ParticleEnv, ParticleState
from matsm.envs.predator_prey import PredatorPrey, predator_prey, predator_prey_safe_zone

ENVS = {
    "predator_prey": predator_prey,
    "predator_prey_safe_zone": predator_prey_safe_zone,
    "box_bumper": box_bumper,
}


def make(name: str, **overrides) -> ParticleEnv:
    """An environment by name; keyword arguments override fields of its config."""
    if name not in ENVS:
        raise KeyError(f"unknown environment {name!r}; choose one of {', '.join(ENVS)}")
    return ENVS[name](**overrides)


__all__ = ["ENVS", "Box", "BoxBumper", "MultiAgentEnv", "ParticleEnv", "ParticleState", "PredatorPrey", "make"]
