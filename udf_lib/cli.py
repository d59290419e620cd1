"""The ``udf`` command line: thin sub-commands over the library.

``udf --version``; ``udf info`` (versions, device, threads). Each sub-command is registered by
an ``_add_<name>(subparsers)`` function that sets ``func`` on its parser.
"""
from __future__ import annotations

import argparse
import platform
import sys
from typing import Sequence

from . import __version__


def _cmd_info(args: argparse.Namespace) -> int:
    import cv2
    import numpy
    import torch

    cuda = torch.cuda.is_available()
    device = f"cuda ({torch.cuda.get_device_name(0)})" if cuda else "cpu"
    rows = [
        ("udf_lib", __version__),
        ("python", platform.python_version()),
        ("torch", torch.__version__),
        ("numpy", numpy.__version__),
        ("opencv", cv2.__version__),
        ("device", device),
        ("torch threads", str(torch.get_num_threads())),
        ("interop threads", str(torch.get_num_interop_threads())),
    ]
    width = max(len(k) for k, _ in rows)
    for key, value in rows:
        print(f"{key:<{width}}  {value}")
    return 0


def _add_info(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("info", help="print versions, device and thread count")
    p.set_defaults(func=_cmd_info)


def _cmd_demo(args: argparse.Namespace) -> int:
    """The main job of the README's `make demo`. It grows with the package: today it prints the
    environment; once the world and training land it renders, trains, evaluates and reports."""
    print("udf demo: the environment")
    _cmd_info(args)
    return 0


def _add_demo(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="the main job (make demo)")
    p.add_argument("--out", default="runs/demo", help="output folder")
    p.set_defaults(func=_cmd_demo)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="udf", description="UnDepthflow for teaching: optical flow, stereo depth and ego-motion.")
    parser.add_argument("--version", action="version", version=f"udf {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for add in _COMMANDS:
        add(sub)
    return parser


_COMMANDS = [_add_info, _add_demo]


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
