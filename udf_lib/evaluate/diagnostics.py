"""Is a run learning? Three figures that say why a flow network is not, computed on a
scene-flow folder with ground truth (the validation set of ``udf train``).

* ``flow.epe_noc_vs_zero``: the flow's EPE-noc divided by zero flow's. Zero flow's EPE-noc is the
  mean true flow magnitude on the non-occluded pixels, so 1.0 means "no better than predicting
  nothing" -- where an untrained network starts -- and a run that stays near 1.0 is not learning;
  0.5 is half-way to the truth.
* ``flow.mag_pred`` / ``flow.mag_true``: the mean magnitude (pixels, at the ground truth's
  resolution, non-occluded pixels, per-image mean) of the predicted and the true flow. A
  network that keeps its prediction far below the data's motion is held at zero -- by a too
  strong smoothness term, a too small learning rate, or motions beyond what its coarsest level
  can see.
* ``flow.grad_fraction``: the share of pixels where the photometric term can move the flow
  at all: where the second image, sampled at ``x + F(x)``, has a gradient of at least one grey
  level per pixel (:data:`GRAD_THRESHOLD`; Sobel 3 x 3 / 8 of the grey image at the network's
  input size). Where it is flat the loss has no gradient for the flow, and only the smoothness
  term fills the flow in: a flat world (udf's first, half flat) leaves half the pixels untaught.

All three are per-image means over the folder. :func:`flow_diagnostics` needs only a
:class:`~udf_lib.evaluate.predictors.Predictor` with a flow output.

And one for the disparity (:func:`disparity_diagnostics`):

* ``disp.right_use``: does the stereo network look at the right image? The per-image mean of
  ``|d(L, R) - d(L, L)|`` divided by the mean of ``d(L, R)`` (left disparities at the input
  size). With the left image in place of the right one every true disparity is 0: a network
  that matches predicts about 0 there and scores about 1; one that predicts the scene's layout
  from the left image alone (a ramp from the road to the horizon) predicts the same map with or
  without the right image and scores about 0. Its D1-all can still look fair, since the layout
  explains most of a road scene; the objects that stand up from the road are what it misses.
"""
from __future__ import annotations

from typing import Mapping

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from ..warp import backward_warp
from .predictors import PathLike, Predictor, Size
from .resize import flow_to_original
from .scoring import eval_batches, kitti_dataset

__all__ = ["GRAD_THRESHOLD", "image_gradient", "flow_diagnostics", "right_image_use",
           "disparity_diagnostics", "epe_vs_zero"]

#: One grey level (of 255) per pixel: a one-pixel change of the flow changes the reconstruction
#: by at least this much where the image gradient reaches it.
GRAD_THRESHOLD = 1.0 / 255


def image_gradient(img: Tensor) -> Tensor:
    """``(B, 3, H, W)`` RGB in [0, 1] -> ``(B, 1, H, W)`` gradient magnitude of its grey image
    (ITU-R 601 weights), Sobel 3 x 3 divided by 8 (replicated border): grey levels per pixel."""
    if img.dim() != 4 or img.shape[1] != 3:
        raise ValueError(f"image_gradient needs (B, 3, H, W), got {tuple(img.shape)}")
    w = torch.tensor([0.299, 0.587, 0.114], dtype=img.dtype, device=img.device)
    grey = (img * w.view(1, 3, 1, 1)).sum(1, keepdim=True)
    sx = torch.tensor([[-1.0, 0.0, 1.0], [-2.0, 0.0, 2.0], [-1.0, 0.0, 1.0]],
                      dtype=img.dtype, device=img.device) / 8
    padded = F.pad(grey, (1, 1, 1, 1), mode="replicate")
    gx = F.conv2d(padded, sx.view(1, 1, 3, 3))
    gy = F.conv2d(padded, sx.t().contiguous().view(1, 1, 3, 3))
    return torch.sqrt(gx * gx + gy * gy)


def flow_diagnostics(predictor: Predictor, root: PathLike, size: Size | None,
                     layout: str = "kitti2015", row: str = "") -> dict[str, float]:
    """The figures of the module docstring for ``predictor``'s flow (row ``row``) on ``root``.

    Args:
        predictor: a predictor whose row ``row`` carries a flow ``(B, 2, h, w)`` at the input
            size.
        root: a folder in ``layout`` with ``flow_noc`` ground truth.
        size: network input ``(W, H)`` (None: the images' own size).
        layout: ``"kitti2015"`` or ``"kitti2012"``.

    Returns:
        ``{"flow.mag_pred", "flow.mag_true", "flow.grad_fraction"}`` (per-image means; the
        ratio of EPE-noc to zero flow's is :func:`epe_vs_zero`'s, from two evaluations).
    """
    dataset = kitti_dataset(root, layout, size)
    pred_mag, true_mag, grad = [], [], []
    for batch in eval_batches(dataset, 1, type(dataset).collate, False, layout):
        rows = predictor.predict(batch)
        flow = rows[row].flow
        if flow is None:
            raise ValueError(f"{predictor.name}: row {row!r} has no flow to diagnose")
        flow = flow.float().cpu()
        L2 = batch["L2"].float().cpu()
        if flow.shape[-2:] != L2.shape[-2:]:
            raise ValueError(f"{predictor.name}: flow {tuple(flow.shape)} is not at the input "
                             f"size {tuple(L2.shape[-2:])}")
        g, inside = backward_warp(image_gradient(L2), flow)
        grad.append(float(((g >= GRAD_THRESHOLD).float() * inside).mean()))
        gt = batch["flow_occ"][0]
        gt = gt.numpy() if isinstance(gt, Tensor) else np.asarray(gt)
        h, w = gt.shape[:2]
        noc = np.asarray(batch["flow_noc_valid"][0], dtype=bool)
        full = flow_to_original(flow[0].permute(1, 2, 0).numpy(), (w, h))
        if noc.any():
            pred_mag.append(float(np.linalg.norm(full, axis=2)[noc].mean()))
            true_mag.append(float(np.linalg.norm(gt, axis=2)[noc].mean()))
    return {"flow.mag_pred": float(np.mean(pred_mag)) if pred_mag else float("nan"),
            "flow.mag_true": float(np.mean(true_mag)) if true_mag else float("nan"),
            "flow.grad_fraction": float(np.mean(grad)) if grad else float("nan")}


def right_image_use(disp: Tensor, disp_same: Tensor) -> float:
    """``mean |d(L, R) - d(L, L)| / mean d(L, R)`` for one pair: ``disp`` the left disparity of
    the stereo pair, ``disp_same`` that of the left image given as the right one (any equal
    shapes, pixels >= 0). About 1 for a matcher, about 0 for a layout painter."""
    d, d_same = disp.float().cpu(), disp_same.float().cpu()
    return float((d - d_same).abs().mean()) / max(float(d.abs().mean()), 1e-6)


def disparity_diagnostics(predictor: Predictor, root: PathLike, size: Size | None,
                          layout: str = "kitti2015", row: str = "") -> dict[str, float]:
    """``{"disp.right_use"}`` of the module docstring for ``predictor``'s disparity (row
    ``row``, ``(B, 1, h, w)`` at the input size) on the folder ``root`` in ``layout``: the
    per-image mean of :func:`right_image_use`."""
    dataset = kitti_dataset(root, layout, size)
    use = []
    for batch in eval_batches(dataset, 1, type(dataset).collate, False, layout):
        disp = predictor.predict(batch)[row].disp
        if disp is None:
            raise ValueError(f"{predictor.name}: row {row!r} has no disparity to diagnose")
        same = predictor.predict({**batch, "R1": batch["L1"]})[row].disp
        use.append(right_image_use(disp, same))
    return {"disp.right_use": float(np.mean(use)) if use else float("nan")}


def epe_vs_zero(metrics: Mapping[str, float], zero: Mapping[str, float]) -> float:
    """``metrics["flow.epe_noc"] / zero["flow.epe_noc"]`` (1.0: no better than zero flow)."""
    return float(metrics["flow.epe_noc"]) / max(float(zero["flow.epe_noc"]), 1e-12)
