"""Odometry errors of Tables 3 and 4 (``docs/metrics.md`` section 5): the ATE of 5-frame snippets and
KITTI's t_err / r_err over 100-800 m segments; the error of one pose against another
(:func:`pose_errors`); and the rotation's log and exp maps, with which a pose's rotation error
splits into a bias that accumulates and a jitter that cancels (:func:`rotation_error_vectors`)."""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .conventions import ArrayLike, ODOMETRY_LENGTHS, as_float64, as_poses


def relative_poses(poses: ArrayLike) -> np.ndarray:
    """Frame-to-frame poses ``T_{i,i+1} = P_{i+1}^-1 P_i`` of a trajectory.

    Args:
        poses: ``(N, 4, 4)`` or ``(N, 3, 4)`` camera-to-world poses ``P_i`` (KITTI
            ``poses/SS.txt``).

    Returns:
        ``(N-1, 4, 4)``; ``T_{i,i+1}`` maps camera-i coordinates to camera-(i+1) coordinates
        (the project's ``T12``, what MotionNet predicts).
    """
    P = as_poses(poses, "poses")
    return np.linalg.inv(P[1:]) @ P[:-1]


def chain_relative_poses(rel: ArrayLike) -> np.ndarray:
    """Camera-to-world trajectory from frame-to-frame poses, ``P_0 = I``,
    ``P_{i+1} = P_i T_{i,i+1}^-1`` (inverse of :func:`relative_poses`; UDF accumulates the same
    product as world-to-camera ``T_{i,i+1} ... T_{0,1}`` and writes its inverse).

    Args:
        rel: ``(N-1, 4, 4)`` or ``(N-1, 3, 4)`` poses ``T_{i,i+1}`` (camera i -> camera i+1).

    Returns:
        ``(N, 4, 4)`` camera-to-world poses.
    """
    T = as_poses(rel, "rel")
    out = np.empty((T.shape[0] + 1, 4, 4))
    out[0] = np.eye(4)
    inv = np.linalg.inv(T)
    for i in range(T.shape[0]):
        out[i + 1] = out[i] @ inv[i]
    return out


def trajectory_snippets(poses: ArrayLike, length: int = 5) -> np.ndarray:
    """Camera positions of every ``length``-frame snippet, in the snippet's first frame.

    Snippet i holds frames ``i .. i+length-1`` as ``P_i^-1 P_{i+j}`` (the SfMLearner / UDF
    ``pose_gt_data`` snippets: the first frame is the origin). Seq 09 (1591 poses) gives 1587.

    Args:
        poses: ``(N, 4, 4)`` or ``(N, 3, 4)`` camera-to-world poses.
        length: frames per snippet (5 in the paper).

    Returns:
        ``(N - length + 1, length, 3)`` positions in metres.
    """
    P = as_poses(poses, "poses")
    if length < 2 or P.shape[0] < length:
        raise ValueError(f"need length >= 2 and at least length={length} poses, got {P.shape[0]}")
    n = P.shape[0] - length + 1
    idx = np.arange(n)[:, None] + np.arange(length)[None, :]
    local = np.linalg.inv(P[:n])[:, None] @ P[idx]
    xyz = local[..., :3, 3]
    xyz[:, 0] = 0.0   # exactly the origin, as in the snippet files (inv(P) P leaves ~1e-16 m)
    return xyz


def snippet_ate(gt_xyz: ArrayLike, pred_xyz: ArrayLike) -> float:
    """Absolute trajectory error of one snippet with its least-squares scale (docs/metrics.md §5.1).

    ``pred += gt[0] - pred[0]``; ``s = sum(gt . pred) / sum(pred . pred)``;
    ``ATE = sqrt(sum_j ||s pred_j - gt_j||^2) / N``. As SfMLearner and UDF, the root of the
    sum is divided by N, not sqrt(N): it is not a true RMSE. No rotation alignment.

    Args:
        gt_xyz, pred_xyz: ``(N, 3)`` camera positions in metres (prediction in any scale).

    Returns:
        The ATE in metres.
    """
    g = as_float64(gt_xyz, "gt_xyz")
    p = as_float64(pred_xyz, "pred_xyz")
    if g.ndim != 2 or g.shape[1] != 3 or p.shape != g.shape:
        raise ValueError(f"gt_xyz and pred_xyz must both have shape (N, 3), "
                         f"got {g.shape}, {p.shape}")
    return float(_ate(g[None], p[None])[0])


def _ate(g: np.ndarray, p: np.ndarray) -> np.ndarray:
    """:func:`snippet_ate` of ``(S, N, 3)`` snippets -> ``(S,)``."""
    p = p + (g[:, :1] - p[:, :1])
    pp = np.sum(p * p, axis=(1, 2))
    s = np.sum(g * p, axis=(1, 2)) / np.where(pp > 0, pp, 1.0)
    err = s[:, None, None] * p - g
    return np.sqrt(np.sum(err ** 2, axis=(1, 2))) / g.shape[1]


def ate_over_snippets(gt_poses: ArrayLike, pred_poses: ArrayLike, length: int = 5
                      ) -> dict[str, float]:
    """Table 3's ATE: :func:`snippet_ate` of every ``length``-frame snippet of a sequence.

    Args:
        gt_poses, pred_poses: ``(N, 4, 4)`` or ``(N, 3, 4)`` camera-to-world trajectories of the
            same frames (a prediction from MotionNet: :func:`chain_relative_poses` of its
            ``T_{i,i+1}``; its scale does not matter).
        length: snippet length (5).

    Returns:
        ``{"ate_mean", "ate_std"}`` in metres over all snippets (std with ddof = 0).
    """
    g = trajectory_snippets(gt_poses, length)
    p = trajectory_snippets(pred_poses, length)
    if p.shape != g.shape:
        raise ValueError(f"gt_poses and pred_poses differ in length: {g.shape[0] + length - 1} "
                         f"vs {p.shape[0] + length - 1} poses")
    ate = _ate(g, p)
    return {"ate_mean": float(ate.mean()), "ate_std": float(ate.std())}


def kitti_odometry_errors(gt_poses: ArrayLike, pred_poses: ArrayLike, first: int = 9,
                          step: int = 10, lengths: Sequence[float] = ODOMETRY_LENGTHS
                          ) -> dict[str, float]:
    """Table 4's KITTI odometry errors t_err (%) and r_err (deg / 100 m), docs/metrics.md §5.2.

    ``dist[k]`` is the cumulative GT path length. For every start frame ``f`` in
    ``first, first + step, ...`` and every length L, the segment ends at the first frame ``l``
    with ``dist[l] > dist[f] + L`` (skipped if there is none); its error pose is
    ``E = (P_f^-1 P_l)^-1 (G_f^-1 G_l)``, with rotation angle ``arccos((tr R_E - 1) / 2)`` and
    translation ``||t_E||``, each divided by L. ``t_err = 100 mean(t / L)``,
    ``r_err = 100 mean(r / L) 180 / pi``, the mean over **all** (f, L) segments.

    Args:
        gt_poses, pred_poses: ``(N, 4, 4)`` or ``(N, 3, 4)`` camera-to-world poses, metres (no
            alignment is applied: the paper's trajectory is metric).
        first: the first start frame. Default 9, as UDF (``xrange(9, N, 10)``), which produced
            the paper's Table 4; the KITTI devkit and other ports use 0 (a difference of a few
            hundredths of a percent on real data).
        step: frames between start frames (10 = 1 s at 10 Hz).
        lengths: segment lengths in metres (100, 200, ..., 800).

    Returns:
        ``{"t_err", "r_err"}``; NaN when no segment fits (a trajectory shorter than the
        smallest length). Computed in float64 (the devkit uses float32).
    """
    G = as_poses(gt_poses, "gt_poses")
    P = as_poses(pred_poses, "pred_poses")
    if G.shape != P.shape:
        raise ValueError(f"gt_poses has {G.shape[0]} poses, pred_poses {P.shape[0]}")
    if first < 0 or step < 1:
        raise ValueError(f"need first >= 0 and step >= 1, got first={first}, step={step}")
    steps = np.linalg.norm(np.diff(G[:, :3, 3], axis=0), axis=1)
    dist = np.concatenate([[0.0], np.cumsum(steps)])
    starts = np.arange(first, G.shape[0], step)
    L = np.asarray(lengths, dtype=np.float64)
    f = np.repeat(starts, L.size)
    seg = np.tile(L, starts.size)
    last = np.searchsorted(dist, dist[f] + seg, side="right")
    keep = last < G.shape[0]
    f, last, seg = f[keep], last[keep], seg[keep]
    if f.size == 0:
        return {"t_err": math.nan, "r_err": math.nan}
    delta_gt = np.linalg.inv(G[f]) @ G[last]
    delta_pred = np.linalg.inv(P[f]) @ P[last]
    t, r = pose_errors(delta_gt, delta_pred)
    return {"t_err": float(100.0 * np.mean(t / seg)),
            "r_err": float(100.0 * np.degrees(np.mean(r / seg)))}


def pose_errors(T: ArrayLike, T_ref: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """The translation and rotation errors of poses ``T`` against ``T_ref``: of each error pose
    ``E = T_ref^-1 T``, the length ``||t_E||`` (the poses' unit: metres) and the angle
    ``arccos((tr R_E - 1) / 2)`` (radians, the cosine clipped to [-1, 1]). ``E`` and ``E^-1``
    have the same length and angle: the order of the two poses changes only the last bits.

    Args:
        T, T_ref: ``(N, 4, 4)`` or ``(N, 3, 4)`` poses, numpy or torch (computed in float64).

    Returns:
        ``(N,)`` translation errors and ``(N,)`` rotation angles.
    """
    A, B = as_poses(T, "T"), as_poses(T_ref, "T_ref")
    if A.shape != B.shape:
        raise ValueError(f"T and T_ref must have one shape, got {A.shape} and {B.shape}")
    E = np.linalg.inv(B) @ A
    cos = np.clip((np.trace(E[:, :3, :3], axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    return np.linalg.norm(E[:, :3, 3], axis=1), np.arccos(cos)


def rotation_log(R: np.ndarray) -> np.ndarray:
    """``(N, 3)`` axis-angle vectors (radians) of ``(N, 3, 3)`` rotations, for angles below
    pi."""
    R = np.asarray(R, dtype=np.float64)
    if R.ndim != 3 or R.shape[1:] != (3, 3):
        raise ValueError(f"R must be (N, 3, 3) rotations, got shape {R.shape}")
    cos = np.clip((np.trace(R, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0)
    angle = np.arccos(cos)
    vee = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]],
                   1) / 2                                       # sin(angle) * axis
    sin = np.sin(angle)
    factor = np.where(sin > 1e-9, angle / np.where(sin > 1e-9, sin, 1.0), 1.0)
    return vee * factor[:, None]


def rotation_exp(w: np.ndarray) -> np.ndarray:
    """``(3, 3)`` rotation of the axis-angle vector ``w`` (radians; Rodrigues)."""
    w = np.asarray(w, dtype=np.float64)
    if w.shape != (3,):
        raise ValueError(f"w must be one axis-angle vector of shape (3,), got {w.shape}")
    angle = float(np.linalg.norm(w))
    if angle < 1e-12:
        return np.eye(3)
    k = w / angle
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def rotation_error_vectors(gt_rel: ArrayLike, rel: ArrayLike) -> np.ndarray:
    """``(N, 3)`` error rotations ``log(R_true^T R_pred)`` of each frame pair, radians, in the
    camera's axes (x right: pitch, y down: yaw, z forward: roll).

    Args:
        gt_rel, rel: ``(N, 4, 4)`` or ``(N, 3, 4)`` true and predicted frame-to-frame poses
            (:func:`relative_poses`).
    """
    g, p = as_poses(gt_rel, "gt_rel"), as_poses(rel, "rel")
    if g.shape != p.shape:
        raise ValueError(f"gt_rel and rel must have one shape, got {g.shape} and {p.shape}")
    return rotation_log(np.transpose(g[:, :3, :3], (0, 2, 1)) @ p[:, :3, :3])


def rotation_error_stats(gt_rel: ArrayLike, rel: ArrayLike) -> dict[str, float]:
    """The rotation error of frame-to-frame poses split into a bias and the rest, in degrees:
    ``rotation_error_deg`` the mean angle of the error rotations
    (:func:`rotation_error_vectors`), ``bias_pitch_deg``, ``bias_yaw_deg``, ``bias_roll_deg``
    their mean vector (a bias accumulates along a sequence; errors that change sign cancel) and
    ``bias_share`` its length over the mean angle (1: every error is the same rotation; 0: no
    bias)."""
    w = np.degrees(rotation_error_vectors(gt_rel, rel))
    mean_angle = float(np.linalg.norm(w, axis=1).mean())
    bias = w.mean(0)
    return {"rotation_error_deg": mean_angle, "bias_pitch_deg": float(bias[0]),
            "bias_yaw_deg": float(bias[1]), "bias_roll_deg": float(bias[2]),
            "bias_share": float(np.linalg.norm(bias) / max(mean_angle, 1e-12))}
