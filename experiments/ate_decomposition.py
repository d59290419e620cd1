"""Why the rigid alignment can raise the 5-frame ATE while it halves the drift (RESULTS.md claim 2).

Table 3's ATE (:func:`udf_lib.metrics.odometry.ate_over_snippets`) fits one scale per 5-frame
snippet, so a pose whose translation is short by the same factor in every frame pair loses
nothing there, while the drift figures of Table 4 (``t_err``) count every per cent of it. This
script takes two trajectories of the same sequence -- MotionNet's (Ego-motion) and the aligned
one (Ego+align), as ``udf predict --layout odometry --out OUT`` writes them -- and
swaps their parts frame pair by frame pair:

* **rotation of one, translation of the other**: which part makes the ATE difference;
* **translation split into length and direction**: the aligned translation's direction with
  MotionNet's length, and the other way round;

and prints, per frame pair, the spread of the translation length's ratio to the truth (its
coefficient of variation: what one scale per snippet cannot remove) and the mean angle between
the predicted and the true translation direction.

It also splits each trajectory's rotation error (why a pose can be more accurate frame by frame
and still drift more, RESULTS.md claim 2's ``r_err``): per frame pair the error rotation
``log(R_true^T R_pred)`` as a vector in the camera's axes (x right: pitch, y down: yaw, z
forward: roll), its mean length, its mean (the bias, which accumulates along a sequence, while
errors that change sign cancel) and the drift of the same trajectory with that bias taken out
of every rotation (an attribution that uses the truth, not a method).

    udf predict --layout odometry --data runs/world/test_odometry --sequence 09 \\
        --checkpoint runs/full/stage2/best.pt --out /tmp/odo09
    python experiments/ate_decomposition.py --data runs/world/test_odometry --sequence 09 \\
        --ego /tmp/odo09/rigid_ego/09.txt --align /tmp/odo09/rigid_align/09.txt
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from udf_lib.data.kitti.poses import read_odometry_poses
from udf_lib.evaluate.files import write_json
from udf_lib.metrics.odometry import (ate_over_snippets, chain_relative_poses,
                                      kitti_odometry_errors, relative_poses,
                                      rotation_error_stats, rotation_error_vectors,
                                      rotation_exp)


def _compose(rotation_from: np.ndarray, translation_from: np.ndarray) -> np.ndarray:
    """``(N, 4, 4)`` relative poses with the rotations of one and the translations of another."""
    out = rotation_from.copy()
    out[:, :3, 3] = translation_from[:, :3, 3]
    return out


def _with_length(direction_from: np.ndarray, length_from: np.ndarray) -> np.ndarray:
    """Relative poses of ``direction_from`` with their translations rescaled to the lengths of
    ``length_from``'s."""
    out = direction_from.copy()
    t = out[:, :3, 3]
    norm = np.linalg.norm(t, axis=1, keepdims=True)
    out[:, :3, 3] = t / np.where(norm > 0, norm, 1.0) * np.linalg.norm(
        length_from[:, :3, 3], axis=1, keepdims=True)
    return out


def translation_stats(gt_rel: np.ndarray, rel: np.ndarray, min_motion: float = 0.1
                      ) -> dict[str, float]:
    """Per frame pair with a true translation above ``min_motion`` metres: the mean ratio of
    predicted to true length, its coefficient of variation, and the mean angle (degrees)
    between the predicted and the true translation."""
    tg, tp = gt_rel[:, :3, 3], rel[:, :3, 3]
    ng, npred = np.linalg.norm(tg, axis=1), np.linalg.norm(tp, axis=1)
    keep = ng > min_motion
    ratio = npred[keep] / ng[keep]
    cos = (tg[keep] * tp[keep]).sum(1) / np.maximum(ng[keep] * npred[keep], 1e-12)
    return {"length_ratio": float(ratio.mean()),
            "length_ratio_cv": float(ratio.std() / max(ratio.mean(), 1e-12)),
            "direction_error_deg": float(np.degrees(np.arccos(np.clip(cos, -1, 1))).mean()),
            "pairs": int(keep.sum())}


def without_bias(gt_rel: np.ndarray, rel: np.ndarray) -> np.ndarray:
    """``rel`` with the mean error rotation taken out of every rotation: ``R_pred exp(-mean
    w)``, so ``R_true^T R`` is ``exp(w - mean w)`` to first order."""
    out = rel.copy()
    out[:, :3, :3] = rel[:, :3, :3] @ rotation_exp(-rotation_error_vectors(gt_rel, rel).mean(0))
    return out


def decompose(gt: np.ndarray, ego: np.ndarray, align: np.ndarray) -> dict[str, dict]:
    """ATE and drift of the two trajectories and of their swapped combinations."""
    g, e, a = relative_poses(gt), relative_poses(ego), relative_poses(align)
    rows = {"Ego-motion": e, "Ego+align": a,
            "aligned rotation + MotionNet translation": _compose(a, e),
            "MotionNet rotation + aligned translation": _compose(e, a),
            "aligned pose, MotionNet translation length": _with_length(a, e),
            "aligned pose, true translation length": _with_length(a, g),
            "MotionNet pose, true translation length": _with_length(e, g),
            "Ego-motion, its mean rotation error removed": without_bias(g, e),
            "Ego+align, its mean rotation error removed": without_bias(g, a)}
    out = {}
    for name, rel in rows.items():
        traj = chain_relative_poses(rel)
        out[name] = {**ate_over_snippets(gt, traj), **kitti_odometry_errors(gt, traj),
                     **translation_stats(g, rel), **rotation_error_stats(g, rel)}
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", default="runs/world/test_odometry")
    p.add_argument("--sequence", required=True)
    p.add_argument("--ego", required=True, help="MotionNet's trajectory (KITTI poses file)")
    p.add_argument("--align", required=True, help="the aligned trajectory (KITTI poses file)")
    p.add_argument("--json", default=None)
    args = p.parse_args()
    gt = read_odometry_poses(Path(args.data) / "poses" / f"{args.sequence}.txt")
    ego, align = read_odometry_poses(args.ego), read_odometry_poses(args.align)
    res = decompose(gt, ego, align)
    print(f"Sequence {args.sequence} of {args.data}: 5-frame ATE and drift of the two "
          "trajectories and of their parts swapped\n")
    print("| trajectory | ATE (m) | t_err (%) | r_err (°/100 m) | length / true | CV of it | "
          "direction error (°) |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for name, r in res.items():
        print(f"| {name} | {r['ate_mean']:.4f} | {r['t_err']:.2f} | {r['r_err']:.2f} | "
              f"{r['length_ratio']:.3f} | {r['length_ratio_cv']:.3f} | "
              f"{r['direction_error_deg']:.2f} |")
    print("\nRotation error per frame pair, degrees (the mean of log(R_true^T R_pred) is the "
          "bias; camera axes)\n")
    print("| trajectory | mean angle | bias pitch | bias yaw | bias roll | bias / mean angle | "
          "r_err (°/100 m) |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for name, r in res.items():
        if "translation" in name:
            continue
        print(f"| {name} | {r['rotation_error_deg']:.4f} | {r['bias_pitch_deg']:+.4f} | "
              f"{r['bias_yaw_deg']:+.4f} | {r['bias_roll_deg']:+.4f} | {r['bias_share']:.2f} | "
              f"{r['r_err']:.2f} |")
    if args.json:
        write_json(Path(args.json), res)


if __name__ == "__main__":
    main()
