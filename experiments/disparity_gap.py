"""Where the disparity loses to SGBM, and whether the loss is to blame (RESULTS.md, Table 2).

Two measurements on a rendered test set (kitti2015 layout, at the network's size):

1. **D1 by true disparity.** The D1 outlier rate (:func:`udf_lib.metrics.disparity_outliers`) of
   the model and of OpenCV SGBM on the pixels with ground truth, split into moving and static
   pixels (``obj_map``) and binned by the true disparity. Near objects have large disparities:
   a network that has learnt the scene's layout and not the matching (a "ramp") fails on them
   and gives them too small a disparity, which the share of outliers below the truth shows.
2. **Does the stereo loss prefer the truth?** The image term ``Psi`` (the checkpoint's
   photometric style) and the edge-aware second-order smoothness of ``l_st`` at scale 0, for
   the left image, once with the model's left disparity and once with the true one (the model's
   where there is no ground truth), masked by the non-occluded ground truth. If the truth
   scores lower, the loss is not what keeps the network from it: its optimisation is.
3. **Does the network look at the right image?** ``disp.right_use``
   (:func:`udf_lib.evaluate.diagnostics.disparity_diagnostics`): about 1 for a network that
   matches, about 0 for one that predicts the layout from the left image alone.

    python experiments/disparity_gap.py --checkpoint data_samples/checkpoints/stage3.pt \\
        --data runs/world/test_kitti2015 [--every 5] [--json runs/results/disparity_gap.json]
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from udf_lib.checkpoints import check_checkpoint, load_checkpoint
from udf_lib.data.datasets import Kitti2015Eval
from udf_lib.evaluate import load_predictor
from udf_lib.evaluate.diagnostics import disparity_diagnostics
from udf_lib.evaluate.files import write_json
from udf_lib.evaluate.predictors import ModelPredictor, make_predictor
from udf_lib.evaluate.reconstruction import disparity_flow
from udf_lib.losses import photometric_loss, smoothness_loss
from udf_lib.metrics import disparity_outliers
from udf_lib.warp import backward_warp

#: Bin edges of the true disparity (pixels at the network's width).
EDGES = (0, 5, 10, 20, 40, 1000)


def left_loss(left: torch.Tensor, right: torch.Tensor, disp: torch.Tensor, mask: torch.Tensor,
              config) -> tuple[float, float]:
    """``Psi(L, warp(R, (-d, 0)), mask)`` and the disparity smoothness of ``d / w`` at one
    scale, as :func:`udf_lib.losses.stereo_loss` weighs them for the left image (x term 1,
    y term as ``config.stereo_scale_weights``). ``disp`` ``(1, 1, H, W)`` pixels."""
    recon = backward_warp(right, disparity_flow(disp))[0]
    psi = photometric_loss(left, recon, mask, config.alpha, config.photometric)
    y_weight = 1.0 if config.stereo_scale_weights == "paper" else 0.5 ** 4
    smooth = smoothness_loss(disp / disp.shape[-1], left, None, config.beta, (1.0, y_weight))
    return float(psi), float(smooth)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", required=True, help="a checkpoint with a disparity network")
    p.add_argument("--data", default="runs/world/test_kitti2015")
    p.add_argument("--every", type=int, default=1, help="use every n-th pair (default: all)")
    p.add_argument("--json", default=None)
    args = p.parse_args()
    if args.every < 1:
        raise SystemExit("--every must be >= 1")
    torch.set_grad_enabled(False)
    model = load_predictor(args.checkpoint, align=False)
    sgbm = make_predictor("sgbm")
    loss_config = check_checkpoint(load_checkpoint(args.checkpoint), args.checkpoint).loss
    data = Kitti2015Eval(args.data, model.size)
    bins = len(EDGES) - 1
    counts = {(m, r, k): np.zeros(2) for m in ("model", "sgbm") for r in ("moving", "static")
              for k in range(bins)}
    below = {"model": np.zeros(2), "sgbm": np.zeros(2)}
    losses = {"model": [], "truth": []}
    for index in range(0, len(data), args.every):
        item = data[index]
        b = Kitti2015Eval.collate([item])
        gt = item["disp_occ"].astype(np.float64)
        if gt.shape != tuple(b["L1"].shape[-2:]):
            raise SystemExit(f"{args.data}: render the test set at the network size "
                             f"{model.size[0]}x{model.size[1]}, not {gt.shape[1]}x{gt.shape[0]}")
        valid, moving = item["disp_occ_valid"] > 0, item["obj_map"] > 0
        disp = model.disp_net.left_disparity(b["L1"], b["R1"])[0]
        preds = {"model": disp[0, 0].numpy(),
                 "sgbm": sgbm.predict(b)[""].disp[0, 0].numpy()}
        for name, pred in preds.items():
            bad = disparity_outliers(pred, gt)
            for region, m in (("moving", valid & moving), ("static", valid & ~moving)):
                for k in range(bins):
                    sel = m & (gt >= EDGES[k]) & (gt < EDGES[k + 1])
                    counts[(name, region, k)] += (bad[sel].sum(), sel.sum())
            sel = valid & moving & bad
            below[name] += ((pred[sel] < gt[sel]).sum(), sel.sum())
        noc = torch.from_numpy(item["disp_noc_valid"] > 0)[None, None].float()
        truth = torch.where(noc > 0, torch.from_numpy(gt).float()[None, None], disp)
        for name, d in (("model", disp), ("truth", truth)):
            losses[name].append(left_loss(b["L1"], b["R1"], d, noc, loss_config))
    out: dict = {"pairs": len(range(0, len(data), args.every)), "bins_px": list(EDGES)}
    print(f"# {args.checkpoint} and OpenCV SGBM on {args.data}, {out['pairs']} pairs")
    print("| true disparity (px) | region | pixels | model D1 | SGBM D1 |")
    print("|---|---|---:|---:|---:|")
    for region in ("moving", "static"):
        for k in range(bins):
            (mb, n), (sb, _) = counts[("model", region, k)], counts[("sgbm", region, k)]
            if n == 0:
                continue
            hi = "" if EDGES[k + 1] >= 1000 else EDGES[k + 1]
            print(f"| {EDGES[k]}-{hi} | {region} | {int(n)} | {100 * mb / n:.1f} % | "
                  f"{100 * sb / n:.1f} % |")
            out[f"{region}.{EDGES[k]}.pixels"] = int(n)
            out[f"{region}.{EDGES[k]}.model_d1"] = mb / n
            out[f"{region}.{EDGES[k]}.sgbm_d1"] = sb / n
    for name, (k, n) in below.items():
        out[f"{name}.moving_outliers_below_truth"] = k / max(n, 1)
        print(f"{name}: {100 * k / max(n, 1):.1f} % of its moving-pixel outliers lie below "
              "the true disparity")
    for name, rows in losses.items():
        psi, smooth = np.mean(rows, axis=0)
        out[f"loss.{name}.psi"], out[f"loss.{name}.smooth"] = float(psi), float(smooth)
        print(f"left stereo loss at scale 0 with the {name}'s disparity: Psi {psi:.4f}, "
              f"smoothness {smooth:.6f} (x {loss_config.stereo_smooth_weight:g} in l_st)")
    disp_only = ModelPredictor(disp_net=model.disp_net, size=model.size, name="disparity")
    out.update(disparity_diagnostics(disp_only, args.data, model.size))
    print(f"the disparity's use of the right image (disp.right_use): {out['disp.right_use']:.3f} "
          "(1: matches, 0: layout from the left image only)")
    if args.json:
        write_json(Path(args.json), out)


if __name__ == "__main__":
    main()
