"""Training on the user's own stereo frames: a plain folder of left and right frames, with the
camera given by a calibration file or a focal length and a baseline (:mod:`udf_lib.data.camera`).

Layouts of a plain folder (frames in name order, PNG or JPEG, 8-bit colour, one size)::

    ROOT/left/NAME.png    ROOT/right/NAME.png          the same names in both
    ROOT/image_02/NAME.png, ROOT/image_03/NAME.png     KITTI's camera names
    ROOT/image_02/data/NAME.png, image_03/data/        (a raw drive folder)

A stereo video becomes such a folder first (:func:`udf_lib.data.videos.extract_stereo_video`).
"""
from __future__ import annotations

import os
from pathlib import Path

from udf_lib.data.camera import CameraError, camera_for
from udf_lib.data.datasets.common import (PAPER_SIZE, DatasetError, PathLike, Size,
                                          require_dir, stereo_tensors)
from udf_lib.data.datasets.training import CACHE_BYTES, RawPairs
from udf_lib.data.kitti import read_image

__all__ = ["IMAGE_SUFFIXES", "FRAME_FOLDERS", "frame_folders", "is_kitti_training_layout",
           "list_frames", "no_camera_error", "FramePairs"]

#: File name endings read as frames (case-insensitive).
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
#: ``(left, right)`` folder names of a plain folder, in the order they are looked for.
FRAME_FOLDERS = (("left", "right"), ("image_02/data", "image_03/data"), ("image_02", "image_03"))


def frame_folders(root: PathLike) -> tuple[Path, Path] | None:
    """``(left, right)`` image folders of a plain folder of frames (:data:`FRAME_FOLDERS`), or
    None where ``root`` has no left folder of them.

    Raises:
        DatasetError: a left folder without its right one (named).
    """
    root = Path(root)
    for left, right in FRAME_FOLDERS:
        if (root / left).is_dir():
            return root / left, require_dir(root / right, f"the right frames of {root / left}")
    return None


def is_kitti_training_layout(root: PathLike) -> bool:
    """Whether ``root`` looks like a KITTI raw folder (``DATE/DATE_drive_NNNN_sync``) or an
    odometry folder (``sequences/``): the layouts that bring their own calibration."""
    root = Path(root)
    if (root / "sequences").is_dir():
        return True
    return root.is_dir() and any(p.is_dir() for p in root.glob("*/*_drive_*_sync"))


def list_frames(folder: Path) -> list[str]:
    """Sorted names of the image files (:data:`IMAGE_SUFFIXES`) in ``folder``."""
    require_dir(folder, "frames")
    return sorted(e.name for e in os.scandir(folder)
                  if e.is_file() and os.path.splitext(e.name)[1].lower() in IMAGE_SUFFIXES)


def no_camera_error(path: PathLike) -> CameraError:
    """The refusal of the user's frames (or video) at ``path`` without a camera."""
    return CameraError(f"{path}: your own frames need the camera: --calib FILE (a KITTI "
                       f"calib_cam_to_cam.txt or calib.txt of these images) or --fx PX "
                       f"--baseline M (focal length in pixels of the images, baseline in metres)")


def _check_partners(left: Path, right: Path, names: list[str]) -> None:
    """The right folder must hold exactly the left folder's frame names."""
    present = set(list_frames(right))
    missing = [n for n in names if n not in present]
    if missing:
        more = f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""
        raise DatasetError(f"{right / missing[0]}: missing right frame{more} for "
                           f"{left / missing[0]}; the right folder needs the left's file names")
    if len(present) != len(names):
        extra = sorted(present - set(names))
        raise DatasetError(f"{right}: {len(present)} frames, but {left} has {len(names)} (the "
                           f"right folder also holds {extra[0]}); left and right need the same "
                           f"frames")


class FramePairs(RawPairs):
    """:class:`RawPairs` over a plain folder of stereo frames (see the module docstring):
    the pairs of consecutive frames in name order, ``(t, t+1)``.

    Items, augmentation (the paper's mirror and time-order swaps, the photometric option,
    :meth:`set_epoch`) and the image cache are :class:`RawPairs`'s: ``L1, R1, L2, R2`` float32
    ``(3, H, W)`` in ``[0, 1]`` at ``size = (W, H)``, ``K`` float32 ``(3, 3)`` (the camera of
    the images' own size ``(W0, H0)``, ``fx, cx`` times ``W / W0``, ``fy, cy`` times
    ``H / H0``), ``baseline`` metres, ``mirrored``, ``time_swapped``, ``standing``.

    Args:
        root: the plain folder.
        size, augment, seed, mirror_cx, time_swap, photometric, cache_bytes, standing: as
            :class:`RawPairs`.
        calib: a KITTI ``calib_cam_to_cam.txt`` (``P_rect_02/03``) or ``calib.txt``
            (``P2/P3``) at the images' resolution.
        fx: focal length in pixels of the images (instead of ``calib``; principal point at
            the image centre), with ``baseline`` in metres.

    Raises:
        DatasetError: no left/right folders, a missing right frame (named), left and right
            folders of different frame counts, fewer than two frames.
        CameraError: no camera given, or one :func:`~udf_lib.data.camera.camera_for` refuses
            (a calibration of another image size among them).
    """

    _root_what = "folder of stereo frames"

    def __init__(self, root: PathLike, size: Size | None = PAPER_SIZE, augment: bool = False,
                 seed: int = 0, mirror_cx: bool = True, time_swap: bool = True,
                 photometric: bool = False, cache_bytes: int = CACHE_BYTES,
                 standing: float = 0.0, *, calib: PathLike | None = None,
                 fx: float | None = None, baseline: float | None = None) -> None:
        self.camera_given = (calib, fx, baseline)
        #: ``(W0, H0)`` of the frames (the first left one's).
        self.image_size: Size | None = None
        super().__init__(root, size, augment, seed, mirror_cx, time_swap,
                         photometric=photometric, cache_bytes=cache_bytes, standing=standing)

    def _find_pairs(self) -> None:
        folders = frame_folders(self.root)
        if folders is None:
            raise DatasetError(f"{self.root}: no left/ and right/ (or image_02/ and image_03/) "
                               f"folders of frames")
        left, right = folders
        names = list_frames(left)
        if len(names) < 2:
            raise DatasetError(f"{left}: {len(names)} frame(s) ({'/'.join(IMAGE_SUFFIXES)}); "
                               f"training needs at least two consecutive frames")
        _check_partners(left, right, names)
        first = read_image(left / names[0])
        self.image_size = (first.shape[1], first.shape[0])
        calib, fx, baseline = self.camera_given
        camera = camera_for(self.image_size, calib, fx, baseline)
        if camera is None:
            raise no_camera_error(self.root)
        self.calibs.append(camera)
        for a, b in zip(names, names[1:]):
            self.pairs.append(((str(left / a), str(right / a), str(left / b), str(right / b)),
                               0))

    def _stereo(self, calib_index: int, original: Size, image: str) -> dict:
        """``K`` at :attr:`size` and the baseline; every frame must be of the first's size,
        for which the camera was given."""
        if tuple(original) != self.image_size:
            raise ValueError(f"{image}: {original[0]}x{original[1]} pixels, but the first "
                             f"frame is {self.image_size[0]}x{self.image_size[1]}; the frames "
                             f"of a folder must have one size (the camera is for that size)")
        return stereo_tensors(self.calibs[calib_index], original, self.size, image)
