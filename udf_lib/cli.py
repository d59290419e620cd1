"""The ``udf`` command line: thin sub-commands over the library.

``udf --version``; ``udf info`` (versions, device, threads). Each sub-command is registered by
an ``_add_<name>(subparsers)`` function that sets ``func`` on its parser.
"""
from __future__ import annotations

import argparse
import errno
import math
import os
import platform
import sys
from pathlib import Path
from typing import Sequence

from . import __version__

#: libgomp (torch's OpenMP on Linux) lets a waiting thread spin 300,000 times before it sleeps.
#: On a 2-core laptop anything else running (a browser, a second job) then stalls a 2-thread
#: training step up to 20x (0.25 -> 5 s measured here); a short spin keeps the idle speed and
#: degrades gracefully. Set before torch is imported (the sub-commands import it lazily); an
#: explicit GOMP_SPINCOUNT or OMP_WAIT_POLICY in the environment wins.
DEFAULT_GOMP_SPINCOUNT = "10000"
if "OMP_WAIT_POLICY" not in os.environ:
    os.environ.setdefault("GOMP_SPINCOUNT", DEFAULT_GOMP_SPINCOUNT)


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
    from .machine import cpu_description

    cpu = cpu_description()
    yes = {True: "yes", False: "no"}
    rows += [("cpu", str(cpu["model"])),
             ("cpu vectors", f"torch dispatches {cpu['torch_capability']}; avx2 "
                             f"{yes[cpu['avx2']]}, avx512 {yes[cpu['avx512']]}"),
             ("cpu bf16 units", f"{yes[cpu['native_bf16']]} (avx512_bf16 "
                                f"{yes[cpu['avx512_bf16']]}, amx {yes[cpu['amx']]}): "
                                + ("bf16_stages run in bf16" if cpu["native_bf16"] else
                                   "bf16_stages stay in float32 (emulated bf16 is slower)"))]
    width = max(len(k) for k, _ in rows)
    for key, value in rows:
        print(f"{key:<{width}}  {value}")
    return 0


def _add_info(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("info", help="print versions, device, threads and the CPU's vector and "
                                    "bf16 features")
    p.set_defaults(func=_cmd_info)


def _cmd_demo(args: argparse.Namespace) -> int:
    """The main job of the README's `make demo`: train the three stages briefly, evaluate, and
    write OUT/report.md (udf_lib.demo)."""
    from .demo import run_demo
    from .folders import check_output_folder

    check_output_folder(args.out, "--out")
    run_demo(args.out, fast=True if args.fast else None,
             train_seconds=None if args.minutes is None else 60.0 * args.minutes,
             progress=not args.no_progress)
    return 0


def _add_demo(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="the main job (make demo): train briefly, evaluate, report",
                       description="Train the three stages with the tutorial recipe on a quick "
                                   "schedule (data_samples/), evaluate and write "
                                   "OUT/report.md; UDF_FAST=1 or --fast: a seconds-long smoke "
                                   "version.")
    p.add_argument("--out", default="runs/demo", help="output folder (default runs/demo)")
    p.add_argument("--fast", action="store_true", help="the smoke version (as UDF_FAST=1)")
    p.add_argument("--minutes", type=_minutes, default=None,
                   help="training budget in minutes (default 13)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=_cmd_demo)


def _cmd_train(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from . import train
    from .demo import DATA_SAMPLES
    from .train_config import load_config

    config = load_config(args.config)
    if args.seed is not None:
        config = replace(config, seed=args.seed)
    if args.bf16:
        config = replace(config, bf16=True)
    if args.split is not None:
        config = replace(config, split=args.split)
    data = args.data or DATA_SAMPLES / "raw"
    val = None if args.no_val else (args.val or DATA_SAMPLES / "kitti2015")
    stages = train.STAGES if args.all else (args.stage,)
    seconds = None if args.minutes is None else 60.0 * args.minutes
    plan = not args.no_plan
    if seconds is None and plan and config.stage_minutes and not args.all:
        seconds = 60.0 * config.stage_minutes[args.stage - 1]
    _prepare_run_folder(args, config, data, val, stages)
    if args.data is None or (args.val is None and not args.no_val):
        from .data.samples import ensure_samples
        ensure_samples(("raw", "kitti2015"), DATA_SAMPLES)   # the drives: rendered on first use
    try:
        if args.init is not None and not args.all:
            train.run_stage(args.stage, config, data, val, args.out, init=args.init,
                            resume=args.resume, device=args.device, max_steps=args.max_steps,
                            seconds=seconds, progress=not args.no_progress,
                            plan=plan and seconds is not None)
        else:
            train.run_all(config, data, val, args.out, stages, resume=args.resume,
                          device=args.device, max_steps=args.max_steps, seconds=seconds,
                          progress=not args.no_progress, plan=plan)
    except train.NonFiniteLossError as e:
        print(f"udf train: error: {e}", file=sys.stderr)
        return 1
    finally:
        train.shutdown_distributed()
    return 0


def _as_planned(out, config, stages):
    """``config`` as the run in ``out`` planned it: the stage whose ``config.json``
    :func:`~udf_lib.folders.check_resume` compares (the first of ``stages`` that has one) was
    scaled by the factor of its ``plan.json``; the same recipe given again is the same run."""
    import json as _json

    from .folders import FolderError

    have = [s for s in stages if (out / f"stage{s}" / "config.json").is_file()] or \
        [s for s in (1, 2, 3) if (out / f"stage{s}" / "config.json").is_file()]
    if not have or not (out / f"stage{have[0]}" / "plan.json").is_file():
        return config
    path = out / f"stage{have[0]}" / "plan.json"
    try:
        factor = float(_json.loads(path.read_text(encoding="utf-8"))["factor"])
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise FolderError(f"{path}: not a readable plan ({e}); resume cannot check the run's "
                          f"settings") from None
    if not 0 < factor < 1:
        return config
    factors = [1.0, 1.0, 1.0]
    factors[have[0] - 1] = factor
    return config.scaled_schedule(tuple(factors))


def _prepare_run_folder(args: argparse.Namespace, config, data, val, stages) -> None:
    """The run folder before training: writable; its stale temporary files removed; a stage
    folder that holds a run refused unless --resume (then with the run's own settings,
    udf_lib.folders.check_resume) or --overwrite (then deleted); the data recorded in run.json.
    Under torchrun rank 0 alone does this (the others would see its files)."""
    from .folders import RUN_RECORD, check_output_folder, check_resume, claim
    from .folders import remove_stale_temps, write_run_record
    from .train_config import config_to_dict

    out = check_output_folder(args.out, "--out")
    if os.environ.get("RANK", "0") != "0":
        return
    remove_stale_temps(out)
    if args.resume:
        check_resume(out, config_to_dict(_as_planned(out, config, stages)), data, val, stages)
    else:
        claim([out / f"stage{s}" for s in stages], args.overwrite, "udf train")
    if not (args.resume and (out / RUN_RECORD).is_file()):
        write_run_record(out, data, val)


def _add_train(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train stage 1, 2, 3 or all (paper, Training Details)",
                       description="Unsupervised training: stage 1 PWC-Flow; stage 2 PWC-Disp "
                                   "and MotionNet with the flow frozen; stage 3 everything. "
                                   "Writes OUT/stageN/{last,best}.pt, log.csv, val.csv and "
                                   "validation pictures. Runs under torchrun for DDP.")
    which = p.add_mutually_exclusive_group(required=True)
    which.add_argument("--stage", type=int, choices=(1, 2, 3), help="train one stage")
    which.add_argument("--all", action="store_true", help="train stages 1, 2, 3 in sequence")
    p.add_argument("--config", default="tutorial",
                   help="training preset tutorial | paper, or a JSON config file such as a "
                        "run's stage1/config.json (default tutorial)")
    p.add_argument("--data", default=None,
                   help="KITTI-raw-layout training folder (default data_samples/raw); with "
                        "--split odometry an odometry root (sequences/00 ... 08)")
    p.add_argument("--split", choices=["all", "paper", "odometry"], default=None,
                   help="training frames: all drives of --data; paper: without the raw drives "
                        "of the KITTI 2015 training frames (the paper preset's default); "
                        "odometry: sequences 00-08 (default: the preset's)")
    p.add_argument("--val", default=None,
                   help="KITTI-2015-layout validation folder (default data_samples/kitti2015)")
    p.add_argument("--no-val", action="store_true", help="no validation (no best.pt)")
    p.add_argument("--out", default="runs/train", help="run folder (default runs/train)")
    p.add_argument("--init", default=None,
                   help="checkpoint to start from (stage 2/3 default: OUT/stage{N-1}/best.pt; "
                        "stage 1: none, or a checkpoint whose flow network to train further)")
    again = p.add_mutually_exclusive_group()
    again.add_argument("--resume", action="store_true",
                       help="continue from OUT/stageN/last.pt where it exists (with the run's "
                            "own settings: others are refused)")
    again.add_argument("--overwrite", action="store_true",
                       help="replace the stages of a used OUT (without it, and without "
                            "--resume, a used stage folder is refused)")
    p.add_argument("--device", type=_device, default=None,
                   help="cpu, cuda, cuda:1 ... (default: cuda if available)")
    p.add_argument("--bf16", action="store_true", help="bfloat16 autocast for the networks")
    p.add_argument("--max-steps", type=_int_range(1), default=None,
                   help="stop each stage at this step (and save)")
    p.add_argument("--minutes", type=_minutes, default=None,
                   help="training budget in minutes (--all: shared by the stages in proportion "
                        "to the config's stage_minutes, else to their steps); the schedule is "
                        "planned to fit it from this machine's measured step times (default: "
                        "the config's stage_minutes, tutorial 10 per stage; paper: none)")
    p.add_argument("--no-plan", action="store_true",
                   help="keep the schedule's step counts; --minutes only stops the run")
    p.add_argument("--seed", type=_int_range(0, MAX_SEED), default=None,
                   help="seed (default: the preset's, 0)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_train)


#: The largest seed accepted (numpy's and torch's generators take any 32-bit seed).
MAX_SEED = 2 ** 32 - 1
#: The largest image side accepted by --size (KITTI images are 1242 wide, the paper's 832).
MAX_SIDE = 8192


def _parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be WxH, e.g. 416x128, got {text!r}") from None
    if w < 2 or h < 2:
        raise argparse.ArgumentTypeError(f"must be at least 2x2, got {text!r}")
    if max(w, h) > MAX_SIDE:
        raise argparse.ArgumentTypeError(f"sides must be at most {MAX_SIDE}, got {text!r}")
    return w, h


def _parse_indices(text: str) -> list[int]:
    try:
        indices = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be comma-separated integers, got {text!r}") \
            from None
    if not indices or min(indices) < 0:
        raise argparse.ArgumentTypeError(f"must list indices >= 0, e.g. 0,5,9, got {text!r}")
    return indices


def _int_range(low: int, high: int | None = None):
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


def _minutes(text: str) -> float:
    """An argparse type: a finite, positive number of minutes."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number of minutes, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number of minutes > 0, got {text!r}")
    return value


def _device(text: str) -> str:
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


def _claim_render_folder(args: argparse.Namespace) -> None:
    """The render's OUT: writable, its stale temporary files removed, and what the layout
    writes there (udf_lib.data.layouts.owned_paths) free, or cleared with --overwrite. A raw
    date's calib_cam_to_cam.txt, shared by its drives, must be for this --size while other
    drives use it."""
    from .data import layouts
    from .data.kitti import read_calib_cam_to_cam
    from .folders import FolderError, check_output_folder, claim, remove_stale_temps

    out = check_output_folder(args.out, "OUT")
    remove_stale_temps(out)
    owned = layouts.owned_paths(args.layout, out, args.drive, args.sequence)
    if args.layout == "raw":
        calib = owned[0].parent / "calib_cam_to_cam.txt"
        others = [d for d in calib.parent.glob("*_drive_*_sync") if d != owned[0]]
        if calib.is_file() and not others:
            owned.append(calib)
        elif calib.is_file() and read_calib_cam_to_cam(calib).size != tuple(args.size):
            w, h = read_calib_cam_to_cam(calib).size or ("?", "?")
            raise FolderError(f"{calib}: the calibration of {len(others)} other drive(s), for "
                              f"{w}x{h} images; render this drive at --size {w}x{h} or into "
                              f"another folder")
    claim(owned, args.overwrite, "udf render")


def _parse_world(text: str) -> dict:
    from .data.synthetic.config import world_overrides

    try:
        return world_overrides(text)
    except (ValueError, TypeError) as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _cmd_render(args: argparse.Namespace) -> int:
    from .data import layouts

    defaults = {"raw": (0, 200), "kitti2015": (1, 20), "kitti2012": (1, 20),
                "odometry": (2, 1000)}[args.layout]
    seed = defaults[0] if args.seed is None else args.seed
    count = defaults[1] if args.count is None else args.count
    if args.only is not None and max(args.only) >= count:
        raise ValueError(f"--only: indices must lie in [0, {count - 1}] for --count {count}, got "
                         f"{max(args.only)}")
    _claim_render_folder(args)
    common = dict(seed=seed, count=count, size=args.size, only=args.only,
                  progress=not args.no_progress, world=args.world)
    if args.layout == "raw":
        out = layouts.write_raw(args.out, drive=args.drive, **common)
    elif args.layout == "kitti2015":
        out = layouts.write_kitti2015(args.out, **common)
    elif args.layout == "kitti2012":
        out = layouts.write_kitti2012(args.out, **common)
    else:
        out = layouts.write_odometry(args.out, sequence=args.sequence, **common)
    print(f"udf render {args.layout}: wrote {out}")
    return 0


def _add_render(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("render", help="render the synthetic world in a KITTI layout",
                       description="Render the procedural stereo world (udf_lib.data.synthetic) in "
                                   "KITTI's raw, 2015 scene-flow, 2012 stereo/flow or odometry "
                                   "layout.")
    p.add_argument("layout", choices=["raw", "kitti2015", "kitti2012", "odometry"])
    p.add_argument("out", help="output folder")
    p.add_argument("--size", type=_parse_size, default=(416, 128), help="WxH (default 416x128)")
    p.add_argument("--seed", type=_int_range(0, MAX_SEED), default=None,
                   help="world seed (default: raw 0, kitti2015 and kitti2012 1, odometry 2)")
    p.add_argument("--count", type=_int_range(1, 100_000), default=None,
                   help="frames (raw, odometry) or pairs (kitti2015, kitti2012); default 200 / "
                        "20 / 1000")
    p.add_argument("--only", type=_parse_indices, default=None,
                   help="render only these frame / pair indices, e.g. 0,5,9 (others skipped)")
    p.add_argument("--drive", type=_int_range(0, 9999), default=1,
                   help="raw: drive number (default 1)")
    p.add_argument("--sequence", type=_int_range(0, 99), default=0,
                   help="odometry: sequence number (default 0)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace what this layout (and drive / sequence) already holds in OUT "
                        "(without it a used one is refused; other contents stay)")
    p.add_argument("--world", type=_parse_world, default=None, metavar="NAME=VALUE;...",
                   help="WorldConfig overrides, e.g. 'cruise_speed=1.5,2.8;texture_contrast=1.0' "
                        "(ranges as lo,hi; default: the KITTI-like defaults)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_render)


def _predictor_from_args(args: argparse.Namespace, rigid: bool = True):
    from . import evaluate

    if args.checkpoint is not None:
        return evaluate.load_predictor(args.checkpoint, align=not args.no_align, rigid=rigid)
    return evaluate.make_predictor(args.method or "opencv")


def _add_method_args(p: argparse.ArgumentParser, data_required: bool = True) -> None:
    p.add_argument("--data", required=data_required, help="dataset folder in the --layout")
    p.add_argument("--layout", choices=["kitti2015", "kitti2012", "odometry"],
                   default="kitti2015",
                   help="kitti2015 (default), kitti2012 (no obj_map: no move/static columns) "
                        "or odometry")
    p.add_argument("--sequence", default=None, help="odometry: sequence number, e.g. 09")
    p.add_argument("--method", default=None,
                   help="gt | zero | opencv (DIS medium + SGBM) | dis_medium | dis_fast | "
                        "farneback | sgbm | bm | FLOW+STEREO (default opencv; udf predict on "
                        "images: the shipped data_samples/checkpoints/stage3.pt)")
    p.add_argument("--checkpoint", default=None, help="a trained run folder or file (overrides "
                                                      "--method)")
    p.add_argument("--no-align", action="store_true",
                   help="with --checkpoint: skip the rigid alignment (no Ego+align row)")
    p.add_argument("--size", type=_parse_size, default=None,
                   help="network input WxH (default: the method's, 832x256 for checkpoints, "
                        "the original resolution for the others)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _size_arg(args: argparse.Namespace):
    return "auto" if args.size is None else args.size


def _need_sequence(args: argparse.Namespace) -> None:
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


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are the one line ``udf CMD: error: WHAT``."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _cmd_predict_images(args: argparse.Namespace) -> int:
    """``udf predict IMG1 IMG2 | FOLDER [--right ...]``: udf_lib.predict on the user's frames."""
    import time

    from . import predict
    from .demo import DATA_SAMPLES

    start = time.perf_counter()
    if args.data is not None:
        raise ValueError("give images / a folder of frames or --data, not both")
    pairs = predict.frame_pairs(args.inputs, args.right)
    size = predict.check_frames(pairs[:1], progress=False)
    camera = predict.camera_for(size, args.calib, args.fx, args.baseline)
    if args.checkpoint is None and args.method is None:
        args.checkpoint = DATA_SAMPLES / "checkpoints" / "stage3.pt"
    predictor = _predictor_from_args(args, rigid=camera is not None)
    if args.size is not None:
        predictor.size = args.size
    summary = predict.predict_frames(predictor, pairs, args.out, camera,
                                     overwrite=getattr(args, "overwrite", False),
                                     progress=not args.no_progress)
    w, h = summary.size
    seconds = time.perf_counter() - start
    print(f"udf predict: {predictor.name}, {summary.pairs} pair(s) of {w}x{h} images -> "
          f"{args.out} ({', '.join(summary.outputs)}) in {seconds:.2f} s "
          f"({summary.seconds / summary.pairs:.2f} s per pair)")
    for note in summary.notes:
        print(f"udf predict: {note}")
    return 0


def _claim_predict_folder(args: argparse.Namespace) -> None:
    """OUT of ``udf predict --data``: writable, stale temporary files removed, and the
    prediction folders (kitti2015, kitti2012) or OUT/SS.txt (odometry) free, or cleared with
    --overwrite."""
    from .folders import check_output_folder, claim, remove_stale_temps

    out = check_output_folder(args.out, "--out")
    remove_stale_temps(out)
    if args.layout == "odometry":
        seq = f"{int(args.sequence):02d}" if str(args.sequence).isdigit() else args.sequence
        owned = [out / f"{seq}.txt"]
    else:
        owned = [out / "flow", out / "disp_0", out / "mask", out / "rigid_ego",
                 out / "rigid_align"]
    claim(owned, args.overwrite, "udf predict")


def _cmd_predict(args: argparse.Namespace) -> int:
    from . import evaluate

    if args.inputs:
        return _cmd_predict_images(args)
    if args.data is None:
        raise ValueError("give two images, two stereo pairs (IMG1 IMG2 --right R1 R2), a "
                         "folder of frames, or --data FOLDER in a KITTI --layout")
    given = [f"--{k}" for k in ("right", "calib", "fx", "baseline")
             if getattr(args, k) is not None]
    if given:
        raise ValueError(f"{', '.join(given)}: only for images or a folder of frames; --data "
                         f"reads the calibration of its KITTI layout")
    _need_sequence(args)
    _claim_predict_folder(args)
    predictor = _predictor_from_args(args)
    progress = not args.no_progress
    if args.layout in ("kitti2015", "kitti2012"):
        n = evaluate.write_kitti_predictions(predictor, args.data, args.out, args.layout,
                                             _size_arg(args), progress)
        print(f"udf predict: {predictor.name}, {n} frames written to {args.out}")
    else:
        path = evaluate.write_odometry_predictions(predictor, args.data, args.sequence,
                                                   args.out, _size_arg(args), progress)
        print(f"udf predict: {predictor.name}, trajectory written to {path}")
    return 0


def _add_predict(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("predict", help="flow, disparity, depth and pose of your frames, or "
                                       "predictions for a KITTI folder",
                       description="On your frames: `udf predict IMG1 IMG2` (flow), `udf predict "
                                   "IMG1 IMG2 --right R1 R2` (flow, disparity, pose; depth with "
                                   "--calib or --fx/--baseline) or `udf predict FOLDER [--right "
                                   "FOLDER]`, any size, PNG or JPEG: KITTI-format PNGs and "
                                   "colour pictures in OUT (udf_lib.predict). On a KITTI folder "
                                   "(--data): OUT/flow/, OUT/disp_0/, OUT/mask/ (kitti2015, "
                                   "kitti2012) or OUT/SS.txt (odometry) from any method.")
    p.add_argument("inputs", nargs="*", default=[],
                   help="two images (frames 1 and 2) or one folder of consecutive frames")
    p.add_argument("--right", nargs="+", default=None,
                   help="the right images: two files, or a folder with the same file names")
    p.add_argument("--calib", default=None,
                   help="KITTI calibration of the images: calib_cam_to_cam.txt (P_rect_02/03) "
                        "or calib.txt (P2/P3)")
    p.add_argument("--fx", type=float, default=None,
                   help="focal length in pixels of the images (with --baseline, instead of "
                        "--calib)")
    p.add_argument("--baseline", type=float, default=None,
                   help="stereo baseline in metres (with --fx)")
    _add_method_args(p, data_required=False)
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the predictions OUT already holds (without it they are "
                        "refused: one folder never mixes two runs)")
    p.set_defaults(func=_cmd_predict)


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from . import evaluate
    from .folders import check_output_file

    _need_sequence(args)
    if args.json is not None:
        check_output_file(args.json, "--json")
    progress = not args.no_progress
    if args.predictions is not None:
        label = f"predictions {args.predictions}"
        if args.layout != "odometry":
            results = evaluate.evaluate_kitti(
                evaluate.FilePredictor(args.predictions), args.data, args.layout, None,
                evaluate.EvalConfig(pooled=args.pooled), progress=progress)
        else:
            results = evaluate.evaluate_odometry_file(args.data, args.sequence, args.predictions)
    else:
        predictor = _predictor_from_args(args)
        label = predictor.name
        if args.layout != "odometry":
            results = evaluate.evaluate_kitti(predictor, args.data, args.layout,
                                              _size_arg(args),
                                              evaluate.EvalConfig(pooled=args.pooled),
                                              progress=progress)
        else:
            results = evaluate.evaluate_odometry(predictor, args.data, args.sequence,
                                                 _size_arg(args), progress)
    rows12 = None
    if args.kitti2012 is not None:
        if args.layout != "kitti2015" or args.predictions is not None:
            raise ValueError("--kitti2012 goes with --layout kitti2015 and a method or "
                             "checkpoint (it fills Table 1's KITTI 2012 columns)")
        results12 = evaluate.evaluate_kitti2012(predictor, args.kitti2012, _size_arg(args),
                                                evaluate.EvalConfig(pooled=args.pooled),
                                                progress=progress)
        rows12 = evaluate.rows_from_results(results12, label)
    if args.json is not None:
        evaluate.write_json(args.json, results if rows12 is None else
                            {**results, **{f"kitti2012.{k}": v for k, v in results12.items()}})
    rows = evaluate.rows_from_results(results, label)
    if args.layout == "kitti2015":
        print("\n".join([evaluate.format_table1(rows, kitti2012=rows12),
                         evaluate.format_table2(rows), evaluate.format_table5(rows)]))
    elif args.layout == "kitti2012":
        print("\n".join([evaluate.format_table1({}, kitti2012=rows),
                         evaluate.format_table2(rows)]))
    else:
        seq = f"{int(args.sequence):02d}" if str(args.sequence).isdigit() else args.sequence
        by_seq = {k: {seq: v} for k, v in rows.items()}
        print("\n".join([evaluate.format_table3(by_seq, (seq,)),
                         evaluate.format_table4(by_seq, (seq,))]))
    if args.layout != "odometry" and args.predictions is None:
        print(f"time per frame: {1e3 * results['time.per_frame_s']:.1f} ms ({label})")
    return 0


def _add_evaluate(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("evaluate", help="score a method or a predictions folder (paper tables)",
                       description="Compute the metrics of the paper's Tables 1, 2, 5 "
                                   "(kitti2015) or 3, 4 (odometry) and print them in the "
                                   "paper's layout beside the paper's KITTI numbers.")
    _add_method_args(p)
    p.add_argument("--predictions", default=None,
                   help="score files instead of a method: a folder written by `udf predict` "
                        "(kitti2015) or a poses file OUT/SS.txt (odometry)")
    p.add_argument("--pooled", action="store_true",
                   help="pool pixels over images (KITTI devkit) instead of the paper's "
                        "per-image mean")
    p.add_argument("--kitti2012", default=None,
                   help="with --layout kitti2015: also score this kitti2012-layout folder and "
                        "take Table 1's Noc/Occ/All (KITTI 2012) columns from it, as the paper")
    p.add_argument("--json", default=None, help="write every number to this JSON file")
    p.set_defaults(func=_cmd_evaluate)


def _cmd_export(args: argparse.Namespace) -> int:
    import torch

    from .checkpoints import export_checkpoint, find_checkpoint
    from .folders import FolderError, check_output_file

    check_output_file(args.out, "OUT")
    source = find_checkpoint(args.checkpoint)
    if Path(args.out).resolve() == source.resolve():
        raise FolderError(f"OUT {args.out}: the checkpoint itself; the export would replace it "
                          f"and drop its optimizer and RNG state (no --resume from it any more): "
                          f"choose another file")
    dtype = torch.float32 if args.fp32 else torch.float16
    out = export_checkpoint(args.checkpoint, args.out, dtype=dtype)
    size = Path(args.out).stat().st_size
    kept = [n for n, sd in out["models"].items() if sd]
    print(f"udf export: stage {out['stage']} step {out['step']} ({', '.join(kept)}), "
          f"{str(dtype).removeprefix('torch.')}, {size / 1e6:.2f} MB -> {args.out}")
    return 0


def _add_export(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="write a small prediction-only copy of a checkpoint",
                       description="Copy a training checkpoint (a file or a run folder) without "
                                   "its optimizer and RNG states, with the trained networks' "
                                   "weights in float16 (default) -- what data_samples/"
                                   "checkpoints/ ships. The copy evaluates, predicts and "
                                   "serves as --init; it cannot be resumed.")
    p.add_argument("checkpoint", help="a training checkpoint file or run folder")
    p.add_argument("out", help="the file to write (atomically)")
    p.add_argument("--fp32", action="store_true", help="keep float32 weights")
    p.set_defaults(func=_cmd_export)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="udf", description="UnDepthflow for teaching: optical flow, stereo depth and ego-motion.")
    parser.add_argument("--version", action="version", version=f"udf {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for add in _COMMANDS:
        add(sub)
    return parser


def _cmd_samples(args: argparse.Namespace) -> int:
    import json

    from .data import samples

    root = samples.SAMPLES_ROOT
    if args.write_manifest:
        print(f"udf samples: wrote {samples.write_manifest(root)}")
        return 0
    samples.ensure_samples(samples.PARTS, root, progress=not args.no_progress)
    if args.verify:
        manifest = json.loads((root / samples.MANIFEST).read_text())
        for part in samples.PARTS:
            samples.verify_part(root / part, manifest[part], part)
            print(f"udf samples: data_samples/{part} verified ({len(manifest[part])} files)")
    print(f"udf samples: {root} holds {', '.join(samples.PARTS)}")
    return 0


def _add_samples(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("samples", help="render the parts of data_samples/ not in the repository",
                       description="data_samples/ ships the evaluation set; the training drives "
                                   "(raw/) and the odometry sequence are rendered on first use "
                                   "(by this command, udf demo, udf train and the notebooks), "
                                   "verified against data_samples/manifest.json.")
    p.add_argument("--verify", action="store_true",
                   help="also check every file of every part against the manifest")
    p.add_argument("--write-manifest", action="store_true",
                   help="maintainers: write the manifest from the parts present")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_samples)


_COMMANDS = [_add_info, _add_demo, _add_render, _add_train, _add_evaluate, _add_predict,
             _add_export, _add_samples]


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except EXPECTED_ERRORS as e:
        print(f"udf {args.command}: error: {error_line(e)}", file=sys.stderr)
        return 2
    except RuntimeError as e:
        if type(e).__name__ != "OutOfMemoryError":
            raise
        print(f"udf {args.command}: error: {error_line(e)}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
