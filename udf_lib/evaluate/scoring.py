"""Scoring: every row of a predictor against the ground truth, aggregated over a data set.

:func:`evaluate_kitti2015` (and :func:`evaluate_kitti2012`) gives Tables 1, 2 and 5 (fixed
JSON keys ``flow.epe_all``, ..., with a row prefix such as ``rigid_align.flow.epe_static``);
:func:`evaluate_odometry` chains the two-frame poses and gives Tables 3 and 4 (``odometry.*``).
The metrics themselves are :mod:`udf_lib.metrics` (pure functions on arrays).
"""
from __future__ import annotations

import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from torch.utils.data import DataLoader
from tqdm.auto import tqdm

from ..data.datasets import (
    KITTI_EVAL_LAYOUTS,
    DatasetError,
    Kitti2015Eval,
    OdometrySequence,
    collate_eval,
)
from ..data.datasets.common import check_size
from ..metrics import (
    KITTI_FOCAL_BY_WIDTH,
    UDF_BASELINE,
    UDF_DEPTH,
    DepthProtocol,
    Ratio,
    aggregate_images,
    ate_over_snippets,
    chain_relative_poses,
    depth_errors,
    disparity_error_ratios,
    disparity_to_depth_for_eval,
    flow_error_ratios,
    kitti_odometry_errors,
    moving_fraction_in_region_ratio,
    segmentation_scores,
)
from .predictors import AUTO, MAIN_ROW, PathLike, Prediction, Predictor, Size
from .resize import prediction_to_original

__all__ = ["EvalConfig", "evaluate_kitti", "evaluate_kitti2015", "evaluate_kitti2012",
           "kitti_dataset", "odometry_scores", "evaluate_odometry", "resolve_size", "check_rows",
           "eval_batches", "sequence_name", "predict_trajectories"]


# --------------------------------------------------------------------------------------------
# KITTI 2015 evaluation (Tables 1, 2, 5)


@dataclass(frozen=True)
class EvalConfig:
    """Choices of the KITTI 2015 evaluation; the defaults are the paper's (the original code's).

    Attributes:
        pooled: False (paper): flow and disparity metrics are the mean of per-image values;
            True (KITTI devkit): errors and pixel counts are summed over all images first.
            Depth and segmentation are always per-image means (as every reference does).
        strict_d1: D1 outliers with the devkit's ``>`` instead of UDF's ``>=``.
        depth_protocol: cap / mask / crop / scaling of depth (:data:`~udf_lib.metrics.UDF_DEPTH`).
        depth_camera: how disparity becomes depth, for GT and prediction alike. ``"udf"``:
            UDF's focal length from the image width (KITTI widths only) and a 0.54 m baseline;
            ``"calib"``: ``fx`` and baseline of the frame's calibration file; ``"auto"``
            (default): ``"udf"`` for KITTI widths, ``"calib"`` otherwise (rendered sets).
    """

    pooled: bool = False
    strict_d1: bool = False
    depth_protocol: DepthProtocol = field(default=UDF_DEPTH)
    depth_camera: Literal["auto", "udf", "calib"] = "auto"

    def __post_init__(self) -> None:
        if self.depth_camera not in ("auto", "udf", "calib"):
            raise ValueError(f"depth_camera must be 'auto', 'udf' or 'calib', got "
                             f"{self.depth_camera!r}")


def _depth_camera(width: int, K: np.ndarray, baseline: float, config: EvalConfig
                  ) -> tuple[float, float]:
    use_udf = config.depth_camera == "udf" or (config.depth_camera == "auto"
                                               and width in KITTI_FOCAL_BY_WIDTH)
    if use_udf:
        if width not in KITTI_FOCAL_BY_WIDTH:
            raise ValueError(f"depth_camera='udf' needs a KITTI image width "
                             f"{sorted(KITTI_FOCAL_BY_WIDTH)}, got {width}; use 'calib'")
        return KITTI_FOCAL_BY_WIDTH[width], UDF_BASELINE
    return float(K[0, 0]), float(baseline)


def _score_image(arrays: Mapping[str, np.ndarray], gt: Mapping[str, Any], config: EvalConfig
                 ) -> dict[str, Ratio | float]:
    """Every metric of one image of one row: ``{"flow.epe_all": Ratio, "depth.rmse": float}``."""
    moving = gt["obj_map"]
    out: dict[str, Ratio | float] = {}
    if "flow" in arrays:
        ratios = flow_error_ratios(arrays["flow"], gt["flow_occ"], gt["flow_occ_valid"],
                                   gt["flow_noc_valid"], moving)
        out.update({f"flow.{k}": v for k, v in ratios.items()})
    if "disp" in arrays:
        ratios = disparity_error_ratios(arrays["disp"], gt["disp_occ"], gt["disp_noc_valid"],
                                        moving, strict=config.strict_d1)
        out.update({f"disp.{k}": v for k, v in ratios.items()})
        h, w = gt["disp_occ"].shape
        fx, b = _depth_camera(w, gt["K_orig"], gt["baseline"], config)
        valid = gt["disp_occ_valid"]
        depth_gt = disparity_to_depth_for_eval(gt["disp_occ"], fx, b, valid=valid)
        depth_pred = disparity_to_depth_for_eval(arrays["disp"], fx, b)
        errors = depth_errors(depth_pred, depth_gt, valid, config.depth_protocol)
        out.update({f"depth.{k}": v for k, v in errors.items()})
    if "mask" in arrays and moving is not None:
        scores = segmentation_scores(arrays["mask"], moving)
        out.update({f"mask.{k}": v for k, v in scores.items()})
    if "region" in arrays and moving is not None:
        out["region.moving_fraction"] = moving_fraction_in_region_ratio(arrays["region"], moving)
    return out


def _aggregate(per_image: Sequence[Mapping[str, Ratio | float]], pooled: bool
               ) -> dict[str, float]:
    """Ratio metrics pooled or averaged as asked; floats always averaged; region R pooled (the
    paper's "1.4% of the moving object pixels" counts pixels over all images)."""
    keys = list(per_image[0])
    groups = {"pooled": [k for k in keys if k.startswith("region.")
                         or (pooled and isinstance(per_image[0][k], Ratio))]}
    groups["mean"] = [k for k in keys if k not in groups["pooled"]]
    out: dict[str, float] = {}
    for how, ks in groups.items():
        if ks:
            out.update(aggregate_images([{k: d[k] for k in ks} for d in per_image],
                                        pooled=how == "pooled"))
    return {k: out[k] for k in keys}


def resolve_size(size: Size | None | str, predictor: Predictor) -> Size | None:
    """The network input size ``(W, H)`` of an evaluation: the predictor's for ``AUTO``, None
    (the original resolution) for None, else ``size`` checked."""
    if size == AUTO:
        return predictor.size
    return None if size is None else check_size(size)  # type: ignore[arg-type]


def check_rows(rows: Mapping[str, Prediction], predictor: Predictor) -> None:
    """A ValueError unless every row of a prediction carries only what ``predictor.outputs``
    declares for that row."""
    for row, pred in rows.items():
        allowed = predictor.outputs.get(row)
        if allowed is None or not pred.present() <= allowed:
            raise ValueError(f"{predictor.name}: row {row!r} carries {sorted(pred.present())}, "
                             f"but the predictor declares {dict(predictor.outputs)}")


def eval_batches(dataset: Any, batch_size: int, collate: Any, progress: bool, what: str
                 ) -> Iterable[Mapping[str, Any]]:
    """The batches of ``dataset`` in order, with a progress bar ``what`` when ``progress``."""
    loader = DataLoader(dataset, batch_size=batch_size, shuffle=False, collate_fn=collate)
    return tqdm(loader, desc=what, unit="batch", disable=not progress)


def _kitti_gt(batch: Mapping[str, Any], i: int) -> dict[str, Any]:
    keys = ("flow_occ", "flow_occ_valid", "flow_noc_valid", "disp_occ", "disp_occ_valid",
            "disp_noc_valid", "obj_map", "K_orig")
    gt = {k: batch[k][i] for k in keys}
    gt["baseline"] = float(batch["baseline"][i])
    return gt


def evaluate_kitti(predictor: Predictor, root: PathLike, layout: str = "kitti2015",
                   size: Size | None | str = AUTO, config: EvalConfig = EvalConfig(),
                   batch_size: int = 1, progress: bool = True,
                   per_image: list[dict[str, Any]] | None = None) -> dict[str, float]:
    """Tables 1, 2 and 5 on a folder in a scene-flow layout, ``"kitti2015"`` or ``"kitti2012"``
    (:data:`~udf_lib.data.datasets.KITTI_EVAL_LAYOUTS`; KITTI's own data or a rendered set).

    Every row of the predictor is scored on every image at the ground truth's resolution
    (predictions resized by :func:`flow_to_original` etc.), then aggregated over images (per-image
    mean, or pooled with ``config.pooled``).

    Keys (a row prefix ``rigid_ego.`` / ``rigid_align.`` before each for the rigid rows):

    * ``flow.epe_all, epe_noc, epe_occ`` (occluded pixels only), ``epe_move, epe_static``,
      ``fl_all`` (fraction), ``fl_move, fl_static``;
    * ``disp.d1_all`` (fraction), ``disp.epe, d1_noc, d1_occ, d1_move, d1_static``;
    * ``depth.abs_rel, sq_rel, rmse, rmse_log, a1, a2, a3``;
    * ``mask.pixel_acc, mean_acc, mean_iou, fw_iou`` (with ``obj_map``);
    * ``region.moving_fraction`` (alignment row): moving pixels inside ``R`` / moving pixels;
    * ``time.per_frame_s``: the predictor's wall time per image (main row only).

    Move / static splits and mask scores need ``obj_map/`` (KITTI 2012 has none: its results
    hold the other keys only, with the same values as the kitti2015 layout of the same pairs).

    Args:
        predictor: any :class:`Predictor`.
        root: the dataset folder (:class:`~udf_lib.data.datasets.Kitti2015Eval`,
            :class:`~udf_lib.data.datasets.Kitti2012Eval`).
        layout: ``"kitti2015"`` or ``"kitti2012"``.
        size: network input size ``(W, H)``; ``"auto"``: the predictor's; None: original.
        config: :class:`EvalConfig`.
        batch_size: images per predictor call (1 for real KITTI at original size, whose
            image sizes differ).
        progress: show a tqdm progress bar.
        per_image: where given, each image's main-row values are appended to it, as
            ``{"frame_id": ..., key: float}`` (to see which pairs a method makes worse).

    Returns:
        ``{key: float}`` (NaN where a metric has no pixel, e.g. ``epe_move`` without movers).
    """
    dataset = kitti_dataset(root, layout, resolve_size(size, predictor))
    predictor.check_data(dataset)
    per_row: dict[str, list[dict[str, Ratio | float]]] = {}
    seconds, n_images = 0.0, 0
    for batch in eval_batches(dataset, batch_size, collate_eval, progress, layout):
        start = time.perf_counter()
        rows = predictor.predict(batch)
        seconds += time.perf_counter() - start
        check_rows(rows, predictor)
        for i, frame_id in enumerate(batch["frame_id"]):
            gt = _kitti_gt(batch, i)
            h, w = gt["flow_occ"].shape[:2]
            for row, pred in rows.items():
                scores = _score_image(prediction_to_original(pred, i, (w, h)), gt, config)
                per_row.setdefault(row, []).append(scores)
                if per_image is not None and row == MAIN_ROW:
                    per_image.append({"frame_id": frame_id, **aggregate_images([scores])})
            n_images += 1
    results: dict[str, float] = {}
    for row, images in per_row.items():
        if images and images[0]:
            prefix = f"{row}." if row else ""
            results.update({prefix + k: v for k, v in _aggregate(images, config.pooled).items()})
    results["time.per_frame_s"] = seconds / max(n_images, 1)
    return results


def evaluate_kitti2015(predictor: Predictor, root: PathLike, size: Size | None | str = AUTO,
                       config: EvalConfig = EvalConfig(), batch_size: int = 1,
                       progress: bool = True) -> dict[str, float]:
    """:func:`evaluate_kitti` on a folder in the kitti2015 layout (KITTI 2015 or rendered)."""
    return evaluate_kitti(predictor, root, "kitti2015", size, config, batch_size, progress)


def evaluate_kitti2012(predictor: Predictor, root: PathLike, size: Size | None | str = AUTO,
                       config: EvalConfig = EvalConfig(), batch_size: int = 1,
                       progress: bool = True) -> dict[str, float]:
    """:func:`evaluate_kitti` on a folder in the kitti2012 layout (KITTI 2012 or rendered): no
    move / static or mask keys (KITTI 2012 has no object map)."""
    return evaluate_kitti(predictor, root, "kitti2012", size, config, batch_size, progress)


def kitti_dataset(root: PathLike, layout: str, size: Size | None) -> Kitti2015Eval:
    """The evaluation Dataset of ``root`` in ``layout`` (``"kitti2015"`` or ``"kitti2012"``).

    Raises:
        ValueError: an unknown layout.
    """
    if layout not in KITTI_EVAL_LAYOUTS:
        raise ValueError(f"unknown scene-flow layout {layout!r}; expected one of "
                         f"{sorted(KITTI_EVAL_LAYOUTS)}")
    return KITTI_EVAL_LAYOUTS[layout](root, size)


# --------------------------------------------------------------------------------------------
# odometry (Tables 3, 4)


def odometry_scores(gt_poses: np.ndarray, pred_poses: np.ndarray, first: int = 9
                    ) -> dict[str, float]:
    """Tables 3 and 4 of one trajectory: ``odometry.ate_mean``, ``odometry.ate_std`` (metres, 5-
    frame snippets, least-squares scale per snippet) and ``odometry.t_err`` (%),
    ``odometry.r_err`` (degrees per 100 m) over 100-800 m segments starting at frame ``first``
    (UDF: 9; devkit: 0). NaN for t_err / r_err when the trajectory is shorter than 100 m.

    Args:
        gt_poses, pred_poses: ``(N, 4, 4)`` camera-to-world poses of the same frames.
    """
    out = ate_over_snippets(gt_poses, pred_poses)
    out.update(kitti_odometry_errors(gt_poses, pred_poses, first=first))
    return {f"odometry.{k}": v for k, v in out.items()}


def sequence_name(sequence: int | str) -> str:
    """An odometry sequence's two-digit name (``9`` -> ``"09"``); a name that is not a number
    stays as it is."""
    return f"{int(sequence):02d}" if str(sequence).isdigit() else str(sequence)


def predict_trajectories(predictor: Predictor, root: PathLike, sequence: int | str,
                         size: Size | None | str, progress: bool
                          ) -> tuple[OdometrySequence, int, dict[str, np.ndarray]]:
    """Chained camera-to-world trajectories of every row with a pose, from the first frame."""
    dataset = OdometrySequence(root, sequence, resolve_size(size, predictor))
    rel: dict[str, list[np.ndarray]] = {}
    indices: list[int] = []
    for batch in eval_batches(dataset, 1, None, progress, f"odometry {dataset.sequence}"):
        poses = predictor.predict_poses(batch)
        check_rows({row: Prediction(T12=T12) for row, T12 in poses.items()}, predictor)
        indices += [int(i) for i in batch["index"]]
        for row, T12 in poses.items():
            rel.setdefault(row, []).append(T12.detach().cpu().double().numpy())
    if not rel:
        raise ValueError(f"{predictor.name} predicts no pose (T12) for odometry")
    first = indices[0]
    if indices != list(range(first, first + len(indices))):
        gap = next(a for a, b in zip(indices, indices[1:]) if b != a + 1)
        raise DatasetError(f"{root}: sequence {dataset.sequence} has a gap after frame {gap}; "
                           f"the trajectory needs consecutive frames")
    trajectories = {row: chain_relative_poses(_nearest_rigid(np.concatenate(T)))
                    for row, T in rel.items()}
    return dataset, first, trajectories


def _nearest_rigid(T: np.ndarray) -> np.ndarray:
    """``(N, 4, 4)`` poses with each rotation replaced by the nearest rotation matrix (SVD,
    float64). A float32 rotation is orthonormal only to ~1e-7, and ``arccos((tr R - 1) / 2)``
    of r_err turns that into ~3e-4 rad (its derivative is unbounded at 0): the ground-truth
    poses read through float32 would score r_err ~ 0.03 deg / 100 m instead of 0."""
    U, _, Vt = np.linalg.svd(T[:, :3, :3])
    fix = np.ones((T.shape[0], 3))
    fix[:, 2] = np.sign(np.linalg.det(U @ Vt))
    out = T.copy()
    out[:, :3, :3] = (U * fix[:, None, :]) @ Vt
    return out


def evaluate_odometry(predictor: Predictor, root: PathLike, sequence: int | str,
                      size: Size | None | str = AUTO, progress: bool = True,
                      first: int = 9) -> dict[str, float]:
    """Tables 3 and 4 for a KITTI odometry sequence (or a rendered one).

    The predictor's two-frame poses ``T_{i,i+1}`` are chained into a camera-to-world trajectory
    (:func:`~udf_lib.metrics.chain_relative_poses`) and scored against ``poses/SS.txt`` by
    :func:`odometry_scores`, for every row that predicts a pose (``odometry.*``,
    ``rigid_ego.odometry.*``, ...).

    Raises:
        DatasetError: no ground-truth pose file, or a gap in the frames.
    """
    dataset, start, trajectories = predict_trajectories(predictor, root, sequence, size,
                                                         progress)
    if dataset.poses is None:
        raise DatasetError(f"{Path(root) / 'poses' / (dataset.sequence + '.txt')}: missing "
                           f"ground-truth poses")
    results: dict[str, float] = {}
    for row, trajectory in trajectories.items():
        gt = dataset.poses[start:start + len(trajectory)]
        prefix = f"{row}." if row else ""
        results.update({prefix + k: v for k, v in
                        odometry_scores(gt, trajectory, first).items()})
    return results
