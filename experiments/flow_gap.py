"""Where the optical flow loses to OpenCV DIS, and whether the loss is to blame (the class-time
target: stage 1 below DIS on one world).

Two measurements on a rendered test set (kitti2015 layout, at the network's size), the flow
twin of ``experiments/disparity_gap.py``:

1. **EPE-noc by true flow length.** The end-point error of the checkpoint's optical flow and of
   OpenCV DIS (medium) on the non-occluded pixels (``flow_noc``), binned by the true flow's
   length ``|F*|`` (:data:`EDGES`, pixels at the network's size), with each bin's share of the
   pixels, its share of the pooled EPE-noc (``share * EPE``: where the gap lies) and the signed
   length error along the truth, ``(F . F* / |F*| - |F*|) / |F*|`` (negative: too short; on
   pixels with ``|F*| > 1``).
2. **Does the stage-1 loss prefer the truth?** ``Psi(L1, warp(L2, F), O)`` in the checkpoint's
   photometric style, and the edge-aware second-order smoothness times the checkpoint's
   ``smooth_flow_scale`` (as :func:`udf_lib.losses.stage1_loss` weighs it, before
   ``lambda_sm``), at scale 0 over the non-occluded ground truth (the smoothness over that
   region shrunk by 2 px, so no difference crosses into pixels without a truth), once with
   the model's flow, once with DIS's and once with the true one. If the truth scores far
   lower, the loss is not what keeps the network from it: its optimisation is.

    python experiments/flow_gap.py --checkpoint runs/worlds/kitti_like/run_s12/stage1/best.pt \\
        --data runs/worlds/kitti_like/kitti2015 [--every 2] [--json OUT]
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from udf_lib.checkpoints import check_checkpoint, load_checkpoint
from udf_lib.data.datasets import Kitti2015Eval
from udf_lib.evaluate import MAIN_ROW, load_predictor
from udf_lib.evaluate.files import write_json
from udf_lib.evaluate.predictors import make_predictor
from udf_lib.losses import LossConfig, photometric_loss, smoothness_loss
from udf_lib.metrics import signed_length_error
from udf_lib.warp import backward_warp

#: Bin edges of the true flow length (pixels at the network's size).
EDGES = (0, 5, 10, 20, 40, 1000)
#: Shortest true flow (pixels) whose relative length error is counted.
MIN_FLOW = 1.0
#: How far (pixels) the smoothness region is shrunk inside the ground truth.
SHRINK = 2


def flow_loss(left1: torch.Tensor, left2: torch.Tensor, flow: torch.Tensor, mask: torch.Tensor,
              config: LossConfig) -> tuple[float, float]:
    """``Psi(L1, warp(L2, F), mask)`` and ``smooth_flow_scale`` times the edge-aware
    second-order smoothness of ``F`` over ``mask`` shrunk by :data:`SHRINK` px, at one scale.
    ``left1, left2`` ``(1, 3, H, W)``, ``flow`` ``(1, 2, H, W)`` pixels, ``mask`` ``(1, 1, H, W)``.
    """
    recon = backward_warp(left2, flow)[0]
    psi = photometric_loss(left1, recon, mask, config.alpha, config.photometric)
    inner = -F.max_pool2d(-mask, 2 * SHRINK + 1, 1, SHRINK)
    smooth = config.smooth_flow_scale * smoothness_loss(flow, left1, inner, config.beta)
    return float(psi), float(smooth)


def _binned(error: np.ndarray, signed: np.ndarray, length: np.ndarray, valid: np.ndarray
            ) -> np.ndarray:
    """Per bin of :data:`EDGES`: (sum of EPE, pixels, sum of signed length, pixels > MIN_FLOW)."""
    rows = np.zeros((len(EDGES) - 1, 4))
    for k in range(len(EDGES) - 1):
        sel = valid & (length >= EDGES[k]) & (length < EDGES[k + 1])
        long = sel & (length > MIN_FLOW)
        rows[k] = (error[sel].sum(), sel.sum(), signed[long].sum(), long.sum())
    return rows


@torch.no_grad()
def flow_gap(checkpoint: str, data: str, every: int = 1) -> dict:
    """The two measurements of the module docstring, as a dict of plain numbers (gradients off
    inside it only)."""
    if every < 1:
        raise ValueError("every must be >= 1")
    model = load_predictor(checkpoint, align=False)
    dis = make_predictor("dis_medium")
    loss_config = check_checkpoint(load_checkpoint(checkpoint), checkpoint).loss
    pairs = Kitti2015Eval(data, model.size)
    sums = {"model": 0.0, "dis": 0.0}
    binned = {"model": 0.0, "dis": 0.0}
    losses: dict[str, list[tuple[float, float]]] = {"model": [], "dis": [], "truth": []}
    indices = range(0, len(pairs), every)
    for index in indices:
        item = pairs[index]
        b = Kitti2015Eval.collate([item])
        truth, valid = item["flow_occ"].astype(np.float64), item["flow_noc_valid"] > 0
        if truth.shape[:2] != tuple(b["L1"].shape[-2:]):
            raise ValueError(f"{data}: render the test set at the network size "
                             f"{model.size[0]}x{model.size[1]}, not "
                             f"{truth.shape[1]}x{truth.shape[0]}")
        flows = {"model": model.predict(b)[MAIN_ROW].flow,
                 "dis": dis.predict(b)[MAIN_ROW].flow}
        length = np.linalg.norm(truth, axis=-1)
        long = length > MIN_FLOW
        for name, flow in flows.items():
            f = flow[0].permute(1, 2, 0).double().numpy()
            error = np.linalg.norm(f - truth, axis=-1)
            signed = np.zeros_like(length)
            signed[long] = signed_length_error(f[long], truth[long])
            sums[name] += error[valid].mean()
            binned[name] = binned[name] + _binned(error, signed, length, valid)
        mask = torch.from_numpy(valid.astype(np.float32))[None, None]
        true_flow = torch.from_numpy(truth).float().permute(2, 0, 1)[None]
        filled = torch.where(mask > 0, true_flow, flows["model"].float())
        for name, flow in (("model", flows["model"]), ("dis", flows["dis"]), ("truth", filled)):
            losses[name].append(flow_loss(b["L1"], b["L2"], flow.float(), mask, loss_config))
    n = len(indices)
    out: dict = {"pairs": n, "bins_px": list(EDGES)}
    for name in ("model", "dis"):
        rows = binned[name]
        pixels = rows[:, 1].sum()
        out[f"{name}.epe_noc"] = sums[name] / n
        for k in range(len(EDGES) - 1):
            key = f"{name}.{EDGES[k]}"
            out[f"{key}.share"] = rows[k, 1] / pixels
            out[f"{key}.epe"] = rows[k, 0] / max(rows[k, 1], 1)
            out[f"{key}.contribution"] = rows[k, 0] / pixels
            out[f"{key}.length"] = rows[k, 2] / max(rows[k, 3], 1)
    for name, values in losses.items():
        psi, smooth = np.mean(values, axis=0)
        out[f"loss.{name}.psi"], out[f"loss.{name}.smooth"] = float(psi), float(smooth)
        out[f"loss.{name}.total"] = float(psi + loss_config.lambda_sm * smooth)
    out["lambda_sm"] = loss_config.lambda_sm
    return out


def report(out: dict, checkpoint: str, data: str) -> str:
    """The markdown of :func:`flow_gap`'s numbers."""
    lines = [f"# {checkpoint} and OpenCV DIS medium on {data}, {out['pairs']} pairs",
             f"EPE-noc (per-pair mean): model {out['model.epe_noc']:.2f}, DIS "
             f"{out['dis.epe_noc']:.2f} px", "",
             "| true flow (px) | share of pixels | model EPE | DIS EPE | model / DIS share of "
             "the pooled EPE | model / DIS signed length |",
             "|---|---:|---:|---:|---:|---:|"]
    for k in range(len(EDGES) - 1):
        m, d = f"model.{EDGES[k]}", f"dis.{EDGES[k]}"
        hi = "" if EDGES[k + 1] >= 1000 else EDGES[k + 1]
        lines.append(f"| {EDGES[k]}-{hi} | {100 * out[m + '.share']:.1f} % | "
                     f"{out[m + '.epe']:.2f} | {out[d + '.epe']:.2f} | "
                     f"{out[m + '.contribution']:.2f} / {out[d + '.contribution']:.2f} | "
                     f"{100 * out[m + '.length']:+.1f} / {100 * out[d + '.length']:+.1f} % |")
    lines += ["", f"stage-1 loss at scale 0 over the non-occluded truth (Psi + {out['lambda_sm']:g}"
                  " x smoothness):"]
    for name in ("model", "dis", "truth"):
        lines.append(f"- {name}'s flow: Psi {out[f'loss.{name}.psi']:.4f}, smoothness "
                     f"{out[f'loss.{name}.smooth']:.6f}, total {out[f'loss.{name}.total']:.4f}")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", required=True, help="a checkpoint with a flow network")
    p.add_argument("--data", default="runs/world/test_kitti2015")
    p.add_argument("--every", type=int, default=1, help="use every n-th pair (default: all)")
    p.add_argument("--json", default=None)
    args = p.parse_args()
    try:
        out = flow_gap(args.checkpoint, args.data, args.every)
    except ValueError as e:
        raise SystemExit(f"flow_gap: {e}") from None
    print(report(out, args.checkpoint, args.data))
    if args.json:
        write_json(Path(args.json), out)


if __name__ == "__main__":
    main()
