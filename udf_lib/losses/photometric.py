"""How well a reconstruction matches its target: SSIM on 3x3 windows, the paper's ``Psi`` (SSIM
and L1, normalised by the mask), and UnFlow's ternary census (an option, not in the paper)."""
from __future__ import annotations

from typing import Literal

import torch
import torch.nn.functional as F
from torch import Tensor

from .config import EPS, SSIM_C1, SSIM_C2, Style


def masked_mean(x: Tensor, mask: Tensor | None = None) -> Tensor:
    """``sum(x * mask) / max(sum(mask), EPS)``, the mask broadcast over the channels of ``x``.

    Args:
        x: ``(B, C, H, W)``.
        mask: ``(B, 1, H, W)`` or ``(B, C, H, W)`` weights, or ``None`` for the plain mean.

    Returns:
        Scalar; 0 (with zero gradient) for an all-zero mask.
    """
    if mask is None:
        return x.mean()
    mask = mask.expand_as(x)
    return (x * mask).sum() / mask.sum().clamp(min=EPS)


def box_mean3(x: Tensor) -> Tensor:
    """Mean over 3x3 windows without padding: ``(B, C, H, W) -> (B, C, H - 2, W - 2)``, equal
    to ``F.avg_pool2d(x, 3, stride=1)`` (to float rounding). Written as two separable sums of
    shifted slices, which on CPU is ~5x faster forward and ~2.5x forward+backward than
    ``avg_pool2d`` (SSIM calls it five times per image pair and scale)."""
    rows = x[..., :-2] + x[..., 1:-1] + x[..., 2:]
    return (rows[..., :-2, :] + rows[..., 1:-1, :] + rows[..., 2:, :]) * (1.0 / 9.0)


def ssim(x: Tensor, y: Tensor, padding: Literal["valid", "reflect"] = "valid") -> Tensor:
    """Structural similarity on 3x3 mean windows (as the original code).

    ``SSIM = (2 mu_x mu_y + C1)(2 s_xy + C2) / ((mu_x^2 + mu_y^2 + C1)(s_xx + s_yy + C2))`` with
    window means ``mu`` and (co)variances ``s`` from ``E[xy] - mu_x mu_y``.

    Args:
        x, y: ``(B, C, H, W)`` images in [0, 1].
        padding: ``"valid"`` (the original: output ``(B, C, H-2, W-2)``) or ``"reflect"``
            (mirror the border by one pixel: output ``(B, C, H, W)``).

    Returns:
        SSIM per pixel and channel, in ``[-1, 1]``.
    """
    if x.shape != y.shape or x.dim() != 4:
        raise ValueError(f"x and y must be (B, C, H, W) of one shape, got {tuple(x.shape)}, "
                         f"{tuple(y.shape)}")
    if padding == "reflect":
        x = F.pad(x, (1, 1, 1, 1), mode="reflect")
        y = F.pad(y, (1, 1, 1, 1), mode="reflect")
    elif padding != "valid":
        raise ValueError(f"padding must be 'valid' or 'reflect', got {padding!r}")
    mu_x, mu_y = box_mean3(x), box_mean3(y)
    s_xx = box_mean3(x * x) - mu_x ** 2
    s_yy = box_mean3(y * y) - mu_y ** 2
    s_xy = box_mean3(x * y) - mu_x * mu_y
    num = (2 * mu_x * mu_y + SSIM_C1) * (2 * s_xy + SSIM_C2)
    den = (mu_x ** 2 + mu_y ** 2 + SSIM_C1) * (s_xx + s_yy + SSIM_C2)
    return num / den


def dssim(x: Tensor, y: Tensor, padding: Literal["valid", "reflect"] = "valid") -> Tensor:
    """SSIM dissimilarity ``clip((1 - SSIM) / 2, 0, 1)``, shapes as :func:`ssim`."""
    return ((1.0 - ssim(x, y, padding)) / 2).clamp(0.0, 1.0)


def photometric_loss(target: Tensor, recon: Tensor, mask: Tensor, alpha: float = 0.85,
                     style: Style = "paper", norm_mask: Tensor | None = None) -> Tensor:
    """The paper's ``Psi(L1, L~1, O)``:
    ``sum_ij [alpha (1 - SSIM) / 2 + (1 - alpha) |L1 - L~1|] O / sum_ij O`` (``l_opt-ph``).

    Args:
        target: ``(B, C, H, W)`` image ``L1``, values in [0, 1].
        recon: ``(B, C, H, W)`` reconstruction ``L~1`` (frame 2 warped to frame 1).
        mask: ``(B, 1, H, W)`` weights (e.g. ``O1`` or ``O1 (1 - M1)``).
        alpha: SSIM weight.
        style: ``"paper"`` (per-pixel error masked, reflect-padded SSIM, channels averaged) or
            ``"original"``: ``(1 - alpha) mean(|L~1 - L1| mask) / mean(n) + alpha
            mean(DSSIM(L~1 mask, L1 mask)) / mean(n)``, SSIM on the masked images, valid windows.
        norm_mask: the normaliser ``n`` (default ``mask``); the original normalises ``l_rig`` by
            ``O1`` alone.

    Returns:
        Scalar, 0 for a perfect reconstruction; 0 for an all-zero mask.
    """
    if target.shape != recon.shape:
        raise ValueError(f"target {tuple(target.shape)} and recon {tuple(recon.shape)} differ")
    if style == "paper":
        if norm_mask is not None:
            raise ValueError("norm_mask is only used by style='original'")
        error = alpha * dssim(target, recon, "reflect") + (1 - alpha) * (target - recon).abs()
        return masked_mean(error, mask)
    if style != "original":
        raise ValueError(f"style must be 'paper' or 'original', got {style!r}")
    norm = (mask if norm_mask is None else norm_mask).mean().clamp(min=EPS)
    l1 = ((recon - target).abs() * mask).mean()
    structural = dssim(recon * mask, target * mask).mean()
    return ((1 - alpha) * l1 + alpha * structural) / norm


#: Half size of the census window (7 x 7, as UnFlow).
CENSUS_RADIUS = 3
#: Soft-sign and distance constants of UnFlow's ternary census (intensities in 0..255).
CENSUS_SOFT_SIGN_EPS = 0.81
CENSUS_DISTANCE_EPS = 0.1


def census_transform(image: Tensor, radius: int = CENSUS_RADIUS) -> Tensor:
    """Soft ternary census signature of every pixel (Meister et al., UnFlow, AAAI 2018).

    The image is turned to grey ``g = 255 (0.299 R + 0.587 G + 0.114 B)``; for every offset
    ``k`` of the ``(2 radius + 1)^2`` window, ``t_k = (g(p + k) - g(p)) / sqrt(0.81 +
    (g(p + k) - g(p))^2)``, a soft sign in ``(-1, 1)``. Outside the image ``g`` is 0 (those
    pixels are left out of :func:`census_loss`).

    Args:
        image: ``(B, 3, H, W)`` RGB in [0, 1] (or ``(B, 1, H, W)`` grey in [0, 1]).
        radius: half window size (>= 1).

    Returns:
        ``(B, (2 radius + 1)^2, H, W)`` signature, offset ``(dy, dx)`` at index
        ``(dy + r)(2 r + 1) + dx + r``; the centre channel is 0.
    """
    if image.dim() != 4 or image.shape[1] not in (1, 3):
        raise ValueError(f"image must have shape (B, 3, H, W) or (B, 1, H, W), got "
                         f"{tuple(image.shape)}")
    if radius < 1:
        raise ValueError(f"radius must be >= 1, got {radius}")
    grey = _census_grey(image)
    h, w = grey.shape[-2:]
    padded = F.pad(grey, (radius, radius, radius, radius))
    size = 2 * radius + 1
    return torch.cat([_soft_sign(padded[..., i:i + h, j:j + w] - grey)
                      for i in range(size) for j in range(size)], dim=1)


def _census_grey(image: Tensor) -> Tensor:
    """``(B, 3 | 1, H, W)`` in [0, 1] -> ``(B, 1, H, W)`` grey in 0..255."""
    if image.shape[1] == 3:
        weights = image.new_tensor([0.299, 0.587, 0.114]).view(1, 3, 1, 1)
        image = (image * weights).sum(1, keepdim=True)
    return 255.0 * image


def _soft_sign(diff: Tensor) -> Tensor:
    return diff / torch.sqrt(CENSUS_SOFT_SIGN_EPS + diff * diff)


def census_loss(target: Tensor, recon: Tensor, mask: Tensor,
                radius: int = CENSUS_RADIUS) -> Tensor:
    """Ternary census photometric term of UnFlow (Meister, Hur and Roth, "UnFlow: Unsupervised
    Learning of Optical Flow with a Bidirectional Census Loss", AAAI 2018).

    Per pixel, the distance of the :func:`census_transform` signatures ``t``, ``t~`` of ``L1``
    and its reconstruction ``L~1`` is ``mean_k (t_k - t~_k)^2 / (0.1 + (t_k - t~_k)^2)``, in
    ``[0, 1)``; the term is its mean over ``mask`` and over the pixels whose whole window lies in
    the image. UnFlow sums over the window (49 offsets) and applies ``(x^2 + 1e-4)^0.45``; here
    the window is averaged, so the term has the scale of the SSIM term, with no extra penalty.
    It is invariant to additive and nearly to multiplicative brightness changes.

    Args:
        target: ``(B, 3, H, W)`` image ``L1`` in [0, 1]; recon: ``(B, 3, H, W)`` ``L~1``.
        mask: ``(B, 1, H, W)`` weights (e.g. ``O1``).
        radius: half window size; ``H, W > 2 radius``.

    Returns:
        Scalar, 0 when ``recon`` equals ``target``; 0 for an all-zero mask.
    """
    distance, interior = census_distance(target, recon, radius)
    return masked_mean(distance, mask * interior)


def census_distance(target: Tensor, recon: Tensor, radius: int = CENSUS_RADIUS
                    ) -> tuple[Tensor, Tensor]:
    """The per-pixel distance of :func:`census_loss`, before the mask and the mean.

    Args:
        target, recon: ``(B, 3, H, W)`` images in [0, 1]; radius: half window size, ``H, W >
            2 radius``.

    Returns:
        ``(distance, interior)``, both ``(B, 1, H, W)``: the ternary census distance in
        ``[0, 1)``, and 1 on the pixels whose whole window lies in the image (the only ones
        :func:`census_loss` scores), 0 on the band of width ``radius`` around them.
    """
    if target.shape != recon.shape:
        raise ValueError(f"target {tuple(target.shape)} and recon {tuple(recon.shape)} differ")
    h, w = target.shape[-2:]
    if min(h, w) <= 2 * radius:
        raise ValueError(f"census_loss needs H, W > {2 * radius}, got {h}x{w}")
    g1, g2 = _census_grey(target), _census_grey(recon)
    p1 = F.pad(g1, (radius, radius, radius, radius))
    p2 = F.pad(g2, (radius, radius, radius, radius))
    size = 2 * radius + 1
    distance = torch.zeros_like(g1)
    for i in range(size):  # one offset at a time: small tensors, no (B, 49, H, W) buffers
        for j in range(size):
            d = _soft_sign(p1[..., i:i + h, j:j + w] - g1) - _soft_sign(p2[..., i:i + h, j:j + w] - g2)
            d2 = d * d
            distance = distance + d2 / (CENSUS_DISTANCE_EPS + d2)
    distance = distance / (size * size)
    interior = torch.zeros_like(distance)
    interior[..., radius:h - radius, radius:w - radius] = 1.0
    return distance, interior
