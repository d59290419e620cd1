"""Tests of udf_lib.train: each stage learns, freezing, resume, checkpoints, non-finite losses,
the CLI and the demo's smoke version. Tiny images (64 x 32) and quarter-width tutorial
networks keep the file fast; one thread, because the CI machine's cores are shared."""
from __future__ import annotations

import csv
import json
import math
import os
import shutil
from dataclasses import replace
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import pytest
import torch

from udf_lib import train
from udf_lib.checkpoints import export_checkpoint
from udf_lib.cli import main as cli_main
from udf_lib.data.datasets import RawPairs
from udf_lib.demo import DATA_SAMPLES, run_demo
from udf_lib.evaluate import load_predictor
from udf_lib.losses import LossConfig
from udf_lib.train_config import (NetworksConfig, Phase, StageConfig, TrainConfig,
                                  config_from_dict, config_to_dict, load_config)

RAW = DATA_SAMPLES / "raw"
VAL = DATA_SAMPLES / "kitti2015"


pytestmark = pytest.mark.usefixtures("one_thread")


#: The tutorial networks without the feature normalisation of both PWCs (settings of tiny_config).
NO_FEATURE_NORM = {"networks.flow.normalize_features": False,
                   "networks.disp.normalize_features": False}


def tiny_config(steps: int = 4, phases=((0, 64, 32, 2),), lr: float = 1e-3,
                checkpoint_every: int = 100, settings: Mapping[str, Any] = {}) -> TrainConfig:
    """The tutorial preset at 64 x 32 with quarter-width networks and ``steps`` per stage; then
    ``settings`` (dotted path -> value, :meth:`TrainConfig.set`)."""
    stage = StageConfig(steps, tuple(Phase(*p) for p in phases), lr=lr, val_every=0,
                        checkpoint_every=checkpoint_every)
    # float32 everywhere unless a test asks (the preset's stage-1 bf16 would blur exact checks);
    # no class-time budget (a plan measures steps first: test_budget.py tests it)
    config = TrainConfig.preset("tutorial")
    for path, value in {"data.size": (64, 32), "networks.flow.width": 0.25,
                        "networks.disp.width": 0.25, "networks.pose.width": 0.25,
                        "schedule.stage1": stage, "schedule.stage2": stage,
                        "schedule.stage3": stage, "schedule.stage_minutes": None,
                        "runtime.bf16_stages": (), **settings}.items():
        config = config.set(path, value)
    return config


def fixed_batch(size=(64, 32), n: int = 2) -> dict[str, torch.Tensor]:
    dataset = RawPairs(RAW, size, augment=False)
    return train.load_batch(dataset, [(i * 37, 0) for i in range(n)], torch.device("cpu"))


def params_of(net: torch.nn.Module) -> list[torch.Tensor]:
    return [p.detach().clone() for p in net.parameters()]


def same(a: list[torch.Tensor], b: list[torch.Tensor]) -> bool:
    return all(torch.equal(x, y) for x, y in zip(a, b))


def _steps(nets, stage: int, config, batch, steps: int) -> None:
    objective = train.StageObjective(nets, stage, config)
    optimizer = train.make_optimizer(train.set_trainable(nets, stage), 1e-3)
    for _ in range(steps):
        assert not train.train_step(objective, optimizer, batch, 1e-3).skipped


@pytest.mark.parametrize("stage", [1, 2, 3])
def test_steps_lower_the_stage_loss_and_train_only_its_networks(stage):
    """A few Adam steps lower the stage's loss on a fixed batch. Stage 3 starts, as in
    training, from networks that stages 1 and 2 have trained (10 steps each here): from random
    networks its loss is dominated by its discontinuous parts (the motion mask and the region
    R switch pixels), and on a textured batch even one step of lr 1e-5 could raise it by 4 %."""
    config = tiny_config()
    torch.manual_seed(0)
    nets = train.build_networks(config)
    batch = fixed_batch()
    if stage == 3:   # from trained stages 1 and 2 (10 steps each sufficed while stage 1
        # scored one flow direction; with both, 10 left a start whose next 8 steps rose 0.4 %)
        _steps(nets, 1, config, batch, 20)
        _steps(nets, 2, config, batch, 20)
    before = {n: params_of(getattr(nets, n)) for n in ("flow", "disp", "pose")}
    with torch.no_grad():
        loss0 = float(train.compute_stage_loss(nets, batch, stage, config)[0])
    _steps(nets, stage, config, batch, 6 if stage < 3 else 8)
    with torch.no_grad():
        loss1 = float(train.compute_stage_loss(nets, batch, stage, config)[0])
    assert loss1 < 0.97 * loss0, (loss0, loss1)
    changed = {n for n in before if not same(before[n], params_of(getattr(nets, n)))}
    assert changed == set(train.trainable_networks(stage))
    assert changed == {1: {"flow"}, 2: {"disp", "pose"}, 3: {"flow", "disp", "pose"}}[stage]


def test_stage1_options_add_their_terms():
    config = tiny_config(settings={"options.flow_both_directions": True,
                                   "options.census_weight": 1.0})
    nets = train.build_networks(config)
    total, terms = train.compute_stage_loss(nets, fixed_batch(), 1, config)
    expected = (terms["opt_ph"] + terms["opt_ph_bw"] + config.loss.lambda_sm
                * (terms["opt_sm"] + terms["opt_sm_bw"]) + terms["census"])
    assert torch.allclose(total, expected)
    assert float(terms["census"].detach()) > 0


def _stage3_without_and_with(config, changed):
    """Stage 3's ``(total, terms)`` under ``config`` and under ``changed``, for one network
    (seed 0) and one batch, without gradients; also the networks and the batch."""
    torch.manual_seed(0)
    nets = train.build_networks(config)
    batch = fixed_batch()
    with torch.no_grad():
        return (train.compute_stage_loss(nets, batch, 3, config),
                train.compute_stage_loss(nets, batch, 3, changed), nets, batch)


def test_stage3_moving_term_reaches_the_training_loss():
    """``options.lambda_move`` adds its weighted term to stage 3's total in a training step
    (and the term is logged); without it the total has no such term."""
    config = tiny_config(settings={"options.rigid_depth_gate": False})
    (total0, terms0), (total, terms), _, _ = _stage3_without_and_with(
        config, config.set("options.lambda_move", 3.0))
    assert "opt_ph_move" not in terms0 and float(terms["opt_ph_move"]) > 0
    assert torch.allclose(total, total0 + 3.0 * terms["opt_ph_move"])


def test_stage3_flow_backward_adds_stage1_loss_of_the_backward_flow():
    """``options.stage3_flow_backward`` adds stage 1's loss of ``F21`` (frames swapped,
    visibility from ``F12``) to stage 3's total, logged as ``opt_ph_bw`` / ``opt_sm_bw``; it is
    exactly :func:`udf_lib.losses.stage1_loss` of the network's own backward flow."""
    from udf_lib import losses
    from udf_lib.warp import occlusion_mask
    config = tiny_config(settings={"options.rigid_depth_gate": False})
    (total0, terms0), (total, terms), nets, batch = _stage3_without_and_with(
        config, config.set("options.stage3_flow_backward", True))
    with torch.no_grad():
        f12, f21 = nets.flow.bidirectional(batch["L1"], batch["L2"])
        p1, p2 = losses.image_pyramid(batch["L1"]), losses.image_pyramid(batch["L2"])
        expected, _ = losses.stage1_loss(p2, p1, f21, [occlusion_mask(f) for f in f12],
                                         config.loss)
    assert "opt_ph_bw" not in terms0 and float(terms["opt_ph_bw"]) > 0
    assert torch.allclose(total, total0 + expected)
    assert torch.allclose(terms["opt_ph_bw"] + config.loss.lambda_sm * terms["opt_sm_bw"],
                          expected)


@pytest.mark.parametrize("stage", [2, 3])
def test_stereo_census_reaches_the_stage_loss_and_trains_the_disparity_only(stage):
    """``options.stereo_census_weight`` adds its weighted term to stages 2 and 3 (logged as
    ``st_census``); without it there is no such term. Its gradient reaches PWC-Disp alone."""
    config = tiny_config(settings={"options.rigid_depth_gate": False})
    batch = fixed_batch()
    nets = train.build_networks(config, seed=3)
    with torch.no_grad():
        total0, terms0 = train.compute_stage_loss(nets, batch, stage, config)
    census = config.set("options.stereo_census_weight", 2.0)
    train.set_trainable(nets, stage)
    total, terms = train.compute_stage_loss(nets, batch, stage, census)
    assert "st_census" not in terms0 and float(terms["st_census"].detach()) > 0
    assert torch.allclose(total.detach(), total0 + 2.0 * terms["st_census"].detach())
    terms["st_census"].backward()
    grads = {n: any(p.grad is not None and p.grad.abs().sum() > 0
                    for p in getattr(nets, n).parameters()) for n in ("flow", "disp", "pose")}
    assert grads == {"flow": False, "disp": True, "pose": False}


def test_stereo_census_is_zero_for_the_true_disparity_of_a_shifted_pair():
    """The right image is the left one shifted 3 px to the left (a fronto-parallel plane at
    disparity 3): with ``d_L = d_R = 3`` both reconstructions are exact where they are visible,
    so the term is near 0 (only the census windows that reach into the 3 occluded border
    columns differ); one pixel off, or 3, it is a hundred times larger."""
    from udf_lib.train.options import ImagePyramids, stereo_census_term
    torch.manual_seed(0)
    wide = torch.nn.functional.avg_pool2d(torch.rand(1, 3, 40, 90), 3, 1, 1)
    left, right = wide[..., 6:86], wide[..., 9:89]      # right(x) = left(x + 3)

    def term(d: float) -> float:
        disp = torch.full((1, 2, 40, 80), d)
        return float(stereo_census_term(ImagePyramids([left], [right], []), [disp]))

    assert term(3.0) < 0.01
    assert min(term(0.0), term(2.0), term(4.0), term(6.0)) > 0.5


@pytest.mark.parametrize("criterion, open_share", [("measured", 1.0), ("closed", 0.0)])
@pytest.mark.parametrize("stage", [2, 3])
def test_the_rigid_depth_gate_changes_gradients_not_values(stage, criterion, open_share,
                                                           monkeypatch):
    """With ``options.rigid_depth_gate`` the loss is the same number. Random networks: the
    random flow explains even less than a random pose, so the measured criterion
    (:func:`udf_lib.train.options.pose_rivals_flow`) is open for every sample and every gradient
    is the ungated one; with the criterion closed for every sample (replaced here) the depth gets the
    stereo term's gradient only, which differs from the ungated gradient. MotionNet's gradient
    is the same either way. (Which one explains less is a property of these random networks:
    the tutorial ones without the feature normalisation; with it, the seed-4 flow explains one
    of the two pairs better than the pose.)"""
    from udf_lib.train import options
    if criterion == "closed":
        monkeypatch.setattr(options, "pose_rivals_flow",
                            lambda left1, *args: torch.zeros(left1.shape[0], dtype=torch.bool))
    config = tiny_config(settings={"options.rigid_depth_gate": False, **NO_FEATURE_NORM})
    gated = config.set("options.rigid_depth_gate", True)
    batch, grads, totals = fixed_batch(), {}, {}
    for name, c in (("paper", config), ("gated", gated)):
        nets = train.build_networks(c, seed=4)
        train.set_trainable(nets, stage)
        total, terms = train.compute_stage_loss(nets, batch, stage, c)
        total.backward()
        totals[name] = float(total.detach())
        grads[name] = {n: p.grad.clone() for n, p in nets.named_parameters()
                       if p.grad is not None}
        if name == "gated":
            assert float(terms["depth_gate"]) == open_share
        else:
            assert "depth_gate" not in terms
    assert totals["gated"] == pytest.approx(totals["paper"], rel=1e-6)
    disp = [n for n in grads["paper"] if n.startswith("disp.")]
    pose = [n for n in grads["paper"] if n.startswith("pose.")]
    same_disp = [torch.allclose(grads["paper"][n], grads["gated"][n], atol=1e-7) for n in disp]
    assert all(same_disp) if open_share == 1.0 else not all(same_disp)
    assert all(torch.allclose(grads["paper"][n], grads["gated"][n], atol=1e-7) for n in pose)


def _loss_and_grads(config, stage: int, mode: str):
    nets, batch = train.build_networks(config), fixed_batch()
    if mode == "channels_last":
        nets = nets.to(memory_format=torch.channels_last)
        batch = {k: v.contiguous(memory_format=torch.channels_last) if v.dim() == 4 else v
                 for k, v in batch.items()}
    elif mode == "float64":
        nets, batch = nets.double(), {k: v.double() for k, v in batch.items()}
    train.set_trainable(nets, stage)
    total, _ = train.compute_stage_loss(nets, batch, stage, config)
    total.backward()
    return float(total.detach()), {n: p.grad.double() for n, p in nets.named_parameters()
                          if p.grad is not None}


@pytest.mark.parametrize("stage", [1, 2, 3])
def test_channels_last_gives_the_same_loss_and_gradients(stage):
    """Each stage in both memory formats: the same loss; in stages 1 and 2 gradients close to a
    float64 run (a layout bug would break most tensors; a few gradients are ill-conditioned sums
    on which contiguous float32 itself is off by several percent, hence median and max bounds;
    stage 3's mask and alignment are discontinuous, so its gradients are not compared). The
    networks are the tutorial ones without the feature normalisation: with it, these random
    stage-2 networks are so ill-conditioned in float32 that channels_last's median gradient error
    against float64 was 1.2 % against contiguous float32's 0.2 % (this test, once), with
    float64 in both layouts equal; the float64 test below covers the preset itself."""
    config = tiny_config(settings=NO_FEATURE_NORM)
    f32, g32 = _loss_and_grads(config, stage, "contiguous")
    cl, gcl = _loss_and_grads(config, stage, "channels_last")
    assert cl == pytest.approx(f32, rel=1e-5)
    if stage < 3:
        _, g64 = _loss_and_grads(config, stage, "float64")
        errors = {mode: np.array([float((g[n] - ref).norm() / ref.norm()) for n, ref in g64.items()])
                  for mode, g in (("contiguous", g32), ("channels_last", gcl))}
        # channels_last is as accurate as contiguous float32 (a layout bug would break most
        # tensors); contiguous float32 itself is off float64 by up to a few tenths of a percent
        # on the median over the networks' tensors, more on a textured batch
        assert np.median(errors["contiguous"]) < 1e-2 and errors["contiguous"].max() < 0.25
        assert np.median(errors["channels_last"]) < 2 * np.median(errors["contiguous"]) + 1e-4
        assert errors["channels_last"].max() < 0.25, errors["channels_last"].max()


def _loss_and_grads_float64(config, stage: int, channels_last: bool):
    nets, batch = train.build_networks(config).double(), fixed_batch()
    batch = {k: v.double() if v.is_floating_point() else v for k, v in batch.items()}
    if channels_last:
        nets = nets.to(memory_format=torch.channels_last)
        batch = {k: v.contiguous(memory_format=torch.channels_last) if v.dim() == 4 else v
                 for k, v in batch.items()}
    train.set_trainable(nets, stage)
    total, _ = train.compute_stage_loss(nets, batch, stage, config)
    total.backward()
    return float(total.detach()), {n: p.grad for n, p in nets.named_parameters()
                                   if p.grad is not None}


@pytest.mark.parametrize("stage", [1, 2, 3])
def test_channels_last_is_the_same_computation_in_float64(stage):
    """The preset's networks (feature normalisation on) in float64: the memory format changes
    the summation order only, so loss and every gradient agree to float64 rounding (a layout bug
    would not)."""
    config = tiny_config()
    assert config.networks.flow.normalize_features and config.networks.disp.normalize_features
    total, grads = _loss_and_grads_float64(config, stage, False)
    total_cl, grads_cl = _loss_and_grads_float64(config, stage, True)
    assert total_cl == pytest.approx(total, rel=1e-12)
    assert set(grads_cl) == set(grads)
    for name, g in grads.items():
        assert float((grads_cl[name] - g).norm()) <= 1e-9 * float(g.norm()) + 1e-300, name


def test_a_channels_last_run_trains_channels_last_weights(tmp_path):
    cfg = tiny_config(steps=1, settings={"runtime.channels_last": True})
    train.run_stage(1, cfg, RAW, None, tmp_path, progress=False, log=lambda m: None)
    weights = train.load_checkpoint(tmp_path / "stage1" / "last.pt")["models"]["flow"]
    assert any(v.dim() == 4 and not v.is_contiguous() and
               v.is_contiguous(memory_format=torch.channels_last) for v in weights.values())


def test_bf16_step_runs_and_is_close_to_fp32():
    config = tiny_config()
    nets = train.build_networks(config)
    batch = fixed_batch()
    with torch.no_grad():
        fp32 = float(train.compute_stage_loss(nets, batch, 1, config)[0])
        bf16 = float(train.compute_stage_loss(nets, batch, 1, config.set("runtime.bf16", True))[0])
    assert np.isfinite(bf16) and abs(bf16 - fp32) < 0.05 * fp32


def test_stream_is_a_permutation_per_epoch_and_reproducible():
    items = train.stream_items(10, 3, 1, 0, 25)
    assert items == train.stream_items(10, 3, 1, 0, 25)
    assert items[7:19] == train.stream_items(10, 3, 1, 7, 12)
    for e in range(2):
        assert sorted(i for i, ep in items if ep == e) == list(range(10))
    assert [i for i, _ in items[:10]] != [i for i, _ in items[10:20]]
    assert items != train.stream_items(10, 3, 2, 0, 25)


def test_data_standing_makes_standing_cameras_of_the_training_batches():
    """data.standing reaches the stage's datasets: with it near 1 nearly every item of a batch
    repeats its first stereo pair; without it none does."""
    from udf_lib.train.distributed import Distributed
    from udf_lib.train.step import StageBatches
    base = TrainConfig.preset("tutorial").set("data.size", [64, 32])
    phase = base.stage(1).phases[-1]
    phase = replace(phase, width=64, height=32, batch_size=6)
    for standing in (0.0, 0.99):
        config = base.set("data.standing", standing)
        dataset, batch = StageBatches(RAW, 1, config, Distributed()).batch(phase, 0)
        assert dataset.standing == standing
        same = sum(torch.equal(batch["L1"][i], batch["L2"][i]) for i in range(6))
        assert same == 0 if standing == 0 else same >= 5


def test_config_round_trip_and_presets():
    for name in ("paper", "tutorial"):
        config = TrainConfig.preset(name)
        d = config_to_dict(config)
        assert config_from_dict(d) == config
    paper = TrainConfig.preset("paper")
    assert paper.data.size == (832, 256) and paper.networks == NetworksConfig.preset("paper")
    for s in (1, 2, 3):
        sc = paper.stage(s)
        assert (sc.steps, sc.lr, sc.warmup_steps, sc.phases) == (200_000, 1e-4, 0,
                                                                  (Phase(0, 832, 256, 4),))
    assert paper.loss == LossConfig() and not paper.options.flow_both_directions
    assert paper.schedule.stage_minutes is None      # the paper counts steps, not minutes
    # the levers of the claims are options; the paper preset keeps the paper's behaviour
    assert (paper.options.rigid_depth_gate, paper.alignment.selection,
            paper.options.disp_from_flow, paper.alignment.iterations) == (False, "paper", False, 1)
    for bad in (0, 2.0, True):
        with pytest.raises(ValueError, match="alignment.iterations"):
            paper.set("alignment.iterations", bad)
    tutorial = TrainConfig.preset("tutorial")
    assert tutorial.options.rigid_depth_gate and tutorial.options.disp_from_flow
    assert tutorial.schedule.stage_minutes == (10.0, 10.0, 10.0)
    with pytest.raises(ValueError, match="unknown configuration key 'nonsense'"):
        config_from_dict({**config_to_dict(paper), "nonsense": 1})
    with pytest.raises(ValueError, match="multiples of 8"):
        Phase(0, 65, 32, 2)
    sched = TrainConfig.preset("tutorial").stage(1)
    assert sched.lr_at(0) == pytest.approx(sched.lr / sched.warmup_steps)
    assert sched.lr_at(sched.warmup_steps) == sched.lr
    assert sched.phase_at(sched.phases[-1].start_step).width == 416


def test_cooldown_falls_linearly_to_the_final_fraction_at_the_last_step():
    sched = StageConfig(100, (Phase(0, 64, 32, 2),), lr=1e-3, warmup_steps=10,
                        cooldown_steps=40, cooldown_factor=0.1)
    assert sched.lr_at(0) == pytest.approx(1e-4)           # warm-up
    assert sched.lr_at(59) == pytest.approx(1e-3)          # last constant step
    assert sched.lr_at(60) == pytest.approx(1e-3 * (1 - 0.9 / 40))
    assert sched.lr_at(79) == pytest.approx(1e-3 * (1 - 0.9 * 20 / 40))
    assert sched.lr_at(99) == pytest.approx(1e-4)          # the final fraction
    rates = [sched.lr_at(s) for s in range(60, 100)]
    assert all(a > b for a, b in zip(rates, rates[1:]))
    assert StageConfig(100, (Phase(0, 64, 32, 2),)).lr_at(99) == 1e-4   # default: constant
    half = TrainConfig.preset("tutorial").with_stage(1, steps=100, cooldown_steps=40)
    assert half.scaled_schedule(0.5).stage(1).cooldown_steps == 20
    per_stage = TrainConfig.preset("tutorial").scaled_schedule((0.5, 0.2, 0.15))
    assert [per_stage.stage(s).steps for s in (1, 2, 3)] == [800, 300, 150]     # 1600, 1500, 1000
    # phase starts scale too: the preset switches to 416 x 128 at step 800 of 1600
    assert per_stage.stage(1).phases[1].start_step == 400
    assert per_stage.stage(1).cooldown_steps == 300
    with pytest.raises(ValueError, match="three"):
        half.scaled_schedule((0.5, 0.2))
    with pytest.raises(ValueError, match="cooldown"):
        StageConfig(10, (Phase(0, 64, 32, 2),), cooldown_steps=11)
    with pytest.raises(ValueError, match="cooldown"):
        StageConfig(10, (Phase(0, 64, 32, 2),), cooldown_factor=0.0)


def test_bf16_stages_turn_autocast_on_per_stage(monkeypatch):
    from udf_lib.pipeline import run_figure2
    config = tiny_config(steps=1, settings={"runtime.bf16": False, "runtime.bf16_stages": (1,)})
    assert [config.uses_bf16(s) for s in (1, 2, 3)] == [True, False, False]
    assert all(config.set("runtime.bf16", True).uses_bf16(s) for s in (1, 2, 3))
    with pytest.raises(ValueError, match="bf16_stages"):
        config.set("runtime.bf16_stages", (4,))
    # The CPU's capability is injected, never read from the machine: this test must give the
    # same answer on an AVX2-only laptop and on a CPU with AMX / AVX512-BF16 units.
    monkeypatch.setattr(train.objective, "native_bf16", lambda device: True)
    cpu = torch.device("cpu")
    assert [train.objective.stage_plan(s, config, cpu).bf16 for s in (1, 2, 3)] == \
        [True, False, False]
    # a CPU without bf16 matrix units stays in float32 unless bf16 is forced
    monkeypatch.setattr(train.objective, "native_bf16", lambda device: False)
    assert not train.objective.stage_plan(1, config, cpu).bf16
    assert train.objective.stage_plan(1, config.set("runtime.bf16", True), cpu).bf16
    # the plan's bf16 reaches the networks: float32 outputs, rounded as bf16 products round
    nets = train.build_networks(config)
    batch = fixed_batch()
    plan = train.objective.stage_plan(1, config, cpu)
    with torch.no_grad():
        fp32 = run_figure2(nets, batch, plan).flow12[0]
        bf16 = run_figure2(nets, batch, replace(plan, bf16=True)).flow12[0]
    assert bf16.dtype == torch.float32 and not torch.equal(bf16, fp32)
    assert torch.allclose(bf16, fp32, atol=0.05 * float(fp32.abs().max()) + 1e-3)


def read_rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return [{k: v for k, v in r.items() if k not in ("step_s", "elapsed_s")}
                for r in csv.DictReader(f)]


def test_kill_and_resume_equals_uninterrupted(tmp_path, monkeypatch):
    config = tiny_config(steps=5, phases=((0, 64, 32, 2), (3, 64, 48, 2)), checkpoint_every=2)
    a = tmp_path / "a"
    full = train.run_stage(1, config, RAW, None, a, progress=False, log=lambda m: None)
    assert full.finished and full.step == 5

    b = tmp_path / "b"
    real_step = train.train_step
    calls = {"n": 0}

    def killed_at_step_4(*args, **kw):
        calls["n"] += 1
        if calls["n"] == 4:
            raise KeyboardInterrupt  # a kill after the step-2 checkpoint and step 3
        return real_step(*args, **kw)

    monkeypatch.setattr(train.loop, "train_step", killed_at_step_4)
    with pytest.raises(KeyboardInterrupt):
        train.run_stage(1, config, RAW, None, b, progress=False, log=lambda m: None)
    assert train.load_checkpoint(b / "stage1" / "last.pt")["step"] == 2
    monkeypatch.setattr(train.loop, "train_step", real_step)
    resumed = train.run_stage(1, config, RAW, None, b, resume=True, progress=False,
                              log=lambda m: None)
    assert resumed.finished and resumed.step == 5
    ca, cb = (train.load_checkpoint(p / "stage1" / "last.pt") for p in (a, b))
    for name in ("flow", "disp", "pose"):
        for k, v in ca["models"][name].items():
            assert torch.equal(v, cb["models"][name][k]), (name, k)
    assert ca["position"] == cb["position"] == 10
    assert read_rows(a / "stage1" / "log.csv") == read_rows(b / "stage1" / "log.csv")
    # a finished stage returns at once on resume
    again = train.run_stage(1, config, RAW, None, b, resume=True, progress=False)
    assert again.finished and again.step == 5


class _Evil:
    def __init__(self, marker: str) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (Path(self.marker),))


def test_checkpoint_with_python_objects_is_refused(tmp_path):
    marker = tmp_path / "executed"
    path = tmp_path / "evil.pt"
    torch.save({"format": train.CHECKPOINT_FORMAT, "payload": _Evil(str(marker))}, path)
    with pytest.raises(train.CheckpointError, match="refused"):
        train.load_checkpoint(path)
    with pytest.raises(train.CheckpointError, match="evil.pt"):
        load_predictor(path)
    assert not marker.exists()


def test_truncated_checkpoint_and_interrupted_save(tmp_path, monkeypatch):
    config = tiny_config(steps=1)
    run = tmp_path / "run"
    train.run_stage(1, config, RAW, None, run, progress=False, log=lambda m: None)
    last = run / "stage1" / "last.pt"
    good = last.read_bytes()
    cut = tmp_path / "cut.pt"
    cut.write_bytes(good[: len(good) // 2])
    with pytest.raises(train.CheckpointError, match="cut.pt.*truncated"):
        train.load_checkpoint(cut)

    def crash_midway(obj, f, *a, **kw):
        f.write(b"PK\x03\x04 half a checkpoint")
        raise OSError("disk full")

    monkeypatch.setattr(torch, "save", crash_midway)
    with pytest.raises(OSError, match="disk full"):
        train.save_checkpoint(last, {"format": train.CHECKPOINT_FORMAT})
    monkeypatch.undo()
    assert last.read_bytes() == good
    assert train.load_checkpoint(last)["step"] == 1
    assert sorted(p.name for p in last.parent.iterdir()) == [".udf.json", "config.json", "last.pt",
                                                             "log.csv"]


def test_non_finite_losses_are_skipped_then_stop_the_run(tmp_path, monkeypatch):
    real = train.compute_stage_loss
    calls = {"n": 0}

    def nan_on_second_call(nets, batch, stage, config):
        calls["n"] += 1
        total, terms = real(nets, batch, stage, config)
        if calls["n"] == 2:
            total = total * float("nan")
            terms = {**terms, "total": total}
        return total, terms

    monkeypatch.setattr(train.objective, "compute_stage_loss", nan_on_second_call)
    run = tmp_path / "run"
    result = train.run_stage(1, tiny_config(steps=3), RAW, None, run, progress=False,
                             log=lambda m: None)
    assert result.finished and result.nonfinite == 1
    rows = read_rows(run / "stage1" / "log.csv")
    assert [r["skipped"] for r in rows] == ["0", "1", "0"]

    def always_nan(nets, batch, stage, config):
        total, terms = real(nets, batch, stage, config)
        return total * float("inf"), terms

    monkeypatch.setattr(train.objective, "compute_stage_loss", always_nan)
    nets0 = train.build_networks(tiny_config(), seed=1)
    with pytest.raises(train.NonFiniteLossError, match="3 consecutive non-finite"):
        train.run_stage(1, tiny_config(steps=10, settings={"runtime.max_nonfinite": 3}), RAW,
                        None, tmp_path / "nan", progress=False, log=lambda m: None)
    ckpt = train.load_checkpoint(tmp_path / "nan" / "stage1" / "last.pt")
    assert ckpt["step"] == 3 and ckpt["nonfinite"] == 3
    for k, v in nets0.flow.state_dict().items():  # never updated
        assert torch.equal(v, ckpt["models"]["flow"][k])


def test_stages_chain_through_best_checkpoints_and_load_predictor(tmp_path, small_val):
    config = tiny_config(steps=2)
    results = train.run_all(config, RAW, small_val, tmp_path / "run", progress=False,
                            log=lambda m: None)
    assert [r.step for r in results] == [2, 2, 2]
    s1 = train.load_checkpoint(results[0].best_checkpoint)
    s2 = train.load_checkpoint(tmp_path / "run" / "stage2" / "last.pt")
    for k, v in s1["models"]["flow"].items():  # stage 2 kept stage 1's flow
        assert torch.equal(v, s2["models"]["flow"][k])
    for stage in (1, 2, 3):
        folder = tmp_path / "run" / f"stage{stage}"
        assert {"best.pt", "last.pt", "log.csv", "val.csv", "val_000002.png"} <= {
            p.name for p in folder.iterdir()}
    predictor = load_predictor(tmp_path / "run" / "stage1" / "best.pt")
    assert predictor.disp_net is None and predictor.size == (64, 32)
    predictor = load_predictor(tmp_path / "run")
    assert predictor.align and predictor.pose_net is not None


def test_validation_score_of_a_diverged_network_is_infinite():
    assert train.validation_score(3, {"flow.fl_all": 0.5, "disp.d1_all": 0.25}) == 0.75
    assert train.validation_score(1, {"flow.epe_noc": math.nan}) == math.inf


@pytest.mark.parametrize("lr", [1e-3, 10.0])
def test_stage3_validates_its_starting_point(tmp_path, small_val, lr):
    """Stage 3 starts from trained networks: it validates them at step 0, and best.pt is the
    best of all its validations, the start included (lr 10 wrecks or stalls the networks, so
    the start must win); stage 2 (fresh disparity and pose networks) does not."""
    config = tiny_config(steps=2)
    config = config.with_stage(3, val_every=1, lr=lr)
    train.run_all(config, RAW, small_val, tmp_path / "run", progress=False, log=lambda m: None)
    with open(tmp_path / "run" / "stage3" / "val.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["step"]) for r in rows] == [0, 1, 2]
    scores = [float(r["score"]) for r in rows]
    best = train.load_checkpoint(tmp_path / "run" / "stage3" / "best.pt")
    assert best["best"]["step"] == scores.index(min(scores))
    if lr == 10.0:
        assert best["best"]["step"] == 0
    with open(tmp_path / "run" / "stage2" / "val.csv", newline="") as f:
        assert [int(r["step"]) for r in csv.DictReader(f)] == [2]


def test_cli_train_from_a_json_config_stops_and_resumes(tmp_path, capsys):
    config_file = tmp_path / "tiny.json"
    config_file.write_text(json.dumps(config_to_dict(tiny_config(steps=3))))
    args = ["train", "--stage", "1", "--config", str(config_file), "--data", str(RAW),
            "--no-val", "--out", str(tmp_path / "run"), "--no-progress", "--seed", "5"]
    assert cli_main(args + ["--max-steps", "1"]) == 0
    ckpt = train.load_checkpoint(tmp_path / "run" / "stage1" / "last.pt")
    assert (ckpt["step"], ckpt["finished"], ckpt["config"]["runtime"]["seed"]) == (1, False, 5)
    assert cli_main(args + ["--resume"]) == 0
    ckpt = train.load_checkpoint(tmp_path / "run" / "stage1" / "last.pt")
    assert (ckpt["step"], ckpt["finished"]) == (3, True)
    saved = load_config(str(tmp_path / "run" / "stage1" / "config.json"))
    assert saved == tiny_config(steps=3).set("runtime.seed", 5)
    assert cli_main(["train", "--stage", "1", "--config", "nonsense"]) == 2
    assert "nonsense" in capsys.readouterr().err


def test_cli_train_splits(tmp_path, capsys):
    """--split odometry trains on sequences 00-08 of an odometry folder; --split paper leaves
    out the raw drives of KITTI 2015 training frames (here the only drive: a clear error)."""
    config_file = tmp_path / "tiny.json"
    config_file.write_text(json.dumps(config_to_dict(tiny_config(steps=1))))
    odo = tmp_path / "odo"
    for seq in (0, 8, 9):
        assert cli_main(["render", "odometry", str(odo), "--size", "64x32", "--count", "2",
                         "--sequence", str(seq), "--no-progress"]) == 0
    args = ["train", "--stage", "1", "--config", str(config_file), "--no-val", "--no-progress"]
    for seq in range(1, 8):       # the sequences 00-08 must all exist
        shutil.copytree(odo / "sequences" / "00", odo / "sequences" / f"{seq:02d}")
    assert cli_main(args + ["--data", str(odo), "--split", "odometry", "--out",
                            str(tmp_path / "run")]) == 0
    assert load_config(str(tmp_path / "run" / "stage1" / "config.json")).data.split == "odometry"
    assert TrainConfig.preset("paper").data.split == "paper"
    assert TrainConfig.preset("tutorial").data.split == "all"
    raw = tmp_path / "raw"
    assert cli_main(["render", "raw", str(raw), "--size", "64x32", "--count", "2", "--drive",
                     "5", "--no-progress"]) == 0
    capsys.readouterr()
    assert cli_main(args + ["--data", str(raw), "--split", "paper", "--out",
                            str(tmp_path / "run2")]) == 2
    assert "left out by split='paper'" in capsys.readouterr().err
    with pytest.raises(ValueError, match="split must be one of"):
        TrainConfig.preset("paper").set("data.split", "eigen")


def test_cli_train_reports_bad_input(tmp_path, capsys):
    code = cli_main(["train", "--stage", "2", "--init", str(tmp_path / "missing.pt"),
                     "--out", str(tmp_path / "run"), "--no-progress"])
    assert code == 2
    assert "missing.pt" in capsys.readouterr().err


def test_demo_smoke_writes_a_report(tmp_path, small_val):
    report = run_demo(tmp_path / "demo", fast=True, progress=False, data=(RAW, small_val),
                      log=lambda m: None)
    text = report.read_text()
    assert "zero prediction" in text and "udf, demo" in text and "OpenCV" in text
    assert (tmp_path / "demo" / "loss_curves.png").is_file()
    assert os.path.exists(tmp_path / "demo" / "run" / "stage3" / "best.pt")


def test_demo_report_says_when_a_stage_kept_its_start(tmp_path):
    from udf_lib.demo import _kept_start_notes

    kept = train.StageResult(3, tmp_path, 200, True, {"score": 0.906, "step": 0})
    trained = train.StageResult(2, tmp_path, 300, True, {"score": 0.353, "step": 300})
    notes = "\n".join(_kept_start_notes([trained, kept]))
    assert "Stage 3 never beat its starting point" in notes and "0.9060 at step 0" in notes
    assert "Stage 2" not in notes
    assert _kept_start_notes([trained, train.StageResult(1, tmp_path, 1, True, {})]) == []


def test_a_non_finite_gradient_skips_the_update_and_keeps_the_weights():
    """A finite loss whose gradient is infinite (sqrt at 0: what a bf16 overflow in the backward
    pass produces) must not reach the weights."""
    from udf_lib.train import train_step

    class Objective(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.w = torch.nn.Parameter(torch.ones(3))

        def forward(self, batch):
            total = torch.sqrt(self.w - self.w.detach()).sum()      # value 0, gradient inf
            return total, {"total": total}

    obj = Objective()
    opt = torch.optim.Adam(obj.parameters(), lr=0.1)
    result = train_step(obj, opt, {}, lr=0.1)
    assert result.skipped and result.terms["total"] == 0.0
    assert torch.equal(obj.w.detach(), torch.ones(3))


def test_stage1_from_an_init_continues_that_flow_network(tmp_path):
    config = tiny_config(steps=1)
    train.run_stage(1, config, RAW, None, tmp_path / "a", progress=False, log=lambda m: None)
    first = train.load_checkpoint(tmp_path / "a" / "stage1" / "last.pt")["models"]["flow"]
    train.run_stage(1, config, RAW, None, tmp_path / "b", init=tmp_path / "a" / "stage1" / "last.pt",
                    progress=False, log=lambda m: None)
    fresh = train.build_networks(config, seed=config.runtime.seed + 1).flow.state_dict()
    second = train.load_checkpoint(tmp_path / "b" / "stage1" / "last.pt")["models"]["flow"]
    moved_from_init = max(float((second[k] - v).abs().max()) for k, v in first.items())
    moved_from_fresh = max(float((second[k] - v).abs().max()) for k, v in fresh.items())
    # one Adam step moves each weight by at most ~lr (1e-3) from where it started
    assert 0 < moved_from_init <= 1.5e-3 < moved_from_fresh


@pytest.mark.parametrize("from_flow", [False, True])
def test_stage2_disp_starts_from_the_flow_network_only_when_asked(tmp_path, from_flow):
    """``options.disp_from_flow``: stage 2's PWC-Disp starts as the stage-1 PWC-Flow (its
    pyramid copied, its decoders restricted to the cost volume's middle row); off, as the
    paper, from its own random initialisation."""
    config = tiny_config(steps=1, settings={"options.disp_from_flow": from_flow})
    train.run_stage(1, config, RAW, None, tmp_path, progress=False, log=lambda m: None)
    train.run_stage(2, config, RAW, None, tmp_path, progress=False, log=lambda m: None)
    flow1 = train.load_checkpoint(tmp_path / "stage1" / "last.pt")["models"]["flow"]
    models = train.load_checkpoint(tmp_path / "stage2" / "last.pt")["models"]
    pyramid = {k[len("pyramid."):]: v for k, v in models["disp"].items()
               if k.startswith("pyramid.")}
    flow_pyramid = {k[len("pyramid."):]: v for k, v in flow1.items() if k.startswith("pyramid.")}
    assert pyramid.keys() == flow_pyramid.keys() and pyramid
    gap = max(float((pyramid[k] - v).abs().max()) for k, v in flow_pyramid.items())
    if from_flow:        # one Adam step (lr 1e-3) from the copy; flow untouched
        assert 0 < gap <= 1.5e-3
    else:                # independent random initialisations
        assert gap > 0.05
    assert all(torch.equal(models["flow"][k], v) for k, v in flow1.items())
    # the decoders start from the flow's too: its coarsest decoder's first conv is the flow's on
    # the cost volume's middle row, one Adam step away; otherwise unrelated
    w = models["disp"]["left.decoders.5.c1.0.weight"]
    r = 4                                      # the cost volume's search radius
    middle = flow1["flow.decoders.5.c1.0.weight"][:, r * (2 * r + 1):(r + 1) * (2 * r + 1)]
    step = float((w - middle).abs().max())
    assert (step <= 1.5e-3) if from_flow else step > 0.05, step


def test_stage3_init_from_a_stage1_export_says_what_it_lacks(tmp_path):
    """It used to say 'its disp network does not fit the config'."""
    config = tiny_config(steps=1)
    train.run_stage(1, config, RAW, None, tmp_path / "a", progress=False, log=lambda m: None)
    export_checkpoint(tmp_path / "a" / "stage1" / "last.pt", tmp_path / "s1.pt")
    with pytest.raises(train.CheckpointError, match=r"s1.pt: holds no disp or pose network \(an "
                                                    r"export of a stage-1 checkpoint, trained: "
                                                    r"flow\); stage 3 starts from a stage-2 "
                                                    r"checkpoint"):
        train.run_stage(3, config, RAW, None, tmp_path / "b", init=tmp_path / "s1.pt",
                        progress=False, log=lambda m: None)


def test_an_exported_last_pt_is_not_resumed(tmp_path):
    """It used to raise KeyError: 'optimizer'."""
    config = tiny_config(steps=2)
    run = tmp_path / "run"
    train.run_stage(1, config, RAW, None, run, max_steps=1, progress=False, log=lambda m: None)
    last = run / "stage1" / "last.pt"
    export_checkpoint(last, last)
    with pytest.raises(train.CheckpointError, match="last.pt: an exported checkpoint .*cannot "
                                                    "be resumed"):
        train.run_stage(1, config, RAW, None, run, resume=True, progress=False,
                        log=lambda m: None)


def test_a_save_killed_midway_leaves_no_temp_file_for_long(tmp_path):
    """A kill -9 during a checkpoint save left .last.pt.XXXXXXXX.tmp (15 MB) that no later run
    removed; the next run of the stage removes it before writing (other files stay)."""
    config = tiny_config(steps=2)
    run = tmp_path / "run"
    train.run_stage(1, config, RAW, None, run, max_steps=1, progress=False, log=lambda m: None)
    stale = run / "stage1" / ".last.pt.k3x9_q2z.tmp"
    stale.write_bytes(b"PK\x03\x04 half a checkpoint")
    kept = run / "stage1" / "notes.tmp"
    kept.write_text("not an atomic write's\n")
    train.run_stage(1, config, RAW, None, run, resume=True, progress=False, log=lambda m: None)
    assert not stale.exists() and kept.exists()


