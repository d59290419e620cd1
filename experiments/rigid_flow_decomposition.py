"""Which half of the rigid flow limits it: depth or ego-motion? (RESULTS.md, claims 1 and 2.)

The rigid flow ``F_rig = K T D K^-1 P - P`` (Eq. 5) of a trained model is wrong where its depth
``D1`` (PWC-Disp) or its pose ``T12`` (MotionNet, or the rigid alignment's ``T'12``) is. Both
have ground truth in the rendered test set (udf extras ``depth/``, ``pose/``), so each can be
swapped for the truth in turn. Prints the EPE of every combination on the static pixels with
flow ground truth (all / non-occluded / occluded), beside the PWC optical flow of the same model
and of a stage-1 checkpoint, and the pose errors (translation in cm, rotation in degrees).

The rotation of the aligned pose is split as well (RESULTS.md, claim 2's ``r_err``): the mean
error rotation ``log(R_true^T R)`` over the pairs (its bias, which accumulates along a
sequence; :func:`udf_lib.metrics.rotation_error_vectors`) of the alignment run on the model's
own inputs, and with each input swapped for the truth in turn: the depth of frame 1 (frame 2
has no depth truth in this layout) and the optical flow (the truth where it is valid, the
model's elsewhere).

    python experiments/rigid_flow_decomposition.py --checkpoint data_samples/checkpoints/stage2.pt \\
        [--pwc data_samples/checkpoints/stage1.pt] [--data runs/world/test_kitti2015]
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
import torch

from udf_lib.alignment import refine_pose
from udf_lib.data.datasets import Kitti2015Eval
from udf_lib.evaluate import load_predictor
from udf_lib.geometry import disparity_to_depth, rigid_flow
from udf_lib.metrics import pose_errors, rotation_error_stats
from udf_lib.warp import occlusion_mask


def _static_masks(item: dict) -> dict[str, np.ndarray]:
    """The static pixels with flow ground truth of a pair: all, non-occluded, occluded."""
    static = item["obj_map"] == 0
    return {"all": item["flow_occ_valid"] & static,
            "noc": item["flow_noc_valid"] & static,
            "occ": item["flow_occ_valid"] & ~item["flow_noc_valid"] & static}


def _measure_pair(model, pwc, item: dict, acc: dict) -> None:
    """Add one pair's pooled EPE sums (``acc["sums"]``: name -> (3, 2) error sum and pixel count
    per mask), its pose errors (``acc["poses"]``: cm, degrees) and the predicted T12 of each
    alignment variant (``acc["rotations"]``) to ``acc``."""
    batch = Kitti2015Eval.collate([item])
    masks, gt = _static_masks(item), item["flow_occ"]

    def add(name: str, flow: torch.Tensor) -> None:
        epe = np.linalg.norm(flow[0].permute(1, 2, 0).numpy() - gt, axis=-1)
        sums = acc["sums"].setdefault(name, np.zeros((len(masks), 2)))
        for i, m in enumerate(masks.values()):
            sums[i] += (epe[m].sum(), m.sum())

    L1, R1, L2, R2 = (batch[k] for k in ("L1", "R1", "L2", "R2"))
    K, baseline = batch["K"], batch["baseline"]
    fx = K[:, 0, 0]
    flow = model.flow_net(L1, L2)[0]
    depth_pred = disparity_to_depth(model.disp_net.left_disparity(L1, R1)[0], fx, baseline)
    depth2 = disparity_to_depth(model.disp_net.left_disparity(L2, R2)[0], fx, baseline)
    depth_gt = torch.from_numpy(item["depth"]).float()[None, None].clamp(min=1e-3)
    T_ego = model.pose_net.T12(L1, L2)
    visible = occlusion_mask(model.flow_net(L2, L1)[0])

    def align(depth1: torch.Tensor, f: torch.Tensor) -> torch.Tensor:
        return refine_pose(depth1, depth2, T_ego, K, f, visible, selection=model.selection,
                           iterations=model.iterations)[0]

    T_ref = align(depth_pred, flow)
    T_gt = torch.from_numpy(item["T12"]).float()[None]
    add("PWC flow (this model)", flow)
    if pwc is not None:
        add("PWC flow (stage-1 checkpoint)", pwc.flow_net(L1, L2)[0])
    for dname, depth in (("predicted depth", depth_pred), ("GT depth", depth_gt)):
        for tname, T in (("MotionNet pose", T_ego), ("aligned pose", T_ref), ("GT pose", T_gt)):
            add(f"rigid: {dname} + {tname}", rigid_flow(depth, T, K))
    for pname, T in (("MotionNet", T_ego), ("aligned", T_ref)):
        t, r = pose_errors(T[:1], item["T12"][None])      # metres, radians
        acc["poses"][pname].append((100 * float(t[0]), math.degrees(float(r[0]))))
    true_flow = torch.from_numpy(item["flow_occ"]).permute(2, 0, 1)[None].float()
    valid = torch.from_numpy(item["flow_occ_valid"])[None, None]
    variants = {"MotionNet": T_ego, "aligned (the model's depth and flow)": T_ref,
                "aligned, GT depth of frame 1": align(depth_gt, flow),
                "aligned, GT optical flow": align(depth_pred, torch.where(valid, true_flow, flow))}
    acc["true_poses"].append(item["T12"])
    for vname, T in variants.items():
        acc["rotations"].setdefault(vname, []).append(T[0].double().numpy())


def _report(acc: dict, title: str) -> dict[str, dict[str, float]]:
    """Print the three tables of ``acc`` (:func:`_measure_pair`) under ``title``; returns their
    numbers."""
    out: dict[str, dict[str, float]] = {}
    print(f"# {title}, static pixels, pooled EPE (px)")
    print("| flow | EPE all | EPE noc | EPE occ |")
    print("|---|---:|---:|---:|")
    for name, sums in acc["sums"].items():
        vals = sums[:, 0] / np.maximum(sums[:, 1], 1)
        out[name] = dict(zip(("all", "noc", "occ"), map(float, vals)))
        print(f"| {name} | {vals[0]:.3f} | {vals[1]:.3f} | {vals[2]:.3f} |")
    print("\n| pose | translation error cm (mean) | rotation error deg (mean) |")
    print("|---|---:|---:|")
    for name, errs in acc["poses"].items():
        e = np.array(errs)
        out[f"pose {name}"] = {"t_cm": float(e[:, 0].mean()), "r_deg": float(e[:, 1].mean())}
        print(f"| {name} | {e[:, 0].mean():.2f} | {e[:, 1].mean():.3f} |")
    print("\n| pose | rotation error deg (mean angle) | bias pitch | bias yaw | bias roll | "
          "bias / mean angle |")
    print("|---|---:|---:|---:|---:|---:|")
    for name, Ts in acc["rotations"].items():
        r = rotation_error_stats(np.stack(acc["true_poses"]), np.stack(Ts))
        out[f"rotation {name}"] = r
        print(f"| {name} | {r['rotation_error_deg']:.4f} | {r['bias_pitch_deg']:+.4f} | "
              f"{r['bias_yaw_deg']:+.4f} | {r['bias_roll_deg']:+.4f} | {r['bias_share']:.2f} |")
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", required=True, help="a stage-2 or stage-3 checkpoint")
    p.add_argument("--pwc", default=None, help="a stage-1 checkpoint (PWC-only) to compare")
    p.add_argument("--data", default="runs/world/test_kitti2015")
    p.add_argument("--json", default=None)
    args = p.parse_args()
    torch.set_grad_enabled(False)
    model = load_predictor(args.checkpoint, align=True)
    pwc = load_predictor(args.pwc) if args.pwc else None
    data = Kitti2015Eval(args.data, model.size)
    acc = {"sums": {}, "poses": {"MotionNet": [], "aligned": []}, "rotations": {},
           "true_poses": []}
    for item in data:
        if item["depth"] is None or item["T12"] is None or item["obj_map"] is None:
            raise SystemExit(f"{args.data}: needs the udf extras depth/, pose/ and obj_map/")
        H, W = item["flow_occ"].shape[:2]
        if (W, H) != model.size:
            raise SystemExit(f"{args.data}: ground truth {W}x{H} differs from the network "
                             f"size {model.size}; render the test set at the network size")
        _measure_pair(model, pwc, item, acc)
    out = _report(acc, f"{args.checkpoint} on {args.data} ({len(data)} pairs)")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
