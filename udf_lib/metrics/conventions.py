"""The fixed metric keys, thresholds and constants of the evaluation, and the checks every metric
applies to its inputs (arrays or tensors, KITTI's layouts, computed in float64)."""
from __future__ import annotations

from collections.abc import Mapping
from typing import Union

import numpy as np
import torch


#: The fixed JSON keys of the evaluation. Fractions are fractions (Fl-all and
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
#: baseline is about 0.5327 m (docs/metrics.md §1.4, §4.2).
UDF_BASELINE = 0.54
#: UDF's focal length (px) by KITTI image width; depth evaluation does not read the calibration.
KITTI_FOCAL_BY_WIDTH: Mapping[int, float] = {1242: 721.5377, 1241: 718.856, 1224: 707.0493,
                                             1238: 718.3351}
#: Segment lengths (m) of the KITTI odometry metric.
ODOMETRY_LENGTHS: tuple[float, ...] = (100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0)

ArrayLike = Union[np.ndarray, torch.Tensor]


def as_float64(x: ArrayLike, name: str) -> np.ndarray:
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


def as_map(x: ArrayLike, name: str, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """An ``(H, W)`` float64 map, checked against ``shape`` when given."""
    a = as_float64(x, name)
    if a.ndim != 2:
        raise ValueError(f"{name} must have shape (H, W), got {a.shape}")
    if shape is not None and a.shape != shape:
        raise ValueError(f"{name} has shape {a.shape}, expected {shape}")
    return a


def as_mask(x: ArrayLike, name: str, shape: tuple[int, ...]) -> np.ndarray:
    """An ``(H, W)`` boolean mask: booleans as they are, numbers as ``value > 0``."""
    return as_map(x, name, shape) > 0


def as_flow(x: ArrayLike, name: str) -> np.ndarray:
    """An ``(H, W, 2)`` float64 flow (u, v in pixels)."""
    a = as_float64(x, name)
    if a.ndim != 3 or a.shape[2] != 2:
        raise ValueError(f"{name} must have shape (H, W, 2) (u, v in pixels), got {a.shape}; "
                         f"a (1, 2, H, W) network flow is flow[0].permute(1, 2, 0)")
    return a


def as_poses(x: ArrayLike, name: str) -> np.ndarray:
    """``(N, 4, 4)`` poses from ``(N, 4, 4)`` or ``(N, 3, 4)`` (KITTI's 3x4 rows)."""
    a = as_float64(x, name)
    if a.ndim != 3 or a.shape[1:] not in ((4, 4), (3, 4)):
        raise ValueError(f"{name} must have shape (N, 4, 4) or (N, 3, 4), got {a.shape}")
    if a.shape[1] == 3:
        bottom = np.broadcast_to(np.array([0.0, 0.0, 0.0, 1.0]), (a.shape[0], 1, 4))
        a = np.concatenate([a, bottom], axis=1)
    return a
