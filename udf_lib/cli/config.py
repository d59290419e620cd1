"""``udf config``: the configuration surface on the command line.

``udf config show tutorial`` prints every field of a preset (or a JSON config) by its dotted
path; ``udf config diff paper tutorial`` prints only the fields that differ. The same paths take
values in ``udf train --set KEY=VALUE`` (:func:`apply_settings`).
"""
from __future__ import annotations

import argparse
import json
from typing import Any, Sequence

__all__ = ["add_config", "apply_settings", "format_value"]


def format_value(value: Any) -> str:
    """A leaf value as JSON (the form ``--set`` reads back)."""
    return json.dumps(value)


def apply_settings(config, settings: Sequence[str]):
    """``config`` with each ``KEY=VALUE`` of ``settings`` applied in order
    (:func:`udf_lib.config_paths.parse_assignment`, :meth:`TrainConfig.set`).

    Raises:
        udf_lib.config_paths.ConfigError: a bad assignment, key or value (one line).
    """
    from ..config_paths import parse_assignment

    for text in settings:
        key, value = parse_assignment(text)
        config = config.set(key, value)
    return config


def _cmd_show(args: argparse.Namespace) -> int:
    from ..config_paths import leaves
    from ..train_config import load_config

    config = apply_settings(load_config(args.config), args.set or ())
    for path, value in leaves(config):
        print(f"{path} = {format_value(value)}")
    return 0


def _cmd_diff(args: argparse.Namespace) -> int:
    from ..config_paths import leaves
    from ..train_config import load_config

    a, b = dict(leaves(load_config(args.a))), dict(leaves(load_config(args.b)))
    for path in a:
        if a[path] != b[path]:
            print(f"{path}: {format_value(a[path])} -> {format_value(b[path])}")
    return 0


def add_config(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("config", help="print a training config by its dotted keys, or the "
                                      "differences of two",
                       description="Every field of a training config by its dotted path, as "
                                   "JSON files and udf train --set KEY=VALUE take them.")
    verbs = p.add_subparsers(dest="verb", metavar="VERB", required=True)
    show = verbs.add_parser("show", help="every field of a preset or a JSON config")
    show.add_argument("config", help="tutorial | paper | a JSON config file")
    show.add_argument("--set", action="append", metavar="KEY=VALUE",
                      help="change a field first (repeatable)")
    show.set_defaults(func=_cmd_show)
    diff = verbs.add_parser("diff", help="only the fields that differ between two configs")
    diff.add_argument("a", help="tutorial | paper | a JSON config file")
    diff.add_argument("b", help="tutorial | paper | a JSON config file")
    diff.set_defaults(func=_cmd_diff)
