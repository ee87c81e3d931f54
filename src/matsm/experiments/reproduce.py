"""The experiments ``matsm reproduce`` runs, one interface: each module has a frozen config
loaded from TOML (``load(path, **overrides)``), ``run(cfg, progress)`` (checking the config,
training whatever it names unless finished, then playing), ``markdown(result)`` and
``write(result, out)`` (the files written). A module is imported when its experiment runs,
so that the command line starts without them."""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class Experiment:
    """One experiment of ``matsm reproduce``.

    Attributes:
        module: the module that implements the interface.
        config: its default config file.
        options: config fields beyond ``out`` and ``seed`` that the command line may set.
        table: for a two-robot table, its name; its run gives (result, episodes).
    """

    module: str
    config: str
    options: tuple[str, ...] = ()
    table: str = ""

    @property
    def code(self) -> Any:
        return importlib.import_module(self.module)

    def load(self, path: str | Path, **overrides) -> Any:
        """The module's ``load``: its config from a TOML file.

        Args:
            path: the TOML file.
            **overrides: top-level fields to replace; None leaves the file's.

        Returns:
            The config.
        """
        return self.code.load(path, **overrides)

    def run(self, cfg, progress: bool = True) -> Any:
        """The module's ``run``; for a two-robot table, of that table.

        Args:
            cfg: the experiment config.
            progress: whether to show progress bars.

        Returns:
            The result; for a two-robot table (result, episodes).
        """
        return self.code.run(cfg, self.table, progress) if self.table else self.code.run(cfg, progress)

    def markdown(self, result) -> str:
        """The module's ``markdown`` of a result.

        Args:
            result: ``run``'s.

        Returns:
            The markdown.
        """
        return self.code.markdown(result[0] if self.table else result)

    def write(self, result, out: str | Path) -> list[Path]:
        """The module's ``write``: the result's files.

        Args:
            result: ``run``'s.
            out: the folder.

        Returns:
            Every path written.
        """
        return self.code.write(result[0], out, result[1]) if self.table else self.code.write(result, out)


EXPERIMENTS = {
    "table1": Experiment("matsm.experiments.table1", "configs/table1.toml", ("rollouts", "prey")),
    "box-bumper": Experiment("matsm.experiments.box_bumper", "configs/box_bumper.toml", ("starts",)),
    "maddpg": Experiment("matsm.experiments.maddpg", "configs/maddpg_checks.toml"),
    **{t: Experiment("matsm.experiments.two_robot", "configs/two_robot_tables.toml", table=t)
       for t in ("table2", "table3", "table4")},
}
