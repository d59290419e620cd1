"""The rigid alignment module (paper Eq. 3-4): refine the MotionNet pose with depth and flow.

Two point clouds of frame-1 pixels, both expressed in camera-2 coordinates, should agree on the
static, non-occluded part of the scene:

* ``Q^1 = T12 Q1``: frame-1 points (Eq. 1, from ``D1``) moved by the MotionNet pose;
* ``Q~1``: frame-2 points (from ``D2``) backward-warped to frame 1 with the optical flow (Eq. 2).

:func:`rigid_align` picks the region ``R`` where the two clouds are closest and solves
``dT = argmin sum_R ||dT Q^1 - Q~1||^2`` in closed form by SVD (Besl & McKay 1992; Kabsch);
:func:`refine_pose` builds the clouds and returns ``T'12 = dT T12`` (Eq. 4).

Nothing here is differentiable: the module runs under ``torch.no_grad`` and its outputs never
carry gradient (the original code wraps ``T'12`` in ``stop_gradient``).

Where the original code differs (``docs/original_code_notes.md`` section 3):

* region: the paper takes "25% of the points in the non-occluded area" (``selection="paper"``:
  the ``fraction`` of the *valid* points, exactly ``ceil(fraction * n_valid)`` of them). The code
  multiplies the distance of occluded pixels (``O < 0.75``) by 10000 and keeps the pixels strictly
  below the 25th percentile over *all* pixels (nearest rank, as TF's
  ``percentile(..., interpolation='nearest')``) - ``selection="original"``. When fewer than a
  quarter of the pixels are visible that region contains occluded pixels.
* ``selection="relative"`` (not in the paper or the code; an option for the study of claim 5 in
  RESULTS.md): the paper's rule, with the points ranked by their
  distance relative to their depth, ``||Q^1 - Q~1|| / Z^1`` (``Z^1`` the depth of ``Q^1`` in
  camera 2). Stereo depth errors grow with the distance (one pixel of disparity is ``Z^2 / (fx
  B)`` metres), so an absolute ranking fills ``R`` with near points, among them nearby cars
  that move a metre per frame, while far static points are pushed out by their depth error;
  ranked relatively, far static points compete on equal terms. Two guards come with it:

  - only points nearer than :data:`RELATIVE_MAX_DEPTH` in both clouds are ranked. Where both
    depths sit at the clamp of a near-zero disparity (the horizon, the sky: kilometres), the
    clamped sky stays ahead as the camera drives on, so its relative distance is tiny. It then
    filled ``R``, and its kilometres decided Eq. 3: on the test set the aligned rigid flow was
    off by 10^7 px;
  - the SVD minimises the distance ``R`` was ranked by, ``sum_R ||dT Q^1 - Q~1||^2 / Z^2``
    (each point weighted by ``1 / Z^2``, ``Z`` of ``Q^1``).

  It costs the pose: far points pin the translation least (RESULTS.md, claim 5).
* rotation: the code takes ``dR = V U^T`` with no reflection check; by default the sign of the
  last singular direction is fixed so that ``det(dR) = +1`` (``proper_rotation=False`` reproduces
  the code).
"""
from __future__ import annotations

import math
from typing import Literal

import torch
from torch import Tensor

from .geometry import backproject, transform_points
from .warp import backward_warp

__all__ = [
    "ALIGN_FRACTION",
    "ALIGN_VISIBLE_THRESHOLD",
    "ORIGINAL_OCCLUDED_FACTOR",
    "RELATIVE_MAX_DEPTH",
    "SELECTIONS",
    "check_iterations",
    "rigid_align",
    "refine_pose",
]

#: Fraction of the points used for the alignment (paper: 25%).
ALIGN_FRACTION = 0.25
#: A pixel counts as non-occluded when its soft visibility ``O1 >= 0.75`` (the original code's
#: threshold for the alignment; the motion mask uses 0.5).
ALIGN_VISIBLE_THRESHOLD = 0.75
#: ``selection="relative"`` ranks only points nearer than this in both clouds (m): the depth
#: metrics' cap, a disparity of 1.6 px at 416 x 128 and 3.2 px at 832 x 256 on KITTI.
RELATIVE_MAX_DEPTH = 80.0
#: The original code's penalty factor on the distance of occluded pixels.
ORIGINAL_OCCLUDED_FACTOR = 1e4
#: Smallest number of points for which the rigid transform is determined.
_MIN_POINTS = 3
#: Relative size of the second singular value below which the points are collinear (degenerate).
_RANK_TOL = 1e-9

Selection = Literal["paper", "original", "relative"]
#: The region rules of :func:`rigid_align`.
SELECTIONS = ("paper", "original", "relative")


def check_iterations(iterations: object, name: str = "iterations") -> None:
    """Raise ``ValueError`` unless ``iterations`` (named ``name`` in the message) is an integer
    >= 1 (``bool`` is refused)."""
    if isinstance(iterations, bool) or not isinstance(iterations, int) or iterations < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {iterations!r}")


def _check_points(x: Tensor, name: str) -> None:
    if x.dim() != 4 or x.shape[1] != 3:
        raise ValueError(f"{name} must have shape (B, 3, H, W), got {tuple(x.shape)}")


def _select_region(dist: Tensor, valid: Tensor, fraction: float, selection: Selection) -> Tensor:
    """Boolean ``(B, N)`` region ``R`` from distances ``(B, N)`` and boolean validity ``(B, N)``."""
    b, n = dist.shape
    if selection in ("paper", "relative"):
        n_valid = valid.sum(dim=1)
        k = torch.ceil(fraction * n_valid.to(torch.float64)).long()
        order = torch.where(valid, dist, torch.full_like(dist, math.inf)).argsort(dim=1)
        rank = torch.empty_like(order)
        rank.scatter_(1, order, torch.arange(n, device=dist.device).expand(b, n))
        return (rank < k.unsqueeze(1)) & valid
    penalised = torch.where(valid, dist, dist * ORIGINAL_OCCLUDED_FACTOR)
    index = (n - 1) - round((n - 1) * (1.0 - fraction))
    threshold = penalised.sort(dim=1).values[:, index:index + 1]
    return penalised < threshold


def _kabsch(x: Tensor, y: Tensor, w: Tensor, proper_rotation: bool) -> Tensor:
    """Weighted least-squares rigid transform ``y ~ R x + t``.

    Args:
        x, y: ``(B, 3, N)`` corresponding points (float64).
        w: ``(B, N)`` non-negative weights (``{0, 1}``: the plain region); the points with
            ``w > 0`` are the ones counted.
        proper_rotation: fix the sign of the last singular direction so that ``det(R) = +1``.

    Returns:
        ``(B, 4, 4)``; identity for images with fewer than 3 points or collinear points.
    """
    n = (w > 0).sum(dim=1)
    total = w.sum(dim=1)
    wn = (w / torch.where(total > 0, total, torch.ones_like(total)).unsqueeze(1)).unsqueeze(1)
    cx = (x * wn).sum(dim=2, keepdim=True)
    cy = (y * wn).sum(dim=2, keepdim=True)
    cov = ((x - cx) * w.unsqueeze(1)) @ (y - cy).transpose(1, 2)
    U, S, Vh = torch.linalg.svd(cov)
    V = Vh.transpose(1, 2)
    if proper_rotation:
        sign = torch.linalg.det(V @ U.transpose(1, 2)).sign()
        sign = torch.where(sign == 0, torch.ones_like(sign), sign)
        fix = torch.ones_like(S)
        fix[:, 2] = sign
        V = V * fix.unsqueeze(1)
    R = V @ U.transpose(1, 2)
    t = cy - R @ cx
    ok = (n >= _MIN_POINTS) & (S[:, 1] > _RANK_TOL * S[:, 0])
    eye = torch.eye(3, dtype=x.dtype, device=x.device).expand_as(R)
    R = torch.where(ok.view(-1, 1, 1), R, eye)
    t = torch.where(ok.view(-1, 1, 1), t, torch.zeros_like(t))
    T = torch.zeros(x.shape[0], 4, 4, dtype=x.dtype, device=x.device)
    T[:, :3, :3] = R
    T[:, :3, 3:] = t
    T[:, 3, 3] = 1.0
    return T


@torch.no_grad()
def rigid_align(q_hat: Tensor, q_tilde: Tensor, valid: Tensor, fraction: float = ALIGN_FRACTION,
                proper_rotation: bool = True, *,
                visible_threshold: float = ALIGN_VISIBLE_THRESHOLD,
                selection: Selection = "paper", iterations: int = 1) -> tuple[Tensor, Tensor]:
    """Refinement pose ``dT = argmin_dT sum_R ||dT Q^1 - Q~1||^2``, paper Eq. 3, per image.

    The region ``R`` is the ``fraction`` of the valid pixels with the smallest ``||Q^1 - Q~1||``
    (see the module docstring for ``selection="original"``). The transform is the closed-form
    least-squares solution (centroids, cross-covariance, SVD), computed in float64.

    Args:
        q_hat: ``(B, 3, H, W)`` points ``Q^1 = T12 Q1`` in camera-2 coordinates, metres.
        q_tilde: ``(B, 3, H, W)`` corresponding points ``Q~1`` (warped ``Q2``), metres.
        valid: ``(B, 1, H, W)`` visibility ``O1``, soft in ``[0, 1]`` or binary; a pixel is valid
            when ``valid >= visible_threshold``. Pixels with non-finite points are never valid.
        fraction: fraction of the valid points kept in ``R``, in ``(0, 1]``.
        proper_rotation: guard against reflections (``det(dR) = +1``); ``False`` reproduces the
            original ``dR = V U^T``.
        visible_threshold: threshold on ``valid`` (original code: 0.75).
        selection: ``"paper"``, ``"original"`` (percentile over all pixels, occluded ones
            pushed up by a factor of 10000) or ``"relative"`` (the paper's rule on
            ``||Q^1 - Q~1|| / Z^1``, the depth of ``Q^1``, among the points nearer than
            :data:`RELATIVE_MAX_DEPTH`, and Eq. 3 weighted by ``1 / Z^2``).
        iterations: how many times ``R`` and ``dT`` are chosen. 1 is the paper: ``R`` ranked
            with the MotionNet pose. With ``k > 1`` (not in the paper or the code; the lever for
            claims 2, 4 and 5 of RESULTS.md) ``R`` is chosen again
            on the points moved by the transform found so far, ``Q^1 <- dT Q^1``, and the
            result is the product ``dT_k ... dT_1``, as in ICP: a wrong MotionNet rotation moves
            far static points by metres and pushes them out of ``R``, a refined pose lets them
            back in.

    Returns:
        ``delta_T``: ``(B, 4, 4)`` in the dtype of ``q_hat``, mapping ``Q^1`` onto ``Q~1``; the
        identity for an image whose region has fewer than 3 points or only collinear points.
        ``region``: ``(B, 1, H, W)`` float, 1 on ``R`` (the last iteration's).
    """
    _check_points(q_hat, "q_hat")
    _check_points(q_tilde, "q_tilde")
    if q_hat.shape != q_tilde.shape:
        raise ValueError(f"q_hat {tuple(q_hat.shape)} and q_tilde {tuple(q_tilde.shape)} differ")
    b, _, h, w = q_hat.shape
    if valid.shape != (b, 1, h, w):
        raise ValueError(f"valid must have shape {(b, 1, h, w)}, got {tuple(valid.shape)}")
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"fraction must be in (0, 1], got {fraction}")
    if selection not in SELECTIONS:
        raise ValueError(f"selection must be one of {SELECTIONS}, got {selection!r}")
    check_iterations(iterations)
    x = q_hat.detach().reshape(b, 3, -1).to(torch.float64)
    y = q_tilde.detach().reshape(b, 3, -1).to(torch.float64)
    finite = torch.isfinite(x).all(dim=1) & torch.isfinite(y).all(dim=1)
    x = torch.where(finite.unsqueeze(1), x, torch.zeros_like(x))
    y = torch.where(finite.unsqueeze(1), y, torch.zeros_like(y))
    is_valid = (valid.detach().reshape(b, -1) >= visible_threshold) & finite
    if selection == "relative":
        is_valid &= (x[:, 2] < RELATIVE_MAX_DEPTH) & (y[:, 2] < RELATIVE_MAX_DEPTH)
    delta_T = torch.eye(4, dtype=torch.float64, device=x.device).expand(b, 4, 4)
    for _ in range(iterations):
        moved = delta_T[:, :3, :3] @ x + delta_T[:, :3, 3:]
        dist = (moved - y).norm(dim=1)
        # "relative": R ranked, and Eq. 3 solved, on the distance over the depth of Q^1
        scale = moved[:, 2].abs().clamp(min=1e-6) if selection == "relative" else 1.0
        region = _select_region(dist / scale, is_valid, fraction, selection) & finite
        weight = region.to(torch.float64) / scale ** 2
        delta_T = _kabsch(moved, y, weight, proper_rotation) @ delta_T
    return delta_T.to(q_hat.dtype), region.reshape(b, 1, h, w).to(q_hat.dtype)


@torch.no_grad()
def refine_pose(depth1: Tensor, depth2: Tensor, T12: Tensor, K: Tensor, flow12: Tensor,
                visible: Tensor, fraction: float = ALIGN_FRACTION, proper_rotation: bool = True,
                *, visible_threshold: float = ALIGN_VISIBLE_THRESHOLD,
                selection: Selection = "paper", iterations: int = 1) -> tuple[Tensor, Tensor]:
    """The rigid alignment module: ``T'12 = dT T12``, paper Eq. 1-4.

    ``Q1 = D1 K^-1 P`` (Eq. 1), ``Q^1 = T12 Q1``, ``Q~1 = warp(Q2, F12)`` (Eq. 2, border
    padding as in the original), ``dT`` from :func:`rigid_align` (Eq. 3), ``T'12 = dT T12`` (Eq.
    4). Pixels whose flow points outside frame 2 are never valid (their ``Q~1`` is a clamped
    border value); the original relied on ``O1`` alone, which is ~0 there anyway. The original
    runs the module at the finest scale only.

    Args:
        depth1, depth2: ``(B, 1, H, W)`` depths of frames 1 and 2, metres.
        T12: ``(B, 4, 4)`` initial pose (MotionNet), camera-1 to camera-2 coordinates.
        K: ``(B, 3, 3)`` intrinsics in pixels at ``H x W`` (the same camera for both frames).
        flow12: ``(B, 2, H, W)`` optical flow frame 1 -> 2, pixels.
        visible: ``(B, 1, H, W)`` visibility ``O1`` of frame-1 pixels in frame 2 (soft or binary).
        fraction, proper_rotation, visible_threshold, selection: as in :func:`rigid_align`.
        iterations: how many times ``R`` and ``dT`` are chosen (:func:`rigid_align`; 1 is the
            paper).

    Returns:
        ``T12_refined``: ``(B, 4, 4)`` without gradient; ``region``: ``(B, 1, H, W)`` float ``R``.
    """
    if depth2.shape != depth1.shape:
        raise ValueError(f"depth2 {tuple(depth2.shape)} differs from depth1 {tuple(depth1.shape)}")
    if visible.shape != depth1.shape:
        raise ValueError(f"visible must have the shape of depth1 {tuple(depth1.shape)}, got "
                         f"{tuple(visible.shape)}")
    T12 = T12.detach()
    q_hat = transform_points(backproject(depth1.detach(), K), T12)
    q_tilde, in_bounds = backward_warp(backproject(depth2.detach(), K), flow12.detach())
    delta_T, region = rigid_align(q_hat, q_tilde, visible.detach() * in_bounds, fraction,
                                  proper_rotation, visible_threshold=visible_threshold,
                                  selection=selection, iterations=iterations)
    return delta_T @ T12, region
