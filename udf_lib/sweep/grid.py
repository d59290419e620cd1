"""What a sweep trains: the values of each swept field (:class:`Axis`, read from ``KEY=V1,V2``
by :func:`parse_axis`) and one run per combination of values and seed (:func:`sweep_runs`).

A key is a dotted configuration path as ``udf config show`` prints it (``loss.lambda_sm``);
each value is read as ``udf train --set`` reads it (:func:`udf_lib.config_paths.
parse_assignment`) and checked by setting it in the base config, so a bad key or value fails
before anything trains. A list value is written in brackets: ``data.size=[208,64],[416,128]``.
"""
from __future__ import annotations

import itertools
import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

from ..config_paths import ConfigError, parse_assignment
from ..train_config import TrainConfig

__all__ = ["Axis", "SweepRun", "parse_axis", "sweep_runs", "format_value"]

#: Characters kept in a run's folder name; any other becomes ``_``.
_UNSAFE = re.compile(r"[^A-Za-z0-9._=+-]")


@dataclass(frozen=True)
class Axis:
    """One swept field: its dotted ``key`` and its ``values`` (plain JSON values, in order)."""

    key: str
    values: tuple[Any, ...]


@dataclass(frozen=True)
class SweepRun:
    """One training run of a sweep: its folder ``name``, the ``label`` of its curve and table
    row (the swept keys with their values, and the seed where there are several), its
    ``settings`` (``(key, value)`` of every axis) and ``seed``, and its ``config`` (the base
    with the settings and ``runtime.seed`` applied).

    A run made by hand (a benchmark's runs) may also give ``stages``, the stages it trains one
    after the other in its folder, each from the previous one's ``best.pt`` (empty: the
    sweep's stage); ``data`` and ``val``, its own training and validation folders (None: the
    sweep's); and ``entry``, the command that stands for ``python -m udf_lib.cli`` (a script
    that patches the library in its own process, then runs ``udf``; empty: ``udf`` itself).
    """

    name: str
    label: str
    settings: tuple[tuple[str, Any], ...]
    seed: int
    config: TrainConfig
    stages: tuple[int, ...] = ()
    data: Path | None = None
    val: Path | None = None
    entry: tuple[str, ...] = ()


def _split_values(raw: str) -> list[str]:
    """``raw`` split at the commas outside brackets, braces and quotes."""
    pieces, depth, quoted, start = [], 0, False, 0
    for i, ch in enumerate(raw):
        if ch == '"':
            quoted = not quoted
        elif not quoted and ch in "[{":
            depth += 1
        elif not quoted and ch in "]}":
            depth -= 1
        elif not quoted and depth == 0 and ch == ",":
            pieces.append(raw[start:i])
            start = i + 1
    pieces.append(raw[start:])
    return [p.strip() for p in pieces]


def parse_axis(text: str) -> Axis:
    """``"KEY=V1,V2,..."`` as an :class:`Axis` (a single value is a fixed setting of every run).

    Raises:
        ConfigError: no ``=``, an empty key or value, or a value given twice (one line).
    """
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key or not raw.strip():
        raise ConfigError(f"--set {text!r}: expected KEY=V1,V2,..., e.g. loss.lambda_sm=2,10")
    pieces = _split_values(raw)
    if any(not p for p in pieces):
        raise ConfigError(f"--set {text!r}: an empty value; separate the values by single "
                          f"commas, e.g. {key}=2,10")
    values = tuple(parse_assignment(f"{key}={p}")[1] for p in pieces)
    seen = [json.dumps(v) for v in values]
    if len(set(seen)) < len(seen):
        twice = next(s for s in seen if seen.count(s) > 1)
        raise ConfigError(f"--set {text!r}: the value {twice} is given twice")
    return Axis(key, values)


def format_value(value: Any) -> str:
    """A value as a label shows it: JSON, strings without their quotes."""
    return value if isinstance(value, str) else json.dumps(value, separators=(",", ":"))


def _checked(base: TrainConfig, settings: Sequence[tuple[str, Any]]) -> TrainConfig:
    """``base`` with ``settings`` applied; a bad key or value named with its ``--set``."""
    config = base
    for key, value in settings:
        try:
            config = config.set(key, value)
        except ConfigError as e:
            raise ConfigError(f"--set {key}={format_value(value)}: {e}") from None
    return config


def sweep_runs(base: TrainConfig, axes: Sequence[Axis], seeds: int = 1) -> list[SweepRun]:
    """One :class:`SweepRun` per combination of the axes' values (the first axis varies
    slowest) and per seed ``base.runtime.seed + i``, ``i < seeds``.

    Raises:
        ConfigError: no axis, a key given twice, ``runtime.seed`` swept together with
            ``seeds > 1``, a key or value the config refuses, or two runs whose folder names
            would be the same (one line).
    """
    if not axes:
        raise ConfigError("--set: give at least one KEY=V1,V2,... to sweep")
    keys = [a.key for a in axes]
    twice = sorted({k for k in keys if keys.count(k) > 1})
    if twice:
        raise ConfigError(f"--set {twice[0]}: given twice; list all its values in one --set")
    if seeds < 1:
        raise ConfigError(f"--seeds {seeds}: must be at least 1")
    if seeds > 1 and "runtime.seed" in keys:
        raise ConfigError("--set runtime.seed with --seeds: choose one way to vary the seed")
    swept = [a.key for a in axes if len(a.values) > 1] or keys
    runs = []
    for values in itertools.product(*(a.values for a in axes)):
        settings = tuple(zip(keys, values))
        config = _checked(base, settings)
        label = ", ".join(f"{k}={format_value(v)}" for k, v in settings if k in swept)
        for i in range(seeds):
            seed = config.runtime.seed + i
            seeded = config.set("runtime.seed", seed)
            name = label if seeds == 1 else f"{label}, seed={seed}"
            runs.append(SweepRun(_UNSAFE.sub("_", name.replace(", ", "+")), name, settings,
                                 seed, seeded))
    folders = [r.name for r in runs]
    clash = next((n for n in folders if folders.count(n) > 1), None)
    if clash is not None:
        raise ConfigError(f"--set: two runs would share the folder {clash!r} (values that "
                          f"differ only in characters a folder name cannot hold); write them "
                          f"differently")
    return runs
