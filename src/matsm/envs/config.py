"""Every constant of the particle domains, with its default: the one place to look.

Lengths are in MPE units: the arena is the square [-arena, arena]^2 (MPE's usual
[-1, 1]^2). Agents' kinematics default to MPE simple_tag's: the predator is its
adversary (size 0.075, accel 3, max speed 1.0), the prey its good agent (size 0.05,
accel 4, max speed 1.3). The paper gives no sizes for its walls; ours are chosen so
that agents go around the wall in a handful of steps and never tunnel through it at
full speed (tests/test_physics.py checks that).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from matsm.envs.physics import Circle, Physics, Rect


@dataclass(frozen=True)
class PredatorPreyConfig:
    """One predator chases one prey around a vertical wall in the middle of the arena.

    start: "random" (uniform over free space; for data), "same_side" (both left of the
    wall) or "different_sides" (predator left, prey right: the paper's Figure 3). Named
    starts add uniform noise of +-start_jitter to each coordinate.
    safe_zone: where the prey is safe: the predator's distance cost is zero while the prey
    is inside it. None disables it (plain predator-prey).
    """

    physics: Physics = field(default_factory=Physics)
    arena: float = 1.0
    wall: Rect = Rect(center=(0.0, 0.0), half=(0.2, 0.5))
    predator: Circle = Circle(size=0.075, accel=3.0, max_speed=1.0)
    prey: Circle = Circle(size=0.05, accel=4.0, max_speed=1.3)
    safe_zone: Rect | None = None
    max_steps: int = 50
    start: Literal["random", "same_side", "different_sides"] = "random"
    start_jitter: float = 0.05
    same_side: tuple[tuple[float, float], tuple[float, float]] = ((-0.7, 0.6), (-0.4, -0.6))
    different_sides: tuple[tuple[float, float], tuple[float, float]] = ((-0.6, 0.0), (0.6, 0.0))

    def __post_init__(self):
        check_arena(self.arena, self.max_steps)
        if self.start_jitter < 0:
            raise ValueError(f"start_jitter must be >= 0, got {self.start_jitter}")


SAFE_ZONE = Rect(center=(0.75, -0.75), half=(0.25, 0.25))  # the bottom-right corner


@dataclass(frozen=True)
class BoxBumperConfig:
    """Two large agents in a square arena; a wall across its bottom part leaves two
    passages (between the wall's ends and the arena's sides) barely wider than an agent.
    Agent x is rewarded for reaching the goal below the middle of the wall; agent y's
    reward is the negation (it gains by blocking).

    start: "random" (uniform over free space; for data) or "above_wall" (both agents
    uniform above the wall; for evaluation).
    """

    physics: Physics = field(default_factory=Physics)
    arena: float = 1.0
    wall: Rect = Rect(center=(0.0, -0.4), half=(0.5, 0.08))
    agent: Circle = Circle(size=0.2, accel=3.0, max_speed=1.0)
    goal: tuple[float, float] = (0.0, -0.75)
    goal_radius: float = 0.15
    max_steps: int = 50
    start: Literal["random", "above_wall"] = "random"

    def __post_init__(self):
        check_arena(self.arena, self.max_steps)
        if self.goal_radius <= 0:
            raise ValueError(f"goal_radius must be positive, got {self.goal_radius}")


def check_arena(arena: float, max_steps: int) -> None:
    """Check a particle config's arena and episode length.

    Args:
        arena: the arena's half size (MPE units).
        max_steps: steps per episode.

    Raises:
        ValueError: when ``arena`` <= 0 or ``max_steps`` < 1.
    """
    if not (arena > 0 and max_steps >= 1):
        raise ValueError(f"the arena's half size must be positive and max_steps >= 1, got {arena} and {max_steps}")
