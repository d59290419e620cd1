"""The unsupervised losses of the paper ("Unsupervised Losses") and one total per training stage.

Building blocks (each a pure function of tensors at one scale):

* :func:`ssim`, :func:`dssim`: SSIM on 3x3 mean windows, ``C1 = 0.01^2``, ``C2 = 0.03^2``.
* :func:`photometric_loss`: the paper's ``Psi(L1, L~1, O)``, SSIM/L1 mix normalised by the mask.
* :func:`smoothness_loss`: edge-aware second-order smoothness (``l_opt-sm``, and the stereo
  disparity smoothness).
* :func:`stereo_loss`: the stereo loss of Godard et al. as the original code builds it (image
  reconstruction both ways with occlusion masks, disparity smoothness, left-right consistency).
* :func:`rigid_loss`: one term ``Psi(L1, L~1^rig, O1 (1 - M1))`` of ``l_rig``.
* :func:`consistency_loss`: the one-sided ``l_con`` with a stop-gradient on the rigid flow.

Totals, summed (not averaged) over the pyramid scales as in the original code:

* :func:`stage1_loss`: ``l_opt-ph + lambda_sm l_opt-sm`` (PWC-Flow alone);
* :func:`stage2_loss`: ``lambda_st l_st + lambda_rig l_rig^1`` with ``M1 = 0`` (PWC-Disp and
  MotionNet);
* :func:`stage3_loss`: ``l_opt-ph + lambda_sm l_opt-sm + lambda_st l_st + lambda_rig l_rig +
  lambda_con l_con`` (everything; optionally ``+ lambda_move l_opt-ph^M``, not in the paper).

Inputs over scales are lists, finest first: scale ``s`` has size ``(H / 2^s, W / 2^s)``; flows
and disparities are in pixels of their own scale, intrinsics are those of that scale
(:func:`intrinsics_pyramid`), depths are in metres (:func:`depth_pyramid`). Visibility masks
``O1`` are :func:`udf_lib.warp.occlusion_mask` of the backward flow ``F21`` of that scale.

Every masked mean divides by ``max(sum(mask), EPS)`` (the ``"original"`` photometric style by
``max(mean(O), EPS)``): an all-zero mask gives a zero loss and a zero gradient, never NaN (the
original code divides by ``mean(O)`` with no floor in the temporal terms). Differences between
the paper and the original code are :class:`LossConfig` options; :meth:`LossConfig.original`
selects all of the code's choices.
"""
from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Literal, Sequence, Union

import torch
import torch.nn.functional as F
from torch import Tensor

from .consistency import PAPER_DELTA, ORIGINAL_DELTA, VISIBLE_THRESHOLD, motion_mask
from .geometry import disparity_to_depth, rigid_flow, scale_intrinsics
from .warp import backward_warp, occlusion_mask

__all__ = [
    "EPS",
    "SSIM_C1",
    "SSIM_C2",
    "ORIGINAL_SMOOTH_FLOW_SCALE",
    "CHARBONNIER_EXPONENT",
    "CHARBONNIER_EPS",
    "LossConfig",
    "image_pyramid",
    "intrinsics_pyramid",
    "depth_pyramid",
    "masked_mean",
    "box_mean3",
    "ssim",
    "dssim",
    "photometric_loss",
    "smoothness_loss",
    "charbonnier",
    "stereo_loss",
    "rigid_loss",
    "consistency_loss",
    "stage1_loss",
    "stage2_loss",
    "stage3_loss",
    "POSE_GATE_MARGIN",
    "pose_beats_identity",
    "pose_rivals_flow",
    "gate_gradient",
    "CENSUS_RADIUS",
    "census_transform",
    "census_loss",
]

#: Floor of every normaliser ``sum(mask)``.
EPS = 1e-8
#: SSIM stabilisers (intensities in [0, 1]).
SSIM_C1 = 0.01 ** 2
SSIM_C2 = 0.03 ** 2
#: The original code's flow smoothness equals the paper's formula times 1/40: it smooths
#: ``F / 20`` and averages (instead of sums) the x and y terms.
ORIGINAL_SMOOTH_FLOW_SCALE = 1.0 / 40.0
#: The original code's generalised Charbonnier ``(x^2 + eps^2)^a`` used by its ``l_con``.
CHARBONNIER_EXPONENT = 0.45
CHARBONNIER_EPS = 1e-3

Style = Literal["paper", "original"]
Scalar = Union[float, Tensor]


@dataclass(frozen=True)
class LossConfig:
    """Weights and variants of the losses. Defaults are the paper's
    ``[lambda_sm, lambda_st, lambda_rig, lambda_con, alpha, beta, delta] =
    [10, 1, 10, 0.01, 0.85, 10, 3]``.

    Attributes:
        lambda_sm, lambda_st, lambda_rig, lambda_con: weights of ``l_opt-sm``, ``l_st``,
            ``l_rig``, ``l_con`` in the total.
        alpha: SSIM weight in ``Psi`` (the L1 weight is ``1 - alpha``).
        beta: edge weight in the smoothness, ``exp(-beta |dI|)``.
        delta: motion threshold of ``M1`` in full-resolution pixels (original code: 4).
        visible_threshold: ``O1 >= visible_threshold`` is non-occluded in ``M1`` (code: 0.5).
        stereo_smooth_weight, stereo_lr_weight: weights of the disparity smoothness and the
            left-right consistency inside ``l_st`` (Godard et al.; the original code's 10 and 1).
        photometric: ``"paper"``: ``Psi = sum(e * mask) / sum(mask)`` with the per-pixel error
            ``e`` of SSIM (reflect-padded so every pixel has one) and L1. ``"original"``: SSIM on
            the mask-multiplied images (valid windows), and in ``l_rig`` the normaliser is
            ``mean(O1)`` although the error is multiplied by ``O1 (1 - M1)``.
        smooth_flow_scale: multiplies ``l_opt-sm``; 1 is the paper's formula,
            :data:`ORIGINAL_SMOOTH_FLOW_SCALE` (1/40) the original code.
        consistency_penalty: ``"l1"`` (paper) or ``"charbonnier"`` (code:
            ``(x^2 + 1e-6)^0.45``), both over ``1 - M1`` and averaged over all pixels.
        stereo_scale_weights: ``"paper"`` weighs the disparity smoothness of scale ``s`` by
            ``1 / 2^s``; ``"original"`` reproduces the code, which indexes its 8 terms (4 x, then
            4 y) by ``i = 0..7`` and divides each by ``2^i`` (y terms get 1/16 .. 1/128).
        rig1_depth_gradient: in stage 3, let ``l_rig^1`` (MotionNet pose) also train the depth.
            The paper says ``l_rig^1`` is there to supervise MotionNet; the code stops the depth
            gradient in it (``False``, the default). In stage 2 it always trains both.
        lambda_move: weight of ``l_opt-ph^M = Psi(L1, L~1, O1 M1)`` in stage 3, the optical
            flow's photometric error averaged over the moving region alone. Not in the paper
            (0, the default, is the paper's loss): ``l_opt-ph`` averages over all visible pixels,
            so moving objects (a few percent of them) steer the flow little, while the motion
            mask of claim 6 can be no better than the flow on them. ``lambda_move = 1`` gives
            the moving region the weight it would have if it filled the image.
    """

    lambda_sm: float = 10.0
    lambda_st: float = 1.0
    lambda_rig: float = 10.0
    lambda_con: float = 0.01
    alpha: float = 0.85
    beta: float = 10.0
    delta: float = PAPER_DELTA
    visible_threshold: float = VISIBLE_THRESHOLD
    stereo_smooth_weight: float = 10.0
    stereo_lr_weight: float = 1.0
    photometric: Style = "paper"
    smooth_flow_scale: float = 1.0
    consistency_penalty: Literal["l1", "charbonnier"] = "l1"
    stereo_scale_weights: Style = "paper"
    rig1_depth_gradient: bool = False
    lambda_move: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, float) and not value >= 0.0:
                raise ValueError(f"LossConfig.{f.name} must be a number >= 0, got {value}")
        if not self.alpha <= 1.0:
            raise ValueError(f"LossConfig.alpha must be in [0, 1], got {self.alpha}")
        for name, allowed in (("photometric", ("paper", "original")),
                              ("consistency_penalty", ("l1", "charbonnier")),
                              ("stereo_scale_weights", ("paper", "original"))):
            if getattr(self, name) not in allowed:
                raise ValueError(f"LossConfig.{name} must be one of {allowed}, "
                                 f"got {getattr(self, name)!r}")

    @classmethod
    def original(cls) -> "LossConfig":
        """Every choice of the original TensorFlow code (``original_code_notes.md`` section 5)."""
        return cls(delta=ORIGINAL_DELTA, photometric="original",
                   smooth_flow_scale=ORIGINAL_SMOOTH_FLOW_SCALE,
                   consistency_penalty="charbonnier", stereo_scale_weights="original")


# --------------------------------------------------------------------------- pyramids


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
    _check_lists(disparities=disparities, intrinsics=intrinsics)
    return [disparity_to_depth(d[:, :1], K[:, 0, 0], baseline)
            for d, K in zip(disparities, intrinsics)]


# --------------------------------------------------------------------------- building blocks


def _check_lists(**lists: Sequence[Tensor]) -> int:
    lengths = {name: len(v) for name, v in lists.items()}
    n = next(iter(lengths.values()))
    if n == 0 or any(k != n for k in lengths.values()):
        raise ValueError(f"inputs over scales must be non-empty lists of one length, got {lengths}")
    return n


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
    n = _check_lists(left=left, right=right, disparities=disparities)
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


# --------------------------------------------------------------------------- stage totals


def _flow_photometric(left1: Tensor, left2: Tensor, flow: Tensor, visible: Tensor,
                      config: LossConfig) -> Tensor:
    recon = backward_warp(left2, flow)[0]
    return photometric_loss(left1, recon, visible, config.alpha, config.photometric)


def stage1_loss(left1: Sequence[Tensor], left2: Sequence[Tensor], flow12: Sequence[Tensor],
                visible1: Sequence[Tensor], config: LossConfig = LossConfig()
                ) -> tuple[Tensor, dict[str, Tensor]]:
    """Stage 1 (PWC-Flow alone): ``l_opt-ph + lambda_sm l_opt-sm``, summed over scales.

    No motion mask exists yet: the smoothness covers the whole image (``M1 = 1``), as the original
    code's flow mode, which applies it unmasked.

    Args:
        left1, left2: per scale ``(B, 3, h, w)`` frames 1 and 2 (:func:`image_pyramid`).
        flow12: per scale ``(B, 2, h, w)`` flow 1 -> 2 in pixels of that scale (PWC-Flow).
        visible1: per scale ``(B, 1, h, w)`` ``O1`` (``occlusion_mask`` of ``F21``).
        config: weights and variants.

    Returns:
        ``(total, {"opt_ph", "opt_sm", "total"})``, terms unweighted.
    """
    _check_lists(left1=left1, left2=left2, flow12=flow12, visible1=visible1)
    opt_ph = opt_sm = 0.0
    for img1, img2, flow, vis in zip(left1, left2, flow12, visible1):
        opt_ph = opt_ph + _flow_photometric(img1, img2, flow, vis, config)
        opt_sm = opt_sm + config.smooth_flow_scale * smoothness_loss(flow, img1, None, config.beta)
    total = opt_ph + config.lambda_sm * opt_sm
    return total, {"opt_ph": opt_ph, "opt_sm": opt_sm, "total": total}


def stage2_loss(left1: Sequence[Tensor], right1: Sequence[Tensor], left2: Sequence[Tensor],
                disp1: Sequence[Tensor], depth1: Sequence[Tensor], K: Sequence[Tensor],
                T12: Tensor, visible1: Sequence[Tensor], config: LossConfig = LossConfig()
                ) -> tuple[Tensor, dict[str, Tensor]]:
    """Stage 2 (PWC-Disp and MotionNet, flow frozen): ``lambda_st l_st + lambda_rig l_rig^1`` with
    ``M1 = 0``: no rigid alignment and no motion mask, ``l_rig^1 = sum_s Psi(L1, warp(L2,
    F_rig(D1, T12)), O1)``. Gradient reaches the depth and the pose.

    Args:
        left1, right1, left2: per scale ``(B, 3, h, w)`` images.
        disp1: per scale ``(B, 2, h, w)`` disparities of ``(L1, R1)`` in pixels (PWC-Disp).
        depth1: per scale ``(B, 1, h, w)`` depth of ``L1`` in metres (:func:`depth_pyramid`).
        K: per scale ``(B, 3, 3)`` intrinsics (:func:`intrinsics_pyramid`).
        T12: ``(B, 4, 4)`` MotionNet pose.
        visible1: per scale ``O1`` from the frozen flow network's ``F21``.
        config: weights and variants.

    Returns:
        ``(total, {"st", "st_image", "st_smooth", "st_lr", "rig1", "total"})``, terms unweighted.
    """
    _check_lists(left1=left1, right1=right1, left2=left2, disp1=disp1, depth1=depth1, K=K,
                 visible1=visible1)
    st, st_terms = stereo_loss(left1, right1, disp1, config)
    rig1 = 0.0
    for img1, img2, depth, Ks, vis in zip(left1, left2, depth1, K, visible1):
        rig1 = rig1 + rigid_loss(img1, img2, rigid_flow(depth, T12, Ks), vis, None,
                                 config.alpha, config.photometric)
    total = config.lambda_st * st + config.lambda_rig * rig1
    return total, {"st": st, **st_terms, "rig1": rig1, "total": total}


#: The margin of the depth gates: how much better than standing still the pose must reconstruct
#: frame 1 (:func:`pose_beats_identity`: a 10 % lower photometric error), or how much worse
#: than the optical flow it may (:func:`pose_rivals_flow`: at most 10 % higher).
POSE_GATE_MARGIN = 0.1


def _reconstruction_l1(left1: Tensor, left2: Tensor, flow: Tensor, visible1: Tensor) -> Tensor:
    """``(B,)`` per-sample ``mean |L1 - warp(L2, F)| O1`` (no gradient)."""
    recon = backward_warp(left2, flow)[0]
    weight = visible1.expand_as(left1)
    den = weight.sum(dim=(1, 2, 3)).clamp(min=EPS)
    return ((recon - left1).abs() * weight).sum(dim=(1, 2, 3)) / den


def pose_beats_identity(left1: Tensor, left2: Tensor, depth1: Tensor, T12: Tensor, K: Tensor,
                        visible1: Tensor, margin: float = POSE_GATE_MARGIN) -> Tensor:
    """Per sample: does the rigid flow of ``(D1, T12)`` reconstruct ``L1`` from ``L2`` better
    than no motion at all? ``mean |L1 - warp(L2, F_rig)| O1 < (1 - margin) mean |L1 - L2| O1``.

    The measured criterion of ``TrainConfig.rigid_depth_gate``: while MotionNet still predicts
    a wrong pose, the rigid term ``l_rig^1`` pulls the depth towards whatever makes that pose
    fit (RESULTS.md, claim 4: Stereo-only D1 15.7 % against 24.4 % with the rigid term); once
    the pose explains the images better than standing still, its pull carries information.
    No gradient.

    Args:
        left1, left2: ``(B, 3, H, W)`` frames 1 and 2.
        depth1: ``(B, 1, H, W)`` depth of ``L1`` (metres); T12: ``(B, 4, 4)``; K: ``(B, 3, 3)``.
        visible1: ``(B, 1, H, W)`` ``O1``.
        margin: the required relative improvement.

    Returns:
        ``(B,)`` bool.
    """
    with torch.no_grad():
        pose_err = _reconstruction_l1(left1, left2, rigid_flow(depth1, T12, K), visible1)
        still_err = _reconstruction_l1(left1, left2, torch.zeros_like(left1[:, :2]), visible1)
        return pose_err < (1.0 - margin) * still_err


def pose_rivals_flow(left1: Tensor, left2: Tensor, depth1: Tensor, T12: Tensor, K: Tensor,
                     flow12: Tensor, visible1: Tensor, margin: float = POSE_GATE_MARGIN) -> Tensor:
    """Per sample: does the rigid flow of ``(D1, T12)`` reconstruct ``L1`` from ``L2`` nearly as
    well as the optical flow does? ``mean |L1 - warp(L2, F_rig)| O1 < (1 + margin) mean |L1 -
    warp(L2, F_opt)| O1``.

    A stricter criterion for ``TrainConfig.rigid_depth_gate`` than :func:`pose_beats_identity`:
    the optical flow (trained in stage 1) is the measured yardstick of how well a motion can
    explain the pair. The rigid flow reaches it only when the pose and the depth are both nearly
    right (static scenes; moving objects keep it a little above), so the rigid term moves the
    depth only to refine a solution that already fits, never to make a wrong pose fit. No
    gradient.

    Args:
        left1, left2: ``(B, 3, H, W)`` frames 1 and 2.
        depth1: ``(B, 1, H, W)`` depth of ``L1`` (metres); T12: ``(B, 4, 4)``; K: ``(B, 3, 3)``.
        flow12: ``(B, 2, H, W)`` the optical flow ``F12`` (pixels).
        visible1: ``(B, 1, H, W)`` ``O1``.
        margin: the allowed relative excess over the optical flow's error.

    Returns:
        ``(B,)`` bool.
    """
    with torch.no_grad():
        rigid_err = _reconstruction_l1(left1, left2, rigid_flow(depth1, T12, K), visible1)
        flow_err = _reconstruction_l1(left1, left2, flow12, visible1)
        return rigid_err < (1.0 + margin) * flow_err


def gate_gradient(xs: Sequence[Tensor], gate: Tensor) -> list[Tensor]:
    """``xs`` with their values unchanged and their gradient kept only for the samples where
    ``gate`` ``(B,)`` is true (``g x + (1 - g) SG(x)``)."""
    g = gate.to(xs[0].dtype).view(-1, *([1] * (xs[0].dim() - 1)))
    return [g * x + (1.0 - g) * x.detach() for x in xs]


def stage3_loss(left1: Sequence[Tensor], right1: Sequence[Tensor], left2: Sequence[Tensor],
                flow12: Sequence[Tensor], disp1: Sequence[Tensor], depth1: Sequence[Tensor],
                K: Sequence[Tensor], T12: Tensor, T12_refined: Tensor,
                visible1: Sequence[Tensor], config: LossConfig = LossConfig()
                ) -> tuple[Tensor, dict[str, Tensor]]:
    """Stage 3 (everything): ``l_opt-ph + lambda_sm l_opt-sm + lambda_st l_st + lambda_rig l_rig +
    lambda_con l_con`` (``+ lambda_move l_opt-ph^M`` where ``config.lambda_move > 0``), summed
    over scales.

    At scale ``s``: ``F_rig' = F_rig(D1, SG(T'12))`` (gradient to the depth only), ``F_rig =
    F_rig(D1, T12)`` (to the pose; the depth is detached unless
    ``config.rig1_depth_gradient``), ``M1 = motion_mask(F_opt, F_rig', O1, delta, s)``;
    ``l_opt-sm`` is masked by ``M1`` (the moving region), ``l_rig = Psi(.., F_rig, O1 (1 - M1)) +
    Psi(.., F_rig', O1 (1 - M1))`` and ``l_con`` pulls ``F_opt`` towards ``SG(F_rig')`` on
    ``1 - M1``.

    Args:
        left1, right1, left2: per scale ``(B, 3, h, w)`` images.
        flow12: per scale ``(B, 2, h, w)`` optical flow in pixels of that scale.
        disp1: per scale ``(B, 2, h, w)`` disparities of ``(L1, R1)``, pixels.
        depth1: per scale ``(B, 1, h, w)`` depth of ``L1``, metres.
        K: per scale ``(B, 3, 3)`` intrinsics.
        T12: ``(B, 4, 4)`` MotionNet pose; T12_refined: ``(B, 4, 4)`` :func:`refine_pose` output.
        visible1: per scale ``O1``.
        config: weights and variants.

    Returns:
        ``(total, {"opt_ph", "opt_sm", "st", "st_image", "st_smooth", "st_lr", "rig1", "rig2",
        "rig", "con", "total"})``, terms unweighted; with ``config.lambda_move > 0`` also
        ``"opt_ph_move"`` (``l_opt-ph^M``, added to the total with that weight).
    """
    _check_lists(left1=left1, right1=right1, left2=left2, flow12=flow12, disp1=disp1,
                 depth1=depth1, K=K, visible1=visible1)
    st, st_terms = stereo_loss(left1, right1, disp1, config)
    T_ref = T12_refined.detach()
    opt_ph = opt_sm = rig1 = rig2 = con = opt_ph_move = 0.0
    for s, (img1, img2, flow, depth, Ks, vis) in enumerate(
            zip(left1, left2, flow12, depth1, K, visible1)):
        flow_rig_ref = rigid_flow(depth, T_ref, Ks)
        depth_pose = depth if config.rig1_depth_gradient else depth.detach()
        flow_rig = rigid_flow(depth_pose, T12, Ks)
        moving = motion_mask(flow, flow_rig_ref, vis, config.delta, s, config.visible_threshold)
        recon = backward_warp(img2, flow)[0]
        opt_ph = opt_ph + photometric_loss(img1, recon, vis, config.alpha, config.photometric)
        if config.lambda_move:
            opt_ph_move = opt_ph_move + photometric_loss(img1, recon, vis * moving, config.alpha,
                                                         config.photometric)
        opt_sm = opt_sm + config.smooth_flow_scale * smoothness_loss(flow, img1, moving,
                                                                     config.beta)
        rig1 = rig1 + rigid_loss(img1, img2, flow_rig, vis, moving, config.alpha,
                                 config.photometric)
        rig2 = rig2 + rigid_loss(img1, img2, flow_rig_ref, vis, moving, config.alpha,
                                 config.photometric)
        con = con + consistency_loss(flow, flow_rig_ref, moving, config.consistency_penalty)
    rig = rig1 + rig2
    total = (opt_ph + config.lambda_sm * opt_sm + config.lambda_st * st
             + config.lambda_rig * rig + config.lambda_con * con)
    terms = {"opt_ph": opt_ph, "opt_sm": opt_sm, "st": st, **st_terms, "rig1": rig1,
             "rig2": rig2, "rig": rig, "con": con}
    if config.lambda_move:
        total = total + config.lambda_move * opt_ph_move
        terms["opt_ph_move"] = opt_ph_move
    terms["total"] = total
    return total, terms


# --------------------------------------------------------------------------- census (UnFlow)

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
    interior = torch.zeros_like(mask)
    interior[..., radius:h - radius, radius:w - radius] = 1.0
    return masked_mean(distance, mask * interior)
