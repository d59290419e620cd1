"""Tests of udf_lib.evaluate.reconstruction: the measures of frames without ground truth, against
the renderer's exact ground truth, analytic shifts and slanted planes, and a brute-force
least-squares fit of the ramp."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from udf_lib.data import kitti
from udf_lib.demo import DATA_SAMPLES
from udf_lib.evaluate import (census_by_region, disparity_flow, inside_all,
                              left_right_consistency, ramp_share, reconstruction_error)

VAL = DATA_SAMPLES / "kitti2015"


def _image(path) -> torch.Tensor:
    return torch.from_numpy(kitti.read_image(path)).permute(2, 0, 1)[None].float() / 255


def test_the_true_flow_and_disparity_explain_a_rendered_pair_better_than_none():
    L1 = _image(VAL / "image_2" / "000000_10.png")
    L2 = _image(VAL / "image_2" / "000000_11.png")
    R1 = _image(VAL / "image_3" / "000000_10.png")
    flow, valid = kitti.read_flow_png(VAL / "flow_noc" / "000000_10.png")
    disp, dvalid = kitti.read_disparity_png(VAL / "disp_noc_0" / "000000_10.png")
    flow = torch.from_numpy(flow).permute(2, 0, 1)[None].float()
    mask = torch.from_numpy(valid & dvalid)[None, None].float()
    true = reconstruction_error(L1, L2, flow, mask)
    none = reconstruction_error(L1, L2, torch.zeros_like(flow), mask)
    # camera noise, exposure and lighting keep the truth's census error well above 0 (0.27 of a
    # possible 1 here), but far below that of no motion
    assert true["census"] < 0.6 * none["census"] and true["dssim"] < 0.35 * none["dssim"]
    d = torch.from_numpy(disp)[None, None].float()
    stereo = reconstruction_error(L1, R1, disparity_flow(d), mask)
    flat = reconstruction_error(L1, R1, disparity_flow(torch.zeros_like(d)), mask)
    assert stereo["census"] < 0.6 * flat["census"] and stereo["dssim"] < 0.35 * flat["dssim"]
    assert 0.3 < true["coverage"] <= float(mask.mean()) + 1e-6


def _shifted_pair(h: int, w: int, s: int) -> tuple[torch.Tensor, torch.Tensor]:
    """A random ``target`` and a ``source`` with ``target(x) = source(x + s)``."""
    torch.manual_seed(0)
    target = torch.rand(1, 3, h, w)
    source = torch.zeros_like(target)
    source[..., s:] = target[..., :w - s]
    return target, source


def test_an_exact_integer_shift_reconstructs_exactly_and_counts_what_it_scores():
    h, w, s = 24, 40, 3
    target, source = _shifted_pair(h, w, s)
    flow = torch.zeros(1, 2, h, w)
    flow[:, 0] = s
    exact = reconstruction_error(target, source, flow)
    assert exact["coverage"] == pytest.approx((w - s) / w)
    # the census window and the SSIM window reach the last s columns (no valid sample there)
    assert exact["census"] < 0.02 and exact["dssim"] < 0.02
    wrong = reconstruction_error(target, source, torch.zeros_like(flow))
    assert wrong["census"] > 10 * exact["census"] and wrong["dssim"] > 10 * exact["dssim"]


def test_census_by_region_adds_up_to_the_whole_and_finds_the_wrong_half():
    """A flow exact on the left half of the image and wrong on the right half: the left region
    scores (nearly) 0, the right one all the error, and share-weighted the regions give
    reconstruction_error's census; a region with no scored pixel has share 0."""
    h, w, s = 32, 64, 2
    target, source = _shifted_pair(h, w, s)
    flow = torch.zeros(1, 2, h, w)
    flow[:, 0, :, :w // 2] = s                          # right on the left half only
    left = torch.zeros(1, 1, h, w)
    left[..., :w // 2 - 4] = 1.0                        # away from the seam (census window 3)
    seam = torch.zeros(1, 1, h, w)
    seam[..., w // 2 - 4:w // 2 + 4] = 1.0
    right = 1.0 - left - seam
    parts = census_by_region(target, source, flow, {"left": left, "seam": seam, "right": right,
                                                    "none": torch.zeros(1, 1, h, w)})
    assert parts["left"]["census"] < 1e-6 < 0.2 < parts["right"]["census"]
    assert parts["none"] == {"share": 0.0, "census": 0.0}
    assert sum(p["share"] for p in parts.values()) == pytest.approx(1.0)
    whole = reconstruction_error(target, source, flow)["census"]
    assert sum(p["share"] * p["census"] for p in parts.values()) == pytest.approx(whole, rel=1e-5)
    mask = left + seam
    masked = census_by_region(target, source, flow, {"left": left, "right": right}, mask)
    assert masked["right"]["share"] == 0.0 and masked["left"]["share"] > 0.5
    with pytest.raises(ValueError, match="region 'bad' must be"):
        census_by_region(target, source, flow, {"bad": left[..., :8]})
    with pytest.raises(ValueError, match="takes one image"):
        census_by_region(target.expand(2, -1, -1, -1), source.expand(2, -1, -1, -1),
                         flow.expand(2, -1, -1, -1), {"left": left})


def test_left_right_consistency_of_a_slanted_plane_and_of_a_shifted_one():
    h, w = 8, 64
    x = torch.arange(w, dtype=torch.float64).expand(1, 1, h, w)
    a, b = 4.0, 0.05                                 # d_L(x) = a + b x on the left image
    d_left = a + b * x
    # the right pixel x' sees the left pixel x = x' + d_R(x') with d_L(x) = d_R(x'):
    # d_R(x') = a + b (x' + d_R(x'))  =>  d_R(x') = (a + b x') / (1 - b)
    d_right = (a + b * x) / (1 - b)
    agree = left_right_consistency(d_left.float(), d_right.float())
    assert agree["lr_error"] < 1e-4 and agree["lr_outliers"] == 0.0
    off = left_right_consistency(d_left.float(), d_right.float() + 2.5)
    assert off["lr_error"] == pytest.approx(2.5, abs=1e-4) and off["lr_outliers"] == 1.0
    half = d_right.clone()
    half[..., : h // 2, :] += 0.5                   # half the rows off by less than the threshold
    assert left_right_consistency(d_left.float(), half.float())["lr_outliers"] == 0.0
    assert left_right_consistency(d_left.float(), half.float(), threshold=0.25)[
        "lr_outliers"] == pytest.approx(0.5)


def _ramp_share_by_lstsq(d: np.ndarray) -> float:
    """Brute force: for every horizon row v0, numpy's least squares of d on max(0, v - v0)."""
    h, w = d.shape
    v = np.repeat(np.arange(h, dtype=np.float64), w)
    y = d.reshape(-1).astype(np.float64)
    spread = ((y - y.mean()) ** 2).sum()
    best = (y ** 2).sum()
    for v0 in range(-h, h):
        column = np.clip(v - v0, 0, None)[:, None]
        if not column.any():
            continue
        a = max(0.0, float(np.linalg.lstsq(column, y, rcond=None)[0][0]))
        best = min(best, float(((y - a * column[:, 0]) ** 2).sum()))
    return max(0.0, 1 - best / spread)


def test_ramp_share_equals_a_brute_force_fit():
    h, w = 32, 48
    v = torch.arange(h, dtype=torch.float32).view(1, 1, h, 1).expand(1, 1, h, w)
    ramp = (0.7 * (v - 11)).clamp(min=0)
    assert ramp_share(ramp) == pytest.approx(1.0, abs=1e-9)
    above = 0.2 * (v + 5)                           # horizon above the image
    assert ramp_share(above) == pytest.approx(1.0, abs=1e-9)
    scene = ramp.clone()
    scene[..., 4:20, 10:18] = 9.0                   # a car and a facade on the ground
    scene[..., 2:30, 30:34] = 14.0
    rng = np.random.default_rng(0)
    noisy = scene + torch.from_numpy(rng.normal(0, 0.5, (1, 1, h, w))).float()
    for d in (scene, noisy):
        expected = _ramp_share_by_lstsq(d[0, 0].numpy())
        assert 0.1 < expected < 0.95
        assert ramp_share(d) == pytest.approx(expected, abs=1e-6)
    both = torch.cat([ramp, scene])
    assert ramp_share(both) == pytest.approx((1.0 + _ramp_share_by_lstsq(scene[0, 0].numpy())) / 2,
                                             abs=1e-6)
    assert ramp_share(torch.full((1, 1, h, w), 3.0)) == 0.0


def test_bad_shapes_say_what_is_wrong():
    img = torch.rand(1, 3, 16, 16)
    with pytest.raises(ValueError, match="target and source must be"):
        reconstruction_error(img, img[..., :8], torch.zeros(1, 2, 16, 16))
    with pytest.raises(ValueError, match="flow must be"):
        reconstruction_error(img, img, torch.zeros(1, 1, 16, 16))
    with pytest.raises(ValueError, match="disp_left and disp_right must be"):
        left_right_consistency(torch.zeros(1, 1, 16, 16), torch.zeros(1, 1, 16, 8))
    with pytest.raises(ValueError, match="disp must be"):
        ramp_share(torch.zeros(16, 16))


def _real_frames_script():
    import importlib.util
    path = DATA_SAMPLES.parent / "benchmarks" / "real_frames.py"
    spec = importlib.util.spec_from_file_location("real_frames", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_real_frames_benchmark_keeps_one_row_per_checkpoint():
    """Two run folders' best.pt used to share the label "udf best": one row replaced the other."""
    labels = _real_frames_script().checkpoint_labels
    assert labels([Path("data_samples/checkpoints/stage3.pt"),
                   Path("runs/s9/full/stage3/best.pt")]) == ["udf stage3", "udf best"]
    assert labels([Path("runs/align_iter/stage3/best.pt"), Path("runs/moving/stage3/best.pt")]
                  ) == ["udf align_iter/stage3/best", "udf moving/stage3/best"]
    with pytest.raises(SystemExit, match="twice"):
        labels([Path("runs/a/best.pt"), Path("runs/a/best.pt")])


def test_the_real_frames_benchmark_finds_its_pairs_and_measures_every_method(tmp_path):
    """Run on rendered frames named as the benchmark expects (real frames never enter tests)."""
    import shutil
    script = _real_frames_script()
    shutil.copy(VAL / "image_2" / "000001_10.png", tmp_path / "drive_0.png")
    shutil.copy(VAL / "image_2" / "000001_11.png", tmp_path / "drive_1.png")
    shutil.copy(VAL / "image_2" / "000001_10.png", tmp_path / "st_left.png")
    shutil.copy(VAL / "image_3" / "000001_10.png", tmp_path / "st_right.png")
    (tmp_path / "notes_3.png").write_bytes(b"")     # no partner: not a pair
    flow, stereo = script.find_pairs(tmp_path)
    assert [(a.name, b.name) for a, b in flow] == [("drive_0.png", "drive_1.png")]
    assert [(a.name, b.name) for a, b in stereo] == [("st_left.png", "st_right.png")]
    results = script.measure(tmp_path, [script.DEFAULT_CHECKPOINT])
    flows = results["flow"][0]["methods"]
    assert set(flows) == {"zero", "OpenCV DIS medium", "udf stage3"}
    for name in ("OpenCV DIS medium", "udf stage3"):
        assert flows[name]["census"] < flows["zero"]["census"]
        assert flows[name]["coverage"] == flows["zero"]["coverage"]     # the same pixels
    # the same frame twice: DIS finds (almost) no motion, less than between the two frames
    assert flows["zero"]["same_twice_px"] == 0.0
    assert flows["OpenCV DIS medium"]["same_twice_px"] < 0.05
    assert flows["udf stage3"]["same_twice_px"] < flows["udf stage3"]["mean_flow_px"]
    stereo_rows = results["stereo"][0]["methods"]
    assert stereo_rows["OpenCV SGBM"]["census"] < stereo_rows["zero"]["census"]
    assert 0 <= stereo_rows["udf stage3"]["ramp_share"] <= 1
    # SGBM matches; so must the shipped PWC-Disp (one started at random painted a layout: 0.006)
    assert stereo_rows["OpenCV SGBM"]["right_use"] > 0.8
    assert stereo_rows["udf stage3"]["right_use"] > 0.3
    assert "| udf stage3 |" in script.format_tables(results)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(SystemExit, match="empty: no PREFIX_K.png"):
        script.find_pairs(empty)


def test_the_real_frames_benchmark_on_a_rendered_set_scores_the_truth_and_splits_the_gap(
        tmp_path):
    """On a KITTI 2015 layout the truth joins as a method (it must explain its images better
    than no motion), and --breakdown's parts of each partition add up to the gap of the main
    table; a layout without its truth is refused with the missing folder's name."""
    import shutil
    script = _real_frames_script()
    for name in script.TRUTH_FOLDERS:
        (tmp_path / name).mkdir()
        for f in (VAL / name).glob("00000[01]_1*.png"):
            shutil.copy(f, tmp_path / name / f.name)
    results = script.measure(tmp_path, [script.DEFAULT_CHECKPOINT], breakdown_regions=True,
                             limit=1, probes=True)
    assert results["truth"] and len(results["flow"]) == len(results["stereo"]) == 1
    assert {"OpenCV DIS medium on a 1/4 grid", "udf stage3 x0.95", "udf stage3 x1.05"} <= set(
        results["flow"][0]["methods"])
    # the 1/4 grid keeps a constant flow and loses a checkerboard of 4 x 4 blocks' detail
    const = torch.full((1, 2, 16, 24), 2.5)
    assert torch.allclose(script.quarter_grid(const), const)
    blocks = torch.zeros(1, 2, 16, 24)
    blocks[..., ::2, ::2] = 1.0
    assert torch.allclose(script.quarter_grid(blocks), torch.full_like(blocks, 0.25))
    for kind, cv in (("flow", "OpenCV DIS medium"), ("stereo", "OpenCV SGBM")):
        entry = results[kind][0]
        rows = entry["methods"]
        assert rows["truth"]["census"] < 0.7 * rows["zero"]["census"]
        gap = rows["udf stage3"]["census"] - rows[cv]["census"]
        regions = entry["regions"]
        for prefix in ("texture", "rows", "agrees"):
            part = sum(r["udf stage3"]["share"] * r["udf stage3"]["census"]
                       - r[cv]["share"] * r[cv]["census"]
                       for name, r in regions.items() if name.startswith(prefix))
            assert part == pytest.approx(gap, abs=1e-5)
    text = script.format_breakdown(results)
    assert "texture: lowest third" in text and "part of the gap" in text
    shutil.rmtree(tmp_path / "disp_occ_0")
    with pytest.raises(SystemExit, match="needs disp_occ_0/"):
        script.kitti_pairs(tmp_path)


def test_inside_all_keeps_the_pixels_every_flow_keeps_inside():
    h, w = 6, 10
    right = torch.zeros(1, 2, h, w)
    right[:, 0] = 2.0                               # the last two columns leave the image
    up = torch.zeros(1, 2, h, w)
    up[:, 1] = -1.5                                 # the first two rows leave it
    inside = inside_all([right, up])
    expected = torch.zeros(1, 1, h, w)
    expected[..., 2:, :w - 2] = 1.0
    assert torch.equal(inside, expected)
    assert torch.equal(inside_all([torch.zeros(1, 2, h, w)]), torch.ones(1, 1, h, w))
    with pytest.raises(ValueError, match="at least one flow"):
        inside_all([])
