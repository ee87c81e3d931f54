"""Every environment by name: how to build it, and what the pipeline needs to know of it.

An ``Entry`` says how to build its env from a config (a frozen dataclass, which datasets
record), whether the env steps in JAX (a JaxMARL-style ``MultiAgentEnv``) or on the host
(a ``HostEnv``), the exploration policy that collects its data, the task cost its planners
optimise, and its teams. ``make(name)`` builds any of them; ``register`` adds one. A name
``jaxmarl:NAME`` is any JaxMARL env (``matsm.envs.jaxmarl``), registered when first asked for,
its teams JaxMARL's own roles (its ``adversaries`` against its ``good_agents``, the adversaries
first; one team where it has none); simple spread and simple tag are registered with their
task costs (``matsm.envs.jaxmarl``). Envs of other packages join through the entry-point group
``matsm.envs`` (each entry point a module, or a function, that calls ``register``), loaded
when a name is not found, or by ``plugin(MODULE)`` (``matsm --plugin MODULE``).

The name an env was made by is its ``name`` (``make`` records it): every lookup of its entry
goes through that name, never through its class.
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

from matsm.config import from_dict
from matsm.envs.box_bumper import BoxBumper
from matsm.envs.config import SAFE_ZONE, BoxBumperConfig, PredatorPreyConfig
from matsm.envs.exploration import ExplorationPolicy, HeldTorques
from matsm.envs.jaxmarl import PREFIX, JaxMARL, JaxMARLConfig, SpreadCost, TagCost
from matsm.envs.predator_prey import PredatorPrey


@dataclass(frozen=True)
class Entry:
    """build: config -> the env. config: -> its default config (called when needed, so that a
    host env's imports, MuJoCo's, wait until it is used). host: the env steps on the host
    (``matsm.envs.base.HostEnv``), not in JAX. explore: the data's exploration policy.
    cost: env -> the first team's task cost per step from every agent's model features (what
    the planners optimise; ``matsm.planning.mpc.Objective``); None: the env's own reward,
    learned from the data (``matsm.models.reward``). teams: the agents by name, by team, every
    agent once: teammates share a cost, teams play against each other; the first team plans
    (its cost is ``cost``; ``team_of``). fixed: the config
    fields that make the entry what it is (a config read back must keep their defaults).
    spec: config -> the env's ``EnvSpec`` without building it (default: build it, ask it)."""

    build: Callable[[Any], Any]
    config: Callable[[], Any]
    host: bool = False
    explore: Any = None
    cost: Callable[[Any], Callable] | None = None
    teams: tuple[tuple[str, ...], ...] = ()
    fixed: tuple[str, ...] = ()
    spec: Callable[[Any], Any] | None = None

    @property
    def agents(self) -> tuple[str, ...]:
        return tuple(a for team in self.teams for a in team)

    def team_of(self, agents: Sequence[str]) -> tuple[int, ...]:
        """The first team's agents' indices in ``agents`` (the env's order), once the teams are
        checked to name each of them exactly once.

        Args:
            agents: the env's agents' names, in its order.

        Returns:
            The indices, a tuple; (0,) where the entry names no teams.

        Raises:
            ValueError: when the teams do not name each of the agents exactly once.
        """
        if not self.teams:
            return (0,)
        named = self.agents
        twice = sorted({a for a in named if named.count(a) > 1})
        missing, unknown = [a for a in agents if a not in named], [a for a in named if a not in agents]
        wrong = [f"{what} {', '.join(x)}" for what, x in
                 (("named twice", twice), ("not named", missing), ("not agents", unknown)) if x]
        if wrong:
            raise ValueError(f"the registry's teams must name each of the env's agents ({', '.join(agents)}) "
                             f"once: {'; '.join(wrong)} ({DOCS})")
        return tuple(agents.index(a) for a in self.teams[0])

    def spec_of(self, config):
        """The env's ``EnvSpec`` for a config: by the entry's ``spec``, else by building the env.

        Args:
            config: the env's config.

        Returns:
            The ``EnvSpec``.
        """
        return self.spec(config) if self.spec else self.build(config).spec


DOCS = "docs/add_your_environment.md"


def _two_robot(task: Literal["coop", "push_keep"]) -> Entry:
    def config():
        from matsm.envs.two_robot import TwoRobotConfig

        return TwoRobotConfig(task=task)

    def build(cfg):
        from matsm.envs.two_robot import TwoRobotHost

        return TwoRobotHost(cfg)

    def cost(env):
        from matsm.envs.two_robot import PushCost

        return PushCost.of(env.config)

    def spec(cfg):
        from matsm.envs.two_robot import spec

        return spec(cfg)

    teams = (("left", "right"),) if task == "coop" else (("pusher",), ("keeper",))
    return Entry(build, config, host=True, explore=HeldTorques(), cost=cost, teams=teams, fixed=("task",), spec=spec)


def _particle_cost(env):
    return env.cost


CHASE = (("predator",), ("prey",))
REGISTRY: dict[str, Entry] = {
    "predator_prey": Entry(PredatorPrey, PredatorPreyConfig, explore=ExplorationPolicy(), cost=_particle_cost,
                           teams=CHASE),
    "predator_prey_safe_zone": Entry(PredatorPrey, lambda: PredatorPreyConfig(safe_zone=SAFE_ZONE),
                                     explore=ExplorationPolicy(), cost=_particle_cost, teams=CHASE),
    # in box bumper the exploration is biased towards the other agent and along the axes (the paper's)
    "box_bumper": Entry(BoxBumper, BoxBumperConfig, explore=ExplorationPolicy(toward_other=1.0, cardinal=True),
                        cost=_particle_cost, teams=(("x",), ("y",))),
    "two_robot_coop": _two_robot("coop"),
    "two_robot_push_keep": _two_robot("push_keep"),
    # its model features add the landmarks' relative positions, which its cost reads
    "jaxmarl:MPE_simple_spread_v3": Entry(JaxMARL, lambda: JaxMARLConfig("MPE_simple_spread_v3", model_features=10),
                                          explore=ExplorationPolicy(), cost=lambda env: SpreadCost(),
                                          teams=(("agent_0", "agent_1", "agent_2"),)),
    # 3 predators, 1 prey and 2 obstacles; its model features add the obstacles' relative positions
    "jaxmarl:MPE_simple_tag_v3": Entry(JaxMARL, lambda: JaxMARLConfig("MPE_simple_tag_v3", model_features=8),
                                       explore=ExplorationPolicy(), cost=lambda env: TagCost(),
                                       teams=(("adversary_0", "adversary_1", "adversary_2"), ("agent_0",))),
}


def register(name: str, entry: Entry) -> None:
    """Add an environment (its name must be new).

    Args:
        name: its registry name.
        entry: how to build it and what the pipeline needs to know of it.

    Raises:
        ValueError: when an environment of that name is registered already.
    """
    if name in REGISTRY:
        raise ValueError(f"an environment named {name!r} is registered already")
    REGISTRY[name] = entry


def entry(name: str) -> Entry:
    """A name's entry: a ``jaxmarl:NAME`` registered when first asked for, the plugins loaded
    where the name is not found.

    Args:
        name: a registry name.

    Returns:
        The ``Entry``.

    Raises:
        KeyError: when no environment has that name.
    """
    if name not in REGISTRY and name.startswith(PREFIX):
        REGISTRY[name] = jaxmarl_entry(name)
    if name not in REGISTRY:
        plugins()
    if name not in REGISTRY:
        raise KeyError(f"unknown environment {name!r}; choose one of {', '.join(REGISTRY)} or {PREFIX}NAME "
                       f"(an env of your own: {DOCS})")
    return REGISTRY[name]


def plugin(module: str) -> None:
    """Import a module that registers envs (``matsm --plugin MODULE``).

    Args:
        module: its dotted name.
    """
    try:
        importlib.import_module(module)
    except ImportError as err:
        raise ImportError(f"cannot import the plugin {module!r} ({err})") from None


_loaded: set[str] = set()


def plugins() -> None:
    """Load the ``matsm.envs`` entry points of the installed packages, each once: a module is
    imported (it registers its envs at import), a function is called."""
    from importlib.metadata import entry_points

    for ep in entry_points(group="matsm.envs"):
        if ep.value in _loaded:
            continue
        _loaded.add(ep.value)
        loaded = ep.load()
        if callable(loaded):
            loaded()


def known(name: str) -> bool:
    """Whether a name is an environment's (``entry`` finds it without an error).

    Args:
        name: a registry name.

    Returns:
        True where it is.
    """
    try:
        entry(name)
    except (KeyError, ValueError, ImportError):
        return False
    return True


def jaxmarl_entry(name: str) -> Entry:
    """A JaxMARL env's entry: its teams by JaxMARL's own roles (its ``adversaries`` against its
    ``good_agents``, adversaries first; one team of every agent where it names no adversaries),
    the exploration policy in its action space, the env's reward as its cost.

    Args:
        name: ``jaxmarl:NAME``, NAME JaxMARL's.

    Returns:
        The ``Entry``.
    """
    config = JaxMARLConfig(name=name[len(PREFIX):])
    env = JaxMARL(config).env
    bad, good = list(getattr(env, "adversaries", [])), list(getattr(env, "good_agents", []))
    teams = (tuple(bad), tuple(good)) if bad and good else (tuple(env.agents),)
    return Entry(JaxMARL, lambda: config, explore=ExplorationPolicy(), teams=teams)


def names(host: bool | None = None) -> list[str]:
    """The registered names: all, or only those stepped on the host (True) or in JAX (False).

    Args:
        host: True: host envs only; False: JAX envs only; None: all.

    Returns:
        The names, in the order they were registered.
    """
    return [n for n, e in REGISTRY.items() if host is None or e.host == host]


def config_of(name: str, config: dict | None = None, **overrides):
    """An env's config: its default, or one written by ``matsm.config.to_dict`` (dataset
    metadata), with ``overrides`` of its fields.

    Args:
        name: a registry name.
        config: a config as ``matsm.config.to_dict`` writes it; None: the default.
        **overrides: fields of the config to replace.

    Returns:
        The config, a frozen dataclass.

    Raises:
        ValueError: when ``config`` or ``overrides`` change one of the entry's ``fixed`` fields.
    """
    e = entry(name)
    default = e.config()
    if config is None:
        return dataclasses.replace(default, **overrides)
    cfg = dataclasses.replace(from_dict(type(default), config, where=f"{name} config"), **overrides)
    for f in e.fixed:
        if getattr(cfg, f) != getattr(default, f):
            raise ValueError(f"{name} config has {f} {getattr(cfg, f)!r}, not {getattr(default, f)!r}")
    return cfg


def named(name: str, env):
    """``env`` with the name it was made by recorded (its ``name``).

    Args:
        name: its registry name.
        env: the env, changed in place.

    Returns:
        ``env``.
    """
    env.registered = name
    return env


def make(name: str, **overrides):
    """An environment by name; keyword arguments override fields of its default config.

    Args:
        name: a registry name.
        **overrides: fields of its default config to replace.

    Returns:
        The env, its ``name`` recorded.
    """
    return named(name, entry(name).build(config_of(name, **overrides)))


def make_from_dict(name: str, config: dict):
    """An environment from a config written by ``matsm.config.to_dict`` (dataset metadata).

    Args:
        name: a registry name.
        config: the written config.

    Returns:
        The env, its ``name`` recorded.
    """
    return named(name, entry(name).build(config_of(name, config)))


def spec_of(name: str, config: dict | None = None, **overrides):
    """The ``EnvSpec`` of an env by name and config (``config_of``'s arguments).

    Args:
        name: a registry name.
        config: a config as ``matsm.config.to_dict`` writes it; None: the default.
        **overrides: fields of the config to replace.

    Returns:
        The ``EnvSpec``, built without the env where the entry's ``spec`` can.
    """
    return entry(name).spec_of(config_of(name, config, **overrides))
