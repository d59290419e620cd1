"""Small pure helpers shared by the course notebooks (``notebooks/``).

Every figure or widget of a notebook wraps a plain function; the ones that several notebooks need
live here so that they are tested without a browser (``tests/widgets/test_widgets.py``):

* :func:`find_data_samples`: the shipped ``data_samples/`` folder, found from the notebook's
  working directory (``notebooks/`` under nbval and JupyterLab) or from the package location,
  with the parts a notebook names rendered on first use (and announced first).
* :func:`sample_tensors`: a rendered :class:`udf_lib.data.synthetic.Sample` as batched torch
  tensors in the layouts of ``docs/conventions.md``.
* :func:`mask_iou`: intersection over union of two binary masks.

The explorer of notebook 13 (sliders for the hyperparameters of stage 3) splits its work into
an expensive part, computed once per sample, and a cheap part, recomputed on every slider move:

* :class:`ExplorerInputs` (expensive): the networks' outputs on one pair of
  ``data_samples/kitti2015`` (the paper's pipeline up to the rigid alignment,
  :func:`udf_lib.pipeline.run_figure2`), or, without checkpoints, that pair's ground truth made
  imperfect in a controlled way (:class:`ExplorerNoise`); :class:`ExplorerCache` holds them per pair.
* :func:`explore` (cheap): for :class:`ExplorerSettings` (``delta``, the region fraction, the
  loss weights, ``alpha``, ``beta``) the rigid alignment, the refined rigid flow, the motion mask
  ``M1``, the stage-3 loss terms and the errors against the ground truth
  (:class:`ExplorerResult`); :func:`explorer_figure` draws it and :func:`explorer_widget` puts
  sliders on it.

The training notebooks (09-11) plan a stage to a time budget and train it in chunks with a
live plot of its ``log.csv``: :func:`draw_log`, :func:`train_live`. The sweep of notebook 15
shows each run's flow side by side (:mod:`~udf_lib.widgets.sweep`, imported from there).

The package: :mod:`~udf_lib.widgets.samples`, :mod:`~udf_lib.widgets.explorer_inputs`,
:mod:`~udf_lib.widgets.explorer`, :mod:`~udf_lib.widgets.explorer_figure`,
:mod:`~udf_lib.widgets.training` and :mod:`~udf_lib.widgets.sweep`.
"""
from __future__ import annotations

from .samples import find_data_samples, sample_tensors, mask_iou
from .explorer_inputs import (CHECKPOINT_NAMES, EXPLORER_PAIR, EXPLORER_SCALES, KITTI2015_SEED,
                              ExplorerNoise, ExplorerInputs, find_shipped_checkpoint, load_pair,
                              second_frame_truth, noisy_ground_truth_inputs, network_inputs,
                              ExplorerCache)
from .explorer import (ExplorerSettings, ExplorerResult, Alignment, align, loss_terms, explore,
                       format_terms)
from .explorer_figure import explorer_figure, explorer_sliders, explorer_widget
from .training import draw_log, train_live

__all__ = [
    "find_data_samples",
    "sample_tensors",
    "mask_iou",
    "CHECKPOINT_NAMES",
    "EXPLORER_PAIR",
    "EXPLORER_SCALES",
    "KITTI2015_SEED",
    "ExplorerNoise",
    "ExplorerSettings",
    "ExplorerInputs",
    "ExplorerResult",
    "find_shipped_checkpoint",
    "load_pair",
    "second_frame_truth",
    "noisy_ground_truth_inputs",
    "network_inputs",
    "ExplorerCache",
    "Alignment",
    "align",
    "loss_terms",
    "explore",
    "format_terms",
    "explorer_figure",
    "explorer_sliders",
    "explorer_widget",
    "draw_log",
    "train_live",
]
