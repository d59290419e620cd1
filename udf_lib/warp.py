"""Backward warping (paper Eq. 2) and the range-map occlusion mask of Wang et al. (2018).

Both follow the pixel grid of :func:`udf_lib.geometry.pixel_grid`: integer coordinates are pixel
centres, so sampling at ``p + F(p)`` is ``grid_sample`` with ``align_corners=True``.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from .geometry import pixel_grid

__all__ = ["backward_warp", "occlusion_mask", "sample_positions"]


def _check_flow(flow: Tensor, ref_hw: tuple[int, int] | None = None) -> None:
    if flow.dim() != 4 or flow.shape[1] != 2:
        raise ValueError(f"flow must have shape (B, 2, H, W), got {tuple(flow.shape)}")
    if ref_hw is not None and tuple(flow.shape[-2:]) != tuple(ref_hw):
        raise ValueError(f"flow size {tuple(flow.shape[-2:])} differs from image size {tuple(ref_hw)}")


def sample_positions(flow: Tensor) -> Tensor:
    """Absolute sample positions ``p + F(p)``: ``(B, 2, H, W)`` flow -> ``(B, 2, H, W)`` pixels."""
    _check_flow(flow)
    h, w = flow.shape[-2:]
    return pixel_grid(h, w, flow.dtype, flow.device)[:, :2] + flow


def backward_warp(x: Tensor, flow: Tensor, padding: str = "border") -> tuple[Tensor, Tensor]:
    """Bilinear backward warp, paper Eq. 2:
    ``x~(p) = sum_q x(q) max(0, 1 - |q_u - (p_u + F_u(p))|) max(0, 1 - |q_v - (p_v + F_v(p))|)``.

    Warping frame 2 with the flow ``F12`` reconstructs frame 1.

    Args:
        x: ``(B, C, H, W)`` image or feature map (of frame 2) to sample from.
        flow: ``(B, 2, H, W)`` flow in pixels, channel 0 horizontal (u), 1 vertical (v).
        padding: ``'border'`` (replicate the edge value, as the original code) or ``'zeros'``.

    Returns:
        ``warped``: ``(B, C, H, W)``; ``in_bounds``: ``(B, 1, H, W)`` float, 1 where the sample
        point ``p + F(p)`` lies inside the image (``0 <= u <= W-1`` and ``0 <= v <= H-1``).
    """
    if x.dim() != 4:
        raise ValueError(f"x must have shape (B, C, H, W), got {tuple(x.shape)}")
    _check_flow(flow, x.shape[-2:])
    if padding not in ("border", "zeros"):
        raise ValueError(f"padding must be 'border' or 'zeros', got {padding!r}")
    h, w = x.shape[-2:]
    pos = sample_positions(flow.to(x.dtype))
    u, v = pos[:, 0], pos[:, 1]
    grid = torch.stack([2.0 * u / max(w - 1, 1) - 1.0, 2.0 * v / max(h - 1, 1) - 1.0], dim=-1)
    warped = F.grid_sample(x, grid, mode="bilinear", padding_mode=padding, align_corners=True)
    in_bounds = ((u >= 0) & (u <= w - 1) & (v >= 0) & (v <= h - 1)).unsqueeze(1).to(x.dtype)
    return warped, in_bounds


@torch.no_grad()
def occlusion_mask(flow_backward: Tensor) -> Tensor:
    """Soft visibility of frame-1 pixels from the backward flow ``F21`` (range map, Wang et al.
    2018; original code ``transformerFwd``).

    Every pixel ``q`` of frame 2 splats a unit of mass at ``q + F21(q)`` in frame 1 with bilinear
    weights onto its four neighbours; contributions that fall outside the image are dropped. The
    accumulated range map is clipped to ``[0, 1]``. A frame-1 pixel that no frame-2 pixel lands
    near is occluded (or out of view) in frame 2. No gradient flows through the mask. A
    non-finite flow vector lands nowhere (a diverged network gives a mask, not an index error).

    Args:
        flow_backward: ``(B, 2, H, W)`` flow ``F21`` in pixels (frame 2 -> frame 1).

    Returns:
        ``(B, 1, H, W)`` visibility ``O1`` in ``[0, 1]``: 1 = visible (non-occluded), 0 = occluded.
    """
    _check_flow(flow_backward)
    b, _, h, w = flow_backward.shape
    pos = sample_positions(flow_backward)
    u, v = pos[:, 0].reshape(b, -1), pos[:, 1].reshape(b, -1)
    u0, v0 = u.floor(), v.floor()
    fu, fv = u - u0, v - v0
    out = torch.zeros(b, h * w, dtype=flow_backward.dtype, device=flow_backward.device)
    for du, wu in ((0, 1 - fu), (1, fu)):
        for dv, wv in ((0, 1 - fv), (1, fv)):
            ui, vi = u0 + du, v0 + dv
            inside = (ui >= 0) & (ui <= w - 1) & (vi >= 0) & (vi <= h - 1)  # False for NaN
            idx = (vi.clamp(0, h - 1) * w + ui.clamp(0, w - 1)).nan_to_num_(0.0).long()
            out.scatter_add_(1, idx, torch.where(inside, wu * wv, 0.0))
    return out.clamp_(0.0, 1.0).reshape(b, 1, h, w)
