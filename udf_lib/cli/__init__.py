"""The ``udf`` command line: thin sub-commands over the library.

``udf --version``; ``udf info`` (versions, device, threads). Each sub-command is registered by
an ``add_<name>(subparsers)`` function that sets ``func`` on its parser: :mod:`.training`
(``info``, ``demo``, ``train``), :mod:`.config` (``config show``, ``config diff``),
:mod:`.rendering` (``render``, ``samples``), :mod:`.inference` (``predict``, ``evaluate``,
``export``), :mod:`.adapting` (``adapt``), :mod:`.sweeping` (``sweep``); :mod:`.args` holds the argument checks and
:func:`error_line`, the one line every expected error becomes.
"""
from __future__ import annotations

import argparse
import os
import sys
from typing import Sequence

#: libgomp (torch's OpenMP on Linux) lets a waiting thread spin 300,000 times before it sleeps.
#: On a 2-core laptop anything else running (a browser, a second job) then stalls a 2-thread
#: training step up to 20x (0.25 -> 5 s measured here); a short spin keeps the idle speed and
#: degrades gracefully. Set before torch is imported (the sub-commands import it lazily); an
#: explicit GOMP_SPINCOUNT or OMP_WAIT_POLICY in the environment wins.
DEFAULT_GOMP_SPINCOUNT = "10000"
if "OMP_WAIT_POLICY" not in os.environ:
    os.environ.setdefault("GOMP_SPINCOUNT", DEFAULT_GOMP_SPINCOUNT)

from .. import __version__  # noqa: E402  (after the environment, before any torch import)
from .adapting import add_adapt  # noqa: E402
from .args import EXPECTED_ERRORS, OneLineParser, error_line  # noqa: E402
from .config import add_config  # noqa: E402
from .inference import add_evaluate, add_export, add_predict  # noqa: E402
from .rendering import add_render, add_samples  # noqa: E402
from .sweeping import add_sweep  # noqa: E402
from .training import add_demo, add_info, add_train  # noqa: E402

__all__ = ["main", "build_parser", "error_line", "EXPECTED_ERRORS", "DEFAULT_GOMP_SPINCOUNT"]


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="udf", description="UnDepthflow for teaching: optical flow, stereo depth and ego-motion.")
    parser.add_argument("--version", action="version", version=f"udf {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for add in _COMMANDS:
        add(sub)
    return parser


_COMMANDS = [add_info, add_demo, add_render, add_train, add_config, add_evaluate, add_predict,
             add_adapt, add_export, add_samples, add_sweep]


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except BrokenPipeError:   # the reader of the output went away (``udf config show | head``)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except EXPECTED_ERRORS as e:
        print(f"udf {args.command}: error: {error_line(e)}", file=sys.stderr)
        return 2
    except RuntimeError as e:
        written = e.__context__      # torch.save's RuntimeError over a failed write
        if type(e).__name__ != "OutOfMemoryError" and not isinstance(written, OSError):
            raise
        shown = e if type(e).__name__ == "OutOfMemoryError" else written
        print(f"udf {args.command}: error: {error_line(shown)}", file=sys.stderr)
        return 2
