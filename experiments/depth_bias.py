"""Why stage 3 raises the Abs Rel while it lowers D1 (RESULTS.md, claim 4): a scale bias, traced.

Three signed measurements on a rendered test set (kitti2015 layout, at the network's size), by
true depth (bins :data:`EDGES`, metres) on the static pixels (``obj_map == 0``):

1. **depth**: the mean signed relative error ``(Z - Z*) / Z*`` of the left depth
   ``Z = B fx / d`` (capped to [1e-3, 80] m as the evaluation caps it), on the pixels with a
   true depth; positive: too far; and its unsigned mean, the bin's Abs Rel (pooled pixels).
   A scale error of a few percent on near pixels costs Abs Rel and no D1 (at 5-20 m a 4 %
   error is 1-2 px, under D1's 3 px);
2. **optical flow**: the mean of ``(F . F* / |F*| - |F*|) / |F*|``, the predicted flow's signed
   length along the true flow relative to the true length, on pixels with a true flow longer
   than 1 px; negative: too short;
3. **aligned rigid flow**: the same for ``F_rig' = F_rig(D1, T'12)``, the rigid flow of the
   rigid alignment's pose (``--iterations``: how many times it chooses its region); "–" for a
   Stereo-only checkpoint, whose MotionNet never trained (``lambda_rig = 0``).

The chain the numbers test: the rigid alignment fits ``T'12`` to the optical flow, so a flow
too short on near pixels gives a translation too short; stage 3's rigid terms fit the depth to
that pose (``F_rig`` falls as ``t / Z``), so the depth moves too far.

    python experiments/depth_bias.py --checkpoint runs/full/stage2/best.pt \\
        --checkpoint runs/full/stage3/best.pt [--iterations 3] [--json OUT]
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from udf_lib.checkpoints import find_checkpoint, load_checkpoint, networks_from_checkpoint
from udf_lib.data.datasets import Kitti2015Eval
from udf_lib.evaluate import MAIN_ROW, load_predictor
from udf_lib.evaluate.files import write_json
from udf_lib.geometry import disparity_to_depth
from udf_lib.metrics import signed_length_error
from udf_lib.metrics.depth import DepthProtocol

MIN_DEPTH, MAX_DEPTH = DepthProtocol().min_depth, DepthProtocol().max_depth
#: Bin edges of the true depth (metres).
EDGES = (0.0, 10.0, 20.0, 40.0, MAX_DEPTH)
#: Shortest true flow (pixels) whose relative length error is counted.
MIN_FLOW = 1.0


def signed_biases(checkpoint: str, data: str, iterations: int | None = None
                  ) -> dict[str, list[float]]:
    """Per bin of :data:`EDGES`: ``depth``, ``flow`` and ``rigid_flow`` signed relative errors
    and ``abs_rel`` (means over the static pixels of all pairs, pooled) and ``pixels`` (per
    pair)."""
    config = networks_from_checkpoint(load_checkpoint(find_checkpoint(checkpoint)))[1]
    posed = config.loss.lambda_rig > 0   # Stereo-only (lambda_rig = 0) has no trained MotionNet
    model = load_predictor(checkpoint, align=posed, iterations=iterations)
    pairs = Kitti2015Eval(data, model.size)
    n_bins = len(EDGES) - 1
    sums = {k: np.zeros(n_bins) for k in ("depth", "abs_rel", "flow", "rigid_flow")}
    counts = {k: np.zeros(n_bins) for k in ("depth", "flow")}
    for item in pairs:
        batch = Kitti2015Eval.collate([item])
        if batch["L1"].shape[-2:] != item["depth"].shape:
            raise SystemExit(f"{data}: render the test set at the network size {model.size}")
        rows = model.predict(batch)
        main = rows[MAIN_ROW]
        depth = disparity_to_depth(main.disp, batch["K"][:, 0, 0], batch["baseline"])
        depth = depth[0, 0].numpy().clip(MIN_DEPTH, MAX_DEPTH)
        truth = item["depth"]
        static = item["obj_map"] == 0
        has_depth = (truth > MIN_DEPTH) & (truth < MAX_DEPTH) & static
        gt_flow, has_flow = item["flow_occ"], item["flow_occ_valid"] > 0
        has_flow = has_flow & static & (np.linalg.norm(gt_flow, axis=-1) > MIN_FLOW)
        flows = {"flow": main.flow}
        if posed:
            flows["rigid_flow"] = rows["rigid_align"].flow
        flows = {k: f[0].permute(1, 2, 0).numpy() for k, f in flows.items()}
        for i, (lo, hi) in enumerate(zip(EDGES[:-1], EDGES[1:])):
            in_bin = (truth >= lo) & (truth < hi)
            sel = has_depth & in_bin
            sums["depth"][i] += ((depth[sel] - truth[sel]) / truth[sel]).sum()
            sums["abs_rel"][i] += (np.abs(depth[sel] - truth[sel]) / truth[sel]).sum()
            counts["depth"][i] += sel.sum()
            sel = has_flow & in_bin
            for k, f in flows.items():
                sums[k][i] += signed_length_error(f[sel], gt_flow[sel]).sum()
            counts["flow"][i] += sel.sum()

    def mean(key: str, count: str) -> list[float]:
        return [float(v) for v in sums[key] / np.maximum(counts[count], 1)]

    return {"depth": mean("depth", "depth"), "abs_rel": mean("abs_rel", "depth"),
            "flow": mean("flow", "flow"),
            "rigid_flow": mean("rigid_flow", "flow") if posed else [None] * n_bins,
            "pixels": [float(v) for v in counts["depth"] / len(pairs)],
            "iterations": model.iterations, "pairs": len(pairs)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", action="append", required=True,
                   help="a stage-2 or stage-3 checkpoint (repeat to compare)")
    p.add_argument("--data", default="runs/world/test_kitti2015")
    p.add_argument("--iterations", type=int, default=None,
                   help="the rigid alignment's iterations (default: each checkpoint's)")
    p.add_argument("--json", default=None)
    args = p.parse_args()
    torch.set_grad_enabled(False)
    results = {}
    bins = " | ".join(f"{lo:g}-{hi:g} m" for lo, hi in zip(EDGES[:-1], EDGES[1:]))
    print(f"Signed relative errors on static pixels of {args.data}, by true depth "
          "(depth: + too far; flows: + too long along the true flow)\n")
    print(f"| checkpoint | quantity | {bins} |")
    print("|---|---|" + "---|" * (len(EDGES) - 1))
    for ck in args.checkpoint:
        r = signed_biases(ck, args.data, args.iterations)
        results[ck] = r
        for k, label in (("depth", "depth Z"), ("abs_rel", "Abs Rel (unsigned)"),
                         ("flow", "optical flow"),
                         ("rigid_flow", f"aligned rigid flow ({r['iterations']} it.)")):
            sign = "" if k == "abs_rel" else "+"
            cells = " | ".join("–" if v is None else f"{100 * v:{sign}.1f} %" for v in r[k])
            print(f"| {ck} | {label} | {cells} |")
    if args.json:
        write_json(Path(args.json), results)


if __name__ == "__main__":
    main()
