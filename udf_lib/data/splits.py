"""The paper's training and test splits of KITTI, as data (no KITTI file is needed to use them).

* **raw, paper split** (Training Details: "all of the raw data in KITTI excluding the scenes
  appeared in KITTI 2015"): every raw drive except :data:`KITTI2015_TRAIN_DRIVES`, the 29 drives
  that hold one of the 200 KITTI 2015 training frames. The list is KITTI's devkit mapping
  ``train_mapping.txt`` (one ``date drive frame`` line per training frame, blank where a frame
  has no raw source: 142 of the 200 have one), reduced to its distinct drives.
* **odometry**: training on sequences 00-08 (:data:`ODOMETRY_TRAIN_SEQUENCES`), the paper's
  Tables 3 and 4 on 09 and 10 (:data:`ODOMETRY_TEST_SEQUENCES`).
* **frames** (not the paper's): all the frames of a plain folder (the user's own).
"""
from __future__ import annotations

__all__ = ["RAW_SPLITS", "TRAIN_SPLITS", "KITTI2015_TRAIN_DRIVES", "ODOMETRY_TRAIN_SEQUENCES",
           "ODOMETRY_TEST_SEQUENCES", "excluded_by_split"]

#: ``RawPairs(split=...)``: ``"all"`` drives, or the ``"paper"``'s (without KITTI 2015 scenes).
RAW_SPLITS = ("all", "paper")
#: ``TrainConfig.data.split`` / ``udf train --split``: the raw splits, ``"odometry"`` (00-08), or
#: ``"frames"``: every consecutive pair of a plain folder of stereo frames (the user's own frames
#: or video, :class:`~udf_lib.data.datasets.FramePairs`).
TRAIN_SPLITS = RAW_SPLITS + ("odometry", "frames")

#: Raw drives holding a KITTI 2015 training frame (devkit ``train_mapping.txt``), with the
#: number of those frames each holds.
KITTI2015_TRAIN_DRIVES: dict[str, int] = {
    "2011_09_26_drive_0005_sync": 2,
    "2011_09_26_drive_0009_sync": 6,
    "2011_09_26_drive_0011_sync": 5,
    "2011_09_26_drive_0013_sync": 4,
    "2011_09_26_drive_0014_sync": 12,
    "2011_09_26_drive_0015_sync": 9,
    "2011_09_26_drive_0017_sync": 4,
    "2011_09_26_drive_0018_sync": 7,
    "2011_09_26_drive_0019_sync": 3,
    "2011_09_26_drive_0022_sync": 3,
    "2011_09_26_drive_0027_sync": 2,
    "2011_09_26_drive_0028_sync": 8,
    "2011_09_26_drive_0029_sync": 2,
    "2011_09_26_drive_0032_sync": 10,
    "2011_09_26_drive_0036_sync": 2,
    "2011_09_26_drive_0046_sync": 2,
    "2011_09_26_drive_0051_sync": 11,
    "2011_09_26_drive_0056_sync": 7,
    "2011_09_26_drive_0057_sync": 6,
    "2011_09_26_drive_0059_sync": 10,
    "2011_09_26_drive_0070_sync": 2,
    "2011_09_26_drive_0084_sync": 3,
    "2011_09_26_drive_0096_sync": 3,
    "2011_09_26_drive_0101_sync": 5,
    "2011_09_26_drive_0104_sync": 2,
    "2011_09_28_drive_0002_sync": 1,
    "2011_09_29_drive_0004_sync": 8,
    "2011_09_29_drive_0071_sync": 2,
    "2011_10_03_drive_0047_sync": 1,
}

#: Odometry sequences the paper trains on.
ODOMETRY_TRAIN_SEQUENCES = tuple(f"{i:02d}" for i in range(9))
#: Odometry sequences of the paper's Tables 3 and 4.
ODOMETRY_TEST_SEQUENCES = ("09", "10")


def excluded_by_split(drive: str, split: str) -> bool:
    """Whether raw drive folder ``drive`` (e.g. ``"2011_09_26_drive_0005_sync"``) is left out of
    ``split`` (:data:`RAW_SPLITS`).

    Raises:
        ValueError: an unknown split.
    """
    if split not in RAW_SPLITS:
        raise ValueError(f"unknown raw split {split!r}; expected one of {RAW_SPLITS}")
    return split == "paper" and drive in KITTI2015_TRAIN_DRIVES
