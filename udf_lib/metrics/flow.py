"""Optical flow errors of Table 1 (``docs/metrics.md`` section 2): EPE over all, non-occluded,
occluded, moving and static pixels, and Fl-all."""
from __future__ import annotations

import numpy as np

from .aggregation import Ratio, ratio_values
from .conventions import ArrayLike, FL_PIXELS, FL_RELATIVE, as_flow, as_mask


def flow_error_ratios(pred: ArrayLike, gt: ArrayLike, valid_occ: ArrayLike, valid_noc: ArrayLike,
                      moving: ArrayLike | None = None) -> dict[str, Ratio]:
    """Optical-flow errors of one image as :class:`Ratio` (see :func:`flow_errors`)."""
    gt_a = as_flow(gt, "gt")
    pred_a = as_flow(pred, "pred")
    if pred_a.shape != gt_a.shape:
        raise ValueError(f"pred has shape {pred_a.shape}, gt has {gt_a.shape}: resize the "
                         f"prediction to the ground truth's resolution first")
    shape = gt_a.shape[:2]
    all_ = as_mask(valid_occ, "valid_occ", shape)
    noc = as_mask(valid_noc, "valid_noc", shape)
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
        mv = as_mask(moving, "moving", shape)
        out.update(epe_move=mean_epe(all_ & mv), epe_static=mean_epe(all_ & ~mv),
                   fl_move=rate(all_ & mv), fl_static=rate(all_ & ~mv))
    return out


def flow_errors(pred: ArrayLike, gt: ArrayLike, valid_occ: ArrayLike, valid_noc: ArrayLike,
                moving: ArrayLike | None = None) -> dict[str, float]:
    """Optical-flow errors of one image, as UDF's ``eval_flow_avg`` (docs/metrics.md §2).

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
    return ratio_values(flow_error_ratios(pred, gt, valid_occ, valid_noc, moving))


def signed_length_error(flow: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """The predicted flow's signed length along the truth, relative to the true length:
    ``(F . F* / |F*| - |F*|) / |F*|`` (negative: too short; a sideways error adds nothing).

    Args:
        flow, truth: ``(..., 2)`` flows in pixels, ``|F*| > 0`` everywhere.

    Returns:
        ``(...)`` relative errors.
    """
    length = np.linalg.norm(truth, axis=-1)
    return ((flow * truth).sum(-1) / length - length) / length
