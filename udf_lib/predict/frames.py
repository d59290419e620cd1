"""Finding, reading and checking the frames of ``udf predict`` (:mod:`udf_lib.predict`).

:func:`frame_pairs` turns what a user passes (two images, two stereo pairs, one stereo pair, a
folder of frames, a KITTI drive) into :class:`FramePair` s; :func:`read_frame` reads one image
and :func:`check_frames` reads them all once, before anything is written. A bad input raises
:class:`PredictInputError`, whose message names the file and what is wrong.
"""
from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Union

import cv2
import numpy as np
from tqdm.auto import tqdm

__all__ = ["IMAGE_SUFFIXES", "PredictInputError", "FramePair", "frame_pairs", "input_pairs",
           "read_frame", "check_frames"]

PathLike = Union[str, os.PathLike]
#: File name endings read as images (case-insensitive).
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


class PredictInputError(ValueError):
    """An input of ``udf predict`` that cannot be used; the message names the file and why."""


@dataclass(frozen=True)
class FramePair:
    """One prediction: frames 1 and 2 of the left camera, and of the right one for stereo.

    Attributes:
        name: output file stem (the first left frame's stem).
        left1, left2: image paths (``left2`` None: one stereo pair, no motion).
        right1, right2: image paths, or None (flow only).
    """

    name: str
    left1: Path
    left2: Path | None
    right1: Path | None = None
    right2: Path | None = None

    @property
    def stereo(self) -> bool:
        """True when the right images are given."""
        return self.right1 is not None

    @property
    def motion(self) -> bool:
        """True when there is a second frame (flow and pose)."""
        return self.left2 is not None



# --------------------------------------------------------------------------------------------
# finding the frames


def _images_in(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir()
                  if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)


def _kitti_subfolders(folder: Path) -> tuple[Path, Path | None] | None:
    """(left, right) image folders of a KITTI raw drive or odometry sequence folder, or None."""
    for left, right in (("image_02/data", "image_03/data"), ("image_2", "image_3")):
        if (folder / left).is_dir():
            return folder / left, (folder / right if (folder / right).is_dir() else None)
    return None


def _right_partners(left: Sequence[Path], right_folder: Path) -> list[Path]:
    out = []
    for path in left:
        partner = right_folder / path.name
        if not partner.is_file():
            raise PredictInputError(f"{partner}: missing right image for {path} (the right "
                                    f"folder needs the same file names as the left)")
        out.append(partner)
    return out


def frame_pairs(inputs: Sequence[PathLike], right: Sequence[PathLike] | None = None
                ) -> list[FramePair]:
    """The pairs to predict for ``udf predict INPUTS [--right RIGHT]``.

    Args:
        inputs: two image files (frames 1 and 2), one image (with one right image: a single
            stereo pair), or one folder of consecutive frames (images sorted by name; a KITTI
            raw drive or odometry sequence folder is read from its ``image_02/data`` or
            ``image_2`` subfolder).
        right: the right images: one file per left file, or a folder (same file names) for a
            folder; None: flow only (a KITTI folder's ``image_03/data`` / ``image_3`` is used
            when present).

    Raises:
        PredictInputError: a missing file or folder, a folder with fewer than two images, a
            right image missing for a left one, or a mix of files and folders.
    """
    paths = [Path(p) for p in inputs]
    rights = None if right is None else [Path(p) for p in right]
    for p in paths + (rights or []):
        if not p.exists():
            raise PredictInputError(f"{p}: no such file or folder")
    if len(paths) == 1 and paths[0].is_dir():
        folder = paths[0]
        kitti = _kitti_subfolders(folder)
        left_folder, auto_right = kitti if kitti is not None else (folder, None)
        left = _images_in(left_folder)
        if len(left) < 2:
            raise PredictInputError(f"{left_folder}: {len(left)} image(s) "
                                    f"({'/'.join(IMAGE_SUFFIXES)}); a folder of frames needs two "
                                    f"or more")
        if rights is not None and (len(rights) != 1 or not rights[0].is_dir()):
            raise PredictInputError(f"{rights[0]}: with a folder of left frames, --right must be "
                                    f"one folder of right frames")
        right_folder = rights[0] if rights is not None else auto_right
        partners = _right_partners(left, right_folder) if right_folder is not None else None
        return [FramePair(a.stem, a, b,
                          partners[i] if partners else None,
                          partners[i + 1] if partners else None)
                for i, (a, b) in enumerate(zip(left, left[1:]))]
    if len(paths) == 1 and paths[0].is_file():
        if rights is None or len(rights) != 1 or not rights[0].is_file():
            raise PredictInputError(f"{paths[0]}: one image needs its right image (--right R1) "
                                    f"for disparity, or a second frame for flow")
        return [FramePair(paths[0].stem, paths[0], None, rights[0])]
    if len(paths) != 2 or not all(p.is_file() for p in paths):
        raise PredictInputError("give two images (frame 1, frame 2) or one folder of frames, got "
                                + ", ".join(str(p) for p in paths))
    if rights is not None and (len(rights) != 2 or not all(p.is_file() for p in rights)):
        raise PredictInputError("--right needs two images (the right frames 1 and 2), got "
                                + ", ".join(str(p) for p in rights))
    r1, r2 = rights if rights is not None else (None, None)
    return [FramePair(paths[0].stem, paths[0], paths[1], r1, r2)]


def _videos(inputs: Sequence[Path], right: Sequence[Path] | None, side_by_side: bool
            ) -> tuple[Path, Path | None] | None:
    """``(left video, right video or None)`` where the inputs are videos, else None."""
    from ..data.videos import is_video, video_pair_in

    if len(inputs) == 1 and inputs[0].is_dir() and not side_by_side and right is None:
        return video_pair_in(inputs[0])
    if len(inputs) == 1 and is_video(inputs[0]):
        if right is not None and len(right) != 1:
            raise PredictInputError(f"{inputs[0]}: a left video takes one right video "
                                    f"(--right RIGHT_VIDEO)")
        return inputs[0], (right[0] if right is not None else None)
    if side_by_side:
        raise PredictInputError(f"--side-by-side: {inputs[0]} is not a video file")
    return None


@contextlib.contextmanager
def input_pairs(inputs: Sequence[PathLike], right: Sequence[PathLike] | None = None,
                side_by_side: bool = False, scratch: PathLike = ".", progress: bool = True
                ) -> Iterator[list[FramePair]]:
    """:func:`frame_pairs`, and for videos (a left and a right video, one side-by-side video
    with ``side_by_side``, or a folder holding ``left.<ext>`` and ``right.<ext>``) the pairs of
    their frames, decoded (:func:`udf_lib.data.videos.extract_stereo_video`) into a temporary
    folder under ``scratch`` that is removed on leaving the ``with`` block.

    Raises:
        PredictInputError, udf_lib.data.videos.VideoError: a bad input (named).
    """
    from ..data.videos import extract_stereo_video

    paths = [Path(p) for p in inputs]
    rights = None if right is None else [Path(p) for p in right]
    videos = _videos(paths, rights, side_by_side) if paths and paths[0].exists() else None
    if videos is None:
        yield frame_pairs(paths, rights)
        return
    Path(scratch).mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(dir=scratch, prefix=".udf-video-"))
    try:
        folder = extract_stereo_video(work / "frames", videos[0], videos[1],
                                      side_by_side=videos[1] is None, progress=progress)
        yield frame_pairs([folder / "left"], [folder / "right"])
    finally:
        shutil.rmtree(work, ignore_errors=True)


# --------------------------------------------------------------------------------------------
# reading and checking


def read_frame(path: PathLike) -> np.ndarray:
    """An 8-bit PNG or JPEG as ``(H, W, 3)`` uint8 RGB (grey replicated, alpha dropped).

    Raises:
        PredictInputError: no such file, not a readable image (corrupt, truncated, another
            format), or not 8 bits per channel (e.g. a KITTI flow or disparity PNG).
    """
    path = Path(path)
    if not path.is_file():
        raise PredictInputError(f"{path}: no such file")
    raw = cv2.imread(os.fspath(path), cv2.IMREAD_UNCHANGED)
    if raw is None:
        raise PredictInputError(f"{path}: not a readable PNG or JPEG image (corrupt, truncated "
                                f"or another format)")
    if raw.dtype != np.uint8:
        bits = raw.dtype.itemsize * 8
        raise PredictInputError(f"{path}: a {bits}-bit image; udf predict needs 8-bit camera "
                                f"images (KITTI's flow and disparity ground truth are 16-bit "
                                f"PNGs)")
    if raw.ndim == 2:
        return np.ascontiguousarray(np.repeat(raw[:, :, None], 3, axis=2))
    if raw.shape[2] not in (3, 4):
        raise PredictInputError(f"{path}: {raw.shape[2]} channels; expected colour or grey")
    return np.ascontiguousarray(raw[:, :, 2::-1])


def _frame_size(path: Path, cache: dict[Path, tuple[int, int]]) -> tuple[int, int]:
    if path not in cache:
        rgb = read_frame(path)
        cache[path] = (rgb.shape[1], rgb.shape[0])
    return cache[path]


def check_frames(pairs: Sequence[FramePair], progress: bool = True) -> tuple[int, int]:
    """Read every image of ``pairs`` once (so that a corrupt file stops the run before anything
    is written) and check that all have one size.

    Returns:
        The common image size ``(W, H)``.

    Raises:
        PredictInputError: an unreadable image (:func:`read_frame`), or images of different
            sizes (both named).
    """
    sizes: dict[Path, tuple[int, int]] = {}
    first: Path | None = None
    files = list(dict.fromkeys(p for pair in pairs for p in (pair.left1, pair.right1,
                                                             pair.left2, pair.right2)
                               if p is not None))
    for path in tqdm(files, desc="checking images", unit="image", disable=not progress):
        size = _frame_size(path, sizes)
        if first is None:
            first = path
        elif size != sizes[first]:
            w0, h0 = sizes[first]
            raise PredictInputError(f"{path}: {size[0]}x{size[1]}, but {first} is {w0}x{h0}; "
                                    f"all images of one run must have one size")
    assert first is not None
    return sizes[first]
