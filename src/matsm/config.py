"""Typed configs: frozen dataclasses, read from and written to plain dicts (JSON, TOML)."""

from __future__ import annotations

import dataclasses
import math
import types
from pathlib import Path
from typing import Any, Literal, Union, get_args, get_origin, get_type_hints


class ConfigError(ValueError):
    """A config that does not fit its dataclass; the message names the field."""


def to_dict(config) -> dict:
    """A dataclass as nested dicts and lists; infinities become the string "inf".

    Args:
        config: the dataclass (its nested dataclasses too).

    Returns:
        Its fields by name, JSON's kinds of values only ("-inf" for minus infinity).
    """
    def plain(v):
        if isinstance(v, float) and math.isinf(v):
            return "inf" if v > 0 else "-inf"
        if isinstance(v, (list, tuple)):
            return [plain(x) for x in v]
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        return v
    return plain(dataclasses.asdict(config))


def from_dict(cls, data: dict, where: str = ""):
    """Build dataclass ``cls`` from a dict; missing fields keep their defaults.

    Args:
        data: the fields by name (a nested dataclass's as a dict; infinities as ``to_dict`` writes them).
        where: where ``data`` comes from (a file, a field's path), named in errors; "": ``cls``'s name.

    Returns:
        The dataclass, every value checked against its field's type.

    Raises:
        ConfigError: when ``data`` is not a dict, names an unknown field, holds a value of the wrong type, or
            ``cls`` refuses it.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"{where or cls.__name__}: expected a table of fields, got {data!r}")
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ConfigError(f"{where or cls.__name__}: unknown field(s) {', '.join(unknown)}; "
                          f"known: {', '.join(sorted(names))}")
    hints = get_type_hints(cls)
    kwargs = {k: _coerce(hints[k], v, f"{where}.{k}" if where else k) for k, v in data.items()}
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"{where or cls.__name__}: {e}") from None


def load_toml(cls, path, **overrides):
    """Dataclass ``cls`` from a TOML file, fields of ``overrides`` replacing the file's.

    A top-level ``base = "other.toml"`` (relative to the file's folder) names a config to
    start from: the base, resolved the same way, is deep-merged under this file (tables merge
    key by key; any other value, lists included, replaces the base's).

    Args:
        path: the TOML file.
        **overrides: top-level fields to replace; None leaves a field as the file has it (a command line's
            options that were not given pass None).

    Returns:
        The dataclass.

    Raises:
        ConfigError: when the file (or a base) is missing or not TOML, the bases form a cycle, the file sets no
            field, or a field does not fit.
    """
    given = {k: v for k, v in overrides.items() if v is not None}
    table = _read_toml(Path(path))
    if not table:
        raise ConfigError(f"{path} sets no field: it would run every default (the paper's full budget); "
                          "set its fields, or start it from another with base = \"other.toml\"")
    return from_dict(cls, table | given, where=str(path))


def _read_toml(path: Path, chain: tuple[Path, ...] = ()) -> dict:
    """The table of ``path`` with its bases merged in; ``chain`` holds the files that led here."""
    import tomllib

    if path.resolve() in {p.resolve() for p in chain}:
        raise ConfigError(f"{path}: base files form a cycle: {' -> '.join(map(str, (*chain, path)))}")
    try:
        with open(path, "rb") as f:
            raw = tomllib.load(f)
    except FileNotFoundError:
        referrer = f" (the base of {chain[-1]})" if chain else ""
        raise ConfigError(f"{path}: no such config file{referrer}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:  # TOML is UTF-8
        raise ConfigError(f"{path}: not valid TOML ({e})") from None
    base = raw.pop("base", None)
    if base is None:
        return raw
    if not isinstance(base, str):
        raise ConfigError(f"{path}.base: expected a file name, got {base!r}")
    return merge(_read_toml(path.parent / base, (*chain, path)), raw)


def merge(base: dict, over: dict) -> dict:
    """``over`` deep-merged onto ``base``: tables key by key, any other value replaced.

    Args:
        base: the table merged onto.
        over: the table whose values win.

    Returns:
        A new dict; ``base`` and ``over`` are left as they were.
    """
    out = dict(base)
    for k, v in over.items():
        out[k] = merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _coerce(tp, value: Any, where: str):
    origin, args = get_origin(tp), get_args(tp)
    if dataclasses.is_dataclass(tp):
        return from_dict(tp, value, where)
    if origin in (Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        options = [a for a in args if a is not type(None)]
        errors = []
        for a in options:
            try:
                return _coerce(a, value, where)
            except ConfigError as e:
                errors.append(str(e))
        raise ConfigError("; ".join(errors))
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        items = args[:1] * len(value) if len(args) == 2 and args[1] is Ellipsis else args
        if len(items) != len(value):
            raise ConfigError(f"{where}: expected {len(items)} items, got {len(value)}")
        return tuple(_coerce(a, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(items, value)))
    if tp is float:
        if isinstance(value, str) and value in ("inf", "-inf"):  # how to_dict writes infinities
            return float(value)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if tp is str and not isinstance(value, str):
        raise ConfigError(f"{where}: expected a string, got {value!r}")
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is bool and not isinstance(value, bool):
        raise ConfigError(f"{where}: expected true or false, got {value!r}")
    if origin is Literal and value not in args:
        raise ConfigError(f"{where}: expected one of {', '.join(map(repr, args))}, got {value!r}")
    return value
