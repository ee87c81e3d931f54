"""What the core needs to know of a domain: a spec, not a class.

Datasets carry it in their metadata, so windows, models and planners are built from the
data alone; the env itself is needed only where its physics is (episodes, gauges).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class EnvSpec:
    """agents: their names, in the order of every agent axis.
    obs_dim, action_dim: per agent.
    model_features: the leading observation features that the segment models see; a
    model's step is these followed by the action.
    offset_features: of those, the position features that a segment offsets by its first
    step (``matsm.data.segments``); empty where positions must stay absolute.
    position: the features that are the agent's own position (costs, gauges, figures).
    max_step: per agent, the furthest it can move in one step (its top speed times dt).
    action_sizes: per agent, its own action components where agents differ (every action is
    padded to ``action_dim``, the largest: an agent of fewer reads its first ones, the rest
    are zero in the data and in every action executed); empty where all have ``action_dim``.
    """

    agents: tuple[str, ...]
    obs_dim: int
    action_dim: int
    model_features: int
    offset_features: tuple[int, ...]
    position: tuple[int, ...]
    max_step: tuple[float, ...]
    action_sizes: tuple[int, ...] = ()

    def __post_init__(self):
        if not self.agents or len(set(self.agents)) < len(self.agents):
            raise ValueError(f"agents must be distinct names, got {list(self.agents)}")
        if min(self.obs_dim, self.action_dim, self.model_features) < 1 or self.model_features > self.obs_dim:
            raise ValueError(f"need 1 <= model_features ({self.model_features}) <= obs_dim ({self.obs_dim}) "
                             f"and action_dim >= 1 ({self.action_dim})")
        for name in ("offset_features", "position"):
            idx = getattr(self, name)
            if any(not 0 <= i < self.model_features for i in idx) or len(set(idx)) < len(idx):
                raise ValueError(f"{name} must be distinct model features in [0, {self.model_features}), got {idx}")
        if len(self.max_step) != len(self.agents) or not all(s > 0 for s in self.max_step):
            raise ValueError(f"max_step needs one positive value per agent, got {self.max_step}")
        sizes = self.action_sizes
        if sizes and (len(sizes) != len(self.agents) or max(sizes) != self.action_dim or min(sizes) < 1):
            raise ValueError(f"action_sizes needs one size in [1, action_dim] per agent, the largest action_dim "
                             f"({self.action_dim}), got {self.action_sizes}")

    @property
    def num_agents(self) -> int:
        return len(self.agents)

    @property
    def action_mask(self) -> tuple[tuple[float, ...], ...]:
        """Per agent, 1 for its own action components and 0 for its padding; () where none is padded."""
        if len(set(self.action_sizes)) < 2:
            return ()
        return tuple(tuple(1.0 if i < n else 0.0 for i in range(self.action_dim)) for n in self.action_sizes)

    @property
    def channels(self) -> int:
        """Channels of a model's step: the model features, then the action."""
        return self.model_features + self.action_dim
