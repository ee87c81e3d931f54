"""Counting what JAX compiles: how many programs, under which names, and for how long.

``Compiles`` listens to jax's monitoring events (tracing to a jaxpr, lowering to MLIR, and
XLA's backend compilation, each with the function's name) while it is active. The tests use
it to check that a program compiles once per structure; ``benchmarks/main_job_compiles.py``
to profile the main job.
"""

from __future__ import annotations

import collections
from dataclasses import dataclass, field

from jax import monitoring

EVENTS = {"/jax/core/compile/jaxpr_trace_duration": "trace",
          "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower",
          "/jax/core/compile/backend_compile_duration": "compile"}


@dataclass
class Compiles:
    """Within ``with Compiles() as c:``, every event as (stage, function name, seconds) in ``c.events``."""

    events: list = field(default_factory=list)

    def __enter__(self) -> Compiles:
        _ACTIVE.append(self)
        return self

    def __exit__(self, *exc) -> None:
        _ACTIVE.remove(self)

    def of(self, stage: str = "compile") -> list[tuple[str, float]]:
        """(function name, seconds) of each event of one stage.

        Args:
            stage: "trace", "lower" or "compile".

        Returns:
            The pairs, in the order of the events.
        """
        return [(name, s) for st, name, s in self.events if st == stage]

    def count(self, name: str, stage: str = "compile") -> int:
        """How many times ``name`` went through ``stage``.

        Args:
            name: the function's name, as jax reports it.
            stage: "trace", "lower" or "compile".

        Returns:
            The count.
        """
        return sum(n == name for n, _ in self.of(stage))

    def seconds(self, stage: str = "compile") -> float:
        """The seconds every function spent in one stage, together.

        Args:
            stage: "trace", "lower" or "compile".

        Returns:
            The sum of its events' seconds.
        """
        return sum(s for _, s in self.of(stage))

    def by_name(self, stage: str = "compile") -> list[tuple[str, int, float]]:
        """(name, count, seconds) per function name, the most seconds first.

        Args:
            stage: "trace", "lower" or "compile".

        Returns:
            One triple per function name.
        """
        count: collections.Counter[str] = collections.Counter()
        secs: dict[str, float] = collections.defaultdict(float)
        for name, s in self.of(stage):
            count[name] += 1
            secs[name] += s
        return sorted(((n, count[n], secs[n]) for n in count), key=lambda r: -r[2])


_ACTIVE: list[Compiles] = []


def _dispatch(event: str, duration_secs: float, **kwargs: str | int) -> None:
    stage = EVENTS.get(event)
    if stage is not None:
        for c in _ACTIVE:
            c.events.append((stage, str(kwargs.get("fun_name", "?")), duration_secs))


monitoring.register_event_duration_secs_listener(_dispatch)  # once per process: jax keeps its listeners
