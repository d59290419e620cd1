"""KITTI's pose files (odometry ``poses/XX.txt``, one pose matrix per frame pair) and udf's depth
files, read and written exactly."""
from __future__ import annotations

import io
import os

import numpy as np

from ...fileio import atomic_write_bytes
from .png import KittiFormatError, PathLike, check_hw


def _check_rigid(R: np.ndarray, where: str, tolerance: float) -> None:
    err = np.abs(R @ R.T - np.eye(3)).max()
    if err > tolerance or np.linalg.det(R) < 0:
        raise KittiFormatError(f"{where}: the rotation part is not a rotation "
                               f"(|R R^T - I| = {err:.2e}, det = {np.linalg.det(R):.3f})")


def read_odometry_poses(path: PathLike, rigid_tolerance: float | None = 1e-3) -> np.ndarray:
    """Read an odometry pose file (``poses/SS.txt``).

    Each non-empty line holds the 12 numbers of a row-major 3x4 camera-to-world pose of the left
    camera (13 numbers with a leading frame index are accepted too).

    Args:
        rigid_tolerance: the largest ``|R R^T - I|`` accepted; None skips the check.

    Returns:
        ``(N, 4, 4)`` float64 camera-to-world poses.

    Raises:
        FileNotFoundError: no file at ``path``.
        KittiFormatError: a line with another count of numbers, non-numeric or non-finite
            values, no poses, or (with ``rigid_tolerance``) a rotation part that is not a
            rotation.
    """
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path}: no such file")
    poses = []
    with open(path, encoding="utf-8", errors="replace") as f:
        for number, line in enumerate(f, start=1):
            fields = line.split()
            if not fields:
                continue
            if len(fields) not in (12, 13):
                raise KittiFormatError(f"{path}, line {number}: a pose needs 12 numbers "
                                       f"(or 13 with a leading index), got {len(fields)}")
            try:
                values = np.array([float(x) for x in fields[-12:]], dtype=np.float64)
            except ValueError:
                raise KittiFormatError(f"{path}, line {number}: non-numeric values") from None
            if not np.all(np.isfinite(values)):
                raise KittiFormatError(f"{path}, line {number}: non-finite values (nan or inf) "
                                       f"in the pose")
            pose = np.eye(4)
            pose[:3] = values.reshape(3, 4)
            if rigid_tolerance is not None:
                _check_rigid(pose[:3, :3], f"{path}, line {number}", rigid_tolerance)
            poses.append(pose)
    if not poses:
        raise KittiFormatError(f"{path}: no poses in the file")
    return np.stack(poses)


def write_odometry_poses(path: PathLike, poses: np.ndarray) -> None:
    """Write camera-to-world poses, ``(N, 4, 4)`` or ``(N, 3, 4)``, as KITTI ``poses/SS.txt``:
    the first 3 rows, 12 numbers per line in ``%.9e`` (relative precision 1e-10)."""
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 3 or poses.shape[1:] not in ((4, 4), (3, 4)):
        raise ValueError(f"poses must have shape (N, 4, 4) or (N, 3, 4), got {poses.shape}")
    buf = io.StringIO()
    np.savetxt(buf, poses[:, :3, :].reshape(-1, 12), fmt="%.9e")
    atomic_write_bytes(path, buf.getvalue().encode())


def read_pose_matrix(path: PathLike) -> np.ndarray:
    """Read a udf ``pose/NNNNNN.txt``: 16 numbers, the row-major 4x4 ``T12``.

    Returns:
        ``(4, 4)`` float64 rigid transform (camera-1 to camera-2 coordinates, ``X2 = T12 X1``).

    Raises:
        KittiFormatError: not 16 numbers, a last row other than ``(0, 0, 0, 1)``, or a rotation
            part that is not a rotation.
    """
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path}: no such file")
    with open(path, encoding="utf-8", errors="replace") as f:
        fields = f.read().split()
    if len(fields) != 16:
        raise KittiFormatError(f"{path}: a 4x4 pose needs 16 numbers, got {len(fields)}")
    try:
        T = np.array([float(x) for x in fields], dtype=np.float64).reshape(4, 4)
    except ValueError:
        raise KittiFormatError(f"{path}: non-numeric values") from None
    if not np.all(np.isfinite(T)):
        raise KittiFormatError(f"{path}: non-finite values (nan or inf) in the pose")
    if not np.array_equal(T[3], [0.0, 0.0, 0.0, 1.0]):
        raise KittiFormatError(f"{path}: the last row must be 0 0 0 1, got {T[3].tolist()}")
    _check_rigid(T[:3, :3], str(path), 1e-6)
    return T


def write_pose_matrix(path: PathLike, T: np.ndarray) -> None:
    """Write a ``(4, 4)`` rigid transform as 4 lines of 4 numbers (``%.17g``, exact)."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"T must have shape (4, 4), got {T.shape}")
    buf = io.StringIO()
    np.savetxt(buf, T, fmt="%.17g")
    atomic_write_bytes(path, buf.getvalue().encode())


def read_depth_npy(path: PathLike) -> np.ndarray:
    """Read a udf ``depth/NNNNNN_10.npy``: ``(H, W)`` float32 depth in metres."""
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path}: no such file")
    try:
        depth = np.load(path, allow_pickle=False)
    except (ValueError, EOFError, OSError) as e:
        why = "an empty file" if os.path.getsize(path) == 0 else f"{type(e).__name__}: {e}"
        raise KittiFormatError(f"{path}: not a readable .npy array ({why}); render or copy "
                               f"it again") from None
    if depth.ndim != 2 or not np.issubdtype(depth.dtype, np.floating):
        raise KittiFormatError(f"{path}: depth must be a 2-D float array, got shape "
                               f"{depth.shape} and dtype {depth.dtype}")
    return depth.astype(np.float32, copy=False)


def write_depth_npy(path: PathLike, depth: np.ndarray) -> None:
    """Write an ``(H, W)`` depth map in metres as float32 ``.npy``."""
    depth = np.asarray(depth)
    check_hw(depth, "depth", 2)
    buf = io.BytesIO()
    np.save(buf, depth.astype(np.float32), allow_pickle=False)
    atomic_write_bytes(path, buf.getvalue())
