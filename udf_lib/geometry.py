"""Camera geometry of the paper: pixel grid, back-projection (Eq. 1), rigid transforms,
projection and the rigid flow (Eq. 5), 6-DoF poses, and disparity <-> depth.

Conventions (``docs/conventions.md``), which hold for every function here:

* Pixel ``(u, v)`` is column ``u``, row ``v``; integer coordinates ``0..W-1``, ``0..H-1`` sit at
  pixel centres (OpenCV's convention, no half-pixel offset).
* Camera coordinates: x right, y down, z forward, in metres.
* ``K``: ``(B, 3, 3)`` intrinsics in pixels of the resolution they are used with.
* ``T12``: ``(B, 4, 4)``, maps camera-1 coordinates to camera-2 coordinates, ``X2 = T12 X1``.
* Depth ``(B, 1, H, W)`` in metres; disparity ``(B, 1, H, W)`` in pixels; ``D = baseline * fx / d``.

Every function is batched, differentiable, device- and dtype-agnostic (float32 and float64).
"""
from __future__ import annotations

import math
from typing import Union

import torch
from torch import Tensor

__all__ = [
    "MIN_DEPTH",
    "MIN_DISPARITY",
    "pixel_grid",
    "backproject",
    "transform_points",
    "project",
    "rigid_flow",
    "euler_to_rotation",
    "pose_vec_to_mat",
    "pose_mat_to_vec",
    "invert_pose",
    "scale_intrinsics",
    "disparity_to_depth",
    "depth_to_disparity",
]

#: Smallest depth (metres) used as a divisor in :func:`project`. A point at or behind the camera
#: (z <= MIN_DEPTH) is projected as if it were at z = MIN_DEPTH: far outside the image, but finite.
MIN_DEPTH = 1e-3
#: Smallest disparity (pixels) used as a divisor in :func:`disparity_to_depth`.
MIN_DISPARITY = 1e-6

Scalar = Union[float, Tensor]


def _check_map(x: Tensor, channels: int, name: str) -> None:
    if x.dim() != 4 or x.shape[1] != channels:
        raise ValueError(f"{name} must have shape (B, {channels}, H, W), got {tuple(x.shape)}")


def _check_matrix(m: Tensor, n: int, name: str) -> None:
    if m.dim() != 3 or m.shape[1:] != (n, n):
        raise ValueError(f"{name} must have shape (B, {n}, {n}), got {tuple(m.shape)}")


def _per_batch(x: Scalar, ref: Tensor) -> Tensor:
    """A float or a ``(B,)`` tensor as a ``(B or 1, 1, 1, 1)`` tensor broadcastable to ``ref``."""
    t = torch.as_tensor(x, dtype=ref.dtype, device=ref.device)
    return t.reshape(-1, 1, 1, 1)


def pixel_grid(h: int, w: int, dtype: torch.dtype = torch.float32,
               device: torch.device | str | None = None) -> Tensor:
    """Homogeneous pixel coordinates ``P = [u, v, 1]`` of an ``h x w`` image.

    Args:
        h, w: image height and width in pixels.

    Returns:
        ``(1, 3, h, w)``: channel 0 is the column ``u`` (0..w-1), channel 1 the row ``v``
        (0..h-1), channel 2 is ones. Integer coordinates are pixel centres.

    Example:
        >>> pixel_grid(2, 3)[0, :, 1, 2].tolist()
        [2.0, 1.0, 1.0]
    """
    v, u = torch.meshgrid(torch.arange(h, dtype=dtype, device=device),
                          torch.arange(w, dtype=dtype, device=device), indexing="ij")
    return torch.stack([u, v, torch.ones_like(u)], dim=0).unsqueeze(0)


def backproject(depth: Tensor, K: Tensor) -> Tensor:
    """Lift every pixel to a 3-D point in its camera's coordinates, paper Eq. 1:
    ``Q(i, j) = D(i, j) K^-1 P(i, j)``.

    Args:
        depth: ``(B, 1, H, W)`` depth (z) in metres.
        K: ``(B, 3, 3)`` intrinsics in pixels at resolution ``H x W``.

    Returns:
        ``(B, 3, H, W)`` points ``(x, y, z)`` in metres; ``z`` equals ``depth``.
    """
    _check_map(depth, 1, "depth")
    _check_matrix(K, 3, "K")
    b, _, h, w = depth.shape
    rays = torch.linalg.inv(K) @ pixel_grid(h, w, depth.dtype, depth.device).reshape(1, 3, -1)
    return rays.reshape(-1, 3, h, w) * depth


def transform_points(points: Tensor, T: Tensor) -> Tensor:
    """Apply a rigid transform to a map of points: ``X' = R X + t``.

    Args:
        points: ``(B, 3, H, W)`` points in metres, in the source frame.
        T: ``(B, 4, 4)`` rigid transform from the source to the target frame (e.g. ``T12``).

    Returns:
        ``(B, 3, H, W)`` points in the target frame, metres.
    """
    _check_map(points, 3, "points")
    _check_matrix(T, 4, "T")
    b, _, h, w = points.shape
    flat = points.reshape(b, 3, -1)
    out = T[:, :3, :3] @ flat + T[:, :3, 3:]
    return out.reshape(b, 3, h, w)


def project(points: Tensor, K: Tensor, min_depth: float = MIN_DEPTH) -> Tensor:
    """Perspective projection ``p = (K X)_{xy} / z`` of a map of camera-frame points.

    The depth used as divisor is clamped to ``min_depth`` (metres): a point at or behind the
    camera lands far outside the image instead of producing NaN or Inf (the original code
    divided by ``z + 1e-10`` and could return Inf).

    Args:
        points: ``(B, 3, H, W)`` points in metres, camera coordinates.
        K: ``(B, 3, 3)`` intrinsics in pixels.
        min_depth: smallest divisor in metres.

    Returns:
        ``(B, 2, H, W)`` pixel coordinates ``(u, v)``.
    """
    _check_map(points, 3, "points")
    _check_matrix(K, 3, "K")
    b, _, h, w = points.shape
    cam = (K @ points.reshape(b, 3, -1)).reshape(b, 3, h, w)
    z = points[:, 2:3].clamp(min=min_depth)
    # K's last row is (0, 0, 1): cam[:, 2] equals z, so divide by the clamped z directly.
    return cam[:, :2] / z


def rigid_flow(depth: Tensor, T: Tensor, K: Tensor) -> Tensor:
    """Flow induced by camera motion over a static scene, paper Eq. 5:
    ``F_rig = K T D K^-1 P - P``.

    Args:
        depth: ``(B, 1, H, W)`` depth of frame 1 in metres.
        T: ``(B, 4, 4)`` pose ``T12`` (camera-1 to camera-2 coordinates).
        K: ``(B, 3, 3)`` intrinsics in pixels at ``H x W``.

    Returns:
        ``(B, 2, H, W)`` flow in pixels; pixel ``p`` of frame 1 moves to ``p + F`` in frame 2.
    """
    q2 = transform_points(backproject(depth, K), T)
    h, w = depth.shape[-2:]
    return project(q2, K) - pixel_grid(h, w, depth.dtype, depth.device)[:, :2]


def euler_to_rotation(angles: Tensor) -> Tensor:
    """Rotation matrices ``R = Rx(rx) Ry(ry) Rz(rz)`` from Euler angles.

    Args:
        angles: ``(B, 3)`` angles ``(rx, ry, rz)`` in radians.

    Returns:
        ``(B, 3, 3)`` proper rotation matrices.
    """
    if angles.dim() != 2 or angles.shape[1] != 3:
        raise ValueError(f"angles must have shape (B, 3), got {tuple(angles.shape)}")
    rx, ry, rz = angles.unbind(dim=1)
    zero, one = torch.zeros_like(rx), torch.ones_like(rx)

    def mat(rows):
        return torch.stack([torch.stack(r, dim=-1) for r in rows], dim=-2)

    cx, sx, cy, sy, cz, sz = rx.cos(), rx.sin(), ry.cos(), ry.sin(), rz.cos(), rz.sin()
    Rx = mat([[one, zero, zero], [zero, cx, -sx], [zero, sx, cx]])
    Ry = mat([[cy, zero, sy], [zero, one, zero], [-sy, zero, cy]])
    Rz = mat([[cz, -sz, zero], [sz, cz, zero], [zero, zero, one]])
    return Rx @ Ry @ Rz


def pose_vec_to_mat(vec: Tensor) -> Tensor:
    """6-vector pose to a 4x4 rigid transform, as the original MotionNet output is read.

    ``vec = (tx, ty, tz, rx, ry, rz)``: translation in metres, then Euler angles in radians,
    composed as ``R = Rx(rx) Ry(ry) Rz(rz)`` (x applied last). Angles are clipped to
    ``[-pi, pi]`` as in the original code. ``T = [[R, t], [0, 0, 0, 1]]`` maps camera-1
    coordinates to camera-2 coordinates (``T12``).

    Args:
        vec: ``(B, 6)`` pose vectors.

    Returns:
        ``(B, 4, 4)`` rigid transforms.
    """
    if vec.dim() != 2 or vec.shape[1] != 6:
        raise ValueError(f"pose vector must have shape (B, 6), got {tuple(vec.shape)}")
    R = euler_to_rotation(vec[:, 3:].clamp(-math.pi, math.pi))
    top = torch.cat([R, vec[:, :3].unsqueeze(-1)], dim=2)
    bottom = torch.zeros_like(top[:, :1])
    bottom[:, 0, 3] = 1.0
    return torch.cat([top, bottom], dim=1)


def pose_mat_to_vec(T: Tensor) -> Tensor:
    """Inverse of :func:`pose_vec_to_mat`: ``(B, 4, 4) -> (B, 6)`` = ``(tx, ty, tz, rx, ry, rz)``.

    With ``R = Rx Ry Rz``: ``ry = asin(R[0, 2])``, ``rx = atan2(-R[1, 2], R[2, 2])``,
    ``rz = atan2(-R[0, 1], R[0, 0])``; exact for ``|ry| < pi / 2`` (the gimbal-lock case
    ``|ry| = pi / 2`` returns one of the equivalent solutions).
    """
    _check_matrix(T, 4, "T")
    R = T[:, :3, :3]
    ry = torch.asin(R[:, 0, 2].clamp(-1.0, 1.0))
    rx = torch.atan2(-R[:, 1, 2], R[:, 2, 2])
    rz = torch.atan2(-R[:, 0, 1], R[:, 0, 0])
    return torch.cat([T[:, :3, 3], torch.stack([rx, ry, rz], dim=1)], dim=1)


def invert_pose(T: Tensor) -> Tensor:
    """Inverse of a rigid transform, ``[R, t]^-1 = [R^T, -R^T t]`` (``T21`` from ``T12``).

    Args:
        T: ``(B, 4, 4)`` rigid transforms.

    Returns:
        ``(B, 4, 4)``.
    """
    _check_matrix(T, 4, "T")
    Rt = T[:, :3, :3].transpose(1, 2)
    top = torch.cat([Rt, -Rt @ T[:, :3, 3:]], dim=2)
    return torch.cat([top, T[:, 3:]], dim=1)


def scale_intrinsics(K: Tensor, sx: float, sy: float) -> Tensor:
    """Intrinsics of an image resized by factors ``(sx, sy)`` (new size / old size).

    ``fx, cx`` are multiplied by ``sx`` and ``fy, cy`` by ``sy``, the convention of the paper's
    code (a half-pixel-exact resize would map ``cx -> (cx + 0.5) sx - 0.5``; the difference is
    below one pixel and udf keeps the original convention everywhere).

    Args:
        K: ``(B, 3, 3)`` intrinsics in pixels.
        sx, sy: horizontal and vertical scale factors.

    Returns:
        ``(B, 3, 3)`` new intrinsics (a new tensor).
    """
    _check_matrix(K, 3, "K")
    scale = torch.tensor([[sx], [sy], [1.0]], dtype=K.dtype, device=K.device)
    return K * scale


def disparity_to_depth(disp: Tensor, fx: Scalar, baseline: Scalar,
                       min_disp: float = MIN_DISPARITY) -> Tensor:
    """Depth from disparity, ``D = baseline * fx / d`` (paper, Overall Structure).

    Args:
        disp: ``(B, 1, H, W)`` disparity in pixels of the resolution that ``fx`` belongs to.
        fx: horizontal focal length in pixels, a float or a ``(B,)`` tensor.
        baseline: stereo baseline in metres, a float or a ``(B,)`` tensor.
        min_disp: disparities are clamped to at least this (pixels) so that zero or negative
            disparity gives a large finite depth, never Inf or a negative depth.

    Returns:
        ``(B, 1, H, W)`` depth in metres.
    """
    _check_map(disp, 1, "disp")
    return _per_batch(baseline, disp) * _per_batch(fx, disp) / disp.clamp(min=min_disp)


def depth_to_disparity(depth: Tensor, fx: Scalar, baseline: Scalar,
                       min_depth: float = MIN_DEPTH) -> Tensor:
    """Disparity from depth, ``d = baseline * fx / D``; depth is clamped to ``min_depth`` (m).

    Args:
        depth: ``(B, 1, H, W)`` depth in metres.
        fx: focal length in pixels (float or ``(B,)``); baseline in metres (float or ``(B,)``).

    Returns:
        ``(B, 1, H, W)`` disparity in pixels.
    """
    _check_map(depth, 1, "depth")
    return _per_batch(baseline, depth) * _per_batch(fx, depth) / depth.clamp(min=min_depth)
