"""Real frames, numbers only: a trained model against OpenCV DIS and SGBM where no ground truth is.

Usage: ``python benchmarks/real_frames.py FOLDER [--checkpoint CKPT ...] [--breakdown]
[--limit N] [--variational] [--json OUT]``, for instance on a folder of real KITTI frames (not shipped: their
licence keeps them and every image made from them out of the project: this script writes
numbers only).

In ``FOLDER`` it finds:

* **flow pairs**: ``PREFIX_K.png`` and ``PREFIX_{K+1}.png`` (consecutive frames of one camera);
* **stereo pairs**: ``PREFIX_left.png`` and ``PREFIX_right.png`` (one rectified pair).

Every image is resized as ``udf predict`` resizes it (pixel-area average in float,
:func:`udf_lib.data.datasets.common.resize_image`) to the model's input size (the checkpoint config's, 416 x 128 for the tutorial preset), and every
method runs on those same images. For each pair and method it prints
(:mod:`udf_lib.evaluate.reconstruction`):

* flow: the census and SSIM reconstruction error of frame 1 from frame 2 warped by the flow,
  on the pixels where every method's flow stays inside frame 2 (so all score the same pixels);
  the mean flow length, and the mean flow length when frame 1 is given as both frames (the
  same frame twice: nothing moved, so every true flow is 0);
* stereo: the same for the left image from the right one warped by the left disparity; the
  left-right consistency ``|d_L(x) - d_R(x - d_L(x))|`` (mean, px, and the share above 1 px;
  SGBM's right disparity from the mirrored pair); and the share of the left disparity's
  variance that a ground-plane ramp explains (a model that learned only its world's layout
  predicts a ramp: near 1); and the right-image use: how much the left disparity changes when
  the left image is given as the right one (every true disparity is then 0), over its mean
  (about 1 for a method that matches, about 0 for one that paints its world's layout).

``FOLDER`` may also be a KITTI 2015 layout at the model's size (``image_2``, ``image_3``,
``flow_occ``, ``disp_occ_0``: a rendered held-out set, ``udf render kitti2015``): its pairs are
``NNNNNN_10 -> NNNNNN_11`` and ``image_2 / image_3``, and the ground truth joins as the method
"truth", every method then scored on the pixels where the truth is valid. That calibrates the
measure: where the truth is known, it says how far the census error ranks the methods as their
end-point errors do, and what the truth itself scores.

``--breakdown`` splits each census error over three partitions of the scored pixels
(:func:`udf_lib.evaluate.census_by_region`): the target image's texture (the thirds of its
pixels by grey-level gradient), its rows (top, middle, bottom third: sky and far, middle, road)
and where the first checkpoint agrees with OpenCV (its flow or disparity within 1 px of
OpenCV's, 1-3 px, beyond 3 px). Each region's row gives its share, every method's census there
and the part of the gap between the first checkpoint and OpenCV that it holds (share x
difference; the parts of a partition add up to the whole gap).

``--variational`` adds every checkpoint refined by the variational energy of
:mod:`udf_lib.variational` (``udf predict --variational``; both disparities refined, so that the
left-right consistency compares refined with refined) as ``"LABEL + variational"``.

``--probes`` adds three flow rows that test two explanations of a census gap: OpenCV DIS's
flow averaged over 4 x 4 blocks and upsampled bilinearly (the grid of PWC-Flow's finest output,
which is upsampled x 4 the same way: does the output resolution cost that much?), and the first
checkpoint's flow times 0.95 and 1.05 (is it too long or too short?).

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
import torch.nn.functional as F

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from udf_lib.baselines import (opencv_disparity, opencv_flow,  # noqa: E402
                               opencv_right_disparity, search_range)
from udf_lib.checkpoints import load_checkpoint, networks_from_checkpoint  # noqa: E402
from udf_lib.data.datasets.common import resize_image  # noqa: E402
from udf_lib.data import kitti  # noqa: E402
from udf_lib.evaluate import (census_by_region, disparity_flow,  # noqa: E402
                              fill_invalid_disparity, inside_all, left_right_consistency,
                              ramp_share, reconstruction_error, right_image_use)
from udf_lib.machine import cpu_description  # noqa: E402
from udf_lib.predict import read_frame  # noqa: E402
from udf_lib.variational import refine_disparity, refine_flow  # noqa: E402

DEFAULT_CHECKPOINT = ROOT / "data_samples" / "checkpoints" / "stage3.pt"
FLOW_NAME = re.compile(r"^(?P<prefix>.+)_(?P<k>\d+)\.png$")
#: The ground-truth folders that make FOLDER a KITTI 2015 layout with truth.
TRUTH_FOLDERS = ("image_2", "image_3", "flow_occ", "disp_occ_0")
#: ``--probes``: the scale factors of the first checkpoint's flow.
PROBE_SCALES = (0.95, 1.05)
#: ``--variational``: the suffix of a checkpoint's method refined by udf_lib.variational.
VARIATIONAL = " + variational"
#: ``--breakdown``'s agreement bins (px): the first checkpoint against OpenCV.
AGREEMENT_PX = (1.0, 3.0)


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


def kitti_pairs(folder: Path) -> tuple[list[tuple[Path, Path]], list[tuple[Path, Path]]]:
    """``(flow_pairs, stereo_pairs)`` of a KITTI 2015 layout: ``image_2/N_10 -> N_11`` and
    ``image_2/N_10 / image_3/N_10`` for every frame ``N`` with its truth.

    Raises:
        SystemExit: a ground-truth folder or file missing (the message names it).
    """
    for name in TRUTH_FOLDERS:
        if not (folder / name).is_dir():
            raise SystemExit(f"{folder}: a KITTI 2015 layout needs {name}/, which is missing")
    ids = sorted(p.name[:-len("_10.png")] for p in (folder / "image_2").glob("*_10.png"))
    if not ids:
        raise SystemExit(f"{folder / 'image_2'}: no NNNNNN_10.png frames")
    for i in ids:
        for path in (folder / "image_2" / f"{i}_11.png", folder / "image_3" / f"{i}_10.png",
                     folder / "flow_occ" / f"{i}_10.png", folder / "disp_occ_0" / f"{i}_10.png"):
            if not path.is_file():
                raise SystemExit(f"{path}: missing (frame {i} of {folder})")
    return ([(folder / "image_2" / f"{i}_10.png", folder / "image_2" / f"{i}_11.png")
             for i in ids],
            [(folder / "image_2" / f"{i}_10.png", folder / "image_3" / f"{i}_10.png")
             for i in ids])


def _truth(path: Path, kind: str, size: tuple[int, int]) -> tuple[torch.Tensor, torch.Tensor]:
    """``(value, valid)`` of the ground truth of the frame ``path`` (``image_2/N_10.png``):
    ``kind`` ``"flow"`` gives ``(1, 2, H, W)``, ``"disp"`` ``(1, 1, H, W)``, pixels, with the
    ``(1, 1, H, W)`` 0/1 validity.

    Raises:
        SystemExit: a truth map at another size than the model's (it is not resized here).
    """
    root, name = path.parent.parent, path.name
    if kind == "flow":
        value, valid = kitti.read_flow_png(root / "flow_occ" / name)
        value = torch.from_numpy(value).permute(2, 0, 1)[None].float()
    else:
        value, valid = kitti.read_disparity_png(root / "disp_occ_0" / name)
        value = torch.from_numpy(value)[None, None].float()
    if tuple(value.shape[-2:]) != (size[1], size[0]):
        raise SystemExit(f"{root}: ground truth at {value.shape[-1]}x{value.shape[-2]}, the "
                         f"model's size is {size[0]}x{size[1]}; with truth, render the frames "
                         f"at the model's size")
    return value, torch.from_numpy(valid)[None, None].float()


def _texture(img: torch.Tensor, scored: torch.Tensor) -> dict[str, torch.Tensor]:
    """Thirds of the scored pixels by the grey-level gradient magnitude of ``img``."""
    grey = img.mean(1, keepdim=True)
    gx = torch.zeros_like(grey)
    gy = torch.zeros_like(grey)
    gx[..., 1:-1] = (grey[..., 2:] - grey[..., :-2]) / 2
    gy[..., 1:-1, :] = (grey[..., 2:, :] - grey[..., :-2, :]) / 2
    g = (gx ** 2 + gy ** 2).sqrt()
    values = g[scored > 0]
    if values.numel() < 3:
        low = high = float("inf")
    else:
        low, high = (float(torch.quantile(values, q)) for q in (1 / 3, 2 / 3))
    return {"texture: lowest third": (g <= low).float(),
            "texture: middle third": ((g > low) & (g <= high)).float(),
            "texture: highest third": (g > high).float()}


def _rows(img: torch.Tensor) -> dict[str, torch.Tensor]:
    h = img.shape[-2]
    v = torch.arange(h).view(1, 1, h, 1).expand(1, 1, h, img.shape[-1])
    return {"rows: top third": (v < h / 3).float(),
            "rows: middle third": ((v >= h / 3) & (v < 2 * h / 3)).float(),
            "rows: bottom third": (v >= 2 * h / 3).float()}


def _agreement(a: torch.Tensor, b: torch.Tensor) -> dict[str, torch.Tensor]:
    d = (a - b).norm(dim=1, keepdim=True)
    lo, hi = AGREEMENT_PX
    return {f"agrees with OpenCV: within {lo:g} px": (d <= lo).float(),
            f"agrees with OpenCV: {lo:g}-{hi:g} px": ((d > lo) & (d <= hi)).float(),
            f"agrees with OpenCV: beyond {hi:g} px": (d > hi).float()}


def breakdown(target: torch.Tensor, source: torch.Tensor, flows: dict[str, torch.Tensor],
              scored: torch.Tensor, first: str, opencv: str) -> dict[str, dict[str, dict]]:
    """region -> method -> ``{"share", "census"}`` (``census_by_region``) over the partitions of
    the module docstring; ``first`` is the method whose agreement with ``opencv`` bins the
    pixels."""
    regions = {**_texture(target, scored), **_rows(target),
               **_agreement(flows[first], flows[opencv])}
    per_method = {name: census_by_region(target, source, f, regions, scored)
                  for name, f in flows.items()}
    return {region: {name: per_method[name][region] for name in flows} for region in regions}


def quarter_grid(flow: torch.Tensor) -> torch.Tensor:
    """``(1, 2, H, W)`` flow averaged over 4 x 4 blocks and upsampled bilinearly back to ``H x
    W`` (``H, W`` multiples of 4): the grid of PWC-Flow's finest output."""
    return F.interpolate(F.avg_pool2d(flow, 4), size=flow.shape[-2:], mode="bilinear",
                         align_corners=False)


def _read(path: Path, size: tuple[int, int]) -> np.ndarray:
    """``(H, W, 3)`` float32 RGB in [0, 1] at ``size``, resized as ``udf predict`` does."""
    return resize_image(read_frame(path).astype(np.float32) / np.float32(255.0), size)


def _tensor(rgb: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(rgb.transpose(2, 0, 1)))[None]


def _flows(nets_by_name: dict, img1: np.ndarray, img2: np.ndarray,
           variational: bool = False) -> dict[str, torch.Tensor]:
    t1, t2 = _tensor(img1), _tensor(img2)
    out = {"zero": torch.zeros(1, 2, *t1.shape[-2:])}
    out["OpenCV DIS medium"] = torch.from_numpy(opencv_flow(img1, img2, "dis_medium")
                                                ).permute(2, 0, 1)[None]
    with torch.no_grad():
        for name, nets in nets_by_name.items():
            out[name] = nets.flow(t1, t2)[0].float()
            if variational:
                out[name + VARIATIONAL] = refine_flow(t1, t2, out[name])
    return out


def _sgbm(left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    nd = search_range(left.shape[1])
    d_left = opencv_disparity(left, right, "sgbm", num_disparities=nd)
    d_right = opencv_right_disparity(left, right, "sgbm", num_disparities=nd)
    unmatched = float((d_left <= 0).mean())
    return fill_invalid_disparity(d_left), fill_invalid_disparity(d_right), unmatched


def _refined_pair(tl: torch.Tensor, tr: torch.Tensor, dl: torch.Tensor, dr: torch.Tensor
                  ) -> tuple[torch.Tensor, torch.Tensor]:
    """Both disparities refined (:mod:`udf_lib.variational`): the left one as the flow
    ``(-d, 0)`` into the right image, the right one as ``(+d, 0)`` into the left image."""
    right = refine_flow(tr, tl, torch.cat([dr, torch.zeros_like(dr)], dim=1))[:, :1]
    return refine_disparity(tl, tr, dl), right.clamp_min(0.0)


def _disparities(nets_by_name: dict, left: np.ndarray, right: np.ndarray,
                 variational: bool = False
                 ) -> tuple[dict[str, tuple[torch.Tensor, torch.Tensor]], float]:
    d_left, d_right, unmatched = _sgbm(left, right)
    out = {"OpenCV SGBM": (torch.from_numpy(d_left)[None, None].float(),
                           torch.from_numpy(d_right)[None, None].float())}
    tl, tr = _tensor(left), _tensor(right)
    with torch.no_grad():
        for name, nets in nets_by_name.items():
            both = nets.disp(tl, tr)[0].float()
            out[name] = (both[:, :1], both[:, 1:])
            if variational:
                out[name + VARIATIONAL] = _refined_pair(tl, tr, both[:, :1], both[:, 1:])
    return out, unmatched


def _right_use(nets_by_name: dict, left: np.ndarray, disps: dict,
               variational: bool = False) -> dict[str, float]:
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
            if variational:
                same[name + VARIATIONAL] = refine_disparity(tl, tl, same[name])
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


def measure(folder: Path, checkpoints: list[Path], breakdown_regions: bool = False,
            limit: int | None = None, probes: bool = False, variational: bool = False) -> dict:
    """Every figure of the module docstring, as a JSON-ready dict (the first ``limit`` pairs of
    each kind where given); ``variational`` adds each checkpoint refined by
    :mod:`udf_lib.variational` as the method ``"LABEL + variational"``."""
    nets_by_name, size = {}, None
    for path, label in zip(checkpoints, checkpoint_labels(checkpoints)):
        ckpt = load_checkpoint(path)
        nets, config = networks_from_checkpoint(ckpt)
        nets.flow.eval(), nets.disp.eval()
        if size is not None and tuple(config.data.size) != size:
            raise SystemExit(f"{path}: input size {config.data.size}, the others' {size}")
        size = tuple(config.data.size)
        nets_by_name[label] = nets
    with_truth = (folder / "image_2").is_dir()
    flow_pairs, stereo_pairs = kitti_pairs(folder) if with_truth else find_pairs(folder)
    flow_pairs, stereo_pairs = flow_pairs[:limit], stereo_pairs[:limit]
    first = next(iter(nets_by_name))
    results = {"folder": str(folder), "size": list(size), "cpu": cpu_description(),
               "truth": with_truth, "first": first, "flow": [], "stereo": []}
    for a, b in flow_pairs:
        img1, img2 = (_read(p, size) for p in (a, b))
        flows = _flows(nets_by_name, img1, img2, variational)
        if probes:
            flows["OpenCV DIS medium on a 1/4 grid"] = quarter_grid(flows["OpenCV DIS medium"])
            for factor in PROBE_SCALES:
                flows[f"{first} x{factor:g}"] = factor * flows[first]
        t1, t2 = _tensor(img1), _tensor(img2)
        valid = None
        if with_truth:
            flows["truth"], valid = _truth(a, "flow", size)
        inside = inside_all(list(flows.values())) * (1.0 if valid is None else valid)
        rows = {name: {**reconstruction_error(t1, t2, f, inside),
                       "mean_flow_px": float(f.norm(dim=1).mean())} for name, f in flows.items()}
        for name, f in _flows(nets_by_name, img1, img1, variational).items():  # frame 1 twice
            rows[name]["same_twice_px"] = float(f.norm(dim=1).mean())
        entry = {"pair": f"{a.name} -> {b.name}", "methods": rows}
        if breakdown_regions:
            entry["regions"] = breakdown(t1, t2, flows, inside, first, "OpenCV DIS medium")
        results["flow"].append(entry)
    for a, b in stereo_pairs:
        left, right = (_read(p, size) for p in (a, b))
        disps, unmatched = _disparities(nets_by_name, left, right, variational)
        use = _right_use(nets_by_name, left, disps, variational)
        tl, tr = _tensor(left), _tensor(right)
        flows = {name: disparity_flow(dl) for name, (dl, _) in disps.items()}
        flows["zero"] = torch.zeros_like(next(iter(flows.values())))
        valid = None
        if with_truth:
            d, valid = _truth(a, "disp", size)
            flows["truth"] = disparity_flow(d)
        inside = inside_all(list(flows.values())) * (1.0 if valid is None else valid)
        rows = {}
        for name, flow in flows.items():
            row = reconstruction_error(tl, tr, flow, inside)
            if name in disps:
                dl, dr = disps[name]
                row.update(left_right_consistency(dl, dr), ramp_share=ramp_share(dl),
                           mean_disp_px=float(dl.mean()), right_use=use[name])
            rows[name] = row
        entry = {"pair": f"{a.name} / {b.name}", "methods": rows, "sgbm_unmatched": unmatched}
        if breakdown_regions:
            entry["regions"] = breakdown(tl, tr, flows, inside, first, "OpenCV SGBM")
        results["stereo"].append(entry)
    return results


def mean_rows(entries: list[dict]) -> dict[str, dict[str, float]]:
    """``method -> figure -> mean over the pairs`` of one kind of :func:`measure`'s entries."""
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
                  "| method | census | DSSIM | scored share | mean flow length (px) | the same, "
                  "frame 1 given twice (px) |", "|---|---|---|---|---|---|"]
        for name, r in mean_rows(results["flow"]).items():
            twice = f"{r['same_twice_px']:.2f}" if "same_twice_px" in r else "–"
            lines.append(f"| {name} | {r['census']:.4f} | {r['dssim']:.4f} | {r['coverage']:.3f} "
                         f"| {r['mean_flow_px']:.2f} | {twice} |")
        lines.append("")
    if results["stereo"]:
        unmatched = np.mean([e["sgbm_unmatched"] for e in results["stereo"]])
        lines += [f"Stereo, {len(results['stereo'])} pairs (means; SGBM had no match on "
                  f"{unmatched:.1%} of the pixels, filled):", "",
                  "| method | census | DSSIM | LR error (px) | LR > 1 px | ramp share | mean d (px) "
                  "| right-image use |", "|---|---|---|---|---|---|---|---|"]
        for name, r in mean_rows(results["stereo"]).items():
            extra = (f"{r['lr_error']:.2f} | {r['lr_outliers']:.3f} | {r['ramp_share']:.3f} | "
                     f"{r['mean_disp_px']:.2f} | {r['right_use']:.3f}" if "lr_error" in r
                     else "– | – | – | 0 | –")
            lines.append(f"| {name} | {r['census']:.4f} | {r['dssim']:.4f} | {extra} |")
    return "\n".join(lines)


def format_breakdown(results: dict) -> str:
    """The ``--breakdown`` tables: per region its mean share of the scored pixels, each method's
    census there (weighted by the region's pixels in each pair) and the mean part of the gap
    between the first checkpoint and OpenCV that it holds; the parts of one partition add up to
    the gap of the main table."""
    lines = []
    for kind, opencv in (("flow", "OpenCV DIS medium"), ("stereo", "OpenCV SGBM")):
        entries = [e for e in results[kind] if "regions" in e]
        if not entries:
            continue
        first = results["first"]
        regions = list(entries[0]["regions"])
        methods = list(entries[0]["regions"][regions[0]])
        lines += ["", f"{kind.capitalize()}, census by region ({len(entries)} pairs; the gap is "
                  f"{first} minus {opencv}):", "",
                  "| region | share | " + " | ".join(methods) + " | part of the gap |",
                  "|---|---|" + "---|" * len(methods) + "---|"]
        for region in regions:
            cells = [e["regions"][region] for e in entries]
            share = float(np.mean([c[first]["share"] for c in cells]))
            census = []
            for m in methods:
                w = sum(c[m]["share"] for c in cells)
                census.append(sum(c[m]["share"] * c[m]["census"] for c in cells) / w if w
                              else float("nan"))
            part = float(np.mean([c[first]["share"] * c[first]["census"]
                                  - c[opencv]["share"] * c[opencv]["census"] for c in cells]))
            lines.append(f"| {region} | {share:.3f} | "
                         + " | ".join(f"{v:.4f}" for v in census) + f" | {part:+.4f} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path)
    parser.add_argument("--checkpoint", type=Path, action="append",
                        help=f"a trained checkpoint (repeatable; default {DEFAULT_CHECKPOINT})")
    parser.add_argument("--json", type=Path, help="also write every figure to this JSON file")
    parser.add_argument("--breakdown", action="store_true",
                        help="also split each census error by texture, rows and agreement with "
                             "OpenCV (the module docstring)")
    parser.add_argument("--probes", action="store_true",
                        help="also score DIS on PWC-Flow's 1/4 grid and the first checkpoint's "
                             "flow scaled by 0.95 and 1.05 (the module docstring)")
    parser.add_argument("--variational", action="store_true",
                        help="also each checkpoint refined by udf_lib.variational "
                             "(udf predict --variational)")
    parser.add_argument("--limit", type=int, default=None,
                        help="measure only the first N pairs of each kind")
    args = parser.parse_args()
    if args.limit is not None and args.limit < 1:
        parser.error(f"--limit must be at least 1, got {args.limit}")
    checkpoints = args.checkpoint or [DEFAULT_CHECKPOINT]
    for path in checkpoints:
        if not path.is_file():
            raise SystemExit(f"{path}: no such checkpoint file")
    results = measure(args.folder, checkpoints, args.breakdown, args.limit, args.probes,
                      args.variational)
    print(format_tables(results))
    if args.breakdown:
        print(format_breakdown(results))
    if args.json:
        tmp = args.json.with_suffix(args.json.suffix + ".tmp")
        tmp.write_text(json.dumps(results, indent=1))
        tmp.replace(args.json)


if __name__ == "__main__":
    main()
