"""Every metric of the paper's tables, as pure functions: arrays in, floats out.

The definitions follow ``shared/reference/metrics.md`` (read from the original UnDepthflow
evaluation code, "UDF", which produced the paper's numbers; where the KITTI devkit differs, the
devkit's choice is an option):

* Table 1, optical flow (§2): :func:`flow_errors`, :func:`flow_error_ratios`;
* Table 2, disparity (§3): :func:`disparity_errors`, :func:`disparity_error_ratios`;
* Table 2, depth (§4): :func:`depth_errors` under a :class:`DepthProtocol`, with
  :func:`disparity_to_depth_for_eval`;
* Table 3, odometry ATE on 5-frame snippets (§5.1): :func:`snippet_ate`,
  :func:`ate_over_snippets` (trajectories from :func:`chain_relative_poses`);
* Table 4, KITTI odometry t_err / r_err (§5.2): :func:`kitti_odometry_errors`;
* Table 5, motion segmentation (§6): :func:`segmentation_scores`;
* the region-R statistic of the paper's "Rigid Alignment" section:
  :func:`moving_fraction_in_region`.

Inputs are numpy arrays or torch tensors (any float dtype; moved to the CPU and computed in
float64) at the ground truth's resolution, laid out as KITTI stores them: images ``(H, W)``,
flow ``(H, W, 2)`` with channel 0 horizontal (u) and 1 vertical (v), in pixels. A network's
``(1, 2, H, W)`` flow becomes ``flow[0].permute(1, 2, 0)``. Masks are boolean or numeric; a
numeric mask means ``value > 0``, so a KITTI ``obj_map`` or ``disp_noc`` array may be passed as
it is read.

Dataset aggregation. The paper (UDF) computes every flow, disparity, depth and segmentation
metric **per image and then takes the mean over images**; the KITTI devkit instead **pools**
errors and pixel counts over all images before dividing. Flow, disparity and the region-R
statistic therefore also come as :class:`Ratio` objects (numerator and denominator kept apart)
and :func:`aggregate_images` offers both: ``pooled=False`` (default, the paper's) or
``pooled=True`` (the devkit's).

Every returned dict is keyed by the part of the fixed JSON key (:data:`METRIC_KEYS`) after the
dot, so a caller writes ``prefix_keys("flow", flow_errors(...))``.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Literal, Union

import numpy as np
import torch

__all__ = [
    "METRIC_KEYS",
    "FL_PIXELS",
    "FL_RELATIVE",
    "UDF_BASELINE",
    "KITTI_FOCAL_BY_WIDTH",
    "ODOMETRY_LENGTHS",
    "Ratio",
    "aggregate_images",
    "prefix_keys",
    "flow_error_ratios",
    "flow_errors",
    "disparity_error_ratios",
    "disparity_errors",
    "DepthProtocol",
    "UDF_DEPTH",
    "MD1_KITTI_DEPTH",
    "EIGEN_DEPTH",
    "kitti_focal_from_width",
    "disparity_to_depth_for_eval",
    "crop_mask",
    "depth_errors",
    "relative_poses",
    "chain_relative_poses",
    "trajectory_snippets",
    "snippet_ate",
    "ate_over_snippets",
    "kitti_odometry_errors",
    "segmentation_scores",
    "moving_fraction_in_region_ratio",
    "moving_fraction_in_region",
]

#: The fixed JSON keys of the evaluation (issue 7, item 5). Fractions are fractions (Fl-all and
#: D1-all in [0, 1]); EPE and ATE in pixels / metres; ``odometry.t_err`` in percent and
#: ``odometry.r_err`` in degrees per 100 m. Where several rows are evaluated, each key gets a
#: row prefix (``rigid_align.flow.epe_static``).
METRIC_KEYS: tuple[str, ...] = (
    "flow.epe_all", "flow.epe_noc", "flow.epe_occ", "flow.epe_move", "flow.epe_static",
    "flow.fl_all",
    "depth.abs_rel", "depth.sq_rel", "depth.rmse", "depth.rmse_log",
    "depth.a1", "depth.a2", "depth.a3",
    "disp.d1_all",
    "mask.pixel_acc", "mask.mean_acc", "mask.mean_iou", "mask.fw_iou",
    "odometry.ate_mean", "odometry.ate_std", "odometry.t_err", "odometry.r_err",
)

#: Fl / D1 outlier thresholds: end-point error above 3 px and above 5 % of the GT magnitude.
FL_PIXELS = 3.0
FL_RELATIVE = 0.05
#: Stereo baseline (m) that UDF (and monodepth) use to turn disparity into depth; the true KITTI
#: baseline is about 0.5327 m (metrics.md §1.4, §4.2).
UDF_BASELINE = 0.54
#: UDF's focal length (px) by KITTI image width; depth evaluation does not read the calibration.
KITTI_FOCAL_BY_WIDTH: Mapping[int, float] = {1242: 721.5377, 1241: 718.856, 1224: 707.0493,
                                             1238: 718.3351}
#: Segment lengths (m) of the KITTI odometry metric.
ODOMETRY_LENGTHS: tuple[float, ...] = (100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0)

ArrayLike = Union[np.ndarray, torch.Tensor]


# --------------------------------------------------------------------------------------------
# inputs


def _array(x: ArrayLike, name: str) -> np.ndarray:
    """``x`` as a float64 numpy array (torch tensors are detached and moved to the CPU)."""
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().numpy()
    if not isinstance(x, np.ndarray):
        raise TypeError(f"{name} must be a numpy array or a torch tensor, got {type(x).__name__}")
    if x.dtype == bool:
        return x.astype(np.float64)
    if not (np.issubdtype(x.dtype, np.floating) or np.issubdtype(x.dtype, np.integer)):
        raise TypeError(f"{name} must hold numbers, got dtype {x.dtype}")
    return x.astype(np.float64)


def _image(x: ArrayLike, name: str, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """An ``(H, W)`` float64 map, checked against ``shape`` when given."""
    a = _array(x, name)
    if a.ndim != 2:
        raise ValueError(f"{name} must have shape (H, W), got {a.shape}")
    if shape is not None and a.shape != shape:
        raise ValueError(f"{name} has shape {a.shape}, expected {shape}")
    return a


def _mask(x: ArrayLike, name: str, shape: tuple[int, ...]) -> np.ndarray:
    """An ``(H, W)`` boolean mask: booleans as they are, numbers as ``value > 0``."""
    return _image(x, name, shape) > 0


def _flow(x: ArrayLike, name: str) -> np.ndarray:
    a = _array(x, name)
    if a.ndim != 3 or a.shape[2] != 2:
        raise ValueError(f"{name} must have shape (H, W, 2) (u, v in pixels), got {a.shape}; "
                         f"a (1, 2, H, W) network flow is flow[0].permute(1, 2, 0)")
    return a


def _poses(x: ArrayLike, name: str) -> np.ndarray:
    """``(N, 4, 4)`` poses from ``(N, 4, 4)`` or ``(N, 3, 4)`` (KITTI's 3x4 rows)."""
    a = _array(x, name)
    if a.ndim != 3 or a.shape[1:] not in ((4, 4), (3, 4)):
        raise ValueError(f"{name} must have shape (N, 4, 4) or (N, 3, 4), got {a.shape}")
    if a.shape[1] == 3:
        bottom = np.broadcast_to(np.array([0.0, 0.0, 0.0, 1.0]), (a.shape[0], 1, 4))
        a = np.concatenate([a, bottom], axis=1)
    return a


# --------------------------------------------------------------------------------------------
# aggregation over images


@dataclass(frozen=True)
class Ratio:
    """One metric of one image as ``num / den``, kept apart so that images can be pooled.

    Attributes:
        num: numerator (a sum of errors or a count of outliers).
        den: denominator (a pixel count).
        min_den: the denominator is floored at this before dividing (UDF's ``epe_occ``: 1).
        empty: the value when the (floored) denominator is 0: NaN where UDF divides 0 by 0
            (``epe_move`` of an image without moving pixels), 0 where UDF guards (D1 rates).
    """

    num: float
    den: float
    min_den: float = 0.0
    empty: float = math.nan

    def value(self) -> float:
        den = max(self.den, self.min_den)
        return self.num / den if den > 0 else self.empty

    def __add__(self, other: Ratio) -> Ratio:
        same_empty = (self.empty == other.empty
                      or (math.isnan(self.empty) and math.isnan(other.empty)))
        if self.min_den != other.min_den or not same_empty:
            raise ValueError(f"cannot pool ratios of different metrics: {self} + {other}")
        return Ratio(self.num + other.num, self.den + other.den, self.min_den, self.empty)


def aggregate_images(per_image: Sequence[Mapping[str, Ratio | float]], pooled: bool = False,
                     skip_nan: bool = True) -> dict[str, float]:
    """Dataset value of every metric from the per-image results.

    Args:
        per_image: one dict per image, all with the same keys; values are :class:`Ratio`
            (flow, disparity, region R) or floats (depth, segmentation).
        pooled: ``False`` (default, the paper's / UDF's): arithmetic mean of the per-image
            values. ``True`` (KITTI devkit): sum numerators and denominators over all images,
            then divide; needs :class:`Ratio` values.
        skip_nan: with ``pooled=False``, leave out images where a metric is NaN (e.g.
            ``epe_move`` of an image without moving pixels), NaN if no image has it. UDF's
            plain ``np.mean`` would return NaN instead; on KITTI 2015 every image has moving
            pixels, so both agree there. ``False`` reproduces the plain mean.

    Returns:
        ``{key: float}``.
    """
    if len(per_image) == 0:
        raise ValueError("per_image is empty: no image to aggregate")
    keys = list(per_image[0])
    for i, d in enumerate(per_image):
        if set(d) != set(keys):
            raise ValueError(f"per_image[{i}] has keys {sorted(d)}, "
                             f"per_image[0] has {sorted(keys)}")
    out: dict[str, float] = {}
    for k in keys:
        values = [d[k] for d in per_image]
        if pooled:
            if not all(isinstance(v, Ratio) for v in values):
                raise ValueError(f"pooled aggregation of {k!r} needs Ratio values (use the "
                                 f"*_ratios functions); {k!r} has floats")
            total = values[0]
            for v in values[1:]:
                total = total + v
            out[k] = float(total.value())
        else:
            xs = np.array([v.value() if isinstance(v, Ratio) else float(v) for v in values])
            if skip_nan:
                xs = xs[~np.isnan(xs)]
            out[k] = float(xs.mean()) if xs.size else math.nan
    return out


def prefix_keys(prefix: str, values: Mapping[str, float]) -> dict[str, float]:
    """``{"epe_all": x}`` -> ``{"flow.epe_all": x}`` for ``prefix="flow"``."""
    return {f"{prefix}.{k}": v for k, v in values.items()}


def _values(ratios: Mapping[str, Ratio]) -> dict[str, float]:
    return {k: float(r.value()) for k, r in ratios.items()}


# --------------------------------------------------------------------------------------------
# optical flow (Table 1; metrics.md §2)


def flow_error_ratios(pred: ArrayLike, gt: ArrayLike, valid_occ: ArrayLike, valid_noc: ArrayLike,
                      moving: ArrayLike | None = None) -> dict[str, Ratio]:
    """Optical-flow errors of one image as :class:`Ratio` (see :func:`flow_errors`)."""
    gt_a = _flow(gt, "gt")
    pred_a = _flow(pred, "pred")
    if pred_a.shape != gt_a.shape:
        raise ValueError(f"pred has shape {pred_a.shape}, gt has {gt_a.shape}: resize the "
                         f"prediction to the ground truth's resolution first")
    shape = gt_a.shape[:2]
    all_ = _mask(valid_occ, "valid_occ", shape)
    noc = _mask(valid_noc, "valid_noc", shape)
    occ = all_ & ~noc
    epe = np.linalg.norm(pred_a - gt_a, axis=2)
    gt_mag = np.maximum(np.linalg.norm(gt_a, axis=2), 1e-10)
    # (e > 3) and (e / |gt| > 0.05), written so that a non-finite prediction is an outlier
    outlier = ~((epe <= FL_PIXELS) | (epe / gt_mag <= FL_RELATIVE))

    def mean_epe(m: np.ndarray, min_den: float = 0.0) -> Ratio:
        return Ratio(float(epe[m].sum()), float(m.sum()), min_den)

    def rate(m: np.ndarray) -> Ratio:
        return Ratio(float(outlier[m].sum()), float(m.sum()))

    out = {"epe_all": mean_epe(all_), "epe_noc": mean_epe(noc), "epe_occ": mean_epe(occ, 1.0),
           "fl_all": rate(all_)}
    if moving is not None:
        mv = _mask(moving, "moving", shape)
        out.update(epe_move=mean_epe(all_ & mv), epe_static=mean_epe(all_ & ~mv),
                   fl_move=rate(all_ & mv), fl_static=rate(all_ & ~mv))
    return out


def flow_errors(pred: ArrayLike, gt: ArrayLike, valid_occ: ArrayLike, valid_noc: ArrayLike,
                moving: ArrayLike | None = None) -> dict[str, float]:
    """Optical-flow errors of one image, as UDF's ``eval_flow_avg`` (metrics.md §2).

    With ``e(p) = ||pred(p) - gt(p)||`` (pixels), ``A = valid_occ`` (KITTI's "occ" GT, every
    labelled pixel), ``N = valid_noc``, ``O = A and not N`` and ``Mv = moving``:

    * ``epe_all`` = mean of e over A; ``epe_noc`` over N;
    * ``epe_occ`` = sum of e over O / max(|O|, 1): **occluded pixels only** (UDF's meaning;
      KITTI's "occ" is ``epe_all``), 0 when the image has no occluded pixel;
    * ``epe_move`` over A and Mv, ``epe_static`` over A and not Mv: NaN when empty (UDF has
      no guard; :func:`aggregate_images` skips NaN by default);
    * ``fl_all`` = fraction of A with ``e > 3`` **and** ``e / max(|gt|, 1e-10) > 0.05``
      (KITTI's Fl, strict ``>``, a fraction in [0, 1]; a NaN or infinite prediction is an
      outlier); ``fl_move``, ``fl_static`` on A and Mv, A and not Mv (the Fl-fg / Fl-bg
      analogues).

    Args:
        pred: ``(H, W, 2)`` predicted flow (u, v) in pixels, at the GT resolution.
        gt: ``(H, W, 2)`` ground-truth flow from ``flow_occ``.
        valid_occ: ``(H, W)`` valid mask of ``flow_occ``; valid_noc: that of ``flow_noc``.
        moving: ``(H, W)`` moving-object mask (``obj_map > 0``; the raw obj_map may be passed),
            or None (KITTI 2012): then the move / static keys are left out.

    Returns:
        ``{"epe_all", "epe_noc", "epe_occ", "fl_all"}`` and, with ``moving``,
        ``{"epe_move", "epe_static", "fl_move", "fl_static"}``, as floats.
    """
    return _values(flow_error_ratios(pred, gt, valid_occ, valid_noc, moving))


# --------------------------------------------------------------------------------------------
# disparity (Table 2; metrics.md §3)


def disparity_error_ratios(pred: ArrayLike, gt: ArrayLike, valid_noc: ArrayLike | None = None,
                           moving: ArrayLike | None = None, strict: bool = False
                           ) -> dict[str, Ratio]:
    """Disparity errors of one image as :class:`Ratio` (see :func:`disparity_errors`)."""
    gt_a = _image(gt, "gt")
    shape = gt_a.shape
    pred_a = _image(pred, "pred", shape)
    valid = gt_a > 0
    err = np.abs(pred_a - gt_a)
    rel = err / np.where(valid, gt_a, 1.0)
    # written so that a non-finite prediction is bad (a NaN fails every comparison)
    if strict:
        bad = ~((err <= FL_PIXELS) | (rel <= FL_RELATIVE))
    else:
        bad = ~((err < FL_PIXELS) | (rel < FL_RELATIVE))

    def rate(m: np.ndarray) -> Ratio:
        return Ratio(float(bad[m].sum()), float(m.sum()), empty=0.0)

    out = {"epe": Ratio(float(err[valid].sum()), float(valid.sum())), "d1_all": rate(valid)}
    if valid_noc is not None:
        noc = _mask(valid_noc, "valid_noc", shape)
        out["d1_noc"] = rate(valid & noc)
        out["d1_occ"] = rate(valid & ~noc)
    if moving is not None:
        mv = _mask(moving, "moving", shape)
        out["d1_move"] = rate(valid & mv)
        out["d1_static"] = rate(valid & ~mv)
    return out


def disparity_errors(pred: ArrayLike, gt: ArrayLike, valid_noc: ArrayLike | None = None,
                     moving: ArrayLike | None = None, strict: bool = False) -> dict[str, float]:
    """Disparity errors of one image, as UDF's ``eval_disp_avg`` (metrics.md §3).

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
    return _values(disparity_error_ratios(pred, gt, valid_noc, moving, strict))


# --------------------------------------------------------------------------------------------
# depth (Table 2; metrics.md §4)


@dataclass(frozen=True)
class DepthProtocol:
    """How depth is capped, masked, cropped and scaled before the errors (metrics.md §4).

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
    d = _image(disp, "disp")
    if valid is not None:
        d = d + (1.0 - _mask(valid, "valid", d.shape))
    with np.errstate(divide="ignore"):
        return fx * baseline / d


def crop_mask(h: int, w: int, crop: Literal["garg", "eigen"]) -> np.ndarray:
    """``(h, w)`` boolean mask of the Garg or Eigen evaluation crop (metrics.md §4.4).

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
    """Depth errors of one image (metrics.md §4.1), under ``protocol`` (default: the paper's).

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
    g = _image(gt, "gt")
    p = _image(pred, "pred", g.shape)
    m = _mask(valid, "valid", g.shape) if valid is not None else np.isfinite(g) & (g > 0)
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


# --------------------------------------------------------------------------------------------
# odometry (Tables 3, 4; metrics.md §5)


def relative_poses(poses: ArrayLike) -> np.ndarray:
    """Frame-to-frame poses ``T_{i,i+1} = P_{i+1}^-1 P_i`` of a trajectory.

    Args:
        poses: ``(N, 4, 4)`` or ``(N, 3, 4)`` camera-to-world poses ``P_i`` (KITTI
            ``poses/SS.txt``).

    Returns:
        ``(N-1, 4, 4)``; ``T_{i,i+1}`` maps camera-i coordinates to camera-(i+1) coordinates
        (the project's ``T12``, what MotionNet predicts).
    """
    P = _poses(poses, "poses")
    return np.linalg.inv(P[1:]) @ P[:-1]


def chain_relative_poses(rel: ArrayLike) -> np.ndarray:
    """Camera-to-world trajectory from frame-to-frame poses, ``P_0 = I``,
    ``P_{i+1} = P_i T_{i,i+1}^-1`` (inverse of :func:`relative_poses`; UDF accumulates the same
    product as world-to-camera ``T_{i,i+1} ... T_{0,1}`` and writes its inverse).

    Args:
        rel: ``(N-1, 4, 4)`` or ``(N-1, 3, 4)`` poses ``T_{i,i+1}`` (camera i -> camera i+1).

    Returns:
        ``(N, 4, 4)`` camera-to-world poses.
    """
    T = _poses(rel, "rel")
    out = np.empty((T.shape[0] + 1, 4, 4))
    out[0] = np.eye(4)
    inv = np.linalg.inv(T)
    for i in range(T.shape[0]):
        out[i + 1] = out[i] @ inv[i]
    return out


def trajectory_snippets(poses: ArrayLike, length: int = 5) -> np.ndarray:
    """Camera positions of every ``length``-frame snippet, in the snippet's first frame.

    Snippet i holds frames ``i .. i+length-1`` as ``P_i^-1 P_{i+j}`` (the SfMLearner / UDF
    ``pose_gt_data`` snippets: the first frame is the origin). Seq 09 (1591 poses) gives 1587.

    Args:
        poses: ``(N, 4, 4)`` or ``(N, 3, 4)`` camera-to-world poses.
        length: frames per snippet (5 in the paper).

    Returns:
        ``(N - length + 1, length, 3)`` positions in metres.
    """
    P = _poses(poses, "poses")
    if length < 2 or P.shape[0] < length:
        raise ValueError(f"need length >= 2 and at least length={length} poses, got {P.shape[0]}")
    n = P.shape[0] - length + 1
    idx = np.arange(n)[:, None] + np.arange(length)[None, :]
    local = np.linalg.inv(P[:n])[:, None] @ P[idx]
    xyz = local[..., :3, 3]
    xyz[:, 0] = 0.0   # exactly the origin, as in the snippet files (inv(P) P leaves ~1e-16 m)
    return xyz


def snippet_ate(gt_xyz: ArrayLike, pred_xyz: ArrayLike) -> float:
    """Absolute trajectory error of one snippet with its least-squares scale (metrics.md §5.1).

    ``pred += gt[0] - pred[0]``; ``s = sum(gt . pred) / sum(pred . pred)``;
    ``ATE = sqrt(sum_j ||s pred_j - gt_j||^2) / N``. As SfMLearner and UDF, the root of the
    sum is divided by N, not sqrt(N): it is not a true RMSE. No rotation alignment.

    Args:
        gt_xyz, pred_xyz: ``(N, 3)`` camera positions in metres (prediction in any scale).

    Returns:
        The ATE in metres.
    """
    g = _array(gt_xyz, "gt_xyz")
    p = _array(pred_xyz, "pred_xyz")
    if g.ndim != 2 or g.shape[1] != 3 or p.shape != g.shape:
        raise ValueError(f"gt_xyz and pred_xyz must both have shape (N, 3), "
                         f"got {g.shape}, {p.shape}")
    return float(_ate(g[None], p[None])[0])


def _ate(g: np.ndarray, p: np.ndarray) -> np.ndarray:
    """:func:`snippet_ate` of ``(S, N, 3)`` snippets -> ``(S,)``."""
    p = p + (g[:, :1] - p[:, :1])
    pp = np.sum(p * p, axis=(1, 2))
    s = np.sum(g * p, axis=(1, 2)) / np.where(pp > 0, pp, 1.0)
    err = s[:, None, None] * p - g
    return np.sqrt(np.sum(err ** 2, axis=(1, 2))) / g.shape[1]


def ate_over_snippets(gt_poses: ArrayLike, pred_poses: ArrayLike, length: int = 5
                      ) -> dict[str, float]:
    """Table 3's ATE: :func:`snippet_ate` of every ``length``-frame snippet of a sequence.

    Args:
        gt_poses, pred_poses: ``(N, 4, 4)`` or ``(N, 3, 4)`` camera-to-world trajectories of the
            same frames (a prediction from MotionNet: :func:`chain_relative_poses` of its
            ``T_{i,i+1}``; its scale does not matter).
        length: snippet length (5).

    Returns:
        ``{"ate_mean", "ate_std"}`` in metres over all snippets (std with ddof = 0).
    """
    g = trajectory_snippets(gt_poses, length)
    p = trajectory_snippets(pred_poses, length)
    if p.shape != g.shape:
        raise ValueError(f"gt_poses and pred_poses differ in length: {g.shape[0] + length - 1} "
                         f"vs {p.shape[0] + length - 1} poses")
    ate = _ate(g, p)
    return {"ate_mean": float(ate.mean()), "ate_std": float(ate.std())}


def kitti_odometry_errors(gt_poses: ArrayLike, pred_poses: ArrayLike, first: int = 9,
                          step: int = 10, lengths: Sequence[float] = ODOMETRY_LENGTHS
                          ) -> dict[str, float]:
    """Table 4's KITTI odometry errors t_err (%) and r_err (deg / 100 m), metrics.md §5.2.

    ``dist[k]`` is the cumulative GT path length. For every start frame ``f`` in
    ``first, first + step, ...`` and every length L, the segment ends at the first frame ``l``
    with ``dist[l] > dist[f] + L`` (skipped if there is none); its error pose is
    ``E = (P_f^-1 P_l)^-1 (G_f^-1 G_l)``, with rotation angle ``arccos((tr R_E - 1) / 2)`` and
    translation ``||t_E||``, each divided by L. ``t_err = 100 mean(t / L)``,
    ``r_err = 100 mean(r / L) 180 / pi``, the mean over **all** (f, L) segments.

    Args:
        gt_poses, pred_poses: ``(N, 4, 4)`` or ``(N, 3, 4)`` camera-to-world poses, metres (no
            alignment is applied: the paper's trajectory is metric).
        first: the first start frame. Default 9, as UDF (``xrange(9, N, 10)``), which produced
            the paper's Table 4; the KITTI devkit and other ports use 0 (a difference of a few
            hundredths of a percent on real data).
        step: frames between start frames (10 = 1 s at 10 Hz).
        lengths: segment lengths in metres (100, 200, ..., 800).

    Returns:
        ``{"t_err", "r_err"}``; NaN when no segment fits (a trajectory shorter than the
        smallest length). Computed in float64 (the devkit uses float32).
    """
    G = _poses(gt_poses, "gt_poses")
    P = _poses(pred_poses, "pred_poses")
    if G.shape != P.shape:
        raise ValueError(f"gt_poses has {G.shape[0]} poses, pred_poses {P.shape[0]}")
    if first < 0 or step < 1:
        raise ValueError(f"need first >= 0 and step >= 1, got first={first}, step={step}")
    steps = np.linalg.norm(np.diff(G[:, :3, 3], axis=0), axis=1)
    dist = np.concatenate([[0.0], np.cumsum(steps)])
    starts = np.arange(first, G.shape[0], step)
    L = np.asarray(lengths, dtype=np.float64)
    f = np.repeat(starts, L.size)
    seg = np.tile(L, starts.size)
    last = np.searchsorted(dist, dist[f] + seg, side="right")
    keep = last < G.shape[0]
    f, last, seg = f[keep], last[keep], seg[keep]
    if f.size == 0:
        return {"t_err": math.nan, "r_err": math.nan}
    delta_gt = np.linalg.inv(G[f]) @ G[last]
    delta_pred = np.linalg.inv(P[f]) @ P[last]
    E = np.linalg.inv(delta_pred) @ delta_gt
    cos = np.clip((np.trace(E[:, :3, :3], axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    r = np.arccos(cos)
    t = np.linalg.norm(E[:, :3, 3], axis=1)
    return {"t_err": float(100.0 * np.mean(t / seg)),
            "r_err": float(100.0 * np.degrees(np.mean(r / seg)))}


# --------------------------------------------------------------------------------------------
# motion segmentation (Table 5; metrics.md §6)


def segmentation_scores(pred: ArrayLike, gt: ArrayLike) -> dict[str, float]:
    """Motion-segmentation scores of one image, as UDF's ``evaluate_mask`` (FCN metrics).

    Classes are 0 (static) and 1 (moving); as the reference's ``np.unique``, an image's GT
    classes are those present in its GT. All pixels count (no validity mask). With ``t_i`` the
    GT pixels of class i, ``p_i`` the predicted ones and ``n_ii`` both:

    * ``pixel_acc`` = sum_{i in GT} n_ii / sum_{i in GT} t_i (plain accuracy);
    * ``mean_acc`` = mean_{i in GT} n_ii / t_i;
    * ``mean_iou`` = sum_{i: t_i > 0, p_i > 0} IoU_i / |GT classes|;
    * ``fw_iou`` = sum_{i: t_i > 0, p_i > 0} t_i IoU_i / (H W).

    Quirks kept from the reference: an image with no moving GT pixel has one GT class, so
    ``mean_acc`` is the static recall and ``mean_iou`` the static IoU (a predicted moving
    region there costs IoU_static, not a second class). A prediction with no moving pixel on an
    image with moving GT has IoU_moving = 0, so ``mean_iou = IoU_static / 2``.

    Args:
        pred: ``(H, W)`` predicted moving mask: soft or binary, moving where ``>= 0.5`` (UDF's
            threshold after resizing to the GT size; booleans and 0/1, 0/255 masks work too).
        gt: ``(H, W)`` moving GT, ``obj_map > 0`` (the raw obj_map may be passed).

    Returns:
        ``{"pixel_acc", "mean_acc", "mean_iou", "fw_iou"}`` as floats in [0, 1].
    """
    g = _image(gt, "gt") > 0
    p = _image(pred, "pred", g.shape) >= 0.5
    correct, total, accs, ious, fw = 0.0, 0.0, [], 0.0, 0.0
    for c in (False, True):
        t_c = float(np.sum(g == c))
        p_c = float(np.sum(p == c))
        n_cc = float(np.sum((g == c) & (p == c)))
        if t_c > 0:
            correct += n_cc
            total += t_c
            accs.append(n_cc / t_c)
        if t_c > 0 and p_c > 0:
            iou = n_cc / (t_c + p_c - n_cc)
            ious += iou
            fw += t_c * iou
    return {"pixel_acc": correct / total, "mean_acc": float(np.mean(accs)),
            "mean_iou": ious / len(accs), "fw_iou": fw / g.size}


# --------------------------------------------------------------------------------------------
# region R (paper, Rigid Alignment: "only 1.4% of the moving object pixels fall into R")


def moving_fraction_in_region_ratio(region: ArrayLike, moving: ArrayLike) -> Ratio:
    """:func:`moving_fraction_in_region` as a :class:`Ratio` ``|R and Mv| / |Mv|``."""
    r = _image(region, "region") > 0
    mv = _mask(moving, "moving", r.shape)
    return Ratio(float(np.sum(r & mv)), float(np.sum(mv)))


def moving_fraction_in_region(region: ArrayLike, moving: ArrayLike) -> float:
    """Fraction of the moving-object pixels that fall into the rigid-alignment region R.

    The paper's statistic: "On the 200 KITTI 2015 training images, only 1.4% of the moving
    object pixels fall into the region R", i.e. ``|R and Mv| / |Mv|`` (a fraction of the
    *moving* pixels, not of R). The sentence counts pixels over all images, so aggregate
    :func:`moving_fraction_in_region_ratio` with ``aggregate_images(..., pooled=True)`` to
    reproduce it (the per-image mean is the other reading).

    Args:
        region: ``(H, W)`` region R (nonzero inside), from :func:`udf_lib.alignment.rigid_align`,
            at the same resolution as ``moving`` (resize one of them with nearest neighbour).
        moving: ``(H, W)`` moving-object mask (``obj_map > 0``).

    Returns:
        The fraction in [0, 1]; NaN when the image has no moving pixel.
    """
    return float(moving_fraction_in_region_ratio(region, moving).value())
