"""How many moving pixels fall into the rigid alignment's region R, and why (RESULTS.md, claim 5).

The paper: "only 1.4% of the moving object pixels fall into R" on KITTI 2015. Region R is the
25% of valid pixels whose flow-matched 3-D point ``Q~1 = warp(Q2, F12)`` lies nearest to the
rigidly moved one ``Q^1 = T12 Q1``. A moving pixel enters R when its ``Q~1`` happens to agree
with the camera motion -- when the optical flow on the object is wrong in the direction of the
rigid flow, or when the depth is wrong. This script measures ``|R and moving| / |moving|`` on
the test set with the model's own depth and pose and, in turn, its optical flow or the
ground-truth flow (depth of frame 2 has no ground truth in the KITTI 2015 layout, so the depth
stays predicted), and the share of moving pixels in the image for scale.

    python experiments/region_r.py --checkpoint data_samples/checkpoints/stage3.pt \
        [--selection relative]
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from udf_lib.alignment import SELECTIONS, refine_pose
from udf_lib.data.datasets import Kitti2015Eval
from udf_lib.evaluate import load_predictor
from udf_lib.geometry import disparity_to_depth
from udf_lib.warp import occlusion_mask


#: The distance at which the depth resolution is printed (metres).
AT_DEPTH = 20.0


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", required=True, help="a stage-2 or stage-3 checkpoint")
    p.add_argument("--data", default="runs/world/test_kitti2015")
    p.add_argument("--json", default=None)
    p.add_argument("--selection", choices=SELECTIONS, default=None,
                   help="the region rule (default: the checkpoint's alignment.selection); "
                        "'relative' ranks by distance over depth (the claim-5 lever)")
    p.add_argument("--iterations", type=int, default=None,
                   help="how many times the alignment chooses R (default: the checkpoint's "
                        "alignment.iterations; 1 is the paper)")
    args = p.parse_args()
    torch.set_grad_enabled(False)
    model = load_predictor(args.checkpoint, align=True, iterations=args.iterations)
    selection, iterations = args.selection or model.selection, model.iterations
    data = Kitti2015Eval(args.data, model.size)
    counts = {"predicted flow": np.zeros(2), "ground-truth flow": np.zeros(2)}
    moving_share, metres_per_px = [], []
    for item in data:
        b = Kitti2015Eval.collate([item])
        moving = torch.from_numpy(item["obj_map"] > 0)[None, None]
        if moving.shape[-2:] != b["L1"].shape[-2:]:
            raise SystemExit("render the test set at the network size")
        moving_share.append(float(moving.float().mean()))
        K, fx, B = b["K"], b["K"][:, 0, 0], b["baseline"]
        metres_per_px.append(float(AT_DEPTH ** 2 / (fx * B)))   # dZ = Z^2 / (fx B) per pixel
        d1 = disparity_to_depth(model.disp_net.left_disparity(b["L1"], b["R1"])[0], fx, B)
        d2 = disparity_to_depth(model.disp_net.left_disparity(b["L2"], b["R2"])[0], fx, B)
        T = model.pose_net.T12(b["L1"], b["L2"])
        flow = model.flow_net(b["L1"], b["L2"])[0]
        gt_flow = torch.from_numpy(item["flow_occ"]).permute(2, 0, 1)[None].float()
        valid_gt = torch.from_numpy(item["flow_occ_valid"])[None, None]
        occlusion = occlusion_mask(model.flow_net(b["L2"], b["L1"])[0])
        for name, F12 in (("predicted flow", flow), ("ground-truth flow", gt_flow)):
            visible = occlusion
            if name == "ground-truth flow":   # only pixels with a flow ground truth
                visible = visible * valid_gt.float()
            _, region = refine_pose(d1, d2, T, K, F12, visible, selection=selection,
                                    iterations=iterations)
            counts[name] += (float((region.bool() & moving).sum()), float(moving.sum()))
    out = {name: c[0] / max(c[1], 1) for name, c in counts.items()}
    out["moving share of the image"] = float(np.mean(moving_share))
    out[f"depth per disparity pixel at {AT_DEPTH:g} m"] = float(np.mean(metres_per_px))
    print(f"# {args.checkpoint} on {args.data} ({len(data)} pairs), region rule {selection!r}, "
          f"{iterations} iteration(s)")
    print(f"moving pixels: {100 * out['moving share of the image']:.1f}% of the image "
          f"(R is 25% of the valid pixels: a random R would hold ~25% of them)")
    for name in counts:
        print(f"moving pixels in R, model depth and pose + {name}: {100 * out[name]:.2f}%")
    print(f"depth resolution: one pixel of disparity is "
          f"{out[f'depth per disparity pixel at {AT_DEPTH:g} m']:.2f} m of depth at "
          f"{AT_DEPTH:g} m")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
