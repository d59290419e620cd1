"""Figure 2 written once (udf_lib.pipeline): what each plan computes, its gradients, and that
validation and evaluation predict through the same code with the same settings."""

import pytest
import torch

from udf_lib.alignment import refine_pose
from udf_lib.checkpoints import CHECKPOINT_FORMAT, save_checkpoint
from udf_lib.evaluate import load_predictor
from udf_lib.geometry import disparity_to_depth, pose_vec_to_mat, rigid_flow
from udf_lib.models.networks import TRAINED, build_networks
from udf_lib.motion_mask import motion_mask
from udf_lib.pipeline import STAGE_PLANS, Figure2Plan, align, run_figure2
from udf_lib.train.validation import stage_predictor
from udf_lib.train_config import Phase, StageConfig, TrainConfig, config_to_dict
from udf_lib.warp import occlusion_mask


def tiny_config(**settings) -> TrainConfig:
    """The tutorial preset at 64 x 32, quarter-width networks, one step per stage; then
    ``settings`` (dotted path -> value, :meth:`TrainConfig.set`)."""
    stage = StageConfig(1, (Phase(0, 64, 32, 2),), val_every=0)
    config = TrainConfig.preset("tutorial")
    for path, value in {"data.size": (64, 32), "networks.flow.width": 0.25,
                        "networks.disp.width": 0.25, "networks.pose.width": 0.25,
                        "schedule.stage1": stage, "schedule.stage2": stage,
                        "schedule.stage3": stage, **settings}.items():
        config = config.set(path, value)
    return config


def tiny_batch(b: int = 2, seed: int = 0) -> dict:
    g = torch.Generator().manual_seed(seed)
    batch = {k: torch.rand(b, 3, 32, 64, generator=g) for k in ("L1", "R1", "L2", "R2")}
    K = torch.tensor([[60.0, 0, 32], [0, 60.0, 16], [0, 0, 1]])
    batch["K"] = K.expand(b, 3, 3).clone()
    batch["baseline"] = torch.full((b,), 0.54)
    return batch


@pytest.fixture(scope="module")
def nets():
    n = build_networks(tiny_config(), seed=3)
    with torch.no_grad():          # non-initial weights: flows, disparities and poses not ~0
        for p in n.parameters():
            p.add_(0.05 * torch.randn_like(p))
    return n.eval()


def test_the_full_plan_is_the_paper_s_chain_of_steps(nets):
    """Every output against the step functions called by hand, in Figure 2's order."""
    batch = tiny_batch()
    plan = Figure2Plan(flows="both", disparities="left", depth2=True, pose=True, align=True)
    with torch.no_grad():
        out = run_figure2(nets, batch, plan)
        f12, f21 = nets.flow(batch["L1"], batch["L2"]), nets.flow(batch["L2"], batch["L1"])
        d1 = nets.disp.left_disparity(batch["L1"], batch["R1"])[0]
        d2 = nets.disp.left_disparity(batch["L2"], batch["R2"])[0]
        T12 = pose_vec_to_mat(nets.pose(batch["L1"], batch["L2"]))
    fx, B = batch["K"][:, 0, 0], batch["baseline"]
    D1, D2 = disparity_to_depth(d1, fx, B), disparity_to_depth(d2, fx, B)
    O1 = occlusion_mask(f21[0])
    T_ref, region = refine_pose(D1, D2, T12, batch["K"], f12[0], O1)
    assert torch.equal(out.flow12[0], f12[0]) and torch.equal(out.visible1[0], O1)
    assert torch.equal(out.depth1[0], D1) and torch.equal(out.depth2, D2)
    assert torch.equal(out.T12, T12) and torch.equal(out.T12_refined, T_ref)
    assert torch.equal(out.region, region) and region.sum() > 0
    rig_ref = rigid_flow(D1, T_ref, batch["K"])
    assert torch.equal(out.rigid_flow(refined=True), rig_ref)
    assert torch.equal(out.rigid_flow(), rigid_flow(D1, T12, batch["K"]))
    assert torch.equal(out.motion_mask(2.0), motion_mask(f12[0], rig_ref, O1, 2.0))
    # the alignment alone, re-run with another share of the points: only T'12 and R change
    wider = align(out, fraction=1.0)
    assert wider.flow12 is out.flow12 and not torch.equal(wider.region, out.region)


def test_the_shared_pyramid_pass_computes_the_same_flows(nets):
    batch = tiny_batch(b=4)
    with torch.no_grad():
        shared = run_figure2(nets, batch, Figure2Plan(flows="both", disparities="none",
                                                      pose=False, shared_pyramid=True))
        apart = run_figure2(nets, batch, Figure2Plan(flows="both", disparities="none",
                                                     pose=False))
    for a, b in zip(shared.flow12 + shared.flow21, apart.flow12 + apart.flow21):
        assert torch.allclose(a, b, atol=1e-4)


def test_each_stage_plan_keeps_the_gradient_of_the_networks_it_trains(nets):
    batch = tiny_batch()
    nets.train()
    try:
        for stage, plan in STAGE_PLANS.items():
            out = run_figure2(nets, batch, plan)
            assert plan.trainable == set(TRAINED[stage])
            if out.flow12 is not None:
                assert out.flow12[0].requires_grad == ("flow" in plan.trainable)
            if out.flow21 is not None:
                assert not out.visible1[0].requires_grad
            if stage > 1:
                assert out.disp1[0].requires_grad and out.T12.requires_grad
                assert out.disp1[0].shape[1] == 2          # left and right: the stereo loss
            if stage == 3:
                assert not out.depth2.requires_grad and not out.T12_refined.requires_grad
    finally:
        nets.eval()
    assert STAGE_PLANS[2].flows == "backward" and STAGE_PLANS[1].disparities == "none"


def test_a_plan_that_aligns_needs_every_input_of_the_alignment():
    with pytest.raises(ValueError, match="align needs"):
        Figure2Plan(flows="backward", depth2=True, align=True)
    with pytest.raises(ValueError, match="align needs"):
        Figure2Plan(flows="both", depth2=False, align=True)


def test_validation_and_evaluation_predict_identically_from_one_config(nets, tmp_path):
    """The predictor that validates stage 3 and the one `udf evaluate` loads from that stage's
    checkpoint are built from the same config by the same factory: same rows, same numbers, and
    the config's alignment settings (3 rounds here) reach both."""
    config = tiny_config(**{"alignment.iterations": 3, "alignment.selection": "relative"})
    ckpt = {"format": CHECKPOINT_FORMAT, "stage": 3, "step": 1, "finished": True,
            "trained": ["disp", "flow", "pose"],
            "models": {n: getattr(nets, n).state_dict() for n in ("flow", "disp", "pose")},
            "optimizer": {}, "rng": {"torch": torch.get_rng_state()},
            "config": config_to_dict(config), "best": {"score": 1.0}, "nonfinite": 0,
            "elapsed_s": 1.0, "position": 0}
    save_checkpoint(tmp_path / "best.pt", ckpt)
    evaluation = load_predictor(tmp_path / "best.pt")
    validation = stage_predictor(nets, 3, config, torch.device("cpu"))
    assert (evaluation.iterations, evaluation.selection) == (3, "relative")
    assert (validation.iterations, validation.selection) == (3, "relative")
    batch = tiny_batch()
    a, b = evaluation.predict(batch), validation.predict(batch)
    assert a.keys() == b.keys() == {"", "rigid_ego", "rigid_align"}
    for row in a:
        for q in ("flow", "disp", "mask", "T12", "region"):
            x, y = getattr(a[row], q), getattr(b[row], q)
            assert (x is None) == (y is None)
            if x is not None:
                assert torch.equal(x, y), (row, q)
    one_round = stage_predictor(nets, 3, config.set("alignment.iterations", 1),
                                torch.device("cpu"))
    assert not torch.equal(one_round.predict(batch)["rigid_align"].T12, a["rigid_align"].T12)
