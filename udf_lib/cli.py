"""The ``udf`` command line: thin sub-commands over the library.

``udf --version``; ``udf info`` (versions, device, threads). Each sub-command is registered by
an ``_add_<name>(subparsers)`` function that sets ``func`` on its parser.
"""
from __future__ import annotations

import argparse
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
    width = max(len(k) for k, _ in rows)
    for key, value in rows:
        print(f"{key:<{width}}  {value}")
    return 0


def _add_info(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("info", help="print versions, device and thread count")
    p.set_defaults(func=_cmd_info)


def _cmd_demo(args: argparse.Namespace) -> int:
    """The main job of the README's `make demo`: train the three stages briefly, evaluate, and
    write OUT/report.md (udf_lib.demo)."""
    from .demo import run_demo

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
    p.add_argument("--minutes", type=float, default=None,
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
    try:
        if args.init is not None and not args.all:
            train.run_stage(args.stage, config, data, val, args.out, init=args.init,
                            resume=args.resume, device=args.device, max_steps=args.max_steps,
                            seconds=seconds, progress=not args.no_progress)
        else:
            train.run_all(config, data, val, args.out, stages, resume=args.resume,
                          device=args.device, max_steps=args.max_steps, seconds=seconds,
                          progress=not args.no_progress)
    except train.NonFiniteLossError as e:
        print(f"udf train: error: {e}", file=sys.stderr)
        return 1
    finally:
        train.shutdown_distributed()
    return 0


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
    p.add_argument("--resume", action="store_true",
                   help="continue from OUT/stageN/last.pt where it exists")
    p.add_argument("--device", default=None, help="cpu, cuda, cuda:1 ... (default: cuda if "
                                                  "available)")
    p.add_argument("--bf16", action="store_true", help="bfloat16 autocast for the networks")
    p.add_argument("--max-steps", type=int, default=None,
                   help="stop each stage at this step (and save)")
    p.add_argument("--minutes", type=float, default=None,
                   help="stop after M minutes of training and save (--all: shared by the "
                        "stages in proportion to their steps)")
    p.add_argument("--seed", type=int, default=None, help="seed (default: the preset's, 0)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_reporting_errors(_cmd_train))


def _parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--size must be WxH, e.g. 416x128, got {text!r}") from None
    if w < 2 or h < 2:
        raise argparse.ArgumentTypeError(f"--size must be at least 2x2, got {text!r}")
    return w, h


def _parse_indices(text: str) -> list[int]:
    try:
        return [int(x) for x in text.split(",") if x]
    except ValueError:
        raise argparse.ArgumentTypeError(f"--only must be comma-separated integers, got {text!r}") \
            from None


def _cmd_render(args: argparse.Namespace) -> int:
    from .data import layouts

    defaults = {"raw": (0, 200), "kitti2015": (1, 20), "kitti2012": (1, 20),
                "odometry": (2, 1000)}[args.layout]
    seed = defaults[0] if args.seed is None else args.seed
    count = defaults[1] if args.count is None else args.count
    common = dict(seed=seed, count=count, size=args.size, only=args.only,
                  progress=not args.no_progress)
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
    p.add_argument("--seed", type=int, default=None,
                   help="world seed (default: raw 0, kitti2015 and kitti2012 1, odometry 2)")
    p.add_argument("--count", type=int, default=None,
                   help="frames (raw, odometry) or pairs (kitti2015, kitti2012); default 200 / "
                        "20 / 1000")
    p.add_argument("--only", type=_parse_indices, default=None,
                   help="render only these frame / pair indices, e.g. 0,5,9 (others skipped)")
    p.add_argument("--drive", type=int, default=1, help="raw: drive number (default 1)")
    p.add_argument("--sequence", type=int, default=0, help="odometry: sequence number (default 0)")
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


def _reporting_errors(command):
    """Run ``command(args)``; a bad input (missing file, size mismatch, unknown method) is
    printed as ``udf NAME: error: ...`` on stderr with exit status 2 instead of a traceback."""
    def run(args: argparse.Namespace) -> int:
        try:
            return command(args)
        except (FileNotFoundError, ValueError, NotImplementedError) as e:
            print(f"udf {args.command}: error: {e}", file=sys.stderr)
            return 2
    return run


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
    p.set_defaults(func=_reporting_errors(_cmd_predict))


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from . import evaluate

    _need_sequence(args)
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
    p.set_defaults(func=_reporting_errors(_cmd_evaluate))


def _cmd_export(args: argparse.Namespace) -> int:
    import torch

    from .checkpoints import export_checkpoint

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
    p.set_defaults(func=_reporting_errors(_cmd_export))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="udf", description="UnDepthflow for teaching: optical flow, stereo depth and ego-motion.")
    parser.add_argument("--version", action="version", version=f"udf {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for add in _COMMANDS:
        add(sub)
    return parser


_COMMANDS = [_add_info, _add_demo, _add_render, _add_train, _add_evaluate, _add_predict,
             _add_export]


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
