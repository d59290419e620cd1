"""Dataset-level evaluation, predictions on disk, the CLI and the paper-layout tables."""
import json
import math
import os

import cv2
import numpy as np
import pytest
import torch
from torch import nn

from udf_lib.cli import main
from udf_lib.data.kitti import (
    read_flow_png,
    read_obj_map,
    read_odometry_poses,
    write_flow_png,
    write_image,
    write_odometry_calib,
    write_odometry_poses,
)
from udf_lib.evaluate import (
    MAIN_ROW,
    EvalConfig,
    FilePredictor,
    GroundTruthPredictor,
    ModelPredictor,
    OpenCVPredictor,
    ZeroPredictor,
    disparity_to_original,
    evaluate_kitti2015,
    evaluate_odometry,
    evaluate_odometry_file,
    fill_invalid_disparity,
    flow_to_original,
    format_table1,
    format_table2,
    format_table3,
    format_table4,
    format_table5,
    load_predictor,
    make_predictor,
    mask_to_original,
    rows_from_results,
    write_json,
    write_kitti2015_predictions,
)
from udf_lib.folders import MARKER, FolderError
from udf_lib.geometry import pose_mat_to_vec
from udf_lib.metrics import METRIC_KEYS

KITTI_KEYS = [k for k in METRIC_KEYS if not k.startswith("odometry.")]
SIZE = (128, 48)


@pytest.fixture(scope="module")
def kitti_dir(tmp_path_factory):
    """Three rendered pairs in the kitti2015 layout at 128 x 48 (with obj_map, calib)."""
    out = tmp_path_factory.mktemp("k15") / "data"
    assert main(["render", "kitti2015", str(out), "--size", f"{SIZE[0]}x{SIZE[1]}",
                 "--count", "3", "--no-progress"]) == 0
    return out


@pytest.fixture(scope="module")
def odometry_dir(tmp_path_factory):
    """A hand-written odometry sequence 07: 32 frames, 4.9 m per frame along z, a slow yaw
    (152 m, so that a 100 m segment exists), tiny images (only the poses matter)."""
    root = tmp_path_factory.mktemp("odo")
    poses, yaw, pos = [], 0.0, np.zeros(3)
    for i in range(32):
        P = np.eye(4)
        c, s = math.cos(yaw), math.sin(yaw)
        P[:3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
        P[:3, 3] = pos
        poses.append(P)
        pos = pos + 4.9 * P[:3, 2]
        yaw += 0.01
    write_odometry_poses(root / "poses" / "07.txt", np.stack(poses))
    seq = root / "sequences" / "07"
    K = np.array([[20.0, 0, 8], [0, 20.0, 4], [0, 0, 1]])
    write_odometry_calib(seq / "calib.txt", K, 0.5)
    rng = np.random.default_rng(0)
    for i in range(32):
        for cam in (2, 3):
            write_image(seq / f"image_{cam}" / f"{i:06d}.png",
                        rng.integers(0, 256, (8, 16, 3), dtype=np.uint8))
    return root


def _gt_flows(root):
    ids = sorted(f[:6] for f in os.listdir(root / "flow_occ"))
    return [read_flow_png(root / "flow_occ" / f"{i}_10.png") for i in ids]


# --------------------------------------------------------------------------------------------
# KITTI 2015: GT / zero predictions


def test_ground_truth_prediction_gives_zero_errors_and_perfect_scores(kitti_dir):
    r = evaluate_kitti2015(GroundTruthPredictor(), kitti_dir, progress=False)
    for key in KITTI_KEYS:
        assert key in r, key
        group, metric = key.split(".")
        perfect = 1.0 if group == "mask" or metric in ("a1", "a2", "a3") else 0.0
        assert r[key] == pytest.approx(perfect, abs=1e-9), key
    assert r["flow.epe_move"] == 0.0 and r["disp.d1_move"] == 0.0


def test_zero_prediction_epe_is_the_mean_gt_magnitude(kitti_dir):
    flows = _gt_flows(kitti_dir)
    mags = [np.linalg.norm(f, axis=2)[v] for f, v in flows]
    r = evaluate_kitti2015(ZeroPredictor(), kitti_dir, progress=False)
    assert r["flow.epe_all"] == pytest.approx(np.mean([m.mean() for m in mags]), rel=1e-6)
    # Fl: e = |gt| > 3 and e / |gt| = 1 > 5 %.
    assert r["flow.fl_all"] == pytest.approx(np.mean([(m > 3).mean() for m in mags]), rel=1e-6)
    assert r["flow.epe_all"] > 1.0
    pooled = evaluate_kitti2015(ZeroPredictor(), kitti_dir, config=EvalConfig(pooled=True),
                                progress=False)
    all_mags = np.concatenate(mags)
    assert pooled["flow.epe_all"] == pytest.approx(all_mags.mean(), rel=1e-6)
    # Zero disparity: infinite depth capped at 80 m.
    assert r["depth.a1"] < 1.0 and r["disp.d1_all"] > 0.0
    # No moving pixel predicted: mean accuracy is exactly 1/2 on images with movers.
    if all(read_obj_map(kitti_dir / "obj_map" / f"00000{i}_10.png").any() for i in range(3)):
        assert r["mask.mean_acc"] == pytest.approx(0.5)


def test_batched_evaluation_matches_batch_size_one(kitti_dir):
    a = evaluate_kitti2015(ZeroPredictor(), kitti_dir, progress=False)
    b = evaluate_kitti2015(ZeroPredictor(), kitti_dir, batch_size=2, progress=False)
    for k in KITTI_KEYS:
        assert a[k] == pytest.approx(b[k], rel=1e-12), k


# --------------------------------------------------------------------------------------------
# predictions on disk, through the CLI


def test_cli_predict_then_evaluate_ground_truth_end_to_end(kitti_dir, tmp_path, capsys):
    out = tmp_path / "pred"
    assert main(["predict", "--data", str(kitti_dir), "--out", str(out), "--method", "gt",
                 "--no-progress"]) == 0
    for folder in ("flow", "disp_0", "mask"):
        assert sorted(os.listdir(out / folder)) == [f"00000{i}_10.png" for i in range(3)]
    mask = cv2.imread(str(out / "mask" / "000000_10.png"), cv2.IMREAD_UNCHANGED)
    assert mask.dtype == np.uint8 and set(np.unique(mask)) <= {0, 255}
    js = tmp_path / "metrics.json"
    capsys.readouterr()
    assert main(["evaluate", "--data", str(kitti_dir), "--predictions", str(out),
                 "--json", str(js), "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "| Method | Noc | Occ | All (2012) | Move | Static | All (2015) | Fl-all |" in printed
    r = json.loads(js.read_text())
    for key in KITTI_KEYS:
        group, metric = key.split(".")
        perfect = 1.0 if group == "mask" or metric in ("a1", "a2", "a3") else 0.0
        assert r[key] == pytest.approx(perfect, abs=1e-9), key


def test_predictions_on_disk_score_like_in_memory(kitti_dir, tmp_path):
    """A zero prediction written to PNGs and read back scores as in memory (0 is exact)."""
    write_kitti2015_predictions(ZeroPredictor(), kitti_dir, tmp_path / "z", progress=False)
    files = evaluate_kitti2015(FilePredictor(tmp_path / "z"), kitti_dir, None, progress=False)
    memory = evaluate_kitti2015(ZeroPredictor(), kitti_dir, progress=False)
    for k in ("flow.epe_all", "flow.fl_all", "mask.mean_iou"):
        assert files[k] == pytest.approx(memory[k], rel=1e-6), k


def test_missing_prediction_file_is_named(kitti_dir, tmp_path, capsys):
    out = tmp_path / "pred"
    write_kitti2015_predictions(GroundTruthPredictor(), kitti_dir, out, progress=False)
    os.remove(out / "flow" / "000001_10.png")
    with pytest.raises(FileNotFoundError, match=r"flow[/\\]000001_10\.png"):
        evaluate_kitti2015(FilePredictor(out), kitti_dir, None, progress=False)
    assert main(["evaluate", "--data", str(kitti_dir), "--predictions", str(out),
                 "--no-progress"]) == 2
    assert "000001_10.png" in capsys.readouterr().err
    with pytest.raises(FileNotFoundError, match="no prediction folder"):
        FilePredictor(tmp_path)


def test_size_mismatch_is_named(kitti_dir, tmp_path):
    out = tmp_path / "pred"
    write_kitti2015_predictions(GroundTruthPredictor(), kitti_dir, out, progress=False)
    write_flow_png(out / "flow" / "000002_10.png", np.zeros((SIZE[1], SIZE[0] - 1, 2)))
    with pytest.raises(ValueError, match=rf"000002_10\.png: size {SIZE[0] - 1}x{SIZE[1]} "
                                         rf"differs from the ground truth's {SIZE[0]}x{SIZE[1]}"):
        evaluate_kitti2015(FilePredictor(out), kitti_dir, None, progress=False)


def test_missing_dataset_file_is_named(kitti_dir, tmp_path):
    import shutil
    copy = tmp_path / "k"
    shutil.copytree(kitti_dir, copy)
    os.remove(copy / "flow_noc" / "000001_10.png")
    with pytest.raises(FolderError, match=r"flow_noc[/\\]000001_10\.png: missing, but udf "
                                          r"render kitti2015 wrote it"):
        evaluate_kitti2015(ZeroPredictor(), copy, progress=False)
    os.remove(copy / MARKER)                         # as KITTI's own data: no udf marker
    with pytest.raises(FileNotFoundError, match=r"flow_noc[/\\]000001_10\.png"):
        evaluate_kitti2015(ZeroPredictor(), copy, progress=False)


# --------------------------------------------------------------------------------------------
# resizing to the ground truth (docs/metrics.md §1.6)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_flow_to_original_scales_each_component_and_uses_half_pixel_centres(dtype):
    h, w, H, W = 6, 10, 12, 40          # sx = 4, sy = 2
    x = np.arange(w, dtype=dtype)
    flow = np.stack([np.broadcast_to(0.5 * x, (h, w)), np.full((h, w), 1.5)], -1).astype(dtype)
    out = flow_to_original(flow, (W, H))
    assert out.shape == (H, W, 2)
    np.testing.assert_allclose(out[..., 1], 1.5 * 2, rtol=1e-6)
    X = np.arange(W)
    src = (X + 0.5) / 4 - 0.5            # half-pixel centres
    inside = (src >= 0) & (src <= w - 1)
    np.testing.assert_allclose(out[0, inside, 0], 4 * 0.5 * src[inside], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(out[0, ~inside & (X < W / 2), 0], 0.0, atol=1e-6)  # edge clamp


def test_disparity_and_mask_to_original():
    np.testing.assert_allclose(disparity_to_original(np.full((4, 10), 2.0), (30, 8)), 6.0,
                               rtol=1e-6)
    assert mask_to_original(np.full((4, 4), 0.6), (8, 8)).all()
    assert not mask_to_original(np.full((4, 4), 0.4), (8, 8)).any()
    m = np.zeros((2, 4))
    m[:, 2:] = 1.0
    up = mask_to_original(m, (8, 2))
    np.testing.assert_array_equal(up[0], [0, 0, 0, 0, 1, 1, 1, 1])  # 0.25 at 3, 0.75 at 4
    assert mask_to_original(np.full((2, 4), 0.5), (8, 2)).all()      # >= 0.5 is moving


# --------------------------------------------------------------------------------------------
# OpenCV baselines


def test_fill_invalid_disparity_as_the_devkit():
    d = np.array([[0, 5, 0, 0, 3, 0], [0, 0, 0, 0, 0, 0], [2, 0, 0, 0, 0, 0]], np.float32)
    out = fill_invalid_disparity(d)
    np.testing.assert_array_equal(out[0], [5, 5, 3, 3, 3, 3])    # background (min) in gaps
    np.testing.assert_array_equal(out[2], [2] * 6)
    np.testing.assert_array_equal(out[1], np.minimum(out[0], out[2]))
    np.testing.assert_array_equal(fill_invalid_disparity(np.zeros((2, 3))), 0.0)


def test_opencv_predictor_recovers_a_shift():
    rng = np.random.default_rng(1)
    tex = cv2.GaussianBlur(rng.random((48, 140)).astype(np.float32), (0, 0), 1.5)
    tex = (tex - tex.min()) / (tex.max() - tex.min())
    crop = lambda s: torch.from_numpy(np.repeat(tex[:, s:s + 96, None], 3, 2)).permute(2, 0, 1)
    # L2(u) = L1(u + 3): flow -3; R1(u) = L1(u + 4), so L1(u) = R1(u - 4): disparity 4.
    batch = {"L1": crop(20)[None], "L2": crop(23)[None], "R1": crop(24)[None]}
    pred = OpenCVPredictor("dis_medium", "sgbm").predict(batch)[MAIN_ROW]
    flow, disp = pred.flow[0].numpy(), pred.disp[0, 0].numpy()
    assert flow.shape == (2, 48, 96) and disp.shape == (48, 96) and (disp > 0).all()
    c = (slice(10, 38), slice(30, 80))
    assert np.median(flow[0][c]) == pytest.approx(-3.0, abs=0.2)
    assert np.median(flow[1][c]) == pytest.approx(0.0, abs=0.2)
    assert np.median(disp[c]) == pytest.approx(4.0, abs=0.2)


def test_opencv_baseline_evaluates_end_to_end(kitti_dir):
    r = evaluate_kitti2015(make_predictor("dis_fast+bm"), kitti_dir, progress=False)
    z = evaluate_kitti2015(ZeroPredictor(), kitti_dir, progress=False)
    assert r["flow.epe_all"] < z["flow.epe_all"]
    assert 0.0 <= r["disp.d1_all"] <= 1.0 and r["time.per_frame_s"] > 0
    assert "mask.mean_iou" not in r


def test_make_and_load_predictor_errors(tmp_path):
    assert make_predictor("opencv").outputs == {MAIN_ROW: frozenset({"flow", "disp"})}
    with pytest.raises(ValueError, match="unknown method 'sift'"):
        make_predictor("sift")
    ckpt = tmp_path / "run.pt"
    ckpt.write_bytes(b"")
    with pytest.raises(ValueError, match=r"run.pt: an empty file \(0 bytes\)"):
        load_predictor(ckpt)
    with pytest.raises(FileNotFoundError, match="nothere"):
        load_predictor(tmp_path / "nothere")


# --------------------------------------------------------------------------------------------
# the networks' predictor


class _StubFlow(nn.Module):
    """F12 = (u0, 0) plus ``extra`` px on a patch; F21 = -(u0, 0). Frame order is read from the
    image mean (L1 = 0, L2 = 1 in the test batch)."""

    def __init__(self, u0: float, extra: float = 0.0) -> None:
        super().__init__()
        self.u0, self.extra = u0, extra

    def forward(self, a, b):
        sign = 1.0 if float(b.mean()) > float(a.mean()) else -1.0
        f = torch.zeros(a.shape[0], 2, *a.shape[-2:], dtype=a.dtype)
        f[:, 0] = sign * self.u0
        if sign > 0:
            f[:, 1, 8:16, 20:30] += self.extra
        return [f]


class _StubDisp(nn.Module):
    def __init__(self, d: float) -> None:
        super().__init__()
        self.d = d

    def forward(self, left, right):
        return [torch.full((left.shape[0], 2, *left.shape[-2:]), self.d)]


class _StubPose(nn.Module):
    def __init__(self, vec) -> None:
        super().__init__()
        self.vec = torch.tensor(vec, dtype=torch.float32)

    def forward(self, a, b):
        return self.vec.expand(a.shape[0], 6)


@pytest.mark.parametrize("extra", [0.0, 10.0])
def test_model_predictor_rows_from_stub_networks(extra):
    b, h, w = 2, 24, 48
    fx, baseline, d, tx = 30.0, 0.5, 6.0, -0.25
    K = torch.tensor([[fx, 0, w / 2], [0, fx, h / 2], [0, 0, 1.0]]).expand(b, 3, 3)
    batch = {"L1": torch.zeros(b, 3, h, w), "R1": torch.zeros(b, 3, h, w),
             "L2": torch.ones(b, 3, h, w), "R2": torch.ones(b, 3, h, w), "K": K,
             "baseline": torch.full((b,), baseline)}
    u_rig = fx * tx / (fx * baseline / d)            # fronto-parallel plane, pure x translation
    pred = ModelPredictor(_StubFlow(u_rig, extra), _StubDisp(d), _StubPose([tx, 0, 0, 0, 0, 0]),
                          align=True, size=None)
    rows = pred.predict(batch)
    assert set(rows) == {MAIN_ROW, "rigid_ego", "rigid_align"}
    assert set(pred.outputs) == set(rows)
    torch.testing.assert_close(rows["rigid_ego"].flow[:, 0], torch.full((b, h, w), u_rig))
    torch.testing.assert_close(rows["rigid_ego"].flow[:, 1], torch.zeros(b, h, w))
    vec = pose_mat_to_vec(rows["rigid_align"].T12.double())
    torch.testing.assert_close(vec, torch.tensor([[tx, 0, 0, 0, 0, 0]] * b, dtype=torch.float64),
                               atol=1e-4, rtol=0)
    mask = rows[MAIN_ROW].mask[:, 0]
    patch = torch.zeros(h, w, dtype=torch.bool)
    patch[8:16, 20:30] = True
    assert bool((mask[:, ~patch] == 0).all())
    assert bool((mask[:, patch] == (1.0 if extra else 0.0)).all())
    assert rows[MAIN_ROW].disp.shape == (b, 1, h, w)


def test_model_predictor_with_real_networks_end_to_end(kitti_dir):
    from udf_lib.models import MotionNet, PWCDisp, PWCFlow
    torch.manual_seed(0)
    pred = ModelPredictor(PWCFlow(), PWCDisp(), MotionNet(), align=True, size=(64, 32))
    r = evaluate_kitti2015(pred, kitti_dir, progress=False, batch_size=3)
    for key in KITTI_KEYS:
        assert math.isfinite(r[key]), key
        for row in ("rigid_ego", "rigid_align"):
            if key.startswith("flow."):
                assert math.isfinite(r[f"{row}.{key}"]), (row, key)
    assert 0.0 <= r["rigid_align.region.moving_fraction"] <= 1.0
    with pytest.raises(ValueError, match="align=True needs"):
        ModelPredictor(PWCFlow(), None, MotionNet(), align=True)


# --------------------------------------------------------------------------------------------
# odometry


def _snippet_positions(P, i, n=5):
    return np.stack([(np.linalg.inv(P[i]) @ P[i + j])[:3, 3] for j in range(n)])


def test_odometry_ground_truth_gives_zero_errors(odometry_dir):
    r = evaluate_odometry(GroundTruthPredictor(), odometry_dir, 7, progress=False)
    assert set(r) == {"odometry.ate_mean", "odometry.ate_std", "odometry.t_err",
                      "odometry.r_err"}
    for v in r.values():
        assert math.isfinite(v) and abs(v) < 1e-4


class _ForwardPredictor(ZeroPredictor):
    """Drives straight ahead 1 m per frame (T12 = translation (0, 0, -1)), any images."""

    def predict(self, batch):
        rows = super().predict(batch)
        T = torch.eye(4, dtype=torch.float64).repeat(batch["L1"].shape[0], 1, 1)
        T[:, 2, 3] = -1.0
        rows[MAIN_ROW].T12 = T
        return rows


def test_odometry_chains_two_frame_poses_and_scores_snippets(odometry_dir):
    """The chained prediction of a straight 1 m-per-frame drive is at (0, 0, j) in every
    snippet; ATE forgives its scale (4.9 m per frame in the GT) but not the GT's slow turn."""
    P = read_odometry_poses(odometry_dir / "poses" / "07.txt")
    p = np.stack([np.zeros(5), np.zeros(5), np.arange(5.0)], 1)
    expected = []
    for i in range(len(P) - 4):
        g = _snippet_positions(P, i)
        s = (g * p).sum() / (p * p).sum()
        expected.append(np.sqrt(((s * p - g) ** 2).sum()) / 5)
    r = evaluate_odometry(_ForwardPredictor(), odometry_dir, "07", progress=False)
    assert r["odometry.ate_mean"] == pytest.approx(np.mean(expected), rel=1e-6)
    assert r["odometry.ate_std"] == pytest.approx(np.std(expected), rel=1e-4, abs=1e-9)
    assert r["odometry.ate_mean"] > 1e-3
    # t_err / r_err: 4.9 m per frame, so the only 100 m segment is frames 9 -> 30 (44.1 ->
    # 147 m > 144.1 m); the prediction moved 21 m straight, the GT turned by 21 x 0.01 rad.
    gt = np.linalg.inv(P[9]) @ P[30]
    assert r["odometry.t_err"] == pytest.approx(
        np.linalg.norm(gt[:3, 3] - [0, 0, 21.0]) / 100 * 100, rel=1e-6)
    assert r["odometry.r_err"] == pytest.approx(0.21 / 100 * 100 * 180 / math.pi, rel=1e-6)


def test_odometry_ground_truth_file_gives_exactly_zero(odometry_dir):
    r = evaluate_odometry_file(odometry_dir, 7, odometry_dir / "poses" / "07.txt")
    assert all(v == pytest.approx(0.0, abs=1e-9) for v in r.values())


class _Refused(nn.Module):
    """A network that must not run."""

    def forward(self, *args):
        raise AssertionError("this network was run")


@pytest.mark.parametrize("align", [False, True])
def test_odometry_runs_only_what_the_poses_need_and_scores_the_same(odometry_dir, align):
    """Without alignment every pose is MotionNet's: predict_poses runs MotionNet alone (the
    other networks refuse to run) and odometry scores exactly what the full prediction's poses
    score, main and rigid_ego rows; with alignment the poses are those of predict()."""
    from udf_lib.evaluate.predictors import Predictor
    from udf_lib.models import MotionNet, PWCDisp, PWCFlow
    torch.manual_seed(0)
    nets = (PWCFlow("tutorial", width=0.25), PWCDisp("tutorial", width=0.25),
            MotionNet("tutorial"))
    full = ModelPredictor(*nets, align=align, size=(64, 32))
    batch = {k: torch.rand(1, 3, 32, 64) for k in ("L1", "R1", "L2", "R2")}
    batch.update(K=torch.tensor([[[40.0, 0, 32], [0, 40, 16], [0, 0, 1]]]),
                 baseline=torch.tensor([0.54]))
    want = {row: p.T12 for row, p in full.predict(batch).items() if p.T12 is not None}
    got = full.predict_poses(batch)
    assert set(got) == set(want) == ({"", "rigid_ego", "rigid_align"} if align
                                     else {"", "rigid_ego"})
    for row in want:
        torch.testing.assert_close(got[row], want[row], rtol=0, atol=0)
    if not align:
        lean = ModelPredictor(_Refused(), _Refused(), nets[2], size=(64, 32))
        assert set(lean.predict_poses(batch)) == {"", "rigid_ego"}
        with pytest.raises(AssertionError, match="was run"):
            lean.predict(batch)
    r = evaluate_odometry(full, odometry_dir, 7, progress=False)
    full.predict_poses = lambda b: Predictor.predict_poses(full, b)
    assert evaluate_odometry(full, odometry_dir, 7, progress=False) == r


def test_cli_odometry_predict_then_evaluate(odometry_dir, tmp_path, capsys):
    out = tmp_path / "pred"
    assert main(["predict", "--data", str(odometry_dir), "--layout", "odometry", "--sequence",
                 "07", "--method", "gt", "--out", str(out), "--no-progress"]) == 0
    assert len(read_odometry_poses(out / "07.txt")) == 32
    js = tmp_path / "odo.json"
    capsys.readouterr()
    assert main(["evaluate", "--data", str(odometry_dir), "--layout", "odometry",
                 "--sequence", "07", "--predictions", str(out / "07.txt"), "--json",
                 str(js)]) == 0
    printed = capsys.readouterr().out
    assert "| Method | Sequence 07 |" in printed and "Seq 07 t_err (%)" in printed
    r = json.loads(js.read_text())
    assert all(abs(r[k]) < 1e-4 for k in ("odometry.ate_mean", "odometry.t_err",
                                           "odometry.r_err"))
    short = tmp_path / "short.txt"
    write_odometry_poses(short, read_odometry_poses(out / "07.txt")[:30])
    with pytest.raises(ValueError, match=r"short\.txt: 30 poses, but the ground truth"):
        evaluate_odometry_file(odometry_dir, 7, short)


# --------------------------------------------------------------------------------------------
# tables and JSON


def test_tables_have_the_papers_columns_and_reference_rows():
    ours = rows_from_results({"flow.epe_all": 1.0, "flow.fl_all": 0.25, "disp.d1_all": 0.05,
                              "depth.abs_rel": 0.1, "mask.mean_iou": 0.5,
                              "rigid_align.flow.epe_static": 2.0}, "mine")
    assert set(ours) == {"mine", "mine (Ego+align)"}
    t1 = format_table1(ours)
    assert "| Method | Noc | Occ | All (2012) | Move | Static | All (2015) | Fl-all |" in t1
    assert "| mine | -- | -- | 1.00 | -- | -- | 1.00 | 25.00% |" in t1
    assert "| Ours (Full) (paper, KITTI) | 1.04 | 5.18 | 1.64 | 5.30 | 5.39 | 5.58 | 18.00% |" in t1
    t2 = format_table2(ours)
    assert ("| Method | Abs Rel | Sq Rel | RMSE | RMSE log | D1-all | δ < 1.25 | δ < 1.25² | "
            "δ < 1.25³ |") in t2
    assert "| Ours (Full) (paper, KITTI) | 0.049 | 0.515 | 3.404 | 0.121 | 5.94% |" in t2
    seq = {"mine": {"09": {"odometry.ate_mean": 0.02, "odometry.ate_std": 0.01,
                           "odometry.t_err": 7.0, "odometry.r_err": 3.0}}}
    t3 = format_table3(seq)
    assert "| Method | Sequence 09 | Sequence 10 |" in t3
    assert "| mine | 0.020 ± 0.010 | -- |" in t3
    assert "| Ours (Full) (paper, KITTI) | 0.012 ± 0.006 | 0.013 ± 0.008 |" in t3
    t4 = format_table4(seq)
    assert ("| Method | Seq 09 t_err (%) | Seq 09 r_err (°/100 m) | Seq 10 t_err (%) | "
            "Seq 10 r_err (°/100 m) |") in t4
    assert "| Ours (Full) (paper, KITTI) | 5.21 | 1.80 | 5.20 | 2.18 |" in t4
    t5 = format_table5(ours)
    assert "| Method | Pixel Acc. | Mean Acc. | Mean IoU | f.w. IoU |" in t5
    assert "| Ours (Full) (paper, KITTI) | 0.90 | 0.82 | 0.56 | 0.88 |" in t5


def test_write_json_is_valid_json_and_atomic(tmp_path):
    path = tmp_path / "r.json"
    write_json(path, {"flow.epe_move": math.nan, "flow.epe_all": 1.5})
    assert json.loads(path.read_text()) == {"flow.epe_all": 1.5, "flow.epe_move": None}
    assert os.listdir(tmp_path) == ["r.json"]


def test_model_predictor_predicts_without_autograd():
    """predict() runs under no_grad: its tensors convert to numpy directly (notebooks do)."""
    from udf_lib.models import MotionNet, PWCDisp, PWCFlow
    torch.manual_seed(0)
    p = ModelPredictor(PWCFlow("tutorial", width=0.25), PWCDisp("tutorial", width=0.25),
                       MotionNet("tutorial", width=0.25), align=True, size=(64, 32))
    batch = {"L1": torch.rand(1, 3, 32, 64), "R1": torch.rand(1, 3, 32, 64),
             "L2": torch.rand(1, 3, 32, 64), "R2": torch.rand(1, 3, 32, 64),
             "K": torch.tensor([[[40.0, 0, 32], [0, 40.0, 16], [0, 0, 1]]]),
             "baseline": torch.tensor([0.54])}
    rows = p.predict(batch)
    for pred in rows.values():
        for t in (pred.flow, pred.disp, pred.T12, pred.mask):
            assert t is None or not t.requires_grad


def test_evaluate_package_imports_one_way():
    """Each module of udf_lib.evaluate imports only from the modules above it (predictors ->
    resize -> scoring -> diagnostics -> reconstruction -> files -> tables), and every public
    name is importable from the package."""
    import ast
    import importlib
    from pathlib import Path

    import udf_lib.evaluate as package
    order = ["predictors", "resize", "scoring", "diagnostics", "reconstruction", "files", "tables"]
    folder = Path(package.__file__).parent
    assert sorted(p.stem for p in folder.glob("*.py")) == sorted(order + ["__init__"])
    for i, name in enumerate(order):
        tree = ast.parse((folder / f"{name}.py").read_text())
        siblings = {n.module for n in ast.walk(tree)
                    if isinstance(n, ast.ImportFrom) and n.level == 1}
        assert siblings <= set(order[:i]), (name, siblings)
        module = importlib.import_module(f"udf_lib.evaluate.{name}")
        for public in module.__all__:
            assert getattr(package, public) is getattr(module, public), public


# --------------------------------------------------------------------------------------------
# KITTI 2012 layout


@pytest.fixture(scope="module")
def kitti2012_dir(tmp_path_factory):
    """The pairs of ``kitti_dir`` (same seed, count, size) in the kitti2012 layout."""
    out = tmp_path_factory.mktemp("k12") / "data"
    assert main(["render", "kitti2012", str(out), "--size", f"{SIZE[0]}x{SIZE[1]}",
                 "--count", "3", "--no-progress"]) == 0
    return out


def test_kitti2012_render_has_the_official_folders(kitti2012_dir):
    names = sorted(p.name for p in kitti2012_dir.iterdir())
    assert names == [MARKER, "calib", "colored_0", "colored_1", "disp_noc", "disp_occ", "flow_noc",
                     "flow_occ"]
    calib = (kitti2012_dir / "calib" / "000000.txt").read_text().split("\n")
    assert [line.split(":")[0] for line in calib if line] == ["P0", "P1", "P2", "P3"]


def test_kitti2012_agrees_with_kitti2015_on_the_same_pairs(kitti_dir, kitti2012_dir):
    """Every metric both layouts have is the same on the same rendered pairs (flow, disparity,
    depth through the calibration, the rigid rows through K and the baseline); KITTI 2012
    lacks exactly the move/static and mask keys."""
    from udf_lib.evaluate import evaluate_kitti2012
    from udf_lib.models import MotionNet, PWCDisp, PWCFlow
    torch.manual_seed(0)
    nets = (PWCFlow(), PWCDisp(), MotionNet())
    for predictor in (ModelPredictor(*nets, align=True, size=(64, 32)),
                      OpenCVPredictor("dis_fast", "bm"), GroundTruthPredictor()):
        r15 = evaluate_kitti2015(predictor, kitti_dir, progress=False)
        r12 = evaluate_kitti2012(predictor, kitti2012_dir, progress=False)
        r15.pop("time.per_frame_s"), r12.pop("time.per_frame_s")
        assert set(r12) <= set(r15)
        only15 = {k.split(".", 1)[1] if k.startswith("rigid") else k for k in set(r15) - set(r12)}
        assert all(k.startswith("mask.") or k.startswith("region.") or "_move" in k
                   or "_static" in k for k in only15), only15
        for k in r12:
            assert r12[k] == pytest.approx(r15[k], rel=1e-9, abs=1e-12, nan_ok=True), k
        assert "flow.epe_noc" in r12 and "depth.rmse" in r12


def test_cli_evaluate_kitti2012_fills_the_2012_columns(kitti2012_dir, tmp_path, capsys):
    out = tmp_path / "pred"
    assert main(["predict", "--data", str(kitti2012_dir), "--layout", "kitti2012",
                 "--method", "gt", "--out", str(out), "--no-progress"]) == 0
    capsys.readouterr()
    assert main(["evaluate", "--data", str(kitti2012_dir), "--layout", "kitti2012",
                 "--predictions", str(out), "--no-progress"]) == 0
    text = capsys.readouterr().out
    row = next(line for line in text.splitlines() if line.startswith(f"| predictions {out} |"))
    # Noc, Occ, All (KITTI 2012) are 0; Move, Static, All (KITTI 2015) and Fl-all are empty.
    assert row.split("|")[2:9] == [" 0.00 ", " 0.00 ", " 0.00 ", " -- ", " -- ", " -- ", " -- "]
    assert "Table 5" not in text


def test_table1_takes_the_2012_columns_from_kitti2012_results():
    k15 = rows_from_results({"flow.epe_all": 5.0, "flow.epe_noc": 4.0, "flow.epe_occ": 9.0,
                             "flow.epe_move": 6.0, "flow.epe_static": 4.5,
                             "flow.fl_all": 0.2}, "mine")
    k12 = rows_from_results({"flow.epe_all": 2.0, "flow.epe_noc": 1.5, "flow.epe_occ": 7.0},
                            "mine")
    t1 = format_table1(k15, kitti2012=k12)
    assert "| mine | 1.50 | 7.00 | 2.00 | 6.00 | 4.50 | 5.00 | 20.00% |" in t1
    assert "| mine | 4.00 | 9.00 | 5.00 | 6.00 | 4.50 | 5.00 | 20.00% |" in format_table1(k15)
    assert "| mine | 1.50 | 7.00 | 2.00 | -- | -- | -- | -- |" in format_table1({}, kitti2012=k12)


def test_cli_evaluate_fills_table1_from_both_layouts(kitti_dir, kitti2012_dir, tmp_path, capsys):
    out = tmp_path / "r.json"
    assert main(["evaluate", "--data", str(kitti_dir), "--kitti2012", str(kitti2012_dir),
                 "--method", "zero", "--json", str(out), "--no-progress"]) == 0
    row = next(line for line in capsys.readouterr().out.splitlines()
               if line.startswith("| zero |"))
    r = json.loads(out.read_text())
    cells = [c.strip() for c in row.split("|")[2:9]]
    assert cells[:3] == [f"{r[f'kitti2012.flow.{k}']:.2f}" for k in ("epe_noc", "epe_occ",
                                                                     "epe_all")]
    assert cells[3:6] == [f"{r[f'flow.{k}']:.2f}" for k in ("epe_move", "epe_static", "epe_all")]
    assert main(["evaluate", "--data", str(kitti2012_dir), "--layout", "kitti2012",
                 "--kitti2012", str(kitti2012_dir), "--no-progress"]) == 2
