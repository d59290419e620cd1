"""Motion segmentation scores of Table 5 (``docs/metrics.md`` section 6) and the region-R statistic of
the paper's "Rigid Alignment" section."""
from __future__ import annotations

import numpy as np

from .aggregation import Ratio
from .conventions import ArrayLike, as_map, as_mask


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
    g = as_map(gt, "gt") > 0
    p = as_map(pred, "pred", g.shape) >= 0.5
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


def moving_fraction_in_region_ratio(region: ArrayLike, moving: ArrayLike) -> Ratio:
    """:func:`moving_fraction_in_region` as a :class:`Ratio` ``|R and Mv| / |Mv|``."""
    r = as_map(region, "region") > 0
    mv = as_mask(moving, "moving", r.shape)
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
