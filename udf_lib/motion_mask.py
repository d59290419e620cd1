"""Flow consistency and motion segmentation: the moving-region mask ``M1`` of the paper.

With the refined rigid flow ``F_rig' = K T'12 D1 K^-1 P - P`` (Eq. 5), the optical flow and the
rigid flow agree on the static scene and differ on moving objects:

    ``M1 = 1(||F_opt - F_rig'|| > delta  and  O1)``

Pixels occluded in frame 2 are never moving (the optical flow is unreliable there). The
threshold ``delta`` is in pixels of the full training resolution; at pyramid scale ``s`` (image
size divided by ``2^s``) it becomes ``delta / 2^s``, as in the original code.

Paper versus original code (``docs/original_code_notes.md`` section 4): the paper
uses ``delta = 3`` (:data:`PAPER_DELTA`, the default); the code's ``--flow_diff_threshold``
defaults to 4 (:data:`ORIGINAL_DELTA`). The code calls a pixel occluded when ``O1 < 0.5``
(:data:`VISIBLE_THRESHOLD`, the default here) and marks it moving when the difference is
``>= delta``; the paper's strict ``>`` is used here (the two differ only on a measure-zero set).
The code's consistency region ("static or occluded") is exactly ``1 - M1``.
"""
from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["PAPER_DELTA", "ORIGINAL_DELTA", "VISIBLE_THRESHOLD", "motion_mask"]

#: Flow-difference threshold of the paper, pixels at full training resolution.
PAPER_DELTA = 3.0
#: The original code's default ``--flow_diff_threshold`` (its first release used the paper's 3.0).
ORIGINAL_DELTA = 4.0
#: A pixel is visible (non-occluded) when ``O1 >= 0.5`` (the original code's threshold).
VISIBLE_THRESHOLD = 0.5


@torch.no_grad()
def motion_mask(flow_opt: Tensor, flow_rig: Tensor, visible: Tensor, delta: float = PAPER_DELTA,
                scale: int = 0, visible_threshold: float = VISIBLE_THRESHOLD) -> Tensor:
    """Moving-foreground mask ``M1 = 1(||F_opt - F_rig'|| > delta / 2^scale  and  O1)``.

    Args:
        flow_opt: ``(B, 2, H, W)`` optical flow ``F12`` in pixels of this scale.
        flow_rig: ``(B, 2, H, W)`` rigid flow from the refined pose, pixels of this scale.
        visible: ``(B, 1, H, W)`` visibility ``O1`` (soft in ``[0, 1]`` or binary).
        delta: threshold in pixels of the full (scale-0) resolution.
        scale: pyramid scale ``s >= 0`` of the flows; the threshold used is ``delta / 2^s``.
        visible_threshold: a pixel is visible when ``visible >= visible_threshold``.

    Returns:
        ``(B, 1, H, W)`` float in ``{0, 1}`` (dtype of ``flow_opt``), 1 on moving pixels; no
        gradient.
    """
    if flow_opt.dim() != 4 or flow_opt.shape[1] != 2:
        raise ValueError(f"flow_opt must have shape (B, 2, H, W), got {tuple(flow_opt.shape)}")
    if flow_rig.shape != flow_opt.shape:
        raise ValueError(f"flow_rig {tuple(flow_rig.shape)} differs from flow_opt "
                         f"{tuple(flow_opt.shape)}")
    b, _, h, w = flow_opt.shape
    if visible.dim() != 4 or visible.shape[1] != 1 or visible.shape[-2:] != (h, w):
        raise ValueError(f"visible must have shape (B, 1, {h}, {w}), got {tuple(visible.shape)}")
    if delta < 0:
        raise ValueError(f"delta must be >= 0 pixels, got {delta}")
    if scale < 0 or int(scale) != scale:
        raise ValueError(f"scale must be a non-negative integer, got {scale}")
    diff = (flow_opt.detach() - flow_rig.detach()).norm(dim=1, keepdim=True)
    moving = (diff > delta / 2 ** scale) & (visible.detach() >= visible_threshold)
    return moving.to(flow_opt.dtype)
