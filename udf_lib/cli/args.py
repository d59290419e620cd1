"""The argument types and checks of the ``udf`` sub-commands, and the one error line a bad input
gets (:func:`error_line`)."""
from __future__ import annotations

import argparse
import errno
import math
import re


#: The largest seed accepted (numpy's and torch's generators take any 32-bit seed).
MAX_SEED = 2 ** 32 - 1
#: The largest image side accepted by --size (KITTI images are 1242 wide, the paper's 832).
MAX_SIDE = 8192


def parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be WxH, e.g. 416x128, got {text!r}") from None
    if w < 0 or h < 0:
        raise argparse.ArgumentTypeError(f"sides must be positive whole numbers, got {text!r}")
    if w < 2 or h < 2:
        raise argparse.ArgumentTypeError(f"must be at least 2x2, got {text!r}")
    if max(w, h) > MAX_SIDE:
        raise argparse.ArgumentTypeError(f"sides must be at most {MAX_SIDE}, got {text!r}")
    return w, h


def parse_indices(text: str) -> list[int]:
    try:
        indices = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be comma-separated integers, got {text!r}") \
            from None
    if not indices or min(indices) < 0:
        raise argparse.ArgumentTypeError(f"must list indices >= 0, e.g. 0,5,9, got {text!r}")
    return indices


def int_range(low: int, high: int | None = None):
    """An argparse type: a whole number in ``[low, high]``."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
        if value < low or (high is not None and value > high):
            bounds = f">= {low}" if high is None else f"between {low} and {high}"
            raise argparse.ArgumentTypeError(f"must be {bounds}, got {value}")
        return value
    return parse


def parse_minutes(text: str) -> float:
    """An argparse type: a finite, positive number of minutes."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number of minutes, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number of minutes > 0, got {text!r}")
    return value


def parse_device(text: str) -> str:
    """An argparse type: a torch device this machine has (``cpu``, ``cuda``, ``cuda:N``,
    ``mps``)."""
    import torch

    try:
        device = torch.device(text)
    except (RuntimeError, ValueError):
        raise argparse.ArgumentTypeError(f"must be cpu, cuda, cuda:N or mps, got {text!r}") \
            from None
    if device.type == "cuda":
        if torch.version.cuda is None and torch.version.hip is None:
            raise argparse.ArgumentTypeError(
                f"{text}: this torch ({torch.__version__}) is built without CUDA; use --device "
                f"cpu, or install a CUDA build of torch")
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if count == 0 or (device.index is not None and device.index >= count):
            raise argparse.ArgumentTypeError(f"{text}: {count} CUDA device(s) visible; use "
                                             f"--device cpu or one of cuda:0 .. cuda:{count - 1}"
                                             if count else f"{text}: no CUDA GPU is visible; "
                                             f"use --device cpu")
    elif device.type == "mps":
        if not torch.backends.mps.is_available():
            raise argparse.ArgumentTypeError(f"{text}: MPS is not available here; use --device "
                                             f"cpu")
    elif device.type != "cpu":
        raise argparse.ArgumentTypeError(f"must be cpu, cuda, cuda:N or mps, got {text!r}")
    return text


def parse_world(text: str) -> dict:
    from ..data.synthetic.config import world_overrides

    try:
        return world_overrides(text)
    except (ValueError, TypeError) as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def parse_mix(text: str):
    """An argparse type: a world mix (:func:`udf_lib.data.synthetic.mix.load_mix`), a built-in
    mix's name or a mix file."""
    from ..data.synthetic.mix import load_mix

    try:
        return load_mix(text)
    except (OSError, ValueError, TypeError) as e:
        raise argparse.ArgumentTypeError(error_line(e)) from None


def predictor_from_args(args: argparse.Namespace, rigid: bool = True):
    from .. import evaluate

    if args.checkpoint is not None:
        return evaluate.load_predictor(args.checkpoint, align=not args.no_align, rigid=rigid,
                                       iterations=getattr(args, "align_iterations", None),
                                       selection=getattr(args, "align_selection", None),
                                       variational=getattr(args, "variational", False))
    if getattr(args, "variational", False):
        raise ValueError(f"--variational refines a checkpoint's flow and disparity; --method "
                         f"{args.method or 'opencv'} has none (give --checkpoint)")
    return evaluate.make_predictor(args.method or "opencv")


def add_method_args(p: argparse.ArgumentParser, data_required: bool = True,
                    images: bool = False) -> None:
    """The method flags of ``udf evaluate`` and ``udf predict`` (``images``: the command runs
    on the user's images too, with the shipped checkpoint as its default method)."""
    p.add_argument("--data", required=data_required, help="dataset folder in the --layout")
    p.add_argument("--layout", choices=["kitti2015", "kitti2012", "odometry"],
                   default="kitti2015",
                   help="kitti2015 (default), kitti2012 (no obj_map: no move/static columns) "
                        "or odometry")
    p.add_argument("--sequence", default=None, help="odometry: sequence number, e.g. 09")
    p.add_argument("--method", default=None,
                   help="gt | zero | opencv (DIS medium + SGBM) | dis_medium | dis_fast | "
                        "farneback | sgbm | bm | FLOW+STEREO (default opencv"
                        + ("; on images: the shipped data_samples/checkpoints/stage3.pt)"
                           if images else ")"))
    p.add_argument("--checkpoint", default=None, help="a trained run folder or file (overrides "
                                                      "--method)")
    p.add_argument("--no-align", action="store_true",
                   help="with --checkpoint: skip the rigid alignment (no Ego+align row)")
    p.add_argument("--align-iterations", type=int_range(1, 100), default=None, metavar="K",
                   help="with --checkpoint: how many times the rigid alignment chooses its "
                        "region (default: the checkpoint's alignment.iterations; 1 is the paper)")
    p.add_argument("--align-selection", choices=["paper", "original", "relative"],
                   default=None,
                   help="with --checkpoint: the rigid alignment's region rule (default: the "
                        "checkpoint's alignment.selection; 'paper' is the paper's)")
    p.add_argument("--variational", action="store_true",
                   help="with a checkpoint: refine its flow and disparity by a variational "
                        "energy (brightness, gradient, smoothness; DIS's last step) before the "
                        "depth, alignment and mask; beyond the paper")
    p.add_argument("--size", type=parse_size, default=None,
                   help="network input WxH (default: the method's own: a checkpoint's "
                        "training size, the original resolution for the others; another size "
                        "with a checkpoint is warned about)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def size_arg(args: argparse.Namespace):
    return "auto" if args.size is None else args.size


def check_size_for(args: argparse.Namespace, predictor) -> None:
    """``--size`` for ``predictor`` (:func:`udf_lib.evaluate.check_input_size`): refused below
    what its networks can use; one warning line on stderr where it is not a checkpoint's
    training size."""
    import sys

    from ..evaluate import check_input_size

    if args.size is None:
        return
    try:
        warning = check_input_size(predictor, args.size)
    except ValueError as e:
        raise ValueError(f"--size {e}") from None
    if warning is not None:
        print(f"udf {args.command}: warning: --size {warning}", file=sys.stderr)


def need_sequence(args: argparse.Namespace) -> None:
    if args.layout == "odometry" and args.sequence is None:
        raise ValueError("--layout odometry needs --sequence SS")


#: Failures of the user's input or machine, printed as one line (exit status 2): files and
#: folders (OSError), formats, shapes, configs and checkpoints (ValueError and the library's
#: subclasses: KittiFormatError, CheckpointError, FolderError, ...), unsupported options
#: (NotImplementedError), memory. Anything else is a bug and keeps its traceback.
EXPECTED_ERRORS = (OSError, ValueError, NotImplementedError, MemoryError)
#: What to do about an OSError, by errno, where its message does not say it.
_OS_ADVICE = {errno.EACCES: "no permission: choose a path you can write to or fix its "
                            "permissions",
              errno.EPERM: "not permitted: choose another path",
              errno.ENOSPC: "the disk is full: free some space or choose another disk",
              errno.EDQUOT: "the disk quota is used up: free some space or choose another disk",
              errno.EFBIG: "larger than this file system or the file-size limit (ulimit -f) "
                           "allows: raise the limit or choose another disk",
              errno.EROFS: "a read-only file system: choose another path"}


def error_line(e: BaseException) -> str:
    """The one line that reports an expected failure: an OSError as ``FILE: what happened
    (what to do)``, anything else as its message, with line breaks folded."""
    if isinstance(e, OSError) and e.strerror:
        names = " -> ".join(str(n) for n in (e.filename, e.filename2) if n is not None)
        text = f"{names}: {e.strerror}" if names else e.strerror
        if e.errno in _OS_ADVICE:
            text += f" ({_OS_ADVICE[e.errno]})"
    elif type(e).__name__ == "OutOfMemoryError":
        text = f"out of memory on the device ({str(e).splitlines()[0]}); use a smaller --size " \
               f"or batch, or --device cpu"
    else:
        text = str(e) or type(e).__name__
    return " ".join(text.split())


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are the one line ``udf CMD: error: WHAT``.

    A value that starts with a minus and a digit (``--size -416x128``, ``--seed -1``) is a
    value, never an option (no option of udf starts with a digit), so its argument type
    explains what is wrong with it instead of argparse's "expected one argument"."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = re.compile(r"^-\d")

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")
