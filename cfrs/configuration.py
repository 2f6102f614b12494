"""Config dataclasses <-> command line <-> TOML, the CleanRL `Args` way.

Every subcommand takes one dataclass. Each field becomes ``--field-name``; its help text is the
docstring written under the field. ``--config FILE.toml`` supplies values first and the command
line overrides them; `to_toml` writes the resolved config back (runs store it).
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import functools
import inspect
import math
import textwrap
import threading
import tomllib
import types
import typing
from itertools import pairwise
from pathlib import Path
from typing import Any, Literal, TypeVar

T = TypeVar("T")


class UsageError(ValueError):
    """Something a user gave that cannot be used: a flag, a config value, a file named on the
    command line (a config, a CSV, a checkpoint). `cfrs` reports these in one line; any other
    exception is a bug of the program and keeps its traceback."""


class ConfigError(UsageError):
    """A config file or value that does not fit its dataclass."""


_AST_LOCK = threading.Lock()
"""CPython 3.11's ``ast.parse`` is not safe in two threads at once ("AST constructor recursion
depth mismatch", seen here); `cfrs reproduce`'s thread backend writes two configs at
a time."""


@functools.cache
def field_docs(cls: type) -> types.MappingProxyType[str, str]:
    """The docstrings written under each field of a dataclass (attribute docstrings), read
    from the source once per class (every `to_toml` of a run asks again), read-only."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        try:
            with _AST_LOCK:
                tree = ast.parse(textwrap.dedent(inspect.getsource(klass)))
        except (OSError, TypeError):
            continue
        body = tree.body[0].body  # type: ignore[attr-defined]
        for node, nxt in pairwise(body):
            if (
                isinstance(node, ast.AnnAssign)
                and isinstance(node.target, ast.Name)
                and isinstance(nxt, ast.Expr)
                and isinstance(nxt.value, ast.Constant)
                and isinstance(nxt.value.value, str)
            ):
                docs[node.target.id] = " ".join(nxt.value.value.split())
    return types.MappingProxyType(docs)


def _unwrap(tp: Any) -> tuple[Any, bool]:
    """(inner type, optional?) for `X | None`."""
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1:
            return args[0], True
    return tp, False


def _convert(name: str, tp: Any, value: Any) -> Any:
    inner, optional = _unwrap(tp)
    if value is None or (optional and isinstance(value, str) and value.lower() in ("", "none")):
        if optional:
            return None
        raise ConfigError(f"{name}: a value is required")
    origin = typing.get_origin(inner)
    if origin is Literal:
        choices = typing.get_args(inner)
        if value not in choices:
            raise ConfigError(f"{name}: {value!r} is not one of {', '.join(map(str, choices))}")
        return value
    if origin in (tuple, list):
        (item,) = set(typing.get_args(inner)) - {Ellipsis} or {str}
        items = value.split(",") if isinstance(value, str) else value
        if not isinstance(items, list | tuple):
            raise ConfigError(f"{name}: expected a list, got {value!r}")
        return tuple(_convert(name, item, v) for v in items)
    if inner is bool:
        if isinstance(value, bool):
            return value
        if str(value).lower() in ("1", "true", "yes", "on"):
            return True
        if str(value).lower() in ("0", "false", "no", "off"):
            return False
        raise ConfigError(f"{name}: expected true or false, got {value!r}")
    if inner in (int, float):
        if isinstance(value, bool):
            raise ConfigError(f"{name}: expected a number, got {value!r}")
        try:
            number = inner(value)
        except (TypeError, ValueError):
            raise ConfigError(f"{name}: expected {inner.__name__}, got {value!r}") from None
        if inner is int and isinstance(value, float) and value != number:
            raise ConfigError(f"{name}: expected an integer, got {value!r}")
        return number
    if inner is Path:
        if not isinstance(value, str | Path):
            raise ConfigError(f"{name}: expected a path (a string), got {value!r}")
        return Path(value)
    if inner is str:
        if not isinstance(value, str):
            raise ConfigError(f"{name}: expected a string, got {value!r}")
        return value
    raise ConfigError(f"{name}: unsupported config type {inner!r}")


def non_finite_fields(config: Any) -> list[str]:
    """The float fields of a config dataclass (``float``, ``float | None``, tuples of floats)
    whose value is NaN or infinite; a validator refuses them by name."""
    bad = []
    for name, tp in typing.get_type_hints(type(config)).items():
        inner, _ = _unwrap(tp)
        value = getattr(config, name, None)
        if inner is float:
            values = [value]
        elif typing.get_origin(inner) in (tuple, list) and float in typing.get_args(inner):
            values = list(value or ())
        else:
            continue
        if any(isinstance(v, float) and not math.isfinite(v) for v in values):
            bad.append(name)
    return bad


def add_arguments(parser: argparse.ArgumentParser, cls: type) -> None:
    """One ``--flag`` per field, all defaulting to 'not given' so TOML values can show through;
    a bool flag given alone means true (``--dry-run``), or takes a value (``--dry-run false``)."""
    docs = field_docs(cls)
    hints = typing.get_type_hints(cls)
    parser.add_argument("--config", type=Path, help="TOML file of values (flags override it)")
    for f in dataclasses.fields(cls):
        default = f.default if f.default is not dataclasses.MISSING else None
        help_text = docs.get(f.name, "")
        inner, _ = _unwrap(hints[f.name])
        if typing.get_origin(inner) is Literal:
            help_text += f" One of: {', '.join(map(str, typing.get_args(inner)))}."
        flag = {"nargs": "?", "const": "true"} if inner is bool else {}  # --dry-run = true
        parser.add_argument(
            "--" + f.name.replace("_", "-"),
            dest=f.name,
            default=argparse.SUPPRESS,
            metavar=f.name.upper(),
            help=f"{help_text} (default: {default})".replace("%", "%%"),
            **flag,
        )


def build(cls: type[T], args: argparse.Namespace | dict[str, Any]) -> T:
    """The dataclass from ``--config`` (if given) overlaid with explicit flags."""
    given = dict(vars(args) if isinstance(args, argparse.Namespace) else args)
    values: dict[str, Any] = {}
    config_path = given.pop("config", None)
    if config_path is not None:
        values.update(load_toml(cls, config_path))
    from_file = {k: str(config_path) for k in values}  # errors name the file of a value
    names = {f.name for f in dataclasses.fields(cls)}
    flags = {k: v for k, v in given.items() if k in names}
    values.update(flags)
    sources = {k: s for k, s in from_file.items() if k not in flags}
    sources.update(dict.fromkeys(flags, FLAG))
    return from_dict(cls, values, sources=sources)


def given_fields(cls: type, args: argparse.Namespace | dict[str, Any]) -> list[str]:
    """The fields of `cls` the user set: explicit flags and the keys of the ``--config`` file."""
    given = dict(vars(args) if isinstance(args, argparse.Namespace) else args)
    config_path = given.pop("config", None)
    names = set(given)
    if config_path is not None:
        names |= set(load_toml(cls, config_path))
    return sorted(names & {f.name for f in dataclasses.fields(cls)})


FLAG = "--"
"""`from_dict` source of a value given as a command-line flag: errors name the flag."""


def _label(name: str, source: str) -> str:
    """How an error names field `name`: its flag, or its source and the field."""
    return "--" + name.replace("_", "-") if source == FLAG else f"{source}: {name}"


def from_dict(
    cls: type[T],
    values: dict[str, Any],
    source: str = "config",
    sources: dict[str, str] | None = None,
) -> T:
    """The dataclass from field values (strings from flags, or TOML values), converted to the
    field types; errors name `source` (or ``sources[field]``; `FLAG`: the flag) and the field."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise ConfigError(f"{source}: {unknown_fields_message(unknown, names)}")
    where = sources or {}
    converted = {
        k: _convert(_label(k, where.get(k, source)), hints[k], v) for k, v in values.items()
    }
    try:
        return cls(**converted)
    except TypeError as exc:
        raise ConfigError(f"{source}: {exc}") from None


def load_toml(cls: type[T], path: str | Path) -> dict[str, Any]:
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text("utf-8"))
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read config: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ConfigError(f"{path}: {unknown_fields_message(unknown, names)}")
    return data


def unknown_fields_message(unknown: list[str], names: set[str]) -> str:
    """'unknown fields [...]' with the nearest known name of each (a typo is the usual
    cause), then every known field."""
    import difflib

    hints = []
    for name in unknown:
        close = difflib.get_close_matches(name, sorted(names), n=1, cutoff=0.6)
        if close:
            hints.append(f"{name!r}: did you mean {close[0]!r}?")
    said = f" ({'; '.join(hints)})" if hints else ""
    return f"unknown fields {unknown}{said}; known: {sorted(names)}"


def to_toml(config: Any) -> str:
    """Resolved config as TOML (None values are written as comments)."""
    docs = field_docs(type(config))
    lines = [f"# {type(config).__name__}"]
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if f.name in docs:
            lines.append(f"# {docs[f.name]}")
        if value is None:
            lines.append(f"# {f.name} = (unset)")
        else:
            lines.append(f"{f.name} = {_toml_value(value)}")
    return "\n".join(lines) + "\n"


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    text = str(value)
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'
