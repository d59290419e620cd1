"""``udf adapt``: fine-tune a checkpoint on your own frames, then predict them
(:mod:`udf_lib.adapt`)."""
from __future__ import annotations

import argparse
import time
from pathlib import Path

from .args import int_range, parse_size


def _positive(what: str):
    """An argparse type: a finite number > 0 (``what`` names it in the message)."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}") from None
        if not (0 < value < float("inf")):
            raise argparse.ArgumentTypeError(f"must be a finite {what} > 0, got {text!r}")
        return value
    return parse


def _cmd_adapt(args: argparse.Namespace) -> int:
    import torch

    from .. import predict

    start = time.perf_counter()
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    scratch = Path(args.out).resolve().parent
    with predict.input_pairs(args.inputs, args.right, args.side_by_side, scratch,
                             not args.no_progress) as pairs:
        return _adapt(args, pairs, start)


def _adapt(args: argparse.Namespace, pairs, start: float) -> int:
    from .. import adapt, predict
    from ..demo import DATA_SAMPLES

    size = predict.check_frames(pairs[:1], progress=False)
    camera = predict.camera_for(size, args.calib, args.fx, args.baseline)
    checkpoint = args.checkpoint or DATA_SAMPLES / "checkpoints" / "stage3.pt"
    cfg = adapt.AdaptConfig(seconds=None if args.steps is not None else args.seconds,
                            steps=args.steps, lr=args.lr, disp_lr=args.disp_lr,
                            batch_size=args.batch_size,
                            seed=args.seed)
    kind = ("two stereo pairs" if pairs[0].stereo and pairs[0].motion else
            "one stereo pair" if pairs[0].stereo else "two frames")
    budget = f"{cfg.steps} steps" if cfg.steps is not None else f"{cfg.seconds:g} s"
    print(f"udf adapt: {len(pairs)} pair(s) ({kind}{', with a camera' if camera else ''}) from "
          f"{checkpoint}; Adam lr {cfg.lr:g} (PWC-Disp {cfg.disp_lr or cfg.lr:g}), batch {cfg.batch_size}, {budget}, the guard "
          f"every {cfg.guard_every} steps on {min(len(pairs), cfg.guard_pairs)} pair(s), keeping "
          f"weights {cfg.flow_margin:.0%} (flow) and {cfg.disp_margin:.0%} (disparity) below "
          "their start",
          flush=True)
    summary = adapt.adapt_frames(checkpoint, pairs, args.out, camera, cfg,
                                 overwrite=args.overwrite, progress=not args.no_progress,
                                 size=args.size, settings=args.set or (),
                                 variational=args.variational)
    rec = summary.record
    kept = ", ".join(f"{part} from step {step}" + (" (the original: no step improved it)"
                                                   if step == 0 else "")
                     for part, step in rec.kept.items())
    scores = ", ".join(f"{p} {rec.start[p]:.4f} -> {rec.best[p]:.4f}" for p in rec.kept)
    w, h = summary.size
    nw, nh = summary.network_size
    print(f"udf adapt: {rec.objective} terms on {', '.join(rec.networks)}; {rec.steps} steps in "
          f"{rec.seconds:.1f} s on {nw}x{nh}; kept {kept}; guard census {scores}")
    print(f"udf adapt: {summary.pairs} pair(s) of {w}x{h} images -> {args.out} (adapted "
          f"checkpoint, loss curve and before/after pictures in {args.out}/adapt) in "
          f"{time.perf_counter() - start:.1f} s")
    for note in summary.notes:
        print(f"udf adapt: {note}")
    return 0


def add_adapt(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "adapt", help="fine-tune on your own frames without labels, then predict them",
        description="`udf adapt IMG1 IMG2 [--right R1 R2] [--calib F | --fx F --baseline B] "
                    "[--checkpoint CK] [--seconds S] --out OUT`, `udf adapt LEFT --right RIGHT "
                    "...` for one stereo pair, or `udf adapt FOLDER [--right FOLDER]` or videos (`udf adapt LEFT.mp4 --right RIGHT.mp4`, `udf adapt SBS.mp4 --side-by-side`): train "
                    "the checkpoint (default: the shipped Full model) on these frames with the "
                    "paper's unsupervised losses they allow -- stage 1 for two frames, the "
                    "stereo term for a stereo pair, stage 3 for two stereo pairs with a camera "
                    "-- keep per network the weights that reconstruct the frames best, and "
                    "write what `udf predict` writes, plus OUT/adapt/ (checkpoint.pt, loss.csv, "
                    "guard.csv, loss.png, before_after/).")
    p.add_argument("inputs", nargs="+",
                   help="two images (frames 1 and 2), one image (with --right R1), one folder "
                        "of consecutive frames, or a video (a folder with left.<ext> and "
                        "right.<ext> videos too)")
    p.add_argument("--right", nargs="+", default=None,
                   help="the right images: one or two files, a folder with the same names, or "
                        "the right video")
    p.add_argument("--side-by-side", action="store_true",
                   help="the video holds both cameras: left half left, right half right")
    p.add_argument("--calib", default=None,
                   help="KITTI calibration of the images (calib_cam_to_cam.txt or calib.txt)")
    p.add_argument("--fx", type=float, default=None,
                   help="focal length in pixels of the images (with --baseline)")
    p.add_argument("--baseline", type=float, default=None, help="stereo baseline in metres")
    p.add_argument("--checkpoint", default=None,
                   help="the checkpoint to start from (default the shipped "
                        "data_samples/checkpoints/stage3.pt)")
    p.add_argument("--seconds", type=_positive("number of seconds"), default=60.0,
                   help="time for the adaptation steps (default 60)")
    p.add_argument("--steps", type=int_range(1), default=None,
                   help="take this many steps instead of a time budget")
    p.add_argument("--lr", type=_positive("number"), default=5e-5,
                   help="Adam's learning rate of PWC-Flow and MotionNet (default 5e-5)")
    p.add_argument("--disp-lr", type=_positive("number"), default=2e-4,
                   help="Adam's learning rate of PWC-Disp (default 2e-4)")
    p.add_argument("--batch-size", type=int_range(1, 64), default=1,
                   help="pairs per step (default 1)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="change the checkpoint's loss, options or alignment for adapting, "
                        "e.g. options.stereo_census_weight=1 or loss.lambda_sm=5 (repeatable; "
                        "udf config show CHECKPOINT lists the keys)")
    p.add_argument("--size", type=parse_size, default=None,
                   help="network input WxH while adapting and predicting, multiples of 8 "
                        "(default the checkpoint's, 416x128 for the shipped models)")
    p.add_argument("--variational", action="store_true",
                   help="predict with the adapted flow and disparity refined by a variational "
                        "energy (udf predict --variational; beyond the paper)")
    p.add_argument("--seed", type=int_range(0, 2 ** 32 - 1), default=0,
                   help="seed of the pairs drawn and the augmentation")
    p.add_argument("--threads", type=int_range(1, 256), default=None,
                   help="torch threads (default torch's)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--overwrite", action="store_true",
                   help="replace what OUT already holds of a previous run")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_adapt)
