"""``udf info``, ``udf demo`` and ``udf train``."""
from __future__ import annotations

import argparse
import os
import platform
import sys

from .. import __version__
from ..data.splits import TRAIN_SPLITS
from .args import MAX_SEED, int_range, parse_device, parse_minutes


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
    from ..machine import cpu_description

    cpu = cpu_description()
    yes = {True: "yes", False: "no"}
    rows += [("cpu", str(cpu["model"])),
             ("cpu vectors", f"torch dispatches {cpu['torch_capability']}; avx2 "
                             f"{yes[cpu['avx2']]}, avx512 {yes[cpu['avx512']]}"),
             ("cpu bf16 units", f"{yes[cpu['native_bf16']]} (avx512_bf16 "
                                f"{yes[cpu['avx512_bf16']]}, amx {yes[cpu['amx']]}): "
                                + ("runtime.bf16_stages run in bf16" if cpu["native_bf16"] else
                                   "runtime.bf16_stages stay in float32 (emulated bf16 is "
                                   "slower)"))]
    width = max(len(k) for k, _ in rows)
    for key, value in rows:
        print(f"{key:<{width}}  {value}")
    return 0


def add_info(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("info", help="print versions, device, threads and the CPU's vector and "
                                    "bf16 features")
    p.set_defaults(func=_cmd_info)


def _cmd_demo(args: argparse.Namespace) -> int:
    """The main job of the README's `make demo`: train the three stages briefly, evaluate, and
    write OUT/report.md (udf_lib.demo), OUT locked meanwhile (udf_lib.folders.folder_lock)."""
    from ..demo import run_demo
    from ..folders import check_output_folder, folder_lock

    with folder_lock(check_output_folder(args.out, "--out"), "udf demo"):
        run_demo(args.out, fast=True if args.fast else None,
                 train_seconds=None if args.minutes is None else 60.0 * args.minutes,
                 progress=not args.no_progress)
    return 0


def add_demo(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="the main job (make demo): train briefly, evaluate, report",
                       description="Train the three stages with the tutorial recipe on a quick "
                                   "schedule (data_samples/), evaluate and write "
                                   "OUT/report.md; UDF_FAST=1 or --fast: a seconds-long smoke "
                                   "version.")
    p.add_argument("--out", default="runs/demo", help="output folder (default runs/demo)")
    p.add_argument("--fast", action="store_true", help="the smoke version (as UDF_FAST=1)")
    p.add_argument("--minutes", type=parse_minutes, default=None,
                   help="training budget in minutes (default 13)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=_cmd_demo)


def _cmd_train(args: argparse.Namespace) -> int:
    from .. import train
    from ..demo import DATA_SAMPLES
    from ..train_config import load_config
    from .config import apply_settings

    config = apply_settings(load_config(args.config), args.set or ())
    if args.seed is not None:
        config = config.set("runtime.seed", args.seed)
    if args.bf16:
        config = config.set("runtime.bf16", True)
    if args.split is not None:
        config = config.set("data.split", args.split)
    config, source = _own_data(args, config)
    data = args.data or DATA_SAMPLES / "raw"
    val = None if args.no_val else (args.val or DATA_SAMPLES / "kitti2015")
    stages = train.STAGES if args.all else (args.stage,)
    seconds = None if args.minutes is None else 60.0 * args.minutes
    plan = not args.no_plan
    if seconds is None and plan and config.schedule.stage_minutes and not args.all:
        seconds = 60.0 * config.schedule.stage_minutes[args.stage - 1]
    with _run_lock(args):         # before the used-folder check: a second run is named
        out = _check_run_folder(args, config, data, val, stages)
        if args.data is None or (args.val is None and not args.no_val):
            from ..data.samples import ensure_samples
            ensure_samples(("raw", "kitti2015"), DATA_SAMPLES,   # rendered on first use
                           progress=not args.no_progress)
        train.check_inputs(config,
                           None if source is not None and source.kind == "video" else data,
                           val, out, stages, None if args.all else args.init, args.resume)
        _prepare_run_folder(args, out, data, val, stages)
        if source is not None:
            data = _frames_to_train_on(args, source)
        try:
            if args.init is not None and not args.all:
                train.run_stage(args.stage, config, data, val, args.out, init=args.init,
                                resume=args.resume, device=args.device,
                                max_steps=args.max_steps, seconds=seconds,
                                progress=not args.no_progress,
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


def _run_lock(args: argparse.Namespace):
    """The lock of the run folder (udf_lib.folders.folder_lock) while this command trains into
    it; under torchrun rank 0 holds it for every rank."""
    import contextlib

    from ..folders import check_output_folder, folder_lock

    if os.environ.get("RANK", "0") != "0":
        return contextlib.nullcontext()
    return folder_lock(check_output_folder(args.out, "--out"), "udf train")


#: The flags of training on one's own frames or videos (not for a KITTI layout).
_OWN_DATA_FLAGS = ("right", "side_by_side", "calib", "fx", "baseline")


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def _recorded_camera(out) -> dict | None:
    """``data.calib``, ``data.fx``, ``data.baseline`` of the first stage config in the run
    folder ``out`` that has a camera, or None."""
    import json as _json
    from pathlib import Path

    for s in (1, 2, 3):
        path = Path(out) / f"stage{s}" / "config.json"
        try:
            data = _json.loads(path.read_text(encoding="utf-8"))["data"]
        except (OSError, ValueError, KeyError, TypeError):
            continue
        camera = {k: data.get(k) for k in ("calib", "fx", "baseline")} \
            if isinstance(data, dict) else {}
        if any(v is not None for v in camera.values()):
            return camera
    return None


def _own_data(args: argparse.Namespace, config):
    """``(config, source)``: the training input ``--data`` (:func:`udf_lib.data.sources.
    training_source`) and the config with its split and camera. The user's own frames or
    videos train on split ``"frames"`` with the camera of ``--calib`` / ``--fx --baseline``,
    else the config's, else the one a stage of ``--out`` recorded, else the calibration
    KITTI keeps beside a raw drive folder (udf_lib.data.camera.folder_calibration); a KITTI
    layout refuses those flags. Everything is checked before anything is written
    (:func:`udf_lib.data.sources.check_training_source`); ``source`` is None for the default
    data."""
    from dataclasses import replace
    from pathlib import Path

    from ..data.camera import folder_calibration
    from ..data.datasets.frames import no_camera_error
    from ..data.sources import check_training_source, training_source

    given = [_flag(n) for n in _OWN_DATA_FLAGS if getattr(args, n) not in (None, False)]
    if args.data is None:
        if given or config.data.split == "frames":
            raise ValueError(f"{given[0] if given else 'split frames'}: for your own frames or "
                             f"videos; give them with --data")
        return config, None
    source = training_source(args.data, args.right, args.side_by_side)
    if not source.own:
        if config.data.split == "frames":
            raise ValueError(f"{args.data}: a KITTI layout, but the split is 'frames' (for your "
                             f"own frames or videos); give --split all, paper or odometry")
        camera = [f for f in ("--calib", "--fx", "--baseline") if f in given]
        if camera:
            raise ValueError(f"{camera[0]}: {args.data} is a KITTI layout, which has its own "
                             f"calibration; --calib / --fx / --baseline are for your own frames "
                             f"or videos")
        check_training_source(source, **config.data.camera())    # a camera in the config
        return config, source
    if args.split not in (None, "frames"):
        raise ValueError(f"--split {args.split}: for a KITTI layout; {args.data} is your own "
                         f"{'video' if source.kind == 'video' else 'frames'} (split 'frames')")
    if args.calib is not None or args.fx is not None or args.baseline is not None:
        camera = {"calib": None if args.calib is None else str(Path(args.calib).resolve()),
                  "fx": args.fx, "baseline": args.baseline}
    elif any(v is not None for v in config.data.camera().values()):
        camera = config.data.camera()
    else:
        camera, how = _recorded_camera(args.out), f"as {args.out} recorded it"
        if camera is None and folder_calibration(args.data) is not None:
            camera = {"calib": str(folder_calibration(args.data).resolve()), "fx": None,
                      "baseline": None}
            how = "KITTI's calibration of these frames"
        if camera is None:
            raise no_camera_error(args.data)
        if os.environ.get("RANK", "0") == "0":
            print(f"udf train: the camera of {args.data}: {_describe(camera)} ({how})")
    check_training_source(source, **camera)
    data = replace(config.data, split="frames", **camera)
    return replace(config, data=data), source


def _describe(camera: dict) -> str:
    if camera.get("calib") is not None:
        return f"--calib {camera['calib']}"
    return f"--fx {camera['fx']} --baseline {camera['baseline']}"


def _frames_to_train_on(args: argparse.Namespace, source):
    """The folder to train on: ``--data`` itself, or for a video ``OUT/frames`` (decoded by
    rank 0 on first use, reused afterwards: :func:`udf_lib.data.sources.training_frames`; the
    other ranks wait for it)."""
    import time
    from pathlib import Path

    from ..data.sources import training_frames
    from ..data.videos import SOURCE_RECORD

    frames = Path(args.out) / "frames"
    if source.kind != "video" or os.environ.get("RANK", "0") == "0":
        return training_frames(source, frames, progress=not args.no_progress,
                               replace=args.overwrite)
    while not (frames / SOURCE_RECORD).is_file():    # rank 0 is decoding (torchrun ends
        time.sleep(1.0)                              # every rank if it fails)
    return frames


def _as_planned(out, config, stages):
    """``config`` as the run in ``out`` planned it: the stage whose ``config.json``
    :func:`~udf_lib.folders.check_resume` compares (the first of ``stages`` that has one) was
    scaled by the factor of its ``plan.json``; the same recipe given again is the same run."""
    import json as _json

    from ..folders import FolderError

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


def _check_run_folder(args: argparse.Namespace, config, data, val, stages):
    """The run folder ``--out``, checked without writing anything: writable; a stage folder
    that holds a run refused unless --resume (then with the run's own settings,
    udf_lib.folders.check_resume) or --overwrite."""
    from ..folders import check_output_folder, check_resume, claim
    from ..train_config import config_from_dict, config_to_dict

    out = check_output_folder(args.out, "--out")
    if os.environ.get("RANK", "0") != "0":
        return out
    if args.resume:
        check_resume(out, config_to_dict(_as_planned(out, config, stages)), data, val, stages,
                     complete=lambda d: config_to_dict(config_from_dict(d)))
    elif not args.overwrite:
        claim([out / f"stage{s}" for s in stages], False, "udf train")
    return out


def _prepare_run_folder(args: argparse.Namespace, out, data, val, stages) -> None:
    """The run folder before training (:func:`_check_run_folder` passed, the inputs checked):
    its stale temporary files removed; with --overwrite the stage folders deleted; the data
    recorded in run.json. Under torchrun rank 0 alone does this (the others would see its
    files)."""
    from ..folders import RUN_RECORD, claim, remove_stale_temps, write_run_record

    if os.environ.get("RANK", "0") != "0":
        return
    remove_stale_temps(out)
    if not args.resume:
        claim([out / f"stage{s}" for s in stages], args.overwrite, "udf train")
    if not (args.resume and (out / RUN_RECORD).is_file()):
        write_run_record(out, data, val)


def _add_own_data_args(p: argparse.ArgumentParser) -> None:
    """``udf train``'s flags for one's own frames and videos."""
    p.add_argument("--right", default=None, metavar="PATH",
                   help="with --data LEFT_VIDEO: the right camera's video (same size and "
                        "frame count)")
    p.add_argument("--side-by-side", action="store_true",
                   help="--data is one side-by-side stereo video: its left half is the left "
                        "camera, its right half the right camera")
    p.add_argument("--calib", default=None, metavar="FILE",
                   help="the camera of your own frames or video: a KITTI calib_cam_to_cam.txt "
                        "(P_rect_02/03) or calib.txt (P2/P3) at the images' resolution "
                        "(recorded in the run's config)")
    p.add_argument("--fx", type=float, default=None, metavar="PX",
                   help="instead of --calib: the focal length in pixels of your images "
                        "(principal point at the image centre), with --baseline")
    p.add_argument("--baseline", type=float, default=None, metavar="M",
                   help="with --fx: the distance between the two cameras in metres")


def add_train(sub: argparse._SubParsersAction) -> None:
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
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="change one field of the config by its dotted path, e.g. "
                        "loss.lambda_sm=5 or networks.flow.width=0.5 (repeatable; udf config "
                        "show lists the keys)")
    p.add_argument("--data", default=None,
                   help="training data (default data_samples/raw): a KITTI raw folder "
                        "(DATE/DATE_drive_NNNN_sync/image_02/data), with --split odometry an "
                        "odometry root (sequences/00 ... 08); or your own: a plain folder of "
                        "stereo frames (left/ and right/, or image_02/ and image_03/, PNG or "
                        "JPEG of any size, the same names in both), a video (with --right or "
                        "--side-by-side; decoded once into OUT/frames) or a folder holding "
                        "left.<ext> and right.<ext> videos; your own need --calib or --fx "
                        "with --baseline")
    _add_own_data_args(p)
    p.add_argument("--split", choices=list(TRAIN_SPLITS), default=None,
                   help="training frames: all drives of --data; paper: without the raw drives "
                        "of the KITTI 2015 training frames (the paper preset's default); "
                        "odometry: sequences 00-08; frames: every consecutive pair of your own "
                        "frames (chosen by itself for them; default: the preset's)")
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
    p.add_argument("--device", type=parse_device, default=None,
                   help="cpu, cuda, cuda:1 ... (default: cuda if available)")
    p.add_argument("--bf16", action="store_true", help="bfloat16 autocast for the networks")
    p.add_argument("--max-steps", type=int_range(1), default=None,
                   help="stop each stage at this step (and save)")
    p.add_argument("--minutes", type=parse_minutes, default=None,
                   help="training budget in minutes (--all: shared by the stages in proportion "
                        "to the config's schedule.stage_minutes, else to their steps); the "
                        "schedule is planned to fit it from this machine's measured step times "
                        "(default: the config's schedule.stage_minutes, tutorial 10 per stage; "
                        "paper: none)")
    p.add_argument("--no-plan", action="store_true",
                   help="keep the schedule's step counts; --minutes only stops the run")
    p.add_argument("--seed", type=int_range(0, MAX_SEED), default=None,
                   help="seed (default: the preset's, 0)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_train)
