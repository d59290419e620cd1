"""The configuration surface: every field of a nested config dataclass by its dotted path.

``loss.lambda_sm``, ``schedule.stage1.lr``, ``networks.flow.width``: the same names in a JSON
file, on the command line (``udf train --set loss.lambda_sm=5``) and in ``udf config show``.

* :func:`build` turns plain JSON values into a dataclass tree, checking every key and type;
* :func:`leaves` lists a tree's fields by path, :func:`set_path` replaces one by path;
* :func:`parse_assignment` reads ``KEY=VALUE`` as the command line writes it.

Errors are one line that names the key and what is valid.
"""
from __future__ import annotations

import json
import typing
from dataclasses import fields, is_dataclass, replace
from typing import Any, Iterator, Literal, Mapping, Union

__all__ = ["ConfigError", "build", "to_plain", "leaves", "set_path", "parse_assignment"]


class ConfigError(ValueError):
    """A configuration key or value that is not valid (one line)."""


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _type_name(hint: Any) -> str:
    origin = typing.get_origin(hint)
    if origin is Literal:
        return " or ".join(repr(a) for a in typing.get_args(hint))
    if origin is Union:
        return " or ".join(_type_name(a) for a in typing.get_args(hint))
    if origin is tuple:
        return "a list"
    return "null" if hint is type(None) else getattr(hint, "__name__", str(hint))


def build(hint: Any, value: Any, path: str = "") -> Any:
    """``value`` (JSON: numbers, strings, bools, None, lists, dicts) as type ``hint``: dataclasses
    from dicts (every key checked), tuples from lists, ints accepted for floats.

    Raises:
        ConfigError: an unknown key, a missing one, or a value of the wrong type.
    """
    where = path or "config"
    origin = typing.get_origin(hint)
    if is_dataclass(hint) and isinstance(hint, type):
        if is_dataclass(value):
            return value
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where}: expected a group of settings, got {value!r}")
        hints = _hints(hint)
        unknown = sorted(set(value) - set(hints))
        if unknown:
            raise ConfigError(f"unknown configuration key {_join(path, unknown[0])!r}; valid keys "
                              f"{'of ' + path if path else ''}: {', '.join(sorted(hints))}")
        kwargs = {k: build(hints[k], v, _join(path, k)) for k, v in value.items()}
        try:
            return hint(**kwargs)
        except TypeError as e:
            raise ConfigError(f"{where}: {e}") from None
    if origin is Union:
        options = typing.get_args(hint)
        if value is None and type(None) in options:
            return None
        for option in (o for o in options if o is not type(None)):
            try:
                return build(option, value, path)
            except ConfigError:
                continue
        raise ConfigError(f"{where}: expected {_type_name(hint)}, got {value!r}")
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(build(args[0], v, f"{where}[{i}]") for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(f"{where}: expected {len(args)} values, got {value!r}")
        return tuple(build(a, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    return _scalar(hint, value, where)


def _scalar(hint: Any, value: Any, where: str) -> Any:
    """A number, string, bool or literal of type ``hint``."""
    if typing.get_origin(hint) is Literal:
        if value not in typing.get_args(hint):
            raise ConfigError(f"{where}: expected {_type_name(hint)}, got {value!r}")
        return value
    ok = {bool: isinstance(value, bool), str: isinstance(value, str),
          int: isinstance(value, int) and not isinstance(value, bool),
          float: isinstance(value, (int, float)) and not isinstance(value, bool)}.get(hint)
    if ok is None:
        return value
    if not ok:
        raise ConfigError(f"{where}: expected {_type_name(hint)}, got {value!r}")
    return float(value) if hint is float else value


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def to_plain(value: Any) -> Any:
    """A dataclass tree as plain JSON values (dicts, lists, numbers, strings, bools, None)."""
    if is_dataclass(value) and not isinstance(value, type):
        return {f.name: to_plain(getattr(value, f.name)) for f in fields(value)}
    if isinstance(value, (list, tuple)):
        return [to_plain(v) for v in value]
    return value


def leaves(config: Any, prefix: str = "") -> Iterator[tuple[str, Any]]:
    """``(path, value)`` of every field of a dataclass tree, groups expanded, in field order;
    a value that is not a dataclass (numbers, lists of phases) is one leaf, as plain JSON."""
    for f in fields(config):
        value = getattr(config, f.name)
        path = _join(prefix, f.name)
        if is_dataclass(value) and not isinstance(value, type):
            yield from leaves(value, path)
        else:
            yield path, to_plain(value)


def set_path(config: Any, path: str, value: Any) -> Any:
    """A copy of the dataclass tree ``config`` with the field at dotted ``path`` set to
    ``value`` (plain JSON, checked as :func:`build` checks it; a whole group may be given as a
    dict or a dataclass).

    Raises:
        ConfigError: ``path`` names no field (the message lists the valid keys there) or
            ``value`` has the wrong type.
    """
    return _set(config, path.split("."), value, "")


def _set(config: Any, keys: list[str], value: Any, prefix: str) -> Any:
    """:func:`set_path` below the group at ``prefix``."""
    head, rest = keys[0], keys[1:]
    path = _join(prefix, head)
    hints = _hints(type(config))
    if head not in hints:
        full = ".".join([path] + rest)
        raise ConfigError(f"unknown configuration key {full!r}; valid keys"
                          f"{' of ' + prefix if prefix else ''}: {', '.join(sorted(hints))}")
    current = getattr(config, head)
    if rest and not (is_dataclass(current) and not isinstance(current, type)):
        raise ConfigError(f"unknown configuration key {'.'.join([path] + rest)!r}: {path} is "
                          f"a value, not a group")
    new = _set(current, rest, value, path) if rest else build(hints[head], value, path)
    try:
        return replace(config, **{head: new})
    except ValueError as e:
        message = str(e)
        raise ConfigError(message if message.startswith(path) else f"{path}: {message}") \
            from None


def parse_assignment(text: str) -> tuple[str, Any]:
    """``"KEY=VALUE"`` as ``(key, value)``: the value read as JSON where it is JSON (``5``,
    ``true``, ``null``, ``[416, 128]``), numbers separated by commas as a list (``416,128``), and
    anything else as a string (``relative``).

    Raises:
        ConfigError: no ``=`` or an empty key.
    """
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ConfigError(f"--set {text!r}: expected KEY=VALUE, e.g. loss.lambda_sm=5")
    raw = raw.strip()
    for candidate in (raw, f"[{raw}]" if "," in raw and not raw.startswith("[") else None):
        if candidate is None:
            continue
        try:
            return key, json.loads(candidate)
        except json.JSONDecodeError:
            pass
    return key, raw
