"""Inference speed: stereo pairs per second of flow and disparity together, against OpenCV.

Prints, at the tutorial resolution (416 x 128, batch 1, the threads torch uses here):

* the deployment path -- ``PWCFlow(L1, L2)`` (``F12`` only) plus ``PWCDisp.left_disparity(L1,
  R1)`` -- in fp32, fp32 channels_last and bf16 autocast, for the ``tutorial`` networks
  (trained weights from ``data_samples/checkpoints/stage3.pt`` when it exists; speed does not
  depend on the weights);
* the whole evaluation predictor of the Full model (``udf evaluate``'s: both flow directions for
  the occlusion mask, both frames' disparities, MotionNet, the rigid alignment, the motion mask);
* the same with the variational refinement of its flows and disparities (``udf evaluate
  --variational``, :mod:`udf_lib.variational`), and one refinement alone;
* OpenCV DIS (medium preset) and SGBM on the same images, and their sum.

KITTI records at 10 frames per second: a method keeps up when its pairs/s is at least 10.

Usage: ``python benchmarks/inference.py [--reps N] [--threads T]``. Note the load (``uptime``):
the machine may be shared.
"""
from __future__ import annotations

import argparse
import contextlib
import os
import time
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from udf_lib.baselines import opencv_disparity, opencv_flow
from udf_lib.checkpoints import load_checkpoint, networks_from_checkpoint
from udf_lib.models.networks import build_networks
from udf_lib.data.datasets import Kitti2015Eval
from udf_lib.evaluate import ModelPredictor
from udf_lib.train_config import TrainConfig
from udf_lib.variational import refine_flow

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = ROOT / "data_samples"
SIZE = (416, 128)


def best_time(fn: Callable[[], object], reps: int) -> float:
    """Median wall time of ``fn`` over ``reps`` runs after two warm-up runs (seconds)."""
    fn(), fn()
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=20)
    parser.add_argument("--threads", type=int, default=None)
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    shipped = SAMPLES / "checkpoints" / "stage3.pt"
    if shipped.is_file():
        nets, _ = networks_from_checkpoint(load_checkpoint(shipped))
        source = str(shipped.relative_to(ROOT))
    else:
        nets, source = build_networks(TrainConfig.preset("tutorial")), "fresh weights"
    nets.eval()
    data = Kitti2015Eval(SAMPLES / "kitti2015", SIZE)
    batch = Kitti2015Eval.collate([data[0]])
    L1, R1, L2 = batch["L1"], batch["R1"], batch["L2"]
    print(f"# inference, {SIZE[0]}x{SIZE[1]}, batch 1, {torch.get_num_threads()} threads, "
          f"load {os.getloadavg()[0]:.2f}, networks: {source}")
    print("| method | ms per pair | pairs/s |")
    print("|---|---:|---:|")

    def row(name: str, seconds: float) -> None:
        print(f"| {name} | {1e3 * seconds:.1f} | {1 / seconds:.1f} |", flush=True)

    for mode in ("fp32", "channels_last", "bf16"):
        flow, disp = nets.flow, nets.disp
        a, b, r = L1, L2, R1
        if mode == "channels_last":
            flow = flow.to(memory_format=torch.channels_last)
            disp = disp.to(memory_format=torch.channels_last)
            a, b, r = (x.contiguous(memory_format=torch.channels_last) for x in (L1, L2, R1))
        cast = (torch.autocast("cpu", dtype=torch.bfloat16) if mode == "bf16"
                else contextlib.nullcontext())

        def f() -> None:
            with torch.no_grad(), cast:
                flow(a, b)

        def d() -> None:
            with torch.no_grad(), cast:
                disp.left_disparity(a, r)

        tf, td = best_time(f, args.reps), best_time(d, args.reps)
        row(f"udf PWC-Flow F12, {mode}", tf)
        row(f"udf PWC-Disp left, {mode}", td)
        row(f"udf flow + disparity, {mode}", tf + td)
    nets = nets.to(memory_format=torch.contiguous_format)
    full = ModelPredictor(nets.flow, nets.disp, nets.pose, align=True, size=SIZE)
    row("udf evaluation predictor (Full + alignment + mask), fp32",
        best_time(lambda: full.predict(batch), max(3, args.reps // 4)))
    refined = ModelPredictor(nets.flow, nets.disp, nets.pose, align=True, size=SIZE,
                             variational=True)
    row("udf evaluation predictor + variational refinement (--variational), fp32",
        best_time(lambda: refined.predict(batch), max(3, args.reps // 4)))
    t_ref = best_time(lambda: refine_flow(L1, L2, torch.zeros(1, 2, *L1.shape[-2:])), args.reps)
    row("variational refinement of one flow or disparity", t_ref)
    img1, img2, right = (np.ascontiguousarray((x[0].permute(1, 2, 0).numpy() * 255).round()
                                              .astype(np.uint8)) for x in (L1, L2, R1))
    t_dis = best_time(lambda: opencv_flow(img1, img2, "dis_medium"), args.reps)
    t_sgbm = best_time(lambda: opencv_disparity(img1, right, "sgbm"), args.reps)
    row("OpenCV DIS medium", t_dis)
    row("OpenCV SGBM", t_sgbm)
    row("OpenCV DIS medium + SGBM", t_dis + t_sgbm)


if __name__ == "__main__":
    main()
