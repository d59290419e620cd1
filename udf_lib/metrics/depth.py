"""Disparity (D1-all) and depth errors of Table 2 (``docs/metrics.md`` sections 3 and 4), and the
protocols that turn a disparity into an evaluated depth."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from .aggregation import Ratio, ratio_values
from .conventions import (ArrayLike, FL_PIXELS, FL_RELATIVE, KITTI_FOCAL_BY_WIDTH, UDF_BASELINE,
                          as_map, as_mask)


def disparity_outliers(pred: ArrayLike, gt: ArrayLike, strict: bool = False) -> np.ndarray:
    """The D1 outliers of one image, per pixel: ``(H, W)`` bool, True where
    ``|pred - gt| >= 3`` px **and** ``>= 5 %`` of ``gt`` (``strict=True``: ``>`` and ``>``, see
    :func:`disparity_errors`). A NaN or infinite prediction is an outlier. Pixels without
    ground truth (``gt <= 0``) get the 3 px test alone; :func:`disparity_errors` leaves them
    out."""
    gt_a = as_map(gt, "gt")
    pred_a = as_map(pred, "pred", gt_a.shape)
    err = np.abs(pred_a - gt_a)
    rel = err / np.where(gt_a > 0, gt_a, 1.0)
    # written so that a non-finite prediction is bad (a NaN fails every comparison)
    if strict:
        return ~((err <= FL_PIXELS) | (rel <= FL_RELATIVE))
    return ~((err < FL_PIXELS) | (rel < FL_RELATIVE))


def disparity_error_ratios(pred: ArrayLike, gt: ArrayLike, valid_noc: ArrayLike | None = None,
                           moving: ArrayLike | None = None, strict: bool = False
                           ) -> dict[str, Ratio]:
    """Disparity errors of one image as :class:`Ratio` (see :func:`disparity_errors`)."""
    gt_a = as_map(gt, "gt")
    shape = gt_a.shape
    pred_a = as_map(pred, "pred", shape)
    valid = gt_a > 0
    err = np.abs(pred_a - gt_a)
    bad = disparity_outliers(pred_a, gt_a, strict)

    def rate(m: np.ndarray) -> Ratio:
        return Ratio(float(bad[m].sum()), float(m.sum()), empty=0.0)

    out = {"epe": Ratio(float(err[valid].sum()), float(valid.sum())), "d1_all": rate(valid)}
    if valid_noc is not None:
        noc = as_mask(valid_noc, "valid_noc", shape)
        out["d1_noc"] = rate(valid & noc)
        out["d1_occ"] = rate(valid & ~noc)
    if moving is not None:
        mv = as_mask(moving, "moving", shape)
        out["d1_move"] = rate(valid & mv)
        out["d1_static"] = rate(valid & ~mv)
    return out


def disparity_errors(pred: ArrayLike, gt: ArrayLike, valid_noc: ArrayLike | None = None,
                     moving: ArrayLike | None = None, strict: bool = False) -> dict[str, float]:
    """Disparity errors of one image, as UDF's ``eval_disp_avg`` (docs/metrics.md §3).

    With ``err = |pred - gt|`` (pixels) on ``valid = gt > 0``, a pixel is bad (a D1 outlier)
    when ``err >= 3`` **and** ``err / gt >= 0.05`` (UDF / monodepth: ``>=``; ``strict=True``
    gives the KITTI devkit's ``>`` and ``>``; the two differ only for errors of exactly 3 px or
    5 %, e.g. on PNG-quantised predictions); a NaN or infinite prediction is bad.

    * ``epe`` = mean err over valid (NaN when no pixel is valid);
    * ``d1_all`` = bad fraction of valid (KITTI's D1-all, a fraction in [0, 1]);
    * ``d1_noc`` on valid and noc, ``d1_occ`` on valid and not noc (occluded only);
    * ``d1_move`` / ``d1_static`` on valid and Mv / not Mv (D1-fg / D1-bg analogues).

    Every rate is 0 when its mask is empty (UDF's guard).

    Args:
        pred: ``(H, W)`` predicted disparity in pixels at the GT resolution (a network's
            normalised disparity times the GT width).
        gt: ``(H, W)`` GT disparity in pixels (``disp_occ_0`` / 256); 0 = no ground truth.
        valid_noc: ``(H, W)`` non-occluded GT mask (``disp_noc_0 > 0``; the array itself may be
            passed), or None to leave out ``d1_noc`` / ``d1_occ``.
        moving: ``(H, W)`` moving-object mask (``obj_map > 0``), or None (KITTI 2012).
        strict: use the devkit's ``>`` instead of UDF's ``>=``.

    Returns:
        ``{"epe", "d1_all", ["d1_noc", "d1_occ"], ["d1_move", "d1_static"]}`` as floats.
    """
    return ratio_values(disparity_error_ratios(pred, gt, valid_noc, moving, strict))


@dataclass(frozen=True)
class DepthProtocol:
    """How depth is capped, masked, cropped and scaled before the errors (docs/metrics.md §4).

    Attributes:
        min_depth, max_depth: the cap in metres, ``[1e-3, 80]``.
        gt_out_of_range: what happens to GT depths outside the cap. ``"clamp"`` (UDF, the
            paper): set to the bound and kept, so GT beyond 80 m counts as 80 m. ``"keep"``
            (monodepth's KITTI split): left as they are. ``"mask"`` (Eigen split, monodepth 1
            and 2): pixels with GT outside ``(min_depth, max_depth)`` are excluded.
            The prediction is always clamped to the cap.
        crop: ``None`` (UDF: full image), ``"garg"`` or ``"eigen"``, see :func:`crop_mask`.
        median_scaling: scale the prediction by ``median(gt) / median(pred)`` over the evaluated
            pixels before clamping it (monodepth 2's monocular protocol). UDF: False.
    """

    min_depth: float = 1e-3
    max_depth: float = 80.0
    gt_out_of_range: Literal["clamp", "keep", "mask"] = "clamp"
    crop: Literal["garg", "eigen"] | None = None
    median_scaling: bool = False

    def __post_init__(self) -> None:
        if not 0 < self.min_depth < self.max_depth:
            raise ValueError(f"DepthProtocol needs 0 < min_depth < max_depth, got "
                             f"{self.min_depth}, {self.max_depth}")
        if self.gt_out_of_range not in ("clamp", "keep", "mask"):
            raise ValueError(f"DepthProtocol.gt_out_of_range must be 'clamp', 'keep' or 'mask', "
                             f"got {self.gt_out_of_range!r}")
        if self.crop not in (None, "garg", "eigen"):
            raise ValueError(f"DepthProtocol.crop must be None, 'garg' or 'eigen', "
                             f"got {self.crop!r}")


#: The paper's protocol (UDF, KITTI 2015 ``disp_occ_0``): clamp GT and prediction, no crop,
#: no median scaling.
UDF_DEPTH = DepthProtocol()
#: Monodepth's KITTI-split protocol: only the prediction is clamped (GT from ``disp_noc_0``).
MD1_KITTI_DEPTH = DepthProtocol(gt_out_of_range="keep")
#: The Eigen-split protocol (velodyne GT): GT outside the cap masked out, Garg crop.
EIGEN_DEPTH = DepthProtocol(gt_out_of_range="mask", crop="garg")


def kitti_focal_from_width(width: int) -> float:
    """UDF's focal length (pixels) for a KITTI image ``width`` (:data:`KITTI_FOCAL_BY_WIDTH`)."""
    if width not in KITTI_FOCAL_BY_WIDTH:
        raise ValueError(f"width {width} is not a KITTI image width "
                         f"{sorted(KITTI_FOCAL_BY_WIDTH)}; pass the focal length from the calib")
    return KITTI_FOCAL_BY_WIDTH[width]


def disparity_to_depth_for_eval(disp: ArrayLike, fx: float, baseline: float = UDF_BASELINE,
                                valid: ArrayLike | None = None) -> np.ndarray:
    """Depth (m) ``fx * baseline / disp`` exactly as UDF converts for evaluation (§4.2).

    Unlike :func:`udf_lib.geometry.disparity_to_depth` (which clamps disparity so that training
    never sees Inf), this keeps UDF's arithmetic so that the [1e-3, 80] m cap of
    :func:`depth_errors` acts as in the original: a zero disparity gives ``+inf`` (capped to
    80 m), a negative one a negative depth (capped to 1e-3 m).

    Args:
        disp: ``(H, W)`` disparity in pixels.
        fx: focal length in pixels (UDF: :func:`kitti_focal_from_width`).
        baseline: metres (UDF: 0.54; the true KITTI baseline is about 0.5327).
        valid: for ground truth, the ``(H, W)`` valid mask (``disp > 0``): as UDF, invalid
            pixels get ``disp + 1`` so that the division is finite (they are masked out later).
            None for predictions.

    Returns:
        ``(H, W)`` float64 depth in metres.
    """
    d = as_map(disp, "disp")
    if valid is not None:
        d = d + (1.0 - as_mask(valid, "valid", d.shape))
    with np.errstate(divide="ignore"):
        return fx * baseline / d


def crop_mask(h: int, w: int, crop: Literal["garg", "eigen"]) -> np.ndarray:
    """``(h, w)`` boolean mask of the Garg or Eigen evaluation crop (docs/metrics.md §4.4).

    Garg: rows ``[int(0.40810811 h), int(0.99189189 h))``; Eigen: rows
    ``[int(0.3324324 h), int(0.91351351 h))``; both: cols ``[int(0.03594771 w),
    int(0.96405229 w))`` (``[153:371, 44:1197]`` for Garg on 375 x 1242).
    """
    rows = {"garg": (0.40810811, 0.99189189), "eigen": (0.3324324, 0.91351351)}
    if crop not in rows:
        raise ValueError(f"crop must be 'garg' or 'eigen', got {crop!r}")
    top, bottom = rows[crop]
    m = np.zeros((h, w), dtype=bool)
    m[int(top * h):int(bottom * h), int(0.03594771 * w):int(0.96405229 * w)] = True
    return m


def depth_errors(pred: ArrayLike, gt: ArrayLike, valid: ArrayLike | None = None,
                 protocol: DepthProtocol = UDF_DEPTH) -> dict[str, float]:
    """Depth errors of one image (docs/metrics.md §4.1), under ``protocol`` (default: the paper's).

    On the evaluated pixels, with g the GT and p the predicted depth (metres) after the
    protocol's cap:

    * ``abs_rel`` = mean(|g - p| / g), ``sq_rel`` = mean((g - p)^2 / g);
    * ``rmse`` = sqrt(mean((g - p)^2)) (m), ``rmse_log`` = sqrt(mean((ln g - ln p)^2));
    * ``a1``, ``a2``, ``a3`` = fraction with max(g / p, p / g) **<** 1.25, 1.25^2, 1.25^3.

    The paper's protocol (:data:`UDF_DEPTH`): both GT and prediction are clamped to
    [1e-3, 80] m (not masked), no crop, no median scaling. Average the per-image dicts with
    :func:`aggregate_images` (depth is never pixel-pooled).

    Args:
        pred: ``(H, W)`` predicted depth in metres at the GT resolution.
        gt: ``(H, W)`` GT depth in metres.
        valid: ``(H, W)`` GT mask (UDF: ``gt_disp > 0``); None: ``gt > 0`` and finite.
        protocol: a :class:`DepthProtocol`.

    Returns:
        ``{"abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"}`` as floats; all NaN when
        no pixel is evaluated.
    """
    g = as_map(gt, "gt")
    p = as_map(pred, "pred", g.shape)
    m = as_mask(valid, "valid", g.shape) if valid is not None else np.isfinite(g) & (g > 0)
    lo, hi = protocol.min_depth, protocol.max_depth
    if protocol.gt_out_of_range == "clamp":
        g = np.clip(g, lo, hi)
    elif protocol.gt_out_of_range == "mask":
        m = m & (g > lo) & (g < hi)
    if protocol.crop is not None:
        m = m & crop_mask(*g.shape, protocol.crop)
    g, p = g[m], p[m]
    keys = ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")
    if g.size == 0:
        return dict.fromkeys(keys, math.nan)
    if protocol.median_scaling:
        p = p * (np.median(g) / np.median(p))
    p = np.clip(p, lo, hi)
    ratio = np.maximum(g / p, p / g)
    diff = g - p
    values = (np.mean(np.abs(diff) / g), np.mean(diff ** 2 / g), np.sqrt(np.mean(diff ** 2)),
              np.sqrt(np.mean((np.log(g) - np.log(p)) ** 2)),
              np.mean(ratio < 1.25), np.mean(ratio < 1.25 ** 2), np.mean(ratio < 1.25 ** 3))
    return {k: float(v) for k, v in zip(keys, values)}
