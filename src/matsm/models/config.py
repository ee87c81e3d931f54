"""A model run's configuration (the TOML of ``matsm train``): its data, its model's tables and
its training, and the registry of model kinds (``KINDS``, filled by ``matsm.models.kinds``'
``@kind``: the names a config's ``model`` may take)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Literal, Protocol

import jax

from matsm.config import load_toml
from matsm.models.single_step import SingleStepConfig
from matsm.models.tsm import TSMConfig


class ModelKind(Protocol):
    """What a model kind is (``matsm.models.kinds``): built from a run config and an env spec,
    trained on its windows with its one loss, and planned on through its latents."""

    name: ClassVar[str]  # its registry name, a run config's ``model``
    agents: ClassVar[int | None]  # the agents it models (None: any number)
    joint_windows: ClassVar[bool]  # windows of every agent together, or one agent's
    both_agents: ClassVar[bool]  # a planner's rollout decodes every agent at once
    offset: tuple[int, ...]  # the position features a segment is offset by

    @classmethod
    def build(cls, cfg: RunConfig, spec: Any) -> ModelKind:
        """The model of a run config, for data of an env spec.

        Args:
            cfg: the run config (its model's table: ``tsm``, ``joint`` or ``single_step``).
            spec: the data's env spec (``matsm.envs.spec.EnvSpec``: channels, offset features, action size).

        Returns:
            The model kind.
        """

    @classmethod
    def windows(cls, cfg: RunConfig) -> tuple[int, bool]:
        """The windows a run config's model trains on, known before any data.

        Args:
            cfg: the run config.

        Returns:
            (horizon H, whether the windows are joint: every agent's steps together).
        """

    @property
    def horizon(self) -> int: ...

    def init(self, key: jax.Array, past: jax.Array, future: jax.Array) -> Any:
        """Initial parameters, shaped by a batch of example windows.

        Args:
            key: the initialization's PRNG key.
            past: past segments [B, H, C] (joint windows: [B, H, A, C]).
            future: future segments, shaped as ``past``.

        Returns:
            The parameters, a pytree.
        """

    def loss(self, params: Any, past: jax.Array, future: jax.Array, key: jax.Array) -> tuple[jax.Array, dict]:
        """The training loss of a batch of windows.

        Args:
            params: the model's parameters.
            past: past segments [B, H, C] (joint windows: [B, H, A, C]).
            future: future segments, shaped as ``past``.
            key: the PRNG key of its noise (the reparameterization's).

        Returns:
            (the scalar loss, its terms by name: batch means).
        """

    def plan_shape(self, segments: int, replan: int) -> tuple[int, int]:
        """The shape of one agent's plan variables.

        Args:
            segments: k, the segments a plan holds.
            replan: the steps of each segment (the planner's ``horizon``, else the model's).

        Returns:
            (rows, columns) of the variables: one latent per segment, or one action per step.
        """


KINDS: dict[str, type[ModelKind]] = {}  # name -> model class (matsm.models.kinds; importing matsm.models fills it)


@dataclass(frozen=True)
class JointConfig:
    """The joint model's latent layout and disentanglement (the ``[joint]`` table).

    Z = [Z_x, Z_y, Z_n]: Z_x and Z_y have ``tsm.latent`` dimensions each, Z_n (noise, the
    appendix's unconstrained part for stochastic dynamics) ``noise``. ``disentangle``
    picks the term the loss adds, weighted by ``gamma``: "none" (the control),
    "mutual_information" (auxiliary encoders with ``aux_channels``-channel layers, the
    main encoder's depth and dilations: the paper's 16) or "gradient" (squared cross
    Jacobian norms, ``jacobian`` "random" with ``directions`` JVPs per block, or "exact").
    The paper's two-robot values: beta = 0.002, gamma = 0.001.
    """

    noise: int = 0
    disentangle: Literal["none", "mutual_information", "gradient"] = "mutual_information"
    gamma: float = 0.001
    aux_channels: int = 16
    jacobian: Literal["random", "exact"] = "random"
    directions: int = 1

    def __post_init__(self):
        if self.disentangle not in ("none", "mutual_information", "gradient"):
            raise ValueError(f"unknown disentangle {self.disentangle!r}: use none, mutual_information or gradient")
        if self.jacobian not in ("random", "exact"):
            raise ValueError(f"unknown jacobian {self.jacobian!r}: use random or exact")
        if self.noise < 0 or self.aux_channels < 1 or self.directions < 1:
            raise ValueError("noise must be >= 0, aux_channels and directions positive")
        if not 0 <= self.gamma < float("inf"):
            raise ValueError(f"gamma must be a finite number >= 0, got {self.gamma}")


@dataclass(frozen=True)
class DataConfig:
    env: str = "predator_prey"
    episodes: int = 30000
    steps: int = 50
    seed: int = 0
    random_coast: bool = False  # the exploration policy's coasts: random lengths (ours) or fixed (the paper's)
    directions: str = "sphere"  # its pushes: unit directions (the paper's) or the action box's "corners" (ours)
    # A dataset file to train on instead of collecting (``matsm collect``, or a MADDPG run's replay
    # data from ``matsm maddpg-data``); ``env`` must be its env, and episodes, steps, seed,
    # random_coast and directions are not used.
    file: str = ""

    def __post_init__(self):
        from matsm.envs import entry, known, names
        from matsm.envs.registry import DOCS

        if not (known(self.env) and (self.file or not entry(self.env).host)):  # a host env's data come from files only
            choices = names() if self.file else names(host=False)
            raise ValueError(f"unknown environment {self.env!r}; choose one of {', '.join(choices)} or jaxmarl:NAME "
                             f"(an env of your own: {DOCS})")
        if self.episodes < 1 or self.steps < 1 or not 0 <= self.seed < 2 ** 32:
            raise ValueError("episodes and steps must be positive and the seed in [0, 2**32)")
        if self.directions not in ("sphere", "corners"):
            raise ValueError(f"unknown directions {self.directions!r}: use sphere or corners")


MAX_EPOCHS = 30_000_000  # the paper trains 2,000


@dataclass(frozen=True)
class TrainConfig:
    epochs: int = 2000
    batch_size: int = 256
    learning_rate: float = 1e-3  # Adam, otherwise its standard hyperparameters
    validation: float = 0.05  # fraction of episodes held out
    validation_windows: int = 8192  # of which this many windows are scored each epoch
    checkpoint_every: int = 50
    seed: int = 0
    # 0: an epoch passes over every window once; n: an epoch is the first n batches of its shuffle
    # (budgets smaller than one pass over large replay data)
    batches: int = 0

    def __post_init__(self):
        if min(self.epochs, self.batch_size, self.validation_windows, self.checkpoint_every) < 1:
            raise ValueError("epochs, batch_size, validation_windows and checkpoint_every must be positive")
        if self.epochs > MAX_EPOCHS:
            raise ValueError(f"epochs ({self.epochs:g}) beyond {MAX_EPOCHS:,}: at the fastest epoch measured here "
                             "(about a second) that is more than a year of training")
        if self.batches < 0:
            raise ValueError("batches must be >= 0")
        if not 0 < self.learning_rate < float("inf") or not 0 <= self.validation < 1:
            raise ValueError("learning_rate must be positive and finite, and validation in [0, 1)")
        if not 0 <= self.seed < 2 ** 32:
            raise ValueError("the seed must lie in [0, 2**32)")


@dataclass(frozen=True)
class RunConfig:
    """One model, its data and its training. ``model`` picks the kind (of ``KINDS``) and which
    of the model tables applies."""

    out: str = "runs/tsm"
    model: str = "tsm"  # a kind of KINDS
    data: DataConfig = field(default_factory=DataConfig)
    tsm: TSMConfig = field(default_factory=TSMConfig)
    joint: JointConfig = field(default_factory=JointConfig)
    single_step: SingleStepConfig = field(default_factory=SingleStepConfig)
    train: TrainConfig = field(default_factory=TrainConfig)

    def __post_init__(self):
        if self.model not in KINDS:
            raise ValueError(f"unknown model {self.model!r}: choose one of {', '.join(KINDS)}")


def load_config(path: str | Path, **overrides) -> RunConfig:
    """A RunConfig from a TOML file; keyword arguments replace top-level fields.

    Args:
        path: the TOML file (a top-level ``base`` names a config it starts from: ``matsm.config.load_toml``).
        **overrides: top-level fields to replace; None leaves the file's value (an option not given).

    Returns:
        The run config.
    """
    return load_toml(RunConfig, path, **overrides)
