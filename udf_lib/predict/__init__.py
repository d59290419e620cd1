"""Predictions on your own frames: two images, two stereo pairs, or a folder of video frames.

``udf predict`` on anything a user has (:func:`frame_pairs` finds the work):

* two images ``IMG1 IMG2``: optical flow ``F12``;
* with ``--right R1 R2``: two stereo pairs, giving flow, left disparity, and with a camera
  (:func:`camera_for`) depth, the motion mask and the rigid alignment; the pose ``T12``;
* one image with ``--right R1``: one stereo pair, giving disparity (and depth with a camera);
* a folder of consecutive frames (sorted by name), optionally ``--right FOLDER`` with the same
  file names: every consecutive pair, and the chained trajectory. A KITTI raw drive folder
  (``image_02/data``, ``image_03/data``) or odometry sequence (``image_2``, ``image_3``) is
  recognised as such; its ``velodyne_points``/``oxts`` folders are ignored;
* videos (:func:`input_pairs`): a left and a right video, one side-by-side video
  (``--side-by-side``), or a folder holding ``left.<ext>`` and ``right.<ext>``: every
  consecutive pair of their frames, named ``0000000000`` on.

Images may be PNG or JPEG, 8-bit colour (or grey), of any size: each is resized to the network's
input size (:attr:`~udf_lib.evaluate.predictors.Predictor.size`) and every prediction back to the
image's own size (:mod:`udf_lib.evaluate.resize`), so the numbers are in pixels of the images
given. Every input is read and checked before anything is written, and everything is written
into a fresh folder beside ``OUT`` that is renamed into place at the end: a bad input, an error
or an interruption leaves no half-written output.

Written per pair, named after the first frame (``NAME``)::

    OUT/flow/NAME.png         KITTI flow PNG (16-bit, u, v, valid), pixels of the image
    OUT/flow_color/NAME.png   the flow on the Middlebury colour wheel (viz.flow_to_color), one
                              scale for every pair (viz.flow_scale of all their flows)
    OUT/flow_legend.png       that scale's colour wheel: its rim is the full-colour length (px)
    OUT/disp_0/NAME.png       stereo: KITTI disparity PNG (uint16, d * 256) of the left image
    OUT/disp_color/NAME.png   stereo: the disparity map (viz.disparity_to_color)
    OUT/depth/NAME.png        stereo + camera: KITTI depth PNG (uint16, metres * 256, 0 = none)
    OUT/depth_color/NAME.png  stereo + camera: inverse depth over each image's own robust
                              range (viz.depth_to_color, viz.depth_range)
    OUT/mask/NAME.png         stereo + camera + MotionNet: uint8, 255 = moving
    OUT/poses.txt             stereo + MotionNet: KITTI poses (camera-to-world, frame 0 = I),
                              refined by the rigid alignment with a camera (else MotionNet's,
                              and the summary says so)

The package: :mod:`.frames` (finding, reading and checking the inputs), :mod:`.camera` (the
camera, and what the inputs allow) and :mod:`.output` (predicting and writing).
"""
from __future__ import annotations

from .camera import camera_for, restrict_predictor
from .frames import (IMAGE_SUFFIXES, FramePair, PredictInputError, check_frames, frame_pairs,
                     input_pairs, read_frame)
from .output import OUTPUT_ENTRIES, Summary, pair_batch, predict_frames

__all__ = ["IMAGE_SUFFIXES", "OUTPUT_ENTRIES", "PredictInputError", "FramePair", "Summary",
           "frame_pairs", "input_pairs", "read_frame", "check_frames", "camera_for",
           "restrict_predictor", "pair_batch", "predict_frames"]
