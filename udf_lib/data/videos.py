"""Stereo videos read with OpenCV (``cv2.VideoCapture``) and decoded once into a folder of
frames that :class:`~udf_lib.data.datasets.FramePairs` trains on.

Two forms: a left and a right video of one size and frame count, or one side-by-side video
whose left half is the left camera and whose right half the right camera. :func:`extract_stereo_video`
writes every frame at its own resolution as an 8-bit PNG::

    OUT/left/0000000000.png, 0000000001.png, ...    left camera, (H, W, 3)
    OUT/right/0000000000.png, ...                   right camera, same names and size
    OUT/source.json                                 the videos (resolved paths, bytes), frames

The folder appears whole or not at all (written as a hidden temporary folder next to ``OUT``,
then renamed); an existing one of the same videos is reused. Every problem is a
:class:`VideoError` whose one-line message names the video and what is wrong.
"""
from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Iterator, Union

import cv2
import numpy as np
from tqdm.auto import tqdm

from ..fileio import atomic_write_text, write_png

__all__ = ["VIDEO_SUFFIXES", "SOURCE_RECORD", "VideoError", "is_video", "open_video",
           "frame_count", "read_frames", "count_frames", "split_side_by_side", "video_pair_in",
           "video_source", "extract_stereo_video"]

PathLike = Union[str, os.PathLike]

#: File name endings taken as videos (case-insensitive).
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg", ".wmv")
#: The file of an extracted folder that names the videos it came from.
SOURCE_RECORD = "source.json"


class VideoError(ValueError):
    """A video that cannot be used for training (the message names it and why)."""


def is_video(path: PathLike) -> bool:
    """Whether ``path`` names a file with a :data:`VIDEO_SUFFIXES` ending."""
    return Path(path).suffix.lower() in VIDEO_SUFFIXES and Path(path).is_file()


def open_video(path: PathLike) -> cv2.VideoCapture:
    """An opened ``cv2.VideoCapture`` of ``path``.

    Raises:
        VideoError: no such file, or OpenCV cannot open it (not a video, or a codec this
            OpenCV build lacks).
    """
    path = Path(path)
    if not path.is_file():
        raise VideoError(f"{path}: no such video file")
    capture = cv2.VideoCapture(os.fspath(path))
    if not capture.isOpened():
        capture.release()
        raise VideoError(f"{path}: OpenCV cannot open this video (not a video, or a codec this "
                         f"OpenCV build lacks); convert it (e.g. ffmpeg -i IN -c:v mjpeg "
                         f"OUT.avi) or extract its frames into left/ and right/ folders")
    return capture


def frame_count(path: PathLike) -> int:
    """The frame count the container states (``CAP_PROP_FRAME_COUNT``; 0 where it does not
    say; some formats state it only approximately: :func:`count_frames` decodes)."""
    capture = open_video(path)
    try:
        return max(0, int(capture.get(cv2.CAP_PROP_FRAME_COUNT)))
    finally:
        capture.release()


def _bgr_frames(path: PathLike) -> Iterator[np.ndarray]:
    """Every frame of the video ``path`` in order, ``(H, W, 3)`` uint8 in OpenCV's BGR order."""
    capture = open_video(path)
    try:
        while True:
            ok, frame = capture.read()
            if not ok or frame is None:
                return
            if frame.ndim == 2:
                frame = cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR)
            yield frame[:, :, :3]
    finally:
        capture.release()


def read_frames(path: PathLike) -> Iterator[np.ndarray]:
    """Every frame of the video ``path`` in order, as ``(H, W, 3)`` uint8 RGB arrays."""
    for frame in _bgr_frames(path):
        yield np.ascontiguousarray(frame[:, :, ::-1])


def count_frames(path: PathLike) -> int:
    """The number of frames of the video ``path``, counted by reading them (exact)."""
    capture = open_video(path)
    try:
        n = 0
        while capture.grab():
            n += 1
        return n
    finally:
        capture.release()


def split_side_by_side(frame: np.ndarray, path: PathLike = "side-by-side video"
                       ) -> tuple[np.ndarray, np.ndarray]:
    """The left and right halves of a side-by-side stereo frame.

    Args:
        frame: ``(H, W, C)`` with an even width ``W``.
        path: the video, for the message.

    Returns:
        ``(left, right)``: columns ``[0, W/2)`` (the left camera) and ``[W/2, W)``, each
        ``(H, W/2, C)``, contiguous copies.

    Raises:
        VideoError: an odd width (no two halves of one size).
    """
    width = frame.shape[1]
    if width % 2:
        raise VideoError(f"{path}: a side-by-side video must have an even width (two halves "
                         f"of one size), got {width}x{frame.shape[0]}")
    half = width // 2
    return np.ascontiguousarray(frame[:, :half]), np.ascontiguousarray(frame[:, half:])


def video_pair_in(folder: PathLike) -> tuple[Path, Path] | None:
    """``(left video, right video)`` of a folder holding ``left.<ext>`` and ``right.<ext>``
    (:data:`VIDEO_SUFFIXES`), or None where it holds neither.

    Raises:
        VideoError: only one of them, or several of one side (``left.mp4`` and ``left.avi``).
    """
    folder = Path(folder)
    found = {side: sorted(p for p in folder.iterdir() if p.stem.lower() == side and is_video(p))
             for side in ("left", "right")}
    if not found["left"] and not found["right"]:
        return None
    if len(found["left"]) != 1 or len(found["right"]) != 1:
        names = ", ".join(p.name for p in found["left"] + found["right"])
        raise VideoError(f"{folder}: a folder of stereo videos needs exactly one left.<ext> and "
                         f"one right.<ext>, found {names}")
    return found["left"][0], found["right"][0]


def video_source(left: PathLike, right: PathLike | None = None, side_by_side: bool = False
                 ) -> dict:
    """What an extracted folder records of its videos: resolved paths, sizes in bytes and the
    form (compared to tell whether an existing folder holds these videos' frames).

    Raises:
        VideoError: neither or both of ``right`` and ``side_by_side``, or a missing video.
    """
    if (right is None) != bool(side_by_side):
        raise VideoError(f"{left}: a stereo video needs the right camera's video (--right "
                         f"RIGHT) or --side-by-side (left half left camera), one of them")
    videos = [Path(left)] + ([] if right is None else [Path(right)])
    for v in videos:
        if not v.is_file():
            raise VideoError(f"{v}: no such video file")
    return {"left": str(videos[0].resolve()),
            "right": None if right is None else str(videos[1].resolve()),
            "side_by_side": bool(side_by_side),
            "bytes": [v.stat().st_size for v in videos]}


def _frame_pairs(left: Path, right: Path | None) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """``(left, right)`` BGR frames of two videos (``right`` None: halves of a side-by-side
    one), checked to be of one size and, at the end, of one count."""
    if right is None:
        for frame in _bgr_frames(left):
            yield split_side_by_side(frame, left)
        return
    lefts, rights = _bgr_frames(left), _bgr_frames(right)
    n = 0
    for a in lefts:
        b = next(rights, None)
        if b is None:
            rest = sum(1 for _ in lefts)
            raise VideoError(f"{left}: {n + 1 + rest} frames, but {right} has {n}; the left "
                             f"and right videos must have the same number of frames")
        if a.shape != b.shape:
            raise VideoError(f"{right}: {b.shape[1]}x{b.shape[0]} frames, but {left} has "
                             f"{a.shape[1]}x{a.shape[0]}; the left and right videos must have "
                             f"one size")
        n += 1
        yield a, b
    rest = sum(1 for _ in rights)
    if rest:
        raise VideoError(f"{right}: {n + rest} frames, but {left} has {n}; the left and right "
                         f"videos must have the same number of frames")


def _write_frames(folder: Path, left: Path, right: Path | None, progress: bool) -> dict:
    """Decode the videos into ``folder/left``, ``folder/right``; their count and size."""
    total = frame_count(left) or None
    count, size = 0, None
    bar = tqdm(total=total, desc=f"decoding {left.name}", unit="frame", disable=not progress,
               leave=False)
    try:
        for a, b in _frame_pairs(left, right):
            name = f"{count:010d}.png"
            write_png(folder / "left" / name, a)
            write_png(folder / "right" / name, b)
            size = (a.shape[1], a.shape[0])
            count += 1
            bar.update(1)
    finally:
        bar.close()
    if count < 2:
        raise VideoError(f"{left}: {count} frame(s); training needs a video of at least two "
                         f"frames")
    return {"frames": count, "size": list(size)}


def _recorded_source(folder: Path) -> dict | None:
    """The :data:`SOURCE_RECORD` of an extracted folder, or None where it has none."""
    try:
        return json.loads((folder / SOURCE_RECORD).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def extract_stereo_video(out: PathLike, left: PathLike, right: PathLike | None = None,
                         side_by_side: bool = False, progress: bool = True,
                         replace: bool = False) -> Path:
    """Decode a stereo video into the frames folder ``out`` (see the module docstring), or
    reuse ``out`` where it already holds the frames of the same videos.

    Args:
        out: the frames folder to write (e.g. ``RUN/frames``).
        left: the left camera's video, or the side-by-side video.
        right: the right camera's video (None with ``side_by_side``).
        side_by_side: ``left`` holds both cameras, left half and right half.
        progress: a tqdm progress bar while decoding.
        replace: an ``out`` that holds something else (other videos' frames) is deleted and
            written again; without it, such a folder is refused.

    Returns:
        ``out`` as a Path.

    Raises:
        VideoError: a video that does not open, has fewer than two frames or a different count
            or size than the other, an odd width side by side, or an ``out`` that holds other
            frames (without ``replace``).
    """
    out = Path(out)
    source = video_source(left, right, side_by_side)
    if out.exists():
        recorded = _recorded_source(out)
        if recorded is not None and {k: recorded.get(k) for k in source} == source:
            return out
        if not replace:
            raise VideoError(f"{out}: holds frames of other videos than {left}"
                             f"{' and ' + str(right) if right is not None else ''}; pass "
                             f"--overwrite to decode these, or train into another --out")
        if out.is_dir():
            shutil.rmtree(out)
        else:
            out.unlink()
    out.parent.mkdir(parents=True, exist_ok=True)
    for stale in out.parent.glob(f".{out.name}.*.tmp"):
        if stale.is_dir():
            shutil.rmtree(stale, ignore_errors=True)
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.", suffix=".tmp"))
    try:
        source.update(_write_frames(tmp, Path(left), None if right is None else Path(right),
                                    progress))
        atomic_write_text(tmp / SOURCE_RECORD, json.dumps(source, indent=1) + "\n")
        os.chmod(tmp, 0o755)
        os.rename(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out
