"""The experiment configs in ``experiments/*.json`` are what ``experiments/make_configs.py``
writes (a stale JSON would silently train something else than RESULTS.md describes), and each
ablation changes exactly its one lever against the recipe."""
from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from udf_lib.config_paths import leaves
from udf_lib.train_config import config_to_dict, load_config

ROOT = Path(__file__).resolve().parents[2]


def _make_configs():
    spec = importlib.util.spec_from_file_location("make_configs",
                                                  ROOT / "experiments" / "make_configs.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.configs()


CONFIGS = _make_configs()


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_json_is_what_make_configs_writes(name):
    path = ROOT / "experiments" / f"{name}.json"
    assert json.loads(path.read_text()) == json.loads(json.dumps(config_to_dict(CONFIGS[name])))
    assert load_config(str(path)) == CONFIGS[name]


def test_every_json_is_written_by_make_configs():
    assert {p.stem for p in (ROOT / "experiments").glob("*.json")} == set(CONFIGS)


def changed(a, b) -> set[str]:
    """The dotted paths (:func:`udf_lib.config_paths.leaves`) where configs ``a`` and ``b``
    differ."""
    la, lb = dict(leaves(a)), dict(leaves(b))
    return {path for path in la if la[path] != lb[path]}


def groups(paths) -> set[str]:
    """``paths`` cut to their first two keys (``schedule.stage1.lr`` -> ``schedule.stage1``)."""
    return {".".join(path.split(".")[:2]) for path in paths}


def test_levers_change_one_thing():
    full = CONFIGS["full_cpu"]
    assert full.options.rigid_depth_gate and full.options.lambda_move == 0
    assert full.alignment.iterations == 1 and not full.options.stage3_flow_backward
    assert full.options.census_weight == 0 and full.options.stereo_census_weight == 0
    levers = {"ungated": {"options.rigid_depth_gate": False},
              "moving": {"options.lambda_move": 1.0},
              "align_iter": {"alignment.iterations": 3},
              "flow_backward": {"options.stage3_flow_backward": True},
              "census": {"options.census_weight": 1.0, "options.stereo_census_weight": 1.0}}
    for name, lever in levers.items():
        assert changed(full, CONFIGS[name]) == {"name", *lever}, name
        assert all(dict(leaves(CONFIGS[name]))[k] == v for k, v in lever.items()), name
        assert CONFIGS[name].name == name
    assert CONFIGS["stereo_only"].loss.lambda_rig == 0 and full.loss.lambda_rig > 0
    assert CONFIGS["pwc_longer"].stage(1) == full.stage(3)
    assert groups(changed(full, CONFIGS["pwc_longer"])) == {"name", "schedule.stage1"}


def _claims_module():
    spec = importlib.util.spec_from_file_location("claims", ROOT / "experiments" / "claims.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _kitti(epe=5.0, fl=0.3, d1=0.3, abs_rel=0.3, iou=0.5, rigid_static=4.0, rigid_occ=20.0,
           ego_static=4.5):
    return {"flow.epe_all": epe, "flow.fl_all": fl, "flow.epe_static": 4.0, "flow.epe_occ": 20.0,
            "disp.d1_all": d1, "depth.abs_rel": abs_rel, "mask.mean_iou": iou,
            "rigid_align.flow.epe_static": rigid_static, "rigid_align.flow.epe_occ": rigid_occ,
            "rigid_ego.flow.epe_static": ego_static, "rigid_align.region.moving_fraction": 0.1}


def _write(folder, name, data):
    (folder / f"{name}.json").write_text(json.dumps(data))


def test_claims_hold_and_fail_with_their_numbers(tmp_path):
    claims = _claims_module()
    _write(tmp_path, "kitti_zero", _kitti(iou=0.47))
    _write(tmp_path, "kitti_stage1", _kitti(epe=5.0, fl=0.30))
    _write(tmp_path, "kitti_stereo_only", _kitti(d1=0.20, abs_rel=0.25))
    _write(tmp_path, "kitti_stage2", _kitti(d1=0.18, abs_rel=0.22, rigid_static=3.0,
                                             rigid_occ=10.0, iou=0.49))
    _write(tmp_path, "kitti_stage3", _kitti(epe=4.0, fl=0.25, d1=0.19, abs_rel=0.20,
                                             rigid_static=2.0, rigid_occ=30.0, iou=0.53))
    odo = {f"{row}.odometry.{k}": v for row, scale in (("rigid_ego", 2.0), ("rigid_align", 1.0))
           for k, v in (("ate_mean", 0.02 * scale), ("t_err", 5.0 * scale),
                        ("r_err", 2.0 * scale))}
    for seq in ("09", "10"):
        for model in ("stage2", "stage3"):
            _write(tmp_path, f"odometry_{seq}_{model}", odo)
    _write(tmp_path, "region_r_stage3", {"predicted flow": 0.02, "ground-truth flow": 0.01,
                                         "moving share of the image": 0.08})
    got = {(c["claim"], c["text"]): c["holds"] for c in claims.check(tmp_path)}
    by_claim = {}
    for (n, text), holds in got.items():
        by_claim.setdefault(n, []).append(holds)
    assert by_claim[1] == [True, False]      # the Full model's occluded EPE 30 > PWC's 20
    assert by_claim[2] == [True, True]
    assert by_claim[3] == [True]
    assert by_claim[4] == [False]            # D1-all rises from stage 2 (18 %) to Full (19 %)
    assert by_claim[5] == [True]             # 2.0 % <= 2.8 %
    assert by_claim[6] == [True]             # 0.53 >= 0.52 and >= 0.47 + 0.05
    _write(tmp_path, "kitti_ungated", _kitti(rigid_static=6.0, rigid_occ=10.0))
    for seq in ("09", "10"):
        _write(tmp_path, f"odometry_{seq}_ungated", odo)
    verdicts = {(c["claim"], c["text"]): c["holds"] for c in claims.check(tmp_path)}
    ungated = {n: h for (n, text), h in verdicts.items() if "ungated stage-2" in text}
    assert ungated == {1: False, 2: False}   # static 6.0 > PWC's 4.0 and > Ego-motion's 4.5
    # the paper's schedule to the end: claim 4 along Stereo-only -> ungated -> ungated Full
    _write(tmp_path, "kitti_ungated_full", _kitti(d1=0.15, abs_rel=0.15, rigid_static=2.0,
                                                   rigid_occ=10.0))
    checked = [c for c in claims.check(tmp_path) if "ungated stages 2 and 3" in c["text"]]
    assert [(c["claim"], c["holds"]) for c in checked] == [(1, True), (2, None), (4, False)]
    assert checked[2]["rows"]["Ego-motion, ungated D1-all / Abs Rel"] == "30.0 % / 0.300"
    _write(tmp_path, "kitti_ungated", _kitti(d1=0.18, abs_rel=0.2, rigid_static=6.0,
                                              rigid_occ=10.0))
    assert [c["holds"] for c in claims.check(tmp_path)
            if c["claim"] == 4 and "ungated stages" in c["text"]] == [True]
    (tmp_path / "kitti_ungated_full.json").unlink()
    _write(tmp_path, "kitti_ungated", _kitti(rigid_static=6.0, rigid_occ=10.0))
    # the alignment lever: a Full model whose D1 falls below stage 2's gives a claim 4 that holds
    _write(tmp_path, "kitti_align_iter", _kitti(epe=4.0, fl=0.25, d1=0.17, abs_rel=0.20,
                                                 rigid_static=2.0, rigid_occ=10.0))
    for seq in ("09", "10"):
        _write(tmp_path, f"odometry_{seq}_align_iter", odo)
    verdicts = [(c["claim"], c["text"], c["holds"]) for c in claims.check(tmp_path)]
    assert [(n, h) for n, text, h in verdicts if "lever" in text] == [
        (1, True), (2, True), (4, True)]
    _write(tmp_path, "kitti_pwc_longer", _kitti(epe=3.5, fl=0.20))
    _write(tmp_path, "region_r_stage3", {"predicted flow": 0.05, "ground-truth flow": 0.01,
                                         "moving share of the image": 0.08})
    _write(tmp_path, "region_r_stage3_relative", {"predicted flow": 0.02,
                                                  "ground-truth flow": 0.01})
    verdicts = [(c["claim"], c["text"], c["holds"]) for c in claims.check(tmp_path)]
    assert [h for n, text, h in verdicts if n == 5] == [False, True]   # 5 % > 2.8 % >= 2 %
    _write(tmp_path, "region_r_stage3_relative", {"predicted flow": 0.03,
                                                  "ground-truth flow": 0.01})
    verdicts = [(c["claim"], c["text"], c["holds"]) for c in claims.check(tmp_path)]
    assert [h for n, text, h in verdicts if n == 5] == [False, False]
    text = claims.to_markdown(claims.check(tmp_path))
    assert "Claim 3: the Full model's optical flow beats PWC-only: does not hold" in text
    assert "Claim 5: few moving pixels fall into region R (paper: 1.4 %): does not hold" in text
    # another run as the Full model: its own test-set and odometry figures, its own label
    _write(tmp_path, "kitti_seed1", _kitti(epe=3.0, fl=0.15, d1=0.19, abs_rel=0.20,
                                            rigid_static=2.0, rigid_occ=10.0, iou=0.40))
    for seq in ("09", "10"):
        _write(tmp_path, f"odometry_{seq}_seed1", {**odo, "rigid_align.odometry.r_err": 9.0})
    seeded = claims.check(tmp_path, full_run="seed1")
    by_text = {(c["claim"], c["text"]): c["holds"] for c in seeded}
    assert by_text[(3, "the Full model's optical flow beats PWC-only")] is True   # 3.0 < 3.5
    assert by_text[(2, "the rigid alignment improves the static rigid flow and the odometry "
                       "(Full model, run seed1)")] is False   # aligned r_err 9.0 > 4.0
    assert by_text[(6, "the motion mask segments the moving objects (paper: 0.56, EPC 0.52)")] \
        is False                                                # 0.40 < 0.52
    # no region_r_seed1.json: claim 5 falls back on udf evaluate's figure (10 % > 2.8 %)
    assert [c["holds"] for c in seeded if c["claim"] == 5] == [False]
    with pytest.raises(SystemExit, match="kitti_seed2.json: missing"):
        claims.check(tmp_path, full_run="seed2")
    (tmp_path / "kitti_stage1.json").unlink()
    with pytest.raises(SystemExit, match="kitti_stage1.json: missing"):
        claims.check(tmp_path)


def _disparity_gap():
    spec = importlib.util.spec_from_file_location("disparity_gap",
                                                  ROOT / "experiments" / "disparity_gap.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_disparity_gap_loss_prefers_the_true_disparity_of_a_shifted_pair():
    """On a right image that is the left one shifted by 3 px, the left image term at the true
    disparity is far below the term at disparities 1 px and 3 px off, and a constant disparity
    has no smoothness cost."""
    import torch

    from udf_lib.losses import LossConfig
    gap = _disparity_gap()
    torch.manual_seed(0)
    wide = torch.nn.functional.avg_pool2d(torch.rand(1, 3, 40, 90), 3, 1, 1)
    left, right = wide[..., 6:86], wide[..., 9:89]     # right(x) = left(x + 3)
    mask = torch.zeros(1, 1, 40, 80)
    mask[..., 4:] = 1                                    # the 3 left columns are out of view
    terms = {d: gap.left_loss(left, right, torch.full((1, 1, 40, 80), d), mask,
                              LossConfig.original()) for d in (0.0, 2.0, 3.0, 4.0, 6.0)}
    assert terms[3.0][0] < 0.1 * min(terms[d][0] for d in (0.0, 2.0, 4.0, 6.0))
    assert all(smooth < 1e-9 for _, smooth in terms.values())


def _experiment(name):
    spec = importlib.util.spec_from_file_location(name, ROOT / "experiments" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_signed_length_along_the_truth():
    """udf_lib.metrics.signed_length_error, which depth_bias and flow_gap bin."""
    import numpy as np

    from udf_lib.metrics import signed_length_error
    truth = np.array([[3.0, 4.0], [0.0, -10.0]])
    assert np.allclose(signed_length_error(0.9 * truth, truth), -0.1)
    assert np.allclose(signed_length_error(1.2 * truth, truth), 0.2)
    sideways = truth + np.array([[4.0, -3.0], [5.0, 0.0]])   # perpendicular: no change
    assert np.allclose(signed_length_error(sideways, truth), 0.0)


def test_depth_bias_on_the_shipped_models(tmp_path):
    """Two pairs: the script's bins hold pixels, Stereo-only has no rigid row, and the stage-2
    depth's error is the one the tables report (signed, so at most the Abs Rel in size)."""
    import shutil

    bias = _experiment("depth_bias")
    samples = ROOT / "data_samples" / "kitti2015"
    for folder in samples.iterdir():
        (tmp_path / folder.name).mkdir()
        for f in folder.glob("00000[01]*"):
            shutil.copy(f, tmp_path / folder.name / f.name)
    ckpt = ROOT / "data_samples" / "checkpoints"
    stereo = bias.signed_biases(str(ckpt / "stereo_only.pt"), str(tmp_path))
    posed = bias.signed_biases(str(ckpt / "stage2.pt"), str(tmp_path), iterations=2)
    assert stereo["rigid_flow"] == [None] * (len(bias.EDGES) - 1) and stereo["pairs"] == 2
    assert posed["iterations"] == 2 and all(v is not None for v in posed["rigid_flow"])
    assert sum(posed["pixels"]) > 1000
    assert all(abs(v) < 0.5 for v in posed["depth"] + posed["flow"])
    assert all(a >= abs(d) for a, d in zip(posed["abs_rel"], posed["depth"]))


def test_ate_decomposition_tells_a_constant_scale_from_a_jitter():
    """MotionNet 20 % short in every pair: no 5-frame ATE, large drift. The aligned pose right
    on average but with a 10 % jitter of its length: an ATE. Swapping in MotionNet's lengths
    gives the aligned directions (here exact) no ATE, so the script blames the length."""
    import numpy as np
    import torch

    from udf_lib.geometry import pose_vec_to_mat
    from udf_lib.metrics.odometry import chain_relative_poses

    decomposition = _experiment("ate_decomposition")
    rng = np.random.default_rng(0)
    n = 400
    vec = np.zeros((n, 6))
    vec[:, 2] = -1.5 + 0.3 * np.sin(np.arange(n) / 20)       # forward, changing speed
    vec[:, 4] = 0.01 * np.sin(np.arange(n) / 30)             # gentle yaw
    true_rel = pose_vec_to_mat(torch.tensor(vec)).numpy()
    ego_rel, align_rel = true_rel.copy(), true_rel.copy()
    ego_rel[:, :3, 3] *= 0.8
    align_rel[:, :3, 3] *= (1 + 0.1 * rng.standard_normal(n))[:, None]
    gt, ego, align = (chain_relative_poses(r) for r in (true_rel, ego_rel, align_rel))
    res = decomposition.decompose(gt, ego, align)
    assert res["Ego-motion"]["ate_mean"] < 1e-6 < res["Ego+align"]["ate_mean"]
    assert res["Ego-motion"]["t_err"] > 10 > res["Ego+align"]["t_err"]
    assert res["aligned pose, MotionNet translation length"]["ate_mean"] < 1e-6
    assert res["aligned pose, true translation length"]["t_err"] < 1e-6
    assert abs(res["Ego-motion"]["length_ratio"] - 0.8) < 1e-9
    assert res["Ego+align"]["length_ratio_cv"] == pytest.approx(0.1, abs=0.02)
    assert res["Ego+align"]["direction_error_deg"] < 1e-4


def test_ate_decomposition_tells_a_rotation_bias_from_a_rotation_jitter():
    """MotionNet's yaw off by a random +-0.05 deg per pair, the aligned yaw off by a constant
    0.02 deg: per pair the aligned rotation is better, but only its error accumulates, so it
    drifts more (claim 2's r_err). The script finds the bias, its share, and the drift without
    it; the log and exp maps invert each other."""
    import numpy as np
    import torch

    from udf_lib.geometry import euler_to_rotation, pose_vec_to_mat
    from udf_lib.metrics.odometry import chain_relative_poses, rotation_exp, rotation_log

    decomposition = _experiment("ate_decomposition")
    rng = np.random.default_rng(1)
    w = rng.normal(0, 0.2, (50, 3))
    R = np.stack([rotation_exp(v) for v in w])
    assert np.allclose(rotation_log(R), w, atol=1e-9)
    # an independent truth: a rotation about the y axis alone is that axis times its angle
    yaw = euler_to_rotation(torch.tensor([[0.0, 0.3, 0.0]], dtype=torch.float64)).numpy()
    assert np.allclose(rotation_log(yaw), [[0.0, 0.3, 0.0]], atol=1e-12)
    with pytest.raises(ValueError, match=r"R must be \(N, 3, 3\)"):
        rotation_log(np.eye(3))
    n = 600
    vec = np.zeros((n, 6))
    vec[:, 2] = -1.2
    vec[:, 4] = 0.004 * np.sin(np.arange(n) / 40)            # gentle yaw (radians)
    true_rel = pose_vec_to_mat(torch.tensor(vec)).numpy()
    jitter = np.radians(0.05) * np.where(np.arange(n) % 2, 1.0, -1.0)
    ego_rel, align_rel = true_rel.copy(), true_rel.copy()
    for i in range(n):
        ego_rel[i, :3, :3] = true_rel[i, :3, :3] @ rotation_exp(np.array([0.0, jitter[i], 0.0]))
        align_rel[i, :3, :3] = true_rel[i, :3, :3] @ rotation_exp(
            np.array([0.0, np.radians(0.02), 0.0]))
    gt, ego, align = (chain_relative_poses(r) for r in (true_rel, ego_rel, align_rel))
    res = decomposition.decompose(gt, ego, align)
    e, a = res["Ego-motion"], res["Ego+align"]
    assert e["rotation_error_deg"] == pytest.approx(0.05, rel=1e-3)
    assert a["rotation_error_deg"] == pytest.approx(0.02, rel=1e-3)
    assert a["bias_yaw_deg"] == pytest.approx(0.02, rel=1e-3) and a["bias_share"] > 0.99
    assert abs(e["bias_yaw_deg"]) < 1e-6 and e["bias_share"] < 1e-3
    assert a["r_err"] > e["r_err"]
    assert res["Ego+align, its mean rotation error removed"]["r_err"] < 0.01 * a["r_err"]


def test_log_summary_reads_step_times_and_the_gate(tmp_path):
    """Median, mean and sum of ``step_s`` and the gate's mean, from a log.csv as udf train
    writes it; a folder without a log is refused with its name."""
    spec = importlib.util.spec_from_file_location("log_summary",
                                                  ROOT / "experiments" / "log_summary.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    stage = tmp_path / "run" / "stage2"
    stage.mkdir(parents=True)
    (stage / "log.csv").write_text("step,step_s,elapsed_s,depth_gate,con_gate\n1,1.0,1.0,0.0,1.0\n"
                                   "2,3.0,4.0,0.5,0.0\n3,1.2,5.2,0.25,0.0\n4,600.0,605.2,0.25,0.0\n")
    s = module.summary(stage)
    assert s["steps"] == 4 and s["median_step_s"] == pytest.approx(2.1)
    assert s["mean_step_s"] == pytest.approx(151.3) and s["steps_min"] == pytest.approx(605.2 / 60)
    assert s["depth_gate"] == pytest.approx(0.25) and s["con_gate"] == pytest.approx(0.25)
    (stage / "log.csv").write_text("step,step_s\n1,1.0\n")
    assert module.summary(stage)["depth_gate"] is None
    assert module.summary(stage)["con_gate"] is None
    with pytest.raises(SystemExit, match="stage3/log.csv: missing"):
        module.summary(tmp_path / "run" / "stage3")


def test_flow_gap_loss_prefers_the_true_flow_of_a_shifted_pair():
    """L2 is L1 shifted by (3, 1) px: the photometric term at the true flow is far below the
    term at flows 1 px and more off, and a constant flow has no smoothness cost."""
    import torch

    from udf_lib.losses import LossConfig
    gap = _experiment("flow_gap")
    torch.manual_seed(0)
    wide = torch.nn.functional.avg_pool2d(torch.rand(1, 3, 50, 100), 3, 1, 1)
    left1, left2 = wide[..., 5:45, 8:88], wide[..., 4:44, 5:85]   # L2(x + 3, y + 1) = L1(x, y)
    mask = torch.zeros(1, 1, 40, 80)
    mask[..., 2:-2, 2:-5] = 1                                       # where L1 + (3, 1) is in L2

    def flow(u, v):
        return torch.tensor([u, v]).view(1, 2, 1, 1).expand(1, 2, 40, 80).float()

    terms = {uv: gap.flow_loss(left1, left2, flow(*uv), mask, LossConfig.original())
             for uv in ((3.0, 1.0), (2.0, 1.0), (3.0, 0.0), (0.0, 0.0), (5.0, 2.0))}
    right = terms.pop((3.0, 1.0))
    assert right[0] < 0.1 * min(psi for psi, _ in terms.values())
    assert right[1] < 1e-9 and all(smooth < 1e-9 for _, smooth in terms.values())


def test_flow_gap_on_the_shipped_model_agrees_with_the_evaluation(tmp_path):
    """Two pairs: the script's per-pair EPE-noc is the one `udf evaluate` reports for the model
    and for DIS, the bins' shares sum to 1 and their contributions to the pooled EPE."""
    import shutil

    import numpy as np
    import torch

    from udf_lib.evaluate import evaluate_kitti2015, load_predictor, make_predictor
    gap = _experiment("flow_gap")
    for folder in (ROOT / "data_samples" / "kitti2015").iterdir():
        (tmp_path / folder.name).mkdir()
        for f in folder.glob("00000[01]*"):
            shutil.copy(f, tmp_path / folder.name / f.name)
    ckpt = str(ROOT / "data_samples" / "checkpoints" / "stage1.pt")
    out = gap.flow_gap(ckpt, str(tmp_path))
    model = load_predictor(ckpt, align=False)
    ours = evaluate_kitti2015(model, tmp_path, progress=False)["flow.epe_noc"]
    dis = evaluate_kitti2015(make_predictor("dis_medium"), tmp_path, size=model.size,
                             progress=False)["flow.epe_noc"]
    assert out["pairs"] == 2
    assert np.isclose(out["model.epe_noc"], ours, rtol=1e-3)
    assert np.isclose(out["dis.epe_noc"], dis, rtol=1e-3)
    bins = [f"model.{e}" for e in gap.EDGES[:-1]]
    assert np.isclose(sum(out[b + ".share"] for b in bins), 1.0)
    pooled = sum(out[b + ".contribution"] for b in bins)
    assert 0 < pooled and all(out[b + ".epe"] >= 0 for b in bins)
    assert out["loss.truth.psi"] < out["loss.model.psi"]
    # gradients off inside flow_gap only: it once switched them off for the whole process, and
    # every later test that needed one failed
    assert torch.is_grad_enabled()
    with pytest.raises(ValueError, match="every"):
        gap.flow_gap(ckpt, str(tmp_path), every=0)


def _benchmark(name):
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_stage1_levers_change_one_thing_at_the_baselines_cost():
    """benchmarks/stage1_levers.py: each lever differs from the baseline in one field, the
    baseline has 416 x 128 from three quarters of the steps, and a lever that moves the
    switch costs within 6 % of the baseline for a 416 x 128 step at 1.72-1.9 208 x 64 steps."""
    levers = _benchmark("stage1_levers")
    configs = levers.levers()
    assert tuple(configs) == levers.ORDER
    base = configs["preset"]
    assert base.stage(1).steps == levers.STEPS
    assert [p.start_step for p in base.stage(1).phases] == [0, round(0.75 * levers.STEPS)]
    against = {name: changed(base, c) for name, c in configs.items()}
    assert against["preset"] == against["finest"] == set()
    assert against["census"] == {"options.census_weight"}
    for name in ("smooth4", "smooth16"):
        assert against[name] == {"loss.smooth_flow_scale"}
    for name in ("switch50", "switch25", "full_only", "cooldown_all"):
        assert groups(against[name]) == {"schedule.stage1"}
    assert groups(against["switch50_smooth4"]) == {"schedule.stage1", "loss.smooth_flow_scale"}
    # one change each from switch50
    switch50 = configs["switch50"]
    against50 = {name: changed(switch50, c) for name, c in configs.items()}
    assert against50["featnorm"] == {"networks.flow.normalize_features",
                                     "networks.disp.normalize_features"}
    assert against50["lr2x"] == against50["lr_half"] == {"schedule.stage1.lr"}
    assert configs["lr2x"].stage(1).lr == 2 * switch50.stage(1).lr \
        == 4 * configs["lr_half"].stage(1).lr
    featnorm = configs["featnorm"]
    assert changed(featnorm, configs["featnorm_photaug"]) == {"options.photometric_augment"}
    assert configs["featnorm_lr_half"].stage(1) == replace(featnorm.stage(1),
                                                           lr=featnorm.stage(1).lr / 2)

    def cost(c, ratio):
        s = c.stage(1)
        switch = s.phases[-1].start_step if s.phases[-1].width == 416 else s.steps
        return switch + (s.steps - switch) * ratio

    for name in ("switch50", "switch25", "full_only"):
        ratio = 1.72 if name == "switch50" else 1.9
        assert abs(cost(configs[name], ratio) / cost(base, ratio) - 1) < 0.06, name


def _tiny_recipe(stages=(1,)):
    """The smoke recipe (64 x 32, quarter-width networks), two steps per stage, validating at
    the second."""
    from udf_lib.demo import demo_config

    config = demo_config(fast=True)
    for stage in stages:
        config = config.with_stage(stage, steps=2, val_every=2, checkpoint_every=2)
    return config


def _tiny_world(root, small_val):
    """A world folder as benchmarks/worlds.py renders it: the shipped drives and three pairs."""
    from udf_lib.demo import DATA_SAMPLES

    root.mkdir()
    (root / "raw").symlink_to(DATA_SAMPLES / "raw")
    (root / "kitti2015").symlink_to(small_val)
    return root


def test_stage1_levers_train_as_one_sweep_with_the_patched_lever(tmp_path, small_val,
                                                                 monkeypatch):
    """benchmarks/stage1_levers.py end to end at a tiny size: two levers side by side through
    udf_lib.sweep, the patched one through the script's --patch entry; its table; run again,
    both are kept."""
    levers = _benchmark("stage1_levers")
    monkeypatch.setattr(levers, "levers", lambda: {"preset": _tiny_recipe(),
                                                   "finest": _tiny_recipe()})
    world, out = _tiny_world(tmp_path / "world", small_val), tmp_path / "levers"
    records = levers.run(["preset", "finest"], world, out, 1)
    assert [r.status for r in records] == ["trained", "trained"]
    assert [r.run.name for r in records] == ["preset_seed1", "finest_seed1"]
    log = (out / "runs" / "finest_seed1" / "train.log").read_text()
    assert "stage1_levers.py --patch finest train --stage 1" in log
    assert "--no-plan" in log
    text = levers.table(records)
    for name in ("preset_seed1", "finest_seed1"):
        assert f"| {name} | 2 + 0 | " in text
    assert (out / "sweep.md").is_file()
    again = levers.run(["preset", "finest"], world, out, 1)
    assert [r.status for r in again] == ["kept", "kept"]
    assert levers.table(levers.run(["preset"], world, out, 1, table_only=True)) \
        == text.rsplit("\n", 1)[0]


def test_worlds_train_stage_2_after_stage_1_in_one_run_folder(tmp_path, small_val):
    """benchmarks/worlds.py end to end at a tiny size: a world's stage 1 and then its stage 2
    in one run folder through udf_lib.sweep, both stages in its table; asked again for stage
    1 alone, the run is kept."""
    worlds = _benchmark("worlds")
    out = tmp_path / "worlds"
    out.mkdir()
    _tiny_world(out / "kitti_like", small_val)
    configs = {"tiny": _tiny_recipe((1, 2))}
    # stage 2 only on the worlds of --stage2-worlds
    assert [r.stages for r in worlds.sweep(out, ["kitti_like"], [1, 2], configs, 5.0, 1,
                                           [])[0]] == [(1,)]
    assert worlds.sweep(out, ["kitti_like"], [2], configs, 5.0, 1, [])[0] == []
    runs, settings = worlds.sweep(out, ["kitti_like"], [1, 2], configs, 5.0, 1, ["kitti_like"])
    records = worlds.train(runs, settings, out, False)
    record = records["kitti_like_tiny"]
    assert record.status == "trained" and sorted(record.summaries) == [1, 2]
    log = (out / "runs" / "kitti_like_tiny" / "train.log").read_text()
    assert "train --stage 1" in log and "train --stage 2" in log
    text = worlds.table(out, records, [1, 2], "tiny")
    assert "| kitti_like | 1 |" in text and "| kitti_like | 2 |" in text
    report = json.loads((out / "sweep.json").read_text())   # of stage 1
    assert report["score"] == "flow.epe_noc"
    assert report["runs"][0]["curve"] == record.summaries[1]["curve"]
    runs, settings = worlds.sweep(out, ["kitti_like"], [1], configs, 5.0, 1, ["kitti_like"])
    again = worlds.train(runs, settings, out, False)
    assert again["kitti_like_tiny"].status == "kept"



def test_worlds_bf16_ab_arms_differ_in_bf16_alone(tmp_path, monkeypatch, capsys):
    """benchmarks/worlds.py --bf16-ab: its two recipes are the preset with bf16_stages () and
    with the A/B's stages, nothing else changed; on a CPU without bf16 units the A/B refuses in
    one line (exit 2) before it renders or trains anything."""
    from udf_lib.train_config import TrainConfig

    worlds = _benchmark("worlds")
    arms = worlds.ab_configs("tutorial", [1])
    base = TrainConfig.preset("tutorial")
    for arm, config in arms.items():
        assert changed(base, config) <= {"runtime.bf16_stages"}, arm
    assert arms["fp32"].runtime.bf16_stages == () and arms["bf16"].runtime.bf16_stages == (1,)
    assert not arms["fp32"].uses_bf16(1, True) and arms["bf16"].uses_bf16(1, True)
    assert not arms["bf16"].uses_bf16(1, False)   # never emulated: the A/B needs the units

    monkeypatch.setattr(worlds, "cpu_description", lambda: {
        "model": "Test CPU", "avx2": True, "avx512": False, "amx": False, "native_bf16": False})
    monkeypatch.setattr(worlds, "render", lambda *a: pytest.fail("rendered before refusing"))
    monkeypatch.setattr(sys, "argv", ["worlds.py", "--bf16-ab", "--out", str(tmp_path)])
    with pytest.raises(SystemExit) as stop:
        worlds.main()
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "bf16 matrix units" in err and "Test CPU" in err


def test_results_refuses_without_the_rendered_test_sets(monkeypatch):
    """``results.py`` (``--shipped`` too) names the missing test set and how to render it,
    before it exports or evaluates anything."""
    spec = importlib.util.spec_from_file_location("results", ROOT / "experiments" / "results.py")
    results = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(results)
    monkeypatch.setattr(results, "TEST", "runs/no_such_test_set")
    with pytest.raises(SystemExit, match="runs/no_such_test_set: missing; render the test sets "
                                         "with bash experiments/full_cpu.sh --render-only"):
        results.main(["--shipped"])


@pytest.mark.parametrize("script, expected", [("full_cpu.sh", "--street, --render-only or nothing"),
                                              ("ablations.sh", "nothing or --analyses-only")])
def test_recipe_scripts_refuse_an_unknown_argument(script, expected):
    proc = subprocess.run(["bash", str(ROOT / "experiments" / script), "--bogus"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        f"{script}: error: unknown argument '--bogus' (expected {expected})"]


def test_the_adapt_benchmark_counts_the_pairs_adapting_made_worse():
    """benchmarks/adapt.py: a pair counts as made worse when its adapted EPE or D1-all is above
    the unadapted one; equal is not worse."""
    spec = importlib.util.spec_from_file_location("adapt_bench", ROOT / "benchmarks" / "adapt.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)

    def row(pairs):
        mean = {k: sum(p[k] for p in pairs) / len(pairs) for k in bench.KEYS}
        return {"mean": mean, "pairs": pairs}

    def pair(epe, d1):
        return {"flow.epe_all": epe, "flow.fl_all": 0.1, "disp.d1_all": d1}

    world = {"unadapted": row([pair(2.0, 0.1), pair(3.0, 0.2)]),
             "OpenCV": row([pair(4.0, 0.3), pair(4.0, 0.3)]),
             "adapted on the video": {**row([pair(2.5, 0.1), pair(3.0, 0.1)]),
                                      "adapt": {"pairs": 9, "steps": 4, "seconds": 8.0}},
             "adapted on each pair": {**row([pair(1.0, 0.3), pair(2.0, 0.3)]),
                                      "adapt": [{"steps": 2, "seconds": 1.0,
                                                 "kept": {"flow": 2, "disp": 0}}] * 2},
             "same frame twice": [0.5, 0.1]}
    text = bench.format_table({"cpu": {"model": "x", "torch_capability": "AVX2",
                                       "native_bf16": False}, "threads": 2, "budget": "2 steps",
                               "worlds": {"w": world}})
    assert "| w | adapted on the video | 2.75 | 10.0 % | 10.0 % | 1 / 0 of 2 |" in text
    assert "| w | adapted on each pair | 1.50 | 10.0 % | 30.0 % | 0 / 2 of 2 |" in text
    assert "0.50 -> 0.10 px" in text


def test_the_adapt_benchmark_takes_the_first_pairs_of_a_kitti_folder(tmp_path):
    """benchmarks/adapt.py --kitti: the first n pairs of a KITTI 2015 layout folder are linked,
    every file of theirs in every sub-folder and nothing of the other pairs; a folder with at
    most n pairs is used as it is; one without pairs is refused with its name."""
    spec = importlib.util.spec_from_file_location("adapt_bench", ROOT / "benchmarks" / "adapt.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    src = tmp_path / "training"
    files = {"image_2": ["{i}_10.png", "{i}_11.png"], "image_3": ["{i}_10.png", "{i}_11.png"],
             "flow_occ": ["{i}_10.png"], "calib_cam_to_cam": ["{i}.txt"]}
    for i in ("000000", "000001", "000002"):
        for sub, names in files.items():
            (src / sub).mkdir(parents=True, exist_ok=True)
            for n in names:
                (src / sub / n.format(i=i)).write_text(f"{sub} {i}")
    out = bench.first_pairs(src, 2, tmp_path / "subset")
    assert out == tmp_path / "subset"
    for sub, names in files.items():
        assert sorted(f.name for f in (out / sub).iterdir()) == sorted(
            n.format(i=i) for i in ("000000", "000001") for n in names)
    assert (out / "calib_cam_to_cam" / "000001.txt").read_text() == "calib_cam_to_cam 000001"
    assert bench.first_pairs(src, 3, tmp_path / "unused") == src
    assert not (tmp_path / "unused").exists()
    with pytest.raises(SystemExit, match="empty: no image_2"):
        bench.first_pairs(tmp_path / "empty", 2, tmp_path / "x")


def test_the_adapt_benchmark_own_size_table_counts_against_the_networks_at_416():
    """benchmarks/adapt.py --own-size: every row (OpenCV, the networks at either size, unadapted
    or adapted) is compared pair by pair with the unadapted networks at 416 x 128."""
    spec = importlib.util.spec_from_file_location("adapt_bench", ROOT / "benchmarks" / "adapt.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)

    def row(pairs, adapt=None):
        mean = {k: sum(p[k] for p in pairs) / len(pairs) for k in bench.KEYS}
        return {"mean": mean, "pairs": pairs, **({"adapt": adapt} if adapt else {})}

    def pair(epe, d1):
        return {"flow.epe_all": epe, "flow.fl_all": 0.2, "disp.d1_all": d1}

    records = [{"steps": 17, "seconds": 30.0, "kept": {}}, {"steps": 17, "seconds": 50.0,
                                                          "kept": {}}]
    world = {"unadapted, networks at 416x128": row([pair(2.0, 0.1), pair(3.0, 0.2)]),
             "unadapted, networks at 832x256": row([pair(5.0, 0.1), pair(1.0, 0.3)]),
             "adapted on each pair, networks at 832x256": row([pair(2.0, 0.05), pair(2.0, 0.2)],
                                                              records)}
    text = bench.format_own_size({"worlds": {"w": world}})
    assert "| w | unadapted, networks at 416x128 | 2.50 | 20.0 % | 15.0 % | – | 0 / 0 of 2 |" \
        in text
    assert "| w | unadapted, networks at 832x256 | 3.00 | 20.0 % | 20.0 % | – | 1 / 1 of 2 |" \
        in text
    assert "| w | adapted on each pair, networks at 832x256 | 2.00 | 20.0 % | 12.5 % | 17, 40 s " \
        "| 0 / 0 of 2 |" in text


def test_the_headline_table_reads_the_results_and_says_what_stage_3_costs(tmp_path, monkeypatch):
    """experiments/headline.py: each cell from its JSON file, "–" where a file is missing; the
    stage-3 table compares the Full model with the model each network starts from."""
    headline = _experiment("headline")
    monkeypatch.setattr(headline, "RESULTS", tmp_path)
    (tmp_path / "kitti_stage3.json").write_text(json.dumps(
        {"flow.epe_noc": 2.0, "flow.epe_all": 4.5, "flow.fl_all": 0.2, "disp.d1_all": 0.066,
         "depth.abs_rel": 0.1, "mask.mean_iou": 0.61}))
    (tmp_path / "odometry_09_stage3.json").write_text(json.dumps(
        {"rigid_align.odometry.ate_mean": 0.019}))
    (tmp_path / "kitti_stage3_variational.json").write_text(json.dumps(
        {"flow.epe_noc": 1.9, "flow.epe_all": 4.4, "flow.fl_all": 0.19, "disp.d1_all": 0.064,
         "depth.abs_rel": 0.09, "mask.mean_iou": 0.62}))
    (tmp_path / "odometry_10_stage3_variational.json").write_text(json.dumps(
        {"rigid_align.odometry.ate_mean": 0.021}))
    real = {"flow": {"udf stage3": {"census": 0.25, "same_twice_px": 0.9},
                     "udf stage3 + variational": {"census": 0.2, "same_twice_px": 0.7},
                     "udf stage1": {"census": 0.24, "same_twice_px": 1.2},
                     "OpenCV DIS medium": {"census": 0.21, "same_twice_px": 0.0}},
            "stereo": {"udf stage3": {"census": 0.23}, "udf stage2": {"census": 0.24},
                       "udf stage3 + variational": {"census": 0.21},
                       "OpenCV SGBM": {"census": 0.22}}}
    text = headline.headline(real)
    assert "| udf Full + variational refinement (option) | 1.90 / 4.40 | 19.00 % | 6.40 % | " \
           "0.090 | – / 0.021 | 0.62 | 0.2000 / 0.2100 | 0.70 |" in text
    assert "| udf Full (stage 3; aligned pose) | 2.00 / 4.50 | 20.00 % | 6.60 % | 0.100 | " \
           "0.019 / – | 0.61 | 0.2500 / 0.2300 | 0.90 |" in text
    assert "| udf PWC-only (stage 1) | – / – | – | – | – | – | – | 0.2400 / – | 1.20 |" in text
    assert "| OpenCV DIS medium + SGBM | – / – | – | – | – | – | – | 0.2100 / 0.2200 | 0.00 |" \
        in text
    costs = headline.stage3_costs(real)
    assert "| flow census | 0.2500 | 0.2400 | PWC-only | yes (+0.0100) |" in costs
    assert "| frame twice: mean flow length (px) | 0.9000 | 1.2000 | PWC-only | no (-0.3000) |" \
        in costs
    assert "| stereo census | 0.2300 | 0.2400 | Ego-motion (stage 2) | no (-0.0100) |" in costs
    assert "both refined" not in costs        # no refined PWC-only in ``real``: no refined rows
    real["flow"]["udf stage1 + variational"] = {"census": 0.19, "same_twice_px": 0.3}
    costs = headline.stage3_costs(real)
    assert "| flow census, both refined | 0.2000 | 0.1900 | PWC-only | yes (+0.0100) |" in costs
    assert "| frame twice: mean flow length (px), both refined | 0.7000 | 0.3000 | PWC-only | " \
        "yes (+0.4000) |" in costs
    assert "real frames" not in headline.headline(None)
