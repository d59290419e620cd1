"""The inputs of the losses over scales, finest first: images, intrinsics and depths of the
pyramid (scale ``s`` has size ``(H / 2^s, W / 2^s)``)."""
from __future__ import annotations

from typing import Sequence

import torch.nn.functional as F
from torch import Tensor

from ..geometry import disparity_to_depth, scale_intrinsics
from .config import Scalar


def image_pyramid(img: Tensor, n: int = 4) -> list[Tensor]:
    """``n`` scales of an image by repeated 2x2 average pooling (the original's area resize).

    Args:
        img: ``(B, C, H, W)``; ``H`` and ``W`` divisible by ``2^(n-1)``.
        n: number of scales.

    Returns:
        List of ``(B, C, H / 2^s, W / 2^s)`` for ``s = 0..n-1`` (scale 0 is ``img`` itself).
    """
    if img.dim() != 4:
        raise ValueError(f"img must have shape (B, C, H, W), got {tuple(img.shape)}")
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    h, w = img.shape[-2:]
    if h % 2 ** (n - 1) or w % 2 ** (n - 1):
        raise ValueError(f"image size {h}x{w} is not divisible by 2^{n - 1} for {n} scales")
    out = [img]
    for _ in range(n - 1):
        out.append(F.avg_pool2d(out[-1], 2))
    return out


def intrinsics_pyramid(K: Tensor, n: int = 4) -> list[Tensor]:
    """Intrinsics of the scales of :func:`image_pyramid`: ``K_s = K / 2^s`` (fx, fy, cx, cy).

    Args:
        K: ``(B, 3, 3)`` intrinsics of scale 0, pixels.

    Returns:
        List of ``n`` ``(B, 3, 3)`` tensors.
    """
    return [scale_intrinsics(K, 0.5 ** s, 0.5 ** s) for s in range(n)]


def depth_pyramid(disparities: Sequence[Tensor], intrinsics: Sequence[Tensor],
                  baseline: Scalar) -> list[Tensor]:
    """Left-image depth ``D = baseline fx_s / d`` at every scale.

    Args:
        disparities: per scale ``(B, 2, h, w)`` disparities in pixels of that scale, channel 0
            the left image's (PWC-Disp output).
        intrinsics: per scale ``(B, 3, 3)``.
        baseline: metres, a float or ``(B,)``.

    Returns:
        List of ``(B, 1, h, w)`` depths in metres.
    """
    check_scales(disparities=disparities, intrinsics=intrinsics)
    return [disparity_to_depth(d[:, :1], K[:, 0, 0], baseline)
            for d, K in zip(disparities, intrinsics)]


def check_scales(**lists: Sequence[Tensor]) -> int:
    """The common length of per-scale lists (named by their keyword); ValueError when one is
    empty or they differ."""
    lengths = {name: len(v) for name, v in lists.items()}
    n = next(iter(lengths.values()))
    if n == 0 or any(k != n for k in lengths.values()):
        raise ValueError(f"inputs over scales must be non-empty lists of one length, got {lengths}")
    return n
