"""Real frames, numbers only: a trained model against OpenCV DIS and SGBM where no ground truth is.

Usage: ``python benchmarks/real_frames.py FOLDER [--checkpoint CKPT ...] [--json OUT]``, for
instance on ``../shared/real_kitti`` (real KITTI frames; their licence keeps them and every image
made from them out of the project: this script writes numbers only).

In ``FOLDER`` it finds:

* **flow pairs**: ``PREFIX_K.png`` and ``PREFIX_{K+1}.png`` (consecutive frames of one camera);
* **stereo pairs**: ``PREFIX_left.png`` and ``PREFIX_right.png`` (one rectified pair).

Every image is resized as ``udf predict`` resizes it (pixel-area average in float,
:func:`udf_lib.data.datasets.common.resize_image`) to the model's input size (the checkpoint config's, 416 x 128 for the tutorial preset), and every
method runs on those same images. For each pair and method it prints
(:mod:`udf_lib.evaluate.reconstruction`):

* flow: the census and SSIM reconstruction error of frame 1 from frame 2 warped by the flow,
  on the pixels where every method's flow stays inside frame 2 (so all score the same pixels);
* stereo: the same for the left image from the right one warped by the left disparity; the
  left-right consistency ``|d_L(x) - d_R(x - d_L(x))|`` (mean, px, and the share above 1 px;
  SGBM's right disparity from the mirrored pair); and the share of the left disparity's
  variance that a ground-plane ramp explains (a model that learned only its world's layout
  predicts a ramp: near 1); and the right-image use: how much the left disparity changes when
  the left image is given as the right one (every true disparity is then 0), over its mean
  (about 1 for a method that matches, about 0 for one that paints its world's layout).

"zero" (no motion, no disparity) is the reference a method has to beat. SGBM's pixels without a
match are filled as the evaluation fills them (:func:`~udf_lib.evaluate.fill_invalid_disparity`),
and its share of such pixels is printed.
"""
from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from udf_lib.baselines import (opencv_disparity, opencv_flow,  # noqa: E402
                               opencv_right_disparity, search_range)
from udf_lib.checkpoints import load_checkpoint, networks_from_checkpoint  # noqa: E402
from udf_lib.data.datasets.common import resize_image  # noqa: E402
from udf_lib.evaluate import (disparity_flow, fill_invalid_disparity, right_image_use,  # noqa: E402
                              inside_all, left_right_consistency, ramp_share,
                              reconstruction_error)
from udf_lib.machine import cpu_description  # noqa: E402
from udf_lib.predict import read_frame  # noqa: E402

DEFAULT_CHECKPOINT = ROOT / "data_samples" / "checkpoints" / "stage3.pt"
FLOW_NAME = re.compile(r"^(?P<prefix>.+)_(?P<k>\d+)\.png$")


def find_pairs(folder: Path) -> tuple[list[tuple[Path, Path]], list[tuple[Path, Path]]]:
    """``(flow_pairs, stereo_pairs)`` of ``folder`` by the naming rules of the module docstring.

    Raises:
        SystemExit: no folder, or neither kind of pair in it (the message names the folder).
    """
    if not folder.is_dir():
        raise SystemExit(f"{folder}: no such folder")
    names = {p.name: p for p in folder.glob("*.png")}
    flow = []
    for name, path in sorted(names.items()):
        m = FLOW_NAME.match(name)
        if m:
            nxt = f"{m['prefix']}_{int(m['k']) + 1}.png"
            if nxt in names:
                flow.append((path, names[nxt]))
    stereo = [(path, names[name[:-len("_left.png")] + "_right.png"])
              for name, path in sorted(names.items())
              if name.endswith("_left.png") and name[:-len("_left.png")] + "_right.png" in names]
    if not flow and not stereo:
        raise SystemExit(f"{folder}: no PREFIX_K.png / PREFIX_K+1.png flow pair and no "
                         f"PREFIX_left.png / PREFIX_right.png stereo pair")
    return flow, stereo


def _read(path: Path, size: tuple[int, int]) -> np.ndarray:
    """``(H, W, 3)`` float32 RGB in [0, 1] at ``size``, resized as ``udf predict`` does."""
    return resize_image(read_frame(path).astype(np.float32) / np.float32(255.0), size)


def _tensor(rgb: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(rgb.transpose(2, 0, 1)))[None]


def _flows(nets_by_name: dict, img1: np.ndarray, img2: np.ndarray) -> dict[str, torch.Tensor]:
    t1, t2 = _tensor(img1), _tensor(img2)
    out = {"zero": torch.zeros(1, 2, *t1.shape[-2:])}
    out["OpenCV DIS medium"] = torch.from_numpy(opencv_flow(img1, img2, "dis_medium")
                                                ).permute(2, 0, 1)[None]
    with torch.no_grad():
        for name, nets in nets_by_name.items():
            out[name] = nets.flow(t1, t2)[0].float()
    return out


def _sgbm(left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    nd = search_range(left.shape[1])
    d_left = opencv_disparity(left, right, "sgbm", num_disparities=nd)
    d_right = opencv_right_disparity(left, right, "sgbm", num_disparities=nd)
    unmatched = float((d_left <= 0).mean())
    return fill_invalid_disparity(d_left), fill_invalid_disparity(d_right), unmatched


def _disparities(nets_by_name: dict, left: np.ndarray, right: np.ndarray
                 ) -> tuple[dict[str, tuple[torch.Tensor, torch.Tensor]], float]:
    d_left, d_right, unmatched = _sgbm(left, right)
    out = {"OpenCV SGBM": (torch.from_numpy(d_left)[None, None].float(),
                           torch.from_numpy(d_right)[None, None].float())}
    tl, tr = _tensor(left), _tensor(right)
    with torch.no_grad():
        for name, nets in nets_by_name.items():
            both = nets.disp(tl, tr)[0].float()
            out[name] = (both[:, :1], both[:, 1:])
    return out, unmatched


def _right_use(nets_by_name: dict, left: np.ndarray, disps: dict) -> dict[str, float]:
    """``disp.right_use`` of each method on one pair (``udf_lib.evaluate.diagnostics``): the mean
    change of the left disparity when the left image is given as the right one (every true
    disparity then 0), over its mean; about 1 for a matcher, about 0 for a layout painter."""
    nd = search_range(left.shape[1])
    same = {"OpenCV SGBM": torch.from_numpy(fill_invalid_disparity(
        opencv_disparity(left, left, "sgbm", num_disparities=nd)))[None, None].float()}
    tl = _tensor(left)
    with torch.no_grad():
        for name, nets in nets_by_name.items():
            same[name] = nets.disp(tl, tl)[0][:, :1].float()
    return {name: right_image_use(disps[name][0], d) for name, d in same.items()}


def checkpoint_labels(checkpoints: list[Path]) -> list[str]:
    """``"udf STEM"`` per checkpoint; where stems repeat (``runs/a/stage3/best.pt``,
    ``runs/b/stage3/best.pt``), as many trailing folders as make every label unique
    (``"udf a/stage3/best"``), so that no row silently replaces another.

    Raises:
        SystemExit: the same checkpoint path given twice.
    """
    paths = [Path(p) for p in checkpoints]
    if len({p.resolve() for p in paths}) != len(paths):
        raise SystemExit(f"the same checkpoint is given twice: {', '.join(map(str, paths))}")
    longest = max((len(p.parts) for p in paths), default=1)
    for depth in range(1, longest + 1):
        labels = ["udf " + "/".join(p.with_suffix("").parts[-depth:]) for p in paths]
        if len(set(labels)) == len(labels):
            return labels
    return ["udf " + str(p) for p in paths]


def measure(folder: Path, checkpoints: list[Path]) -> dict:
    """Every figure of the module docstring, as a JSON-ready dict."""
    nets_by_name, size = {}, None
    for path, label in zip(checkpoints, checkpoint_labels(checkpoints)):
        ckpt = load_checkpoint(path)
        nets, config = networks_from_checkpoint(ckpt)
        nets.flow.eval(), nets.disp.eval()
        if size is not None and tuple(config.size) != size:
            raise SystemExit(f"{path}: input size {config.size}, the others' {size}")
        size = tuple(config.size)
        nets_by_name[label] = nets
    flow_pairs, stereo_pairs = find_pairs(folder)
    results = {"folder": str(folder), "size": list(size), "cpu": cpu_description(),
               "flow": [], "stereo": []}
    for a, b in flow_pairs:
        img1, img2 = (_read(p, size) for p in (a, b))
        flows = _flows(nets_by_name, img1, img2)
        t1, t2 = _tensor(img1), _tensor(img2)
        inside = inside_all(list(flows.values()))
        rows = {name: {**reconstruction_error(t1, t2, f, inside),
                       "mean_flow_px": float(f.norm(dim=1).mean())} for name, f in flows.items()}
        results["flow"].append({"pair": f"{a.name} -> {b.name}", "methods": rows})
    for a, b in stereo_pairs:
        left, right = (_read(p, size) for p in (a, b))
        disps, unmatched = _disparities(nets_by_name, left, right)
        use = _right_use(nets_by_name, left, disps)
        tl, tr = _tensor(left), _tensor(right)
        flows = {name: disparity_flow(dl) for name, (dl, _) in disps.items()}
        flows["zero"] = torch.zeros_like(next(iter(flows.values())))
        inside = inside_all(list(flows.values()))
        rows = {}
        for name, flow in flows.items():
            row = reconstruction_error(tl, tr, flow, inside)
            if name in disps:
                dl, dr = disps[name]
                row.update(left_right_consistency(dl, dr), ramp_share=ramp_share(dl),
                           mean_disp_px=float(dl.mean()), right_use=use[name])
            rows[name] = row
        results["stereo"].append({"pair": f"{a.name} / {b.name}", "methods": rows,
                                  "sgbm_unmatched": unmatched})
    return results


def _mean_rows(entries: list[dict]) -> dict[str, dict[str, float]]:
    names = entries[0]["methods"].keys()
    return {n: {k: float(np.mean([e["methods"][n][k] for e in entries]))
                for k in entries[0]["methods"][n]} for n in names}


def format_tables(results: dict) -> str:
    cpu = results["cpu"]
    lines = [f"Frames: `{results['folder']}` at {results['size'][0]}x{results['size'][1]}. "
             f"CPU: {cpu['model']}; avx2 {cpu['avx2']}, avx512 {cpu['avx512']}, amx "
             f"{cpu['amx']}, bf16 units {cpu['native_bf16']}.", ""]
    if results["flow"]:
        lines += [f"Flow, {len(results['flow'])} pairs (means; census and SSIM error of frame 1 "
                  f"from frame 2 on the pixels every method keeps inside frame 2):", "",
                  "| method | census | DSSIM | scored share | mean |F| (px) |", "|---|---|---|---|---|"]
        for name, r in _mean_rows(results["flow"]).items():
            lines.append(f"| {name} | {r['census']:.4f} | {r['dssim']:.4f} | {r['coverage']:.3f} "
                         f"| {r['mean_flow_px']:.2f} |")
        lines.append("")
    if results["stereo"]:
        unmatched = np.mean([e["sgbm_unmatched"] for e in results["stereo"]])
        lines += [f"Stereo, {len(results['stereo'])} pairs (means; SGBM had no match on "
                  f"{unmatched:.1%} of the pixels, filled):", "",
                  "| method | census | DSSIM | LR error (px) | LR > 1 px | ramp share | mean d (px) "
                  "| right-image use |", "|---|---|---|---|---|---|---|---|"]
        for name, r in _mean_rows(results["stereo"]).items():
            extra = (f"{r['lr_error']:.2f} | {r['lr_outliers']:.3f} | {r['ramp_share']:.3f} | "
                     f"{r['mean_disp_px']:.2f} | {r['right_use']:.3f}" if "lr_error" in r
                     else "– | – | – | 0 | –")
            lines.append(f"| {name} | {r['census']:.4f} | {r['dssim']:.4f} | {extra} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path)
    parser.add_argument("--checkpoint", type=Path, action="append",
                        help=f"a trained checkpoint (repeatable; default {DEFAULT_CHECKPOINT})")
    parser.add_argument("--json", type=Path, help="also write every figure to this JSON file")
    args = parser.parse_args()
    checkpoints = args.checkpoint or [DEFAULT_CHECKPOINT]
    for path in checkpoints:
        if not path.is_file():
            raise SystemExit(f"{path}: no such checkpoint file")
    results = measure(args.folder, checkpoints)
    print(format_tables(results))
    if args.json:
        tmp = args.json.with_suffix(args.json.suffix + ".tmp")
        tmp.write_text(json.dumps(results, indent=1))
        tmp.replace(args.json)


if __name__ == "__main__":
    main()
