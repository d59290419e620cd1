"""Adapting the networks to your own frames: ``udf adapt``.

The method learns without labels, so it can keep learning on the frames it is asked about: a
stereo pair, two frames, two stereo pairs, or a folder or video of them. :func:`adapt_networks`
fine-tunes a checkpoint's networks on them with the paper's unsupervised losses that the frames
allow (:func:`adapt_objective`: stage 1's for two frames, the stereo term for a stereo pair,
stage 3's for two stereo pairs with a camera), each loss built on the one forward pass of
Figure 2 (:mod:`udf_lib.train.objective`). A :class:`Guard` keeps, per network, the weights that
reconstruct the inputs best on a fixed set of pixels, so that adapting never leaves a network
worse on its inputs by that measure. :func:`adapt_frames` is the whole command: adapt, predict
with the adapted networks (the files of ``udf predict``), and write the adapted checkpoint, the
loss curve and before / after pictures.

Adapting on the frames one then scores is test-time training: a photometric score on those
same frames says how well the networks fit them, not how well they generalise;
``benchmarks/adapt.py`` therefore scores adaptation against ground truth on held-out pairs of
rendered worlds that look unlike the training world.

The package: :mod:`.loop` (the objective, the augmentation, the steps), :mod:`.guard` (which
weights are kept) and :mod:`.job` (the command's inputs and outputs).
"""
from __future__ import annotations

from .guard import PARTS, Guard, flow_score, stereo_score
from .job import (ADAPT_FOLDER, ADAPT_GROUPS, AdaptSummary, adapt_frames, adapted_config,
                  before_after_picture)
from .loop import AdaptConfig, AdaptRecord, adapt_networks, adapt_objective, augment, guard_split

__all__ = ["PARTS", "Guard", "flow_score", "stereo_score", "ADAPT_FOLDER", "ADAPT_GROUPS",
           "AdaptSummary", "adapt_frames", "adapted_config", "before_after_picture",
           "AdaptConfig", "AdaptRecord", "adapt_networks", "adapt_objective", "augment",
           "guard_split"]
