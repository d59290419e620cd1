"""What a training ``--data`` path is, and the folder of frames the training then reads.

* **kitti**: a KITTI raw folder (``DATE/DATE_drive_NNNN_sync``) or an odometry folder
  (``sequences/``), with its own calibration (:class:`~udf_lib.data.datasets.RawPairs`,
  :class:`~udf_lib.data.datasets.OdometryPairs`);
* **frames**: a plain folder of stereo frames (``left/`` and ``right/``, or ``image_02/`` and
  ``image_03/``, :class:`~udf_lib.data.datasets.FramePairs`), the camera given apart;
* **video**: a left and a right video, one side-by-side video, or a folder holding exactly
  ``left.<ext>`` and ``right.<ext>``: decoded once into a frames folder
  (:func:`~udf_lib.data.videos.extract_stereo_video`), then read as **frames**.

:func:`training_source` tells them apart, :func:`check_training_source` refuses before anything
is written what training would refuse (a missing right frame, a calibration of another image
size, no camera, ...), :func:`training_frames` returns the folder to train on.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Union

from .camera import CameraError, camera_for
from .datasets.common import DatasetError
from .datasets.frames import (IMAGE_SUFFIXES, FramePairs, frame_folders,
                              is_kitti_training_layout, no_camera_error)
from .videos import (VideoError, extract_stereo_video, open_video, split_side_by_side,
                     video_pair_in)

__all__ = ["SOURCE_KINDS", "TrainingSource", "training_source", "check_training_source",
           "training_frames"]

PathLike = Union[str, os.PathLike]

#: The kinds of :class:`TrainingSource`.
SOURCE_KINDS = ("kitti", "frames", "video")


@dataclass(frozen=True)
class TrainingSource:
    """A training input.

    Attributes:
        kind: one of :data:`SOURCE_KINDS`.
        path: the path as given (folder or video file).
        left, right: the videos of kind ``"video"`` (``right`` None side by side), else None.
        side_by_side: ``left`` holds both cameras (left half, right half).
    """

    kind: str
    path: Path
    left: Path | None = None
    right: Path | None = None
    side_by_side: bool = False

    @property
    def own(self) -> bool:
        """True for the user's own frames or videos (split ``"frames"``, camera needed)."""
        return self.kind != "kitti"


def _video_file(path: Path, right: PathLike | None, side_by_side: bool) -> TrainingSource:
    """The source of ``--data VIDEO`` with ``--right`` or ``--side-by-side``."""
    if path.suffix.lower() in IMAGE_SUFFIXES:
        raise DatasetError(f"{path}: an image, not a video or a folder; put your frames into "
                           f"left/ and right/ folders and give the folder")
    if right is not None and side_by_side:
        raise VideoError(f"{path}: give --right RIGHT or --side-by-side, not both")
    if right is None and not side_by_side:
        raise VideoError(f"{path}: a video needs the right camera's video (--right RIGHT) or "
                         f"--side-by-side (left half the left camera, right half the right)")
    if right is not None and not Path(right).is_file():
        raise VideoError(f"{right}: no such video file (--right)")
    return TrainingSource("video", path, path, None if right is None else Path(right),
                          side_by_side)


def training_source(data: PathLike, right: PathLike | None = None, side_by_side: bool = False
                    ) -> TrainingSource:
    """What ``data`` is (see the module docstring), with the ``--right`` video or the
    ``--side-by-side`` flag of a video.

    Raises:
        DatasetError: ``data`` does not exist or is none of the kinds.
        VideoError: a video without its right video or ``side_by_side`` (or with both), or
            ``right`` / ``side_by_side`` given with a folder (they are for videos).
    """
    path = Path(data)
    if not path.exists():
        raise DatasetError(f"{path}: no such file or folder (--data)")
    if path.is_file():
        return _video_file(path, right, side_by_side)
    source = None
    if is_kitti_training_layout(path):
        source = TrainingSource("kitti", path)
    elif frame_folders(path) is not None:
        source = TrainingSource("frames", path)
    else:
        videos = video_pair_in(path)
        if videos is not None:
            source = TrainingSource("video", path, videos[0], videos[1])
    if source is None:
        raise DatasetError(f"{path}: neither a KITTI raw folder (DATE/DATE_drive_NNNN_sync/"
                           f"image_02/data), an odometry folder (sequences/SS/image_2), a folder "
                           f"of frames (left/ and right/, or image_02/ and image_03/) nor one of "
                           f"videos (left.<ext> and right.<ext>)")
    if right is not None or side_by_side:
        flag = "--right" if right is not None else "--side-by-side"
        what = {"kitti": "a KITTI layout", "frames": "a folder of frames",
                "video": "a folder of left and right videos"}[source.kind]
        raise VideoError(f"{flag}: for a video given as --data; {path} is {what}")
    return source


def _video_frame_size(source: TrainingSource) -> tuple[int, int]:
    """``(W, H)`` of one camera's frames of a video source: its first frame (checked to
    decode, of one size left and right, of an even width side by side)."""
    sizes = []
    for video in (source.left, source.right):
        if video is None:
            continue
        capture = open_video(video)
        try:
            ok, frame = capture.read()
        finally:
            capture.release()
        if not ok or frame is None:
            raise VideoError(f"{video}: no frame could be decoded; training needs a video of at "
                             f"least two frames")
        if source.side_by_side:
            frame = split_side_by_side(frame, video)[0]
        sizes.append((video, (frame.shape[1], frame.shape[0])))
    (first, size), *rest = sizes
    for video, other in rest:
        if other != size:
            raise VideoError(f"{video}: {other[0]}x{other[1]} frames, but {first} has "
                             f"{size[0]}x{size[1]}; the left and right videos must have one size")
    return size


def check_training_source(source: TrainingSource, calib: PathLike | None = None,
                          fx: float | None = None, baseline: float | None = None) -> None:
    """Refuse what training on ``source`` with this camera would refuse, reading as little as
    possible (a folder's listing and first frame; a video's first frame): a missing right
    frame, different frame counts of a folder, a video that does not open, videos of
    different sizes, an odd side-by-side width, no camera for the user's own frames, a
    calibration :func:`~udf_lib.data.camera.camera_for` refuses (another image size), a
    camera for a KITTI layout. (A video's frame count is known only once it is decoded.)

    Raises:
        DatasetError, VideoError, CameraError: one line naming the file and what is wrong.
    """
    camera_given = calib is not None or fx is not None or baseline is not None
    if source.kind == "kitti":
        if camera_given:
            raise CameraError(f"{source.path}: a KITTI layout, which has its own calibration; "
                              f"--calib / --fx / --baseline are for your own frames or videos")
        return
    if source.kind == "frames":
        FramePairs(source.path, None, cache_bytes=0, calib=calib, fx=fx, baseline=baseline)
        return
    size = _video_frame_size(source)
    if camera_for(size, calib, fx, baseline) is None:
        raise no_camera_error(source.path)


def training_frames(source: TrainingSource, frames: PathLike, progress: bool = True,
                    replace: bool = False) -> Path:
    """The folder to train on: ``source.path`` for a KITTI layout or a folder of frames; for
    a video, the folder ``frames`` it is decoded into (or was, for the same videos: reused;
    :func:`~udf_lib.data.videos.extract_stereo_video`, with ``progress`` and ``replace``)."""
    if source.kind != "video":
        return source.path
    return extract_stereo_video(frames, source.left, source.right, source.side_by_side,
                                progress=progress, replace=replace)
