"""Dataset-level evaluation: the paper's five tables, for networks, OpenCV baselines and files.

The pieces, in the order one evaluation runs through them:

1. A :class:`Predictor` turns a batch of a dataset (``L1, R1, L2, R2`` at network size, ``K``,
   ``baseline``; :class:`~udf_lib.data.datasets.Kitti2015Eval` or
   :class:`~udf_lib.data.datasets.OdometrySequence`) into one :class:`Prediction` per **row**:

   * ``""`` (the main row): optical flow ``F12``, left disparity, motion mask, pose ``T12``;
   * ``"rigid_ego"``: the rigid flow of depth + MotionNet's pose (the paper's "Ego-motion" row);
   * ``"rigid_align"``: the rigid flow of depth + the refined pose (the "Ego+align" row).

   Implementations: :class:`ModelPredictor` (the three networks, optional rigid alignment),
   :class:`OpenCVPredictor` (DIS / Farneback flow, SGBM / BM stereo), :class:`GroundTruthPredictor`
   (ground truth as the prediction: zero errors), :class:`ZeroPredictor` (zero flow, zero
   disparity, no motion, identity pose: a reference row) and :class:`FilePredictor` (predictions
   written to disk by any method, in KITTI's formats).
2. Predictions go to the ground truth's resolution exactly as the original code did
   (``docs/metrics.md`` §1.6): :func:`flow_to_original`,
   :func:`disparity_to_original`, :func:`mask_to_original`.
3. :func:`evaluate_kitti2015` (:func:`evaluate_kitti2012` for KITTI 2012's layout) scores every
   row with :mod:`udf_lib.metrics` and returns the fixed JSON keys (``flow.epe_all``, ...,
   with a row prefix such as ``rigid_align.flow.epe_static``);
   :func:`evaluate_odometry` chains the two-frame poses and returns ``odometry.*``.
4. :func:`write_kitti2015_predictions` / :func:`write_odometry_predictions` write any
   predictor's output in KITTI's formats; :class:`FilePredictor` and
   :func:`evaluate_odometry_file` score such files.
5. :func:`format_table1` ... :func:`format_table5` print Markdown tables in the paper's layout,
   with the paper's own KITTI numbers (:data:`PAPER_TABLE1` ...) as reference rows.

One module per step, each importing only from the ones above it: :mod:`.predictors` (1),
:mod:`.resize` (2), :mod:`.scoring` (3), :mod:`.diagnostics` (whether a training run learns:
:func:`flow_diagnostics`, :func:`disparity_diagnostics`), :mod:`.reconstruction` (what can be
measured on frames without ground truth: :func:`reconstruction_error`, :func:`census_by_region`,
:func:`left_right_consistency`, :func:`ramp_share`),
:mod:`.files` (4), :mod:`.tables` (5). Every public name is
importable from ``udf_lib.evaluate``.
"""
from __future__ import annotations

from .diagnostics import (GRAD_THRESHOLD, disparity_diagnostics, epe_vs_zero, flow_diagnostics,
                          image_gradient, right_image_use)
from .files import (
    FilePredictor,
    data_identity,
    evaluate_odometry_file,
    prediction_source,
    write_json,
    write_kitti2015_predictions,
    write_kitti_predictions,
    write_odometry_predictions,
)
from .predictors import (
    AUTO,
    MAIN_ROW,
    QUANTITIES,
    ROW_LABELS,
    GroundTruthPredictor,
    ModelPredictor,
    OpenCVPredictor,
    Prediction,
    Predictor,
    PredictorNetworks,
    ZeroPredictor,
    check_input_size,
    fill_invalid_disparity,
    load_predictor,
    networks_predictor,
    stack_arrays,
    make_predictor,
)
from .reconstruction import (
    census_by_region,
    disparity_flow,
    inside_all,
    left_right_consistency,
    ramp_share,
    reconstruction_error,
)
from .resize import (disparity_to_original, flow_to_original, mask_to_original,
                     prediction_to_original)
from .scoring import (
    EvalConfig,
    check_rows,
    eval_batches,
    evaluate_kitti,
    evaluate_kitti2012,
    evaluate_kitti2015,
    evaluate_odometry,
    kitti_dataset,
    odometry_scores,
    predict_trajectories,
    resolve_size,
    sequence_name,
)
from .tables import (
    PAPER_LABEL,
    PAPER_TABLE1,
    PAPER_TABLE2,
    PAPER_TABLE3,
    PAPER_TABLE4,
    PAPER_TABLE5,
    format_table1,
    format_table2,
    format_table3,
    format_table4,
    format_table5,
    rows_from_results,
)

__all__ = [
    "MAIN_ROW",
    "GRAD_THRESHOLD",
    "epe_vs_zero",
    "flow_diagnostics",
    "disparity_diagnostics",
    "right_image_use",
    "image_gradient",
    "disparity_flow",
    "inside_all",
    "reconstruction_error",
    "census_by_region",
    "left_right_consistency",
    "ramp_share",
    "ROW_LABELS",
    "Prediction",
    "Predictor",
    "PredictorNetworks",
    "ModelPredictor",
    "OpenCVPredictor",
    "GroundTruthPredictor",
    "ZeroPredictor",
    "FilePredictor",
    "data_identity",
    "prediction_source",
    "load_predictor",
    "networks_predictor",
    "stack_arrays",
    "make_predictor",
    "check_input_size",
    "flow_to_original",
    "disparity_to_original",
    "mask_to_original",
    "prediction_to_original",
    "fill_invalid_disparity",
    "EvalConfig",
    "evaluate_kitti",
    "evaluate_kitti2015",
    "evaluate_kitti2012",
    "kitti_dataset",
    "odometry_scores",
    "evaluate_odometry",
    "resolve_size",
    "check_rows",
    "eval_batches",
    "sequence_name",
    "predict_trajectories",
    "evaluate_odometry_file",
    "write_kitti_predictions",
    "write_kitti2015_predictions",
    "write_odometry_predictions",
    "write_json",
    "PAPER_TABLE1",
    "PAPER_TABLE2",
    "PAPER_TABLE3",
    "PAPER_TABLE4",
    "PAPER_TABLE5",
    "rows_from_results",
    "format_table1",
    "format_table2",
    "format_table3",
    "format_table4",
    "format_table5",
]
