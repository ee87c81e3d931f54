"""The environments: pure-JAX particle domains with the JaxMARL ``MultiAgentEnv`` interface,
the two-robot MuJoCo scene stepped on the host, and the registry that names them all."""

from __future__ import annotations

from matsm.envs.base import Box, HostEnv, MultiAgentEnv
from matsm.envs.box_bumper import BoxBumper
from matsm.envs.exploration import ExplorationPolicy, HeldTorques
from matsm.envs.particle import ParticleEnv, ParticleState
from matsm.envs.predator_prey import PredatorPrey
from matsm.envs.registry import (
                                 REGISTRY,
                                 Entry,
                                 config_of,
                                 entry,
                                 known,
                                 make,
                                 make_from_dict,
                                 names,
                                 plugin,
                                 register,
                                 spec_of,
)

__all__ = ["REGISTRY", "Box", "BoxBumper", "Entry", "ExplorationPolicy", "HeldTorques", "HostEnv", "MultiAgentEnv",
           "ParticleEnv", "ParticleState", "PredatorPrey", "config_of", "entry", "known", "make", "make_from_dict",
           "names", "plugin", "register", "spec_of"]
