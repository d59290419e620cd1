"""``udf predict``, ``udf evaluate`` and ``udf export``."""
from __future__ import annotations

import argparse
from pathlib import Path

from .args import (add_method_args, check_size_for, need_sequence, predictor_from_args,
                   size_arg)


def _cmd_predict_images(args: argparse.Namespace) -> int:
    """``udf predict IMG1 IMG2 | FOLDER [--right ...]``: udf_lib.predict on the user's frames."""
    import time

    from .. import predict
    from ..data.camera import folder_calibration
    from ..demo import DATA_SAMPLES

    start = time.perf_counter()
    if args.data is not None:
        raise ValueError("give images / a folder of frames or --data, not both")
    scratch = Path(args.out).resolve().parent
    with predict.input_pairs(args.inputs, args.right, args.side_by_side, scratch,
                             not args.no_progress) as pairs:
        size = predict.check_frames(pairs[:1], progress=False)
        calib = args.calib
        if calib is None and args.fx is None and args.baseline is None and \
                len(args.inputs) == 1:
            calib = folder_calibration(args.inputs[0])
            if calib is not None:
                print(f"udf predict: the camera of {args.inputs[0]}: {calib} (KITTI's "
                      f"calibration of these frames; --calib or --fx/--baseline for another)")
        camera = predict.camera_for(size, calib, args.fx, args.baseline)
        if args.checkpoint is None and args.method is None:
            args.checkpoint = DATA_SAMPLES / "checkpoints" / "stage3.pt"
        predictor = predictor_from_args(args, rigid=camera is not None)
        check_size_for(args, predictor)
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


def _predict_kitti_data(args: argparse.Namespace, predictor) -> None:
    """``udf predict --data`` under udf_lib.folders.writing: OUT locked, its stale temporary
    files removed, the prediction folders (kitti2015, kitti2012) free or cleared with
    --overwrite, OUT marked complete at the end with the data set the predictions are of
    (evaluate.prediction_source), and removed again if predicting fails. Odometry writes one
    file per row (atomically), OUT/SS.txt: OUT is locked and the file must be free."""
    from .. import evaluate
    from ..folders import check_output_folder, claim, folder_lock, writing

    out = check_output_folder(args.out, "--out")
    progress = not args.no_progress
    if args.layout == "odometry":
        with folder_lock(out, "udf predict"):
            claim([out / f"{evaluate.sequence_name(args.sequence)}.txt"], args.overwrite,
                  "udf predict")
            path = evaluate.write_odometry_predictions(predictor, args.data, args.sequence,
                                                       args.out, size_arg(args), progress)
        print(f"udf predict: {predictor.name}, trajectory written to {path}")
        return
    owned = [out / "flow", out / "disp_0", out / "mask", out / "rigid_ego", out / "rigid_align"]
    source = evaluate.prediction_source(args.data, args.layout)
    with writing(out, owned, "udf predict", args.overwrite, source=source,
                 method=predictor.name):
        n = evaluate.write_kitti_predictions(predictor, args.data, args.out, args.layout,
                                             size_arg(args), progress)
    print(f"udf predict: {predictor.name}, {n} frames written to {args.out}")


def _cmd_predict(args: argparse.Namespace) -> int:
    if args.inputs:
        return _cmd_predict_images(args)
    if args.data is None:
        raise ValueError("give two images, two stereo pairs (IMG1 IMG2 --right R1 R2), a "
                         "folder of frames, or --data FOLDER in a KITTI --layout")
    given = [f"--{k}" for k in ("right", "calib", "fx", "baseline")
             if getattr(args, k) is not None] + (["--side-by-side"] if args.side_by_side else [])
    if given:
        raise ValueError(f"{', '.join(given)}: only for images or a folder of frames; --data "
                         f"reads the calibration of its KITTI layout")
    need_sequence(args)
    predictor = predictor_from_args(args)
    check_size_for(args, predictor)
    _predict_kitti_data(args, predictor)
    return 0


def add_predict(sub: argparse._SubParsersAction) -> None:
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
                   help="two images (frames 1 and 2), one folder of consecutive frames, or a "
                        "video (a folder with left.<ext> and right.<ext> videos too)")
    p.add_argument("--right", nargs="+", default=None,
                   help="the right images: two files, a folder with the same file names, or "
                        "the right video")
    p.add_argument("--side-by-side", action="store_true",
                   help="the video holds both cameras: left half left, right half right")
    p.add_argument("--calib", default=None,
                   help="KITTI calibration of the images: calib_cam_to_cam.txt (P_rect_02/03) "
                        "or calib.txt (P2/P3)")
    p.add_argument("--fx", type=float, default=None,
                   help="focal length in pixels of the images (with --baseline, instead of "
                        "--calib)")
    p.add_argument("--baseline", type=float, default=None,
                   help="stereo baseline in metres (with --fx)")
    add_method_args(p, data_required=False, images=True)
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the predictions OUT already holds (without it they are "
                        "refused: one folder never mixes two runs)")
    p.set_defaults(func=_cmd_predict)


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from .. import evaluate
    from ..folders import check_output_file

    need_sequence(args)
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
        predictor = predictor_from_args(args)
        check_size_for(args, predictor)
        label = predictor.name
        if args.layout != "odometry":
            results = evaluate.evaluate_kitti(predictor, args.data, args.layout,
                                              size_arg(args),
                                              evaluate.EvalConfig(pooled=args.pooled),
                                              progress=progress)
        else:
            results = evaluate.evaluate_odometry(predictor, args.data, args.sequence,
                                                 size_arg(args), progress)
    rows12 = None
    if args.kitti2012 is not None:
        if args.layout != "kitti2015" or args.predictions is not None:
            raise ValueError("--kitti2012 goes with --layout kitti2015 and a method or "
                             "checkpoint (it fills Table 1's KITTI 2012 columns)")
        results12 = evaluate.evaluate_kitti2012(predictor, args.kitti2012, size_arg(args),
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
        seq = evaluate.sequence_name(args.sequence)
        by_seq = {k: {seq: v} for k, v in rows.items()}
        print("\n".join([evaluate.format_table3(by_seq, (seq,)),
                         evaluate.format_table4(by_seq, (seq,))]))
    if args.layout != "odometry" and args.predictions is None:
        print(f"time per frame: {1e3 * results['time.per_frame_s']:.1f} ms ({label})")
    return 0


def add_evaluate(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("evaluate", help="score a method or a predictions folder (paper tables)",
                       description="Compute the metrics of the paper's Tables 1, 2, 5 "
                                   "(kitti2015) or 3, 4 (odometry) and print them in the "
                                   "paper's layout beside the paper's KITTI numbers.")
    add_method_args(p)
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

    from ..checkpoints import export_checkpoint, find_checkpoint
    from ..folders import FolderError, check_output_file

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


def add_export(sub: argparse._SubParsersAction) -> None:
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
