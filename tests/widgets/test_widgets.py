"""Helpers of the course notebooks: udf_lib.widgets."""
from __future__ import annotations

import json
from pathlib import Path

import matplotlib
import numpy as np
import pytest
import torch

from udf_lib.data import samples as data_samples
from udf_lib.motion_mask import motion_mask
from udf_lib.data.synthetic import make_world, render_sample
from udf_lib.evaluate import ModelPredictor
from udf_lib.losses import LossConfig, stage3_loss
from udf_lib.models import MotionNet, PWCDisp, PWCFlow
from udf_lib.variational import refine_disparity, refine_flow
from udf_lib.widgets import (
    ExplorerCache,
    ExplorerNoise,
    ExplorerSettings,
    align,
    explore,
    explorer_figure,
    explorer_widget,
    find_shipped_checkpoint,
    find_data_samples,
    format_terms,
    load_pair,
    mask_iou,
    network_inputs,
    noisy_ground_truth_inputs,
    sample_tensors,
    second_frame_truth,
)

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (after choosing the headless backend)

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def sample():
    return render_sample(make_world(0), 3, (64, 32))


def test_find_data_samples_from_notebooks_dir_and_root():
    expected = (ROOT / "data_samples").resolve()
    assert find_data_samples(start=ROOT / "notebooks").resolve() == expected
    assert find_data_samples(start=ROOT).resolve() == expected


def test_find_data_samples_falls_back_to_package(tmp_path):
    # tmp_path holds no data_samples/: the package location is the fallback.
    assert find_data_samples(start=tmp_path).resolve() == (ROOT / "data_samples").resolve()


def test_find_data_samples_renders_only_the_parts_asked_for(tmp_path, capsys, monkeypatch):
    """A fresh clone: the shipped part and the manifest. Asking for nothing renders nothing; a
    part that is missing is announced (what, about how long) before anything renders."""
    rendered = []

    def render_part(part, out, **kw):   # instead of minutes of rendering: note what was asked
        print(f"rendering {part}")
        rendered.append(part)

    monkeypatch.setattr(data_samples, "render_part", render_part)
    root = tmp_path / "data_samples"
    (root / "kitti2015").mkdir(parents=True)
    (root / "checkpoints").mkdir()
    (root / "manifest.json").write_text(json.dumps({"raw": {"a.txt": {"numbers": [1, 1, 1]}}}))
    assert find_data_samples(start=tmp_path) == root
    assert sorted(p.name for p in root.iterdir()) == ["checkpoints", "kitti2015", "manifest.json"]
    assert capsys.readouterr().out == ""
    with pytest.raises(ValueError, match="unknown part 'drives'"):
        find_data_samples("drives", start=tmp_path)
    assert rendered == []
    with pytest.raises(ValueError, match="data_samples/raw: 1 files missing"):
        find_data_samples("raw", start=tmp_path)          # nothing rendered: verification fails
    said = capsys.readouterr().out.splitlines()
    assert rendered == ["raw"] and said[1] == "rendering raw"
    assert said[0].startswith("udf: rendering data_samples/raw on first use: the 8 training")
    assert " min on " in said[0] and not (root / "raw").exists()


def test_find_data_samples_prefers_nearer_folder(tmp_path):
    for part in ("raw", "kitti2015", "odometry"):
        (tmp_path / "data_samples" / part).mkdir(parents=True)
    assert find_data_samples(start=tmp_path / "data_samples" / "raw") == tmp_path / "data_samples"


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_sample_tensors_layouts(sample, dtype):
    t = sample_tensors(sample, dtype)
    h, w = sample.depth1.shape
    assert t["L1"].shape == (1, 3, h, w) and t["flow"].shape == (1, 2, h, w)
    assert t["depth1"].shape == (1, 1, h, w) and t["K"].shape == (1, 3, 3)
    assert all(v.dtype == dtype for v in t.values())
    # Channel order: flow channel 0 is u, images are RGB as rendered.
    assert torch.equal(t["flow"][0, 0], torch.from_numpy(sample.flow[..., 0]).to(dtype))
    assert torch.equal(t["R2"][0, 2], torch.from_numpy(sample.right2[..., 2]).to(dtype))
    assert torch.equal(t["moving"][0, 0].bool(), torch.from_numpy(sample.obj_map > 0))
    assert float(t["baseline"]) == pytest.approx(sample.baseline)
    assert torch.allclose(t["T12"][0].double(), torch.from_numpy(sample.T12), atol=1e-6)


def test_sample_tensors_rejects_bad_input(sample):
    with pytest.raises(TypeError, match="Sample"):
        sample_tensors({"left1": 1})
    with pytest.raises(ValueError, match="floating"):
        sample_tensors(sample, torch.int64)


def test_mask_iou():
    a = np.zeros((4, 4), bool)
    b = np.zeros((4, 4), bool)
    assert mask_iou(a, b) == 1.0
    a[0, :2] = True
    b[0, 1:3] = True
    assert mask_iou(a, b) == pytest.approx(1 / 3)
    assert mask_iou(torch.from_numpy(a).float(), torch.from_numpy(a)) == 1.0
    with pytest.raises(ValueError, match="shape"):
        mask_iou(a, b[:2])


# ------------------------------------------------------------------------------------------
# the explorer (notebook 13)


pytestmark = pytest.mark.usefixtures("one_thread")


NO_NOISE = ExplorerNoise(flow_sigma=0.0, depth_sigma=0.0, pose_offset=(0.0,) * 6)
OFFSET = (0.03, 0.0, 0.10, 0.0, 0.01, 0.0)


def _item(s):
    """A rendered sample in the layout of ``load_pair`` (what Kitti2015Eval reads)."""
    t = sample_tensors(s)
    return {"L1": t["L1"], "R1": t["R1"], "L2": t["L2"], "R2": t["R2"], "K": t["K"],
            "baseline": t["baseline"], "flow_occ": s.flow.astype(np.float32),
            "flow_occ_valid": s.flow_occ_valid, "flow_noc_valid": s.flow_noc_valid,
            "depth": s.depth1, "T12": s.T12, "obj_map": s.obj_map, "frame_id": "test"}


@pytest.fixture(scope="module")
def world_sample():
    # 160 x 64 (divisible by 8 for the 4 loss scales), a frame with a moving car near: an
    # oncoming car whose flow differs from the rigid flow by more than 6 px on 436 pixels
    return render_sample(make_world(0), 62, (160, 64))


@pytest.fixture(scope="module")
def exact_inputs(world_sample):
    """Ground truth with no noise but a pose offset: the alignment must undo the offset."""
    noise = ExplorerNoise(flow_sigma=0.0, depth_sigma=0.0, pose_offset=OFFSET)
    return noisy_ground_truth_inputs(_item(world_sample), world_sample.depth2,
                                     world_sample.disp1_right, noise)


class _Cache:
    """The two methods of ExplorerCache that the widget uses."""

    def __init__(self, inputs):
        self.inputs, self.calls = inputs, 0

    def __len__(self):
        return 1

    def get(self, index):
        self.calls += 1
        return self.inputs


def test_settings_defaults_are_the_papers():
    s = ExplorerSettings()
    assert (s.delta, s.fraction) == (3.0, 0.25)
    c = s.loss_config()
    assert (c.lambda_sm, c.lambda_st, c.lambda_rig, c.lambda_con, c.alpha, c.beta, c.delta) == \
        (10.0, 1.0, 10.0, 0.01, 0.85, 10.0, 3.0)
    assert ExplorerSettings(alpha=0.5, delta=2.0).loss_config() == LossConfig(alpha=0.5, delta=2.0)
    for bad in ({"fraction": 0.0}, {"fraction": 1.5}, {"alpha": 1.2}, {"lambda_sm": -1.0}):
        with pytest.raises(ValueError):
            ExplorerSettings(**bad)
    with pytest.raises(ValueError, match="pose_offset"):
        ExplorerNoise(pose_offset=(0.0, 0.0))
    with pytest.raises(ValueError, match="cell"):
        ExplorerNoise(cell=0)


def test_no_noise_inputs_are_the_ground_truth(world_sample):
    inp = noisy_ground_truth_inputs(_item(world_sample), world_sample.depth2,
                                    world_sample.disp1_right, NO_NOISE)
    flow = inp.figure.flow12[0][0].permute(1, 2, 0).numpy()
    assert np.array_equal(flow, world_sample.flow.astype(np.float32))
    assert np.allclose(inp.figure.depth1[0][0, 0].numpy(), world_sample.depth1, rtol=1e-5)
    assert np.allclose(inp.figure.disp1[0][0, 1].numpy(), world_sample.disp1_right, rtol=1e-6)
    assert torch.allclose(inp.figure.T12[0].double(), torch.from_numpy(world_sample.T12),
                          atol=1e-6)
    # Coarser scales: average-pooled, flows and disparities in pixels of their scale.
    f12 = inp.figure.flow12
    assert [tuple(f.shape[-2:]) for f in f12] == [(64, 160), (32, 80), (16, 40), (8, 20)]
    assert torch.allclose(f12[1], 0.5 * torch.nn.functional.avg_pool2d(f12[0], 2))
    assert torch.allclose(inp.figure.K[2][0, 0, 0], inp.figure.K[0][0, 0, 0] / 4)
    with pytest.raises(ValueError, match="depth2"):
        noisy_ground_truth_inputs(_item(world_sample), world_sample.depth2[:8],
                                  world_sample.disp1_right)


def test_noise_has_the_requested_size(world_sample):
    inp = noisy_ground_truth_inputs(_item(world_sample), world_sample.depth2,
                                    world_sample.disp1_right,
                                    ExplorerNoise(flow_sigma=0.7, depth_sigma=0.02, seed=3))
    err = inp.figure.flow12[0][0].permute(1, 2, 0).numpy() - world_sample.flow
    assert err.std() == pytest.approx(0.7, rel=1e-3)
    log_ratio = np.log(inp.figure.depth1[0][0, 0].numpy() / world_sample.depth1)
    assert log_ratio.std() == pytest.approx(0.02, rel=0.02)
    t_err = (inp.figure.T12[0, :3, 3] - inp.gt_T12[0, :3, 3]).norm()
    assert float(t_err) > 0.05     # the default offset moves the pose by about 10 cm


def test_alignment_recovers_the_perturbed_pose(exact_inputs):
    al = align(exact_inputs, 0.25)
    t0, r0 = al.pose_errors["initial"]
    t1, r1 = al.pose_errors["refined"]
    assert t0 == pytest.approx(float(np.hypot(0.03, 0.10)), rel=0.05) and r0 > 0.5
    assert t1 < 0.01 and r1 < 0.05
    assert al.moving_in_region < 0.02
    m = al.flow_metrics
    assert m["rigid_refined"]["epe_static"] < 0.1 < m["rigid"]["epe_static"]
    assert m["optical"]["epe_all"] == 0.0       # F_opt is the ground truth here
    # EPE maps: NaN exactly where the ground truth is invalid.
    assert np.array_equal(np.isnan(al.epe["rigid"]), ~exact_inputs.gt_valid_occ)
    # All points in R (cars and far points included): a worse pose.
    assert align(exact_inputs, 1.0).pose_errors["refined"][0] > t1


def test_explore_matches_stage3_loss_and_motion_mask(exact_inputs):
    s = ExplorerSettings(delta=2.0, alpha=0.6, beta=5.0, lambda_con=0.1)
    r = explore(exact_inputs, s)
    al = r.alignment
    # Independent calls of the library: stage3_loss with the refined pose, motion_mask.
    f = exact_inputs.figure
    total, terms = stage3_loss(exact_inputs.left1, exact_inputs.right1, exact_inputs.left2,
                               f.flow12, f.disp1, f.depth1, f.K, f.T12, al.T12_refined,
                               f.visible1, s.loss_config())
    assert r.total == pytest.approx(float(total), rel=1e-5)
    assert r.terms["rig"] == pytest.approx(float(terms["rig"]), rel=1e-6)
    assert sum(r.weighted.values()) == pytest.approx(r.total)
    assert r.weighted["con"] == pytest.approx(0.1 * r.terms["con"])
    diff = (al.flows["optical"] - al.flows["rigid_refined"]).norm(dim=1)[0].numpy()
    expected = (diff > 2.0) & (exact_inputs.figure.visible1[0][0, 0].numpy() >= 0.5)
    assert np.array_equal(r.motion[0, 0].numpy().astype(bool), expected)
    assert torch.equal(r.motion, motion_mask(al.flows["optical"], al.flows["rigid_refined"],
                                             exact_inputs.figure.visible1[0], 2.0))
    assert r.mask_scores["mean_iou"] > 0.5        # M1 finds the moving car
    # A larger delta marks fewer pixels; the loss weights change the total only.
    assert explore(exact_inputs, ExplorerSettings(delta=6.0), al).motion.sum() < r.motion.sum()
    heavier = explore(exact_inputs, ExplorerSettings(delta=2.0, alpha=0.6, beta=5.0,
                                                     lambda_con=1.0), al)
    assert heavier.terms == r.terms and heavier.total > r.total
    with pytest.raises(ValueError, match="fraction"):
        explore(exact_inputs, ExplorerSettings(fraction=0.5), al)
    assert format_terms(r).startswith(f"stage-3 loss {r.total:.4f} = 1 x opt_ph")


def test_figure_has_every_panel(exact_inputs):
    fig = explorer_figure(exact_inputs, explore(exact_inputs))
    try:
        mosaic, bars = fig.axes
        titles = " ".join(t.get_text() for t in mosaic.texts) + bars.get_title()
        for word in ("M1", "region R", "F_rig'", "EPE F_opt", "EPE F_rig (initial", "stage-3"):
            assert word in titles
        image = mosaic.images[0].get_array()
        assert image.shape == (2 * (64 + 34), 3 * 160 + 2 * 8, 3)    # six 160 x 64 panels
        assert [b.get_width() for b in bars.patches] == pytest.approx(
            [float(v) for v in explore(exact_inputs).weighted.values()])
    finally:
        plt.close(fig)


def test_widget_wires_sliders_to_explore(exact_inputs):
    cache = _Cache(exact_inputs)
    ui = explorer_widget(cache, index=0)
    sliders = {c.description: c for c in ui.children[:-1]}
    assert set(sliders) == {"pair", "δ (px)", "region fraction", "λ_sm", "λ_st", "λ_rig",
                            "λ_con", "α (SSIM)", "β (edges)"}
    assert all(not c.continuous_update for c in sliders.values())
    first = ui.result
    assert first.settings == ExplorerSettings()
    sliders["δ (px)"].value = 6.0
    assert ui.result.settings.delta == 6.0
    assert ui.result.motion.sum() < first.motion.sum()
    assert ui.result.alignment is first.alignment          # memoised per (pair, fraction)
    terms_before = ui.result.terms
    sliders["λ_con"].value = 1.0
    assert ui.result.settings.lambda_con == pytest.approx(1.0)
    assert ui.result.terms == terms_before and ui.result.total > first.total
    sliders["region fraction"].value = 0.5
    assert ui.result.alignment.fraction == 0.5 and ui.result.alignment is not first.alignment
    with pytest.raises(IndexError):
        explorer_widget(cache, index=1)
    plt.close("all")


def test_network_inputs_from_a_model_predictor(world_sample):
    torch.manual_seed(0)
    predictor = ModelPredictor(PWCFlow(), PWCDisp(), MotionNet(), align=True)
    inp = network_inputs(predictor, _item(world_sample), "untrained networks")
    f = inp.figure
    assert [tuple(d.shape) for d in f.disp1][:2] == [(1, 2, 64, 160), (1, 2, 32, 80)]
    assert f.depth2.shape == (1, 1, 64, 160) and f.T12.shape == (1, 4, 4)
    assert all(float(v.min()) >= 0 and float(v.max()) <= 1 for v in f.visible1)
    r = explore(inp)
    assert np.isfinite(r.total) and r.alignment.region.sum() > 0
    with pytest.raises(ValueError, match="flow, disparity and pose"):
        network_inputs(ModelPredictor(PWCFlow()), _item(world_sample), "flow only")


def test_network_inputs_refined_where_the_predictor_is_variational(world_sample):
    """``ExplorerCache(variational=True)``'s predictor: the finest flows and left disparity are
    the refined ones of the plain networks' outputs; the right disparity and coarser scales are
    the networks' own."""
    torch.manual_seed(0)
    nets = (PWCFlow(), PWCDisp(), MotionNet())
    plain = network_inputs(ModelPredictor(*nets, align=True), _item(world_sample), "plain").figure
    refined = network_inputs(ModelPredictor(*nets, align=True, variational=True),
                             _item(world_sample), "refined").figure
    item = _item(world_sample)
    assert torch.allclose(refined.flow12[0], refine_flow(item["L1"], item["L2"],
                                                         plain.flow12[0]))
    assert torch.allclose(refined.disp1[0][:, :1], refine_disparity(item["L1"], item["R1"],
                                                                    plain.disp1[0][:, :1]))
    assert torch.equal(refined.disp1[0][:, 1:], plain.disp1[0][:, 1:])
    assert torch.equal(refined.flow12[1], plain.flow12[1])
    assert np.isfinite(explore(network_inputs(ModelPredictor(*nets, align=True, variational=True),
                                              item, "refined")).total)


def test_find_shipped_checkpoint_prefers_stage3(tmp_path):
    assert find_shipped_checkpoint(tmp_path) is None
    (tmp_path / "checkpoints").mkdir()
    (tmp_path / "checkpoints" / "stage2.pt").write_bytes(b"")
    assert find_shipped_checkpoint(tmp_path).name == "stage2.pt"
    (tmp_path / "checkpoints" / "stage3.pt").write_bytes(b"")
    assert find_shipped_checkpoint(tmp_path).name == "stage3.pt"


def test_cache_falls_back_to_shipped_ground_truth(tmp_path, capsys):
    # A data_samples folder without checkpoints: the shipped kitti2015 pairs, ground truth.
    (tmp_path / "kitti2015").symlink_to(ROOT / "data_samples" / "kitti2015")
    cache = ExplorerCache(tmp_path)
    assert "FALLBACK" in capsys.readouterr().out and cache.predictor is None
    assert len(cache) == 20
    inp = cache.get(3)
    assert cache.get(3) is inp                                 # computed once
    assert inp.frame_id == "000003" and inp.figure.flow12[0].shape == (1, 2, 128, 416)
    # The re-rendered second frame belongs to this pair: the static scene's points agree.
    r = explore(inp)
    assert r.alignment.pose_errors["refined"][0] < r.alignment.pose_errors["initial"][0]
    assert r.alignment.flow_metrics["rigid_refined"]["epe_static"] < 1.0
    with pytest.raises(FileNotFoundError):
        ExplorerCache(tmp_path, checkpoint=tmp_path / "missing.pt")
    with pytest.raises(IndexError):
        load_pair(tmp_path / "kitti2015", 20)


def test_second_frame_truth_detects_other_data(tmp_path):
    root = tmp_path / "kitti2015"
    root.mkdir()
    src = ROOT / "data_samples" / "kitti2015"
    for part in src.iterdir():
        (root / part.name).symlink_to(part)
    with pytest.raises(ValueError, match="seed 5"):
        second_frame_truth(root, 0, seed=5)


def test_cache_uses_a_shipped_checkpoint(tmp_path, capsys):
    # A stage-3 checkpoint of untrained tutorial networks in data_samples/checkpoints/: the
    # explorer loads it through udf_lib.evaluate.load_predictor and runs the networks.
    from udf_lib.train import CHECKPOINT_FORMAT, build_networks, save_checkpoint
    from udf_lib.train_config import TrainConfig, config_to_dict

    config = TrainConfig.preset("tutorial")
    nets = build_networks(config, seed=0)
    (tmp_path / "kitti2015").symlink_to(ROOT / "data_samples" / "kitti2015")
    (tmp_path / "checkpoints").mkdir()
    save_checkpoint(tmp_path / "checkpoints" / "stage3.pt", {
        "format": CHECKPOINT_FORMAT, "stage": 3, "trained": ["disp", "flow", "pose"],
        "models": {n: getattr(nets, n).state_dict() for n in ("flow", "disp", "pose")},
        "config": config_to_dict(config)})
    cache = ExplorerCache(tmp_path)
    out = capsys.readouterr().out
    assert "stage3.pt" in out and "FALLBACK" not in out and cache.predictor is not None
    inp = cache.get(3)
    assert inp.source.endswith("stage3.pt") and inp.figure.flow12[0].shape == (1, 2, 128, 416)
    with torch.no_grad():
        expected = nets.flow.eval()(inp.left1[0], inp.left2[0])[0]
    assert torch.allclose(inp.figure.flow12[0], expected, atol=1e-5)
    assert np.isfinite(explore(inp).total)
