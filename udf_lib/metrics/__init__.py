"""Every metric of the paper's tables, as pure functions: arrays in, floats out.

The definitions follow ``docs/metrics.md`` (read from the original UnDepthflow
evaluation code, "UDF", which produced the paper's numbers; where the KITTI devkit differs, the
devkit's choice is an option):

* Table 1, optical flow (§2): :func:`flow_errors`, :func:`flow_error_ratios`;
* Table 2, disparity (§3): :func:`disparity_errors`, :func:`disparity_error_ratios`
  (:func:`disparity_outliers` per pixel);
* Table 2, depth (§4): :func:`depth_errors` under a :class:`DepthProtocol`, with
  :func:`disparity_to_depth_for_eval`;
* Table 3, odometry ATE on 5-frame snippets (§5.1): :func:`snippet_ate`,
  :func:`ate_over_snippets` (trajectories from :func:`chain_relative_poses`);
* Table 4, KITTI odometry t_err / r_err (§5.2): :func:`kitti_odometry_errors` (each segment's
  error pose: :func:`pose_errors`);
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

The package, one module per table: :mod:`~udf_lib.metrics.conventions` (keys, constants, input
checks), :mod:`~udf_lib.metrics.aggregation`, :mod:`~udf_lib.metrics.flow`,
:mod:`~udf_lib.metrics.depth`, :mod:`~udf_lib.metrics.odometry` and
:mod:`~udf_lib.metrics.segmentation`.
"""
from __future__ import annotations

from .conventions import (METRIC_KEYS, FL_PIXELS, FL_RELATIVE, UDF_BASELINE, KITTI_FOCAL_BY_WIDTH,
                          ODOMETRY_LENGTHS)
from .aggregation import Ratio, aggregate_images, prefix_keys
from .flow import flow_error_ratios, flow_errors, signed_length_error
from .depth import (disparity_error_ratios, disparity_errors, disparity_outliers, DepthProtocol,
                    UDF_DEPTH, MD1_KITTI_DEPTH, EIGEN_DEPTH, kitti_focal_from_width,
                    disparity_to_depth_for_eval, crop_mask, depth_errors)
from .odometry import (relative_poses, chain_relative_poses, trajectory_snippets, snippet_ate,
                       ate_over_snippets, kitti_odometry_errors, pose_errors, rotation_log,
                       rotation_exp, rotation_error_vectors, rotation_error_stats)
from .segmentation import (segmentation_scores, moving_fraction_in_region_ratio,
                           moving_fraction_in_region)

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
    "signed_length_error",
    "disparity_error_ratios",
    "disparity_errors",
    "disparity_outliers",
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
    "pose_errors",
    "rotation_log",
    "rotation_exp",
    "rotation_error_vectors",
    "rotation_error_stats",
    "segmentation_scores",
    "moving_fraction_in_region_ratio",
    "moving_fraction_in_region",
]
