"""The loss terms of the paper's "Unsupervised Losses" at one scale or over the scales:
edge-aware smoothness, the stereo loss, one rigid term, the flow consistency."""
from __future__ import annotations

from typing import Literal, Sequence

import torch
from torch import Tensor

from ..warp import backward_warp, occlusion_mask
from .config import CHARBONNIER_EPS, CHARBONNIER_EXPONENT, LossConfig, Style
from .photometric import masked_mean, photometric_loss
from .pyramids import check_scales


def smoothness_loss(field: Tensor, image: Tensor, mask: Tensor | None = None, beta: float = 10.0,
                    direction_weights: tuple[float, float] = (1.0, 1.0)) -> Tensor:
    """Edge-aware second-order smoothness, the paper's ``l_opt-sm``:
    ``1/N sum_ij sum_{d in x, y} |d^2_d F| exp(-beta |d_d L1|) M``.

    ``d^2_x F(i, j) = F(i, j-1) - 2 F(i, j) + F(i, j+1)`` is taken at the interior columns; its edge
    weight uses the forward image difference ``L1(i, j+1) - L1(i, j)`` averaged over the colour
    channels (as the original code); the same along y. ``|.|`` is averaged over the channels of
    ``F``; each direction is averaged over the pixels where its second difference exists, and the
    two directions are summed.

    Args:
        field: ``(B, C, H, W)`` flow (pixels) or disparity, ``H, W >= 3``.
        image: ``(B, 3, H, W)`` image ``L1`` of the same size.
        mask: ``(B, 1, H, W)`` region (``M1``), or ``None`` for the whole image.
        beta: edge weight.
        direction_weights: weights of the x and y terms.

    Returns:
        Scalar; 0 for any field that is affine in ``(u, v)``.
    """
    if field.dim() != 4 or image.dim() != 4 or field.shape[-2:] != image.shape[-2:]:
        raise ValueError(f"field {tuple(field.shape)} and image {tuple(image.shape)} must be "
                         "(B, C, H, W) of one size")
    if min(field.shape[-2:]) < 3:
        raise ValueError(f"smoothness needs H, W >= 3, got {tuple(field.shape[-2:])}")
    dxx = field[..., :, :-2] - 2 * field[..., :, 1:-1] + field[..., :, 2:]
    dyy = field[..., :-2, :] - 2 * field[..., 1:-1, :] + field[..., 2:, :]
    wx = torch.exp(-beta * (image[..., :, 2:] - image[..., :, 1:-1]).abs().mean(1, keepdim=True))
    wy = torch.exp(-beta * (image[..., 2:, :] - image[..., 1:-1, :]).abs().mean(1, keepdim=True))
    if mask is not None:
        wx = wx * mask[..., :, 1:-1]
        wy = wy * mask[..., 1:-1, :]
    return (direction_weights[0] * (wx * dxx.abs()).mean()
            + direction_weights[1] * (wy * dyy.abs()).mean())


def charbonnier(x: Tensor, exponent: float = CHARBONNIER_EXPONENT,
                eps: float = CHARBONNIER_EPS) -> Tensor:
    """Generalised Charbonnier penalty ``(x^2 + eps^2)^exponent``, element-wise."""
    return (x * x + eps * eps) ** exponent


def _horizontal_flow(dx: Tensor) -> Tensor:
    return torch.cat([dx, torch.zeros_like(dx)], dim=1)


def stereo_loss(left: Sequence[Tensor], right: Sequence[Tensor], disparities: Sequence[Tensor],
                config: LossConfig = LossConfig()) -> tuple[Tensor, dict[str, Tensor]]:
    """The stereo loss ``l_st`` of Godard et al., as the original code builds it (notes 5.4).

    Per scale, with ``d_L, d_R`` the left and right disparities: the left image is rebuilt from
    the right one with the flow ``(-d_L, 0)``, the right from the left with ``(+d_R, 0)``; each
    reconstruction is scored by ``Psi`` masked by its occlusion mask (:func:`occlusion_mask` of
    the opposite flow, no gradient). Disparity smoothness is :func:`smoothness_loss` of the
    normalised disparities ``d / w_s`` (left + right, times 1/2, weighted ``1 / 2^s``; see
    ``LossConfig.stereo_scale_weights``) and left-right consistency is
    ``masked_mean(|warp(d_R, (-d_L, 0)) - d_L|, O_L)`` plus the mirrored term, on ``d / w_s``.
    (The original's disparity smoothness pairs each second difference with the image gradient
    one pixel to the left of the flow version's; one routine serves both here.)

    Args:
        left, right: per scale ``(B, 3, h, w)`` left and right images.
        disparities: per scale ``(B, 2, h, w)`` disparities ``>= 0`` in pixels of that scale,
            channel 0 the left image's, 1 the right image's.
        config: weights and variants.

    Returns:
        ``l_st = image + stereo_smooth_weight * smooth + stereo_lr_weight * lr``, summed over the
        scales, and the terms ``{"st_image", "st_smooth", "st_lr"}`` (unweighted).
    """
    n = check_scales(left=left, right=right, disparities=disparities)
    image_term = smooth_term = lr_term = 0.0
    for s, (img_l, img_r, disp) in enumerate(zip(left, right, disparities)):
        if disp.dim() != 4 or disp.shape[1] != 2 or disp.shape[-2:] != img_l.shape[-2:]:
            raise ValueError(f"disparities[{s}] must have shape (B, 2, {img_l.shape[-2]}, "
                             f"{img_l.shape[-1]}), got {tuple(disp.shape)}")
        d_left, d_right = disp[:, :1], disp[:, 1:]
        flow_lr, flow_rl = _horizontal_flow(-d_left), _horizontal_flow(d_right)
        vis_left, vis_right = occlusion_mask(flow_rl), occlusion_mask(flow_lr)
        left_rec = backward_warp(img_r, flow_lr)[0]
        right_rec = backward_warp(img_l, flow_rl)[0]
        image_term = image_term + (
            photometric_loss(img_l, left_rec, vis_left, config.alpha, config.photometric)
            + photometric_loss(img_r, right_rec, vis_right, config.alpha, config.photometric))
        width = disp.shape[-1]
        if config.stereo_scale_weights == "paper":
            weights = (0.5 ** s, 0.5 ** s)
        else:
            weights = (0.5 ** s, 0.5 ** (s + n))
        smooth_term = smooth_term + 0.5 * (
            smoothness_loss(d_left / width, img_l, None, config.beta, weights)
            + smoothness_loss(d_right / width, img_r, None, config.beta, weights))
        lr_term = lr_term + (
            masked_mean((backward_warp(d_right, flow_lr)[0] - d_left).abs() / width, vis_left)
            + masked_mean((backward_warp(d_left, flow_rl)[0] - d_right).abs() / width, vis_right))
    total = (image_term + config.stereo_smooth_weight * smooth_term
             + config.stereo_lr_weight * lr_term)
    return total, {"st_image": image_term, "st_smooth": smooth_term, "st_lr": lr_term}


def rigid_loss(left1: Tensor, left2: Tensor, flow_rig: Tensor, visible: Tensor,
               motion: Tensor | None = None, alpha: float = 0.85,
               style: Style = "paper") -> Tensor:
    """One term of ``l_rig``: ``Psi(L1, warp(L2, F_rig), O1 (1 - M1))``, at one scale.

    Args:
        left1, left2: ``(B, 3, H, W)`` frames 1 and 2.
        flow_rig: ``(B, 2, H, W)`` rigid flow, pixels.
        visible: ``(B, 1, H, W)`` ``O1``.
        motion: ``(B, 1, H, W)`` ``M1``; ``None`` means ``M1 = 0`` (stage 2).
        alpha, style: as :func:`photometric_loss` (``"original"`` normalises by ``O1`` alone).
    """
    recon = backward_warp(left2, flow_rig)[0]
    mask = visible if motion is None else visible * (1.0 - motion)
    norm_mask = visible if style == "original" else None
    return photometric_loss(left1, recon, mask, alpha, style, norm_mask)


def consistency_loss(flow_opt: Tensor, flow_rig: Tensor, motion: Tensor,
                     penalty: Literal["l1", "charbonnier"] = "l1") -> Tensor:
    """One-sided flow consistency ``l_con = 1/N sum_ij |F_opt - SG(F_rig')| (1 - M1)``.

    ``|.|`` is averaged over the two flow channels and ``N`` counts all pixels (the mask is not
    the normaliser, as in the paper and the original). No gradient reaches ``flow_rig``.

    Args:
        flow_opt: ``(B, 2, H, W)`` optical flow, pixels.
        flow_rig: ``(B, 2, H, W)`` rigid flow from the refined pose (detached here).
        motion: ``(B, 1, H, W)`` ``M1``.
        penalty: ``"l1"`` (paper) or ``"charbonnier"`` (original: ``(x^2 + 1e-6)^0.45``).
    """
    if flow_opt.shape != flow_rig.shape:
        raise ValueError(f"flow_opt {tuple(flow_opt.shape)} and flow_rig "
                         f"{tuple(flow_rig.shape)} differ")
    diff = flow_opt - flow_rig.detach()
    if penalty == "l1":
        error = diff.abs()
    elif penalty == "charbonnier":
        error = charbonnier(diff)
    else:
        raise ValueError(f"penalty must be 'l1' or 'charbonnier', got {penalty!r}")
    return (error * (1.0 - motion)).mean()
