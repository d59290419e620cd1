"""Predictions at the ground truth's resolution, exactly as the original code resizes them
(``docs/metrics.md`` §1.6): flow and disparity scaled by the size ratio, then
bilinear ``cv2.resize``; the motion mask resized bilinearly and thresholded at 0.5."""
from __future__ import annotations

import cv2
import numpy as np

from ..data.datasets.common import check_size
from .predictors import Prediction, Size

__all__ = ["flow_to_original", "disparity_to_original", "mask_to_original",
           "prediction_to_original"]


def flow_to_original(flow: np.ndarray, size: Size) -> np.ndarray:
    """A flow predicted at ``h x w`` at the GT size ``(W, H)``, as the original code does:
    ``u *= W / w``, ``v *= H / h``, then ``cv2.resize(..., INTER_LINEAR)`` (half-pixel centres,
    edge clamp).

    Args:
        flow: ``(h, w, 2)`` flow in pixels of ``h x w``.
        size: ``(W, H)`` of the ground truth.

    Returns:
        ``(H, W, 2)`` float32 flow in pixels of ``H x W``.
    """
    W, H = check_size(size)
    flow = np.asarray(flow, dtype=np.float32)
    if flow.ndim != 3 or flow.shape[2] != 2:
        raise ValueError(f"flow must have shape (h, w, 2), got {flow.shape}")
    h, w = flow.shape[:2]
    scaled = flow * np.array([W / w, H / h], dtype=np.float32)
    if (h, w) == (H, W):
        return scaled
    return cv2.resize(scaled, (W, H), interpolation=cv2.INTER_LINEAR)


def disparity_to_original(disp: np.ndarray, size: Size) -> np.ndarray:
    """A disparity predicted at ``h x w`` (pixels) at the GT size ``(W, H)``: ``d *= W / w``, then
    ``cv2.resize(..., INTER_LINEAR)`` (the original's ``W * resize(d / w)``).

    Returns:
        ``(H, W)`` float32 disparity in pixels of the GT resolution.
    """
    W, H = check_size(size)
    disp = np.asarray(disp, dtype=np.float32)
    if disp.ndim != 2:
        raise ValueError(f"disp must have shape (h, w), got {disp.shape}")
    h, w = disp.shape
    scaled = disp * np.float32(W / w)
    if (h, w) == (H, W):
        return scaled
    return cv2.resize(scaled, (W, H), interpolation=cv2.INTER_LINEAR)


def mask_to_original(mask: np.ndarray, size: Size) -> np.ndarray:
    """A soft motion mask at ``h x w`` at the GT size ``(W, H)``: bilinear ``cv2.resize``, then
    ``>= 0.5`` (the original code).

    Returns:
        ``(H, W)`` bool, True = moving.
    """
    W, H = check_size(size)
    mask = np.asarray(mask, dtype=np.float32)
    if mask.ndim != 2:
        raise ValueError(f"mask must have shape (h, w), got {mask.shape}")
    if mask.shape != (H, W):
        mask = cv2.resize(mask, (W, H), interpolation=cv2.INTER_LINEAR)
    return mask >= 0.5


def _region_to_original(region: np.ndarray, size: Size) -> np.ndarray:
    W, H = size
    region = np.asarray(region, dtype=np.uint8)
    if region.shape != (H, W):
        region = cv2.resize(region, (W, H), interpolation=cv2.INTER_NEAREST)
    return region > 0


def prediction_to_original(pred: Prediction, i: int, size: Size) -> dict[str, np.ndarray]:
    """Image ``i`` of a batch prediction at the GT size ``(W, H)``: numpy ``flow`` ``(H, W, 2)``
    and ``disp`` ``(H, W)`` in pixels of that size, ``mask`` and ``region`` ``(H, W)`` bool; only
    the quantities the prediction holds."""
    out: dict[str, np.ndarray] = {}
    if pred.flow is not None:
        out["flow"] = flow_to_original(pred.flow[i].detach().cpu().permute(1, 2, 0).numpy(), size)
    if pred.disp is not None:
        out["disp"] = disparity_to_original(pred.disp[i, 0].detach().cpu().numpy(), size)
    if pred.mask is not None:
        out["mask"] = mask_to_original(pred.mask[i, 0].detach().cpu().numpy(), size)
    if pred.region is not None:
        out["region"] = _region_to_original(pred.region[i, 0].detach().cpu().numpy(), size)
    return out
