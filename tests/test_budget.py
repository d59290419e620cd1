"""Tests of udf_lib.budget (planning a stage to a time budget) and of its use by run_stage, and
of the learning diagnostics (udf_lib.evaluate.diagnostics) against analytic truths and the
rendered ground truth."""
from __future__ import annotations

import json
from dataclasses import replace

import pytest
import torch

from udf_lib import budget, train
from udf_lib.demo import DATA_SAMPLES
from udf_lib.evaluate import GroundTruthPredictor, ZeroPredictor, evaluate_kitti2015
from udf_lib.evaluate.diagnostics import (GRAD_THRESHOLD, disparity_diagnostics, epe_vs_zero,
                                          flow_diagnostics, image_gradient)
from udf_lib.evaluate.predictors import make_predictor
from udf_lib.train_config import Phase, StageConfig, TrainConfig

RAW = DATA_SAMPLES / "raw"
VAL = DATA_SAMPLES / "kitti2015"

pytestmark = pytest.mark.usefixtures("one_thread")

TWO_PHASES = StageConfig(1000, (Phase(0, 208, 64, 8), Phase(400, 416, 128, 4)),
                         val_every=250)
TIMES = {"208x64x8": 0.5, "416x128x4": 1.0}


def test_phase_steps_and_validations_count_the_schedule():
    assert [(budget.phase_key(p), n) for p, n in budget.phase_steps(TWO_PHASES)] == [
        ("208x64x8", 400), ("416x128x4", 600)]
    assert budget.validations(TWO_PHASES) == 4                       # 250, 500, 750, 1000
    assert budget.validations(replace(TWO_PHASES, steps=1001)) == 5  # ... and the end
    assert budget.validations(TWO_PHASES, at_start=True) == 5
    assert budget.validations(replace(TWO_PHASES, val_every=0)) == 1
    short = replace(TWO_PHASES, steps=300)   # the second phase never starts
    assert [n for _, n in budget.phase_steps(short)] == [300, 0]


def test_plan_factor_solves_the_budget_equation():
    # 400 * 0.5 + 600 * 1.0 = 800 s of steps, 4 validations of 10 s: f = (300 - 40) / 800
    f = budget.plan_factor(TWO_PHASES, 300.0, TIMES, 10.0, margin=1.0)
    assert f == pytest.approx(260 / 800)
    assert budget.plan_factor(TWO_PHASES, 300.0, TIMES, 10.0, margin=0.5) == \
        pytest.approx(110 / 800)
    assert budget.plan_factor(TWO_PHASES, 1e6, TIMES, 10.0) == 1.0       # never longer
    assert budget.plan_factor(TWO_PHASES, 1.0, TIMES, 10.0) == 1 / 1000  # at least a step
    assert budget.predicted_seconds(TWO_PHASES, TIMES, 10.0) == pytest.approx(840.0)
    with pytest.raises(ValueError, match="416x128x4"):
        budget.plan_factor(TWO_PHASES, 300.0, {"208x64x8": 0.5}, 10.0)


def test_a_scaled_schedule_fits_the_budget_it_was_planned_for():
    config = TrainConfig.preset("tutorial")
    full = budget.predicted_seconds(config.stage(1), TIMES, 10.0)
    for seconds in (0.3 * full, 0.6 * full, 0.9 * full):
        f = budget.plan_factor(config.stage(1), seconds, TIMES, 10.0, margin=1.0)
        assert f < 1
        planned = config.scaled_schedule((f, 1.0, 1.0)).stage(1)
        assert planned.steps == pytest.approx(config.stage(1).steps * f, abs=1)
        # rounding of the step counts and intervals moves the prediction by a few steps
        assert budget.predicted_seconds(planned, TIMES, 10.0) == pytest.approx(seconds, rel=0.04)
        assert [p.width for p in planned.phases] == [208, 416]   # the curriculum stays
        assert planned.cooldown_steps == round(config.stage(1).cooldown_steps * f)


def small_config(steps: int = 40) -> TrainConfig:
    stage = StageConfig(steps, (Phase(0, 64, 32, 2), Phase(steps // 2, 128, 32, 2)), lr=1e-3,
                        val_every=steps // 2, checkpoint_every=100, cooldown_steps=steps // 4)
    config = TrainConfig.preset("tutorial")
    for path, value in {"data.size": (128, 32), "networks.flow.width": 0.25,
                        "networks.disp.width": 0.25, "networks.pose.width": 0.25,
                        "schedule.stage1": stage, "schedule.stage2": stage,
                        "schedule.stage3": stage, "runtime.bf16_stages": ()}.items():
        config = config.set(path, value)
    return config


def test_measuring_leaves_the_networks_and_the_random_state_alone(small_val):
    config = small_config()
    nets = train.build_networks(config, seed=3)
    before = {k: v.clone() for k, v in nets.flow.state_dict().items()}
    torch.manual_seed(7)
    expected = torch.rand(3)
    torch.manual_seed(7)
    times, validation = train.measure_stage(nets, 1, config, RAW, small_val,
                                            torch.device("cpu"), steps=1)
    assert torch.equal(torch.rand(3), expected)
    assert all(torch.equal(v, nets.flow.state_dict()[k]) for k, v in before.items())
    assert set(times) == {"64x32x2", "128x32x2"} and all(t > 0 for t in times.values())
    assert validation > 0


def test_a_planned_stage_shrinks_its_schedule_to_the_budget_and_says_so(tmp_path, small_val,
                                                                        monkeypatch):
    """Given far less time than 400 steps need, the plan keeps the curriculum and the
    cool-down, scales them down, writes plan.json, and the run finishes its (shorter) schedule.
    The machine's times are stated (pessimistic ones: this test's steps take less), so that the
    plan is known and the run's clock never cuts it short on a loaded machine."""
    times = {"64x32x2": 0.4, "128x32x2": 0.8}     # about twice this test's steps, idle
    monkeypatch.setattr(train.planning, "measure_stage", lambda *a, **k: (times, 1.0))
    # the run would find itself faster than these times and grow its plan: re-planning is
    # tested on its own below
    monkeypatch.setattr(train.loop, "_replanned", lambda *a, **k: None)
    config = small_config(steps=400)
    lines: list[str] = []
    result = train.run_stage(1, config, RAW, small_val, tmp_path / "run", seconds=40.0,
                             plan=True, progress=False, log=lines.append)
    plan = json.loads((tmp_path / "run" / "stage1" / "plan.json").read_text())
    expected = budget.plan_factor(config.stage(1), 40.0 - plan["measure_s"], times, 1.0)
    assert plan["factor"] <= expected and plan["factor"] > 0.9 * expected
    assert plan["scheduled_steps"] == 400 and 1 <= plan["planned_steps"] < 400
    assert plan["predicted_s"] <= 40.0
    assert any(line.startswith("stage 1: plan") for line in lines)
    ckpt = train.load_checkpoint(tmp_path / "run" / "stage1" / "last.pt")
    sched = ckpt["config"]["schedule"]["stage1"]
    assert sched["steps"] == plan["planned_steps"] and len(sched["phases"]) in (1, 2)
    assert result.step == plan["planned_steps"] and result.finished
    assert not (tmp_path / "run" / "stage1" / "replans.json").exists()


def test_rescaling_the_rest_of_a_schedule_keeps_its_shape():
    """The steps done stay; the rest is mapped by s -> step + f (s - step), shorter or longer:
    the later phase starts, the end and the cool-down; the rate at the current step is unchanged
    and the last step still reaches lr * cooldown_factor."""
    sched = replace(TWO_PHASES, lr=1e-3, warmup_steps=20, cooldown_steps=300)
    for step, f in ((100, 0.5), (500, 0.5), (850, 0.2), (999, 0.5), (100, 1.5), (800, 2.0)):
        new = sched.rest_scaled(step, f)
        assert new.steps == step + max(1, round(f * (1000 - step)))
        assert new.cooldown_steps == min(new.steps, round(f * 300))
        switch = 400 if step >= 400 else step + round(f * (400 - step))
        assert [p.start_step for p in new.phases] == [0, switch]
        if step < 700:   # before the cool-down the rates of the steps done are unchanged
            assert [sched.lr_at(s) for s in range(step)] == [new.lr_at(s) for s in range(step)]
        one_step = 1e-3 * (1 - sched.cooldown_factor) / new.cooldown_steps   # of the new one
        assert new.lr_at(step) == pytest.approx(sched.lr_at(step), abs=1.01 * one_step)
        assert new.lr_at(new.steps - 1) == pytest.approx(1e-4)
        assert (new.val_every, new.warmup_steps) == (250, 20)
    assert sched.rest_scaled(100, 1.0) == sched
    for bad in ((100, 0.0), (100, -1.0), (1000, 0.5), (-1, 0.5)):
        with pytest.raises(ValueError, match="rest_scaled"):
            sched.rest_scaled(*bad)


def test_replan_factor_solves_the_budget_equation_for_the_rest():
    # at step 500: 500 steps of 1.0 s and 2 validations of 10 s ahead
    train_s, val_s = budget.remaining_seconds(TWO_PHASES, 500, TIMES, 10.0)
    assert (train_s, val_s) == (500.0, 20.0)
    assert budget.remaining_seconds(TWO_PHASES, 0, TIMES, 10.0) == (800.0, 40.0)
    # twice as slow as planned, 420 s left: 2 (f 500 + 20) = 420 -> f = 0.38
    assert budget.replan_factor(TWO_PHASES, 500, TIMES, 10.0, 2.0, 420.0, 1000,
                                margin=1.0) == pytest.approx(0.38)
    assert budget.replan_factor(TWO_PHASES, 500, TIMES, 10.0, 5.0, 1.0, 1000) == 1 / 500
    # four times as fast, 420 s left: (f 500 + 20) / 4 = 420 -> f = 3.32, but a plan of a
    # 1000-step recipe never grows beyond it; of a 3000-step recipe it may
    assert budget.replan_factor(TWO_PHASES, 500, TIMES, 10.0, 0.25, 420.0, 1000,
                                margin=1.0) == 1.0
    assert budget.replan_factor(TWO_PHASES, 500, TIMES, 10.0, 0.25, 420.0, 3000,
                                margin=1.0) == pytest.approx(3.32)
    assert budget.replan_factor(TWO_PHASES, 500, TIMES, 10.0, 0.25, 1e6, 3000) == 5.0
    with pytest.raises(ValueError, match="slowdown"):
        budget.replan_factor(TWO_PHASES, 500, TIMES, 10.0, 0.0, 100.0, 1000)


def test_a_replan_looks_every_few_steps_and_both_ways():
    """_replanned: nothing before a full window, off the checking steps, or when the rest fits;
    a slow host shrinks the rest, a fast one grows it up to the recipe's steps."""
    from collections import deque

    from udf_lib.train.loop import REPLAN_EVERY, REPLAN_WINDOW, _replanned

    sched = replace(TWO_PHASES, val_every=0)
    plan = budget.StagePlan(stage=1, budget_s=900.0, factor=0.5, scheduled_steps=2000,
                            planned_steps=1000, step_seconds=TIMES, validation_s=10.0,
                            validations=1, predicted_s=850.0, measure_s=5.0)

    def recent(slowdown):
        return deque([(0.5 * slowdown, 0.5)] * REPLAN_WINDOW, maxlen=REPLAN_WINDOW)

    step = 4 * REPLAN_EVERY   # 100, in the first phase: 300 x 0.5 s + 600 x 1.0 s = 750 s ahead
    fits = (750 + 10) / 0.92   # the rest fills the budget's margin exactly
    assert _replanned(sched, step, plan, recent(1.0), fits) is None
    assert _replanned(sched, step + 1, plan, recent(3.0), fits) is None
    assert _replanned(sched, step, plan, deque(list(recent(3.0))[1:]), fits) is None
    slow, record = _replanned(sched, step, plan, recent(2.0), fits)
    assert record.factor == pytest.approx((760 / 2 - 10) / 750, rel=1e-3) and record.slowdown == 2
    assert slow.steps == record.steps_after < 1000 and record.steps_before == 1000
    fast, record = _replanned(sched, step, plan, recent(0.5), fits)
    assert fast.steps == record.steps_after == 100 + round(record.factor * 900) > 1000
    huge, record = _replanned(sched, step, plan, recent(0.01), 1e6)
    assert huge.steps == 2000   # the recipe's own length, not more


def test_a_run_slower_than_its_plan_shortens_the_rest_and_still_cools_down(tmp_path, small_val,
                                                                           monkeypatch):
    """The plan is told steps take 0.01 s; each takes at least 0.05 s (a host that slowed
    down after the plan measured it). The run notices within its first steps, shortens the
    rest of the schedule (replans.json, a log line), and finishes it, cool-down included,
    before its clock runs out; without the re-plan the clock would stop it mid-schedule."""
    import time as _time

    times = {"64x32x2": 0.01, "128x32x2": 0.01}
    monkeypatch.setattr(train.planning, "measure_stage", lambda *a, **k: (times, 0.05))
    real_step = train.loop.train_step

    def slow_step(*args, **kwargs):
        out = real_step(*args, **kwargs)
        _time.sleep(0.05)
        return out

    monkeypatch.setattr(train.loop, "train_step", slow_step)
    # a short window, so that a loaded host (real steps of 0.2 s beside the 0.05 s sleep) still
    # re-plans well before the clock ends: with the 50-step window it failed to reach one there
    monkeypatch.setattr(train.loop, "REPLAN_WINDOW", 10)
    monkeypatch.setattr(train.loop, "REPLAN_EVERY", 5)
    config = small_config(steps=400)
    result = train.run_stage(1, config, RAW, small_val, tmp_path / "run", seconds=12.0,
                             plan=True, progress=False, log=lambda m: None)
    folder = tmp_path / "run" / "stage1"
    assert json.loads((folder / "plan.json").read_text())["planned_steps"] == 400
    replans = json.loads((folder / "replans.json").read_text())
    assert replans and replans[0]["slowdown"] > 3 and replans[0]["step"] % train.loop.REPLAN_EVERY == 0
    # the first re-plan shortens; a later one may lengthen again where the loaded host sped up
    # (both ways by design), never beyond the recipe's 400 steps
    assert replans[0]["steps_after"] < replans[0]["steps_before"]
    assert all(r["steps_after"] < 400 for r in replans)
    assert result.finished and result.step == replans[-1]["steps_after"] < 400
    sched = train.load_checkpoint(folder / "last.pt")["config"]["schedule"]["stage1"]
    assert sched["steps"] == result.step
    import csv
    with open(folder / "log.csv", newline="") as f:
        last = list(csv.DictReader(f))[-1]
    assert float(last["lr"]) == pytest.approx(1e-3 * config.stage(1).cooldown_factor)


def test_without_a_plan_the_clock_only_stops_the_run(tmp_path):
    config = small_config(steps=400)
    result = train.run_stage(1, config, RAW, None, tmp_path / "run", seconds=2.0, plan=False,
                             progress=False, log=lambda m: None)
    assert not (tmp_path / "run" / "stage1" / "plan.json").exists()
    assert result.step < 400 and not result.finished


# ------------------------------------------------------------------------------ diagnostics


def test_image_gradient_of_a_ramp_is_its_slope():
    x = torch.arange(40, dtype=torch.float32) * 0.01       # 0.01 per pixel, horizontally
    img = x.view(1, 1, 1, 40).expand(1, 3, 20, 40).clone()
    g = image_gradient(img)
    assert g.shape == (1, 1, 20, 40)
    assert torch.allclose(g[..., 1:-1], torch.full_like(g[..., 1:-1], 0.01), atol=1e-6)
    assert image_gradient(torch.full((1, 3, 8, 8), 0.5)).abs().max() == 0


def test_diagnostics_of_the_truth_and_of_zero_flow():
    """The ground truth predicts exactly the true magnitude, zero flow none; zero flow's EPE-noc
    is the true magnitude (the identity the ratio rests on)."""
    truth = flow_diagnostics(GroundTruthPredictor(), VAL, (416, 128))
    zero = flow_diagnostics(ZeroPredictor(), VAL, (416, 128))
    assert truth["flow.mag_pred"] == pytest.approx(truth["flow.mag_true"], rel=1e-6)
    assert zero["flow.mag_pred"] == 0.0 and zero["flow.mag_true"] == truth["flow.mag_true"]
    z = evaluate_kitti2015(ZeroPredictor(), VAL, size=(416, 128), progress=False)
    assert z["flow.epe_noc"] == pytest.approx(truth["flow.mag_true"], rel=1e-5)
    assert epe_vs_zero(z, z) == 1.0
    # textured world: most pixels give the photometric term a gradient, not all (out of view)
    assert 0.5 < truth["flow.grad_fraction"] < zero["flow.grad_fraction"] <= 1.0
    assert GRAD_THRESHOLD == 1 / 255


def test_validation_logs_the_diagnostics(tmp_path, small_val):
    config = small_config(steps=2)
    train.run_stage(1, config, RAW, small_val, tmp_path / "run", progress=False,
                    log=lambda m: None)
    import csv
    with open(tmp_path / "run" / "stage1" / "val.csv", newline="") as f:
        row = list(csv.DictReader(f))[-1]
    z = evaluate_kitti2015(ZeroPredictor(), small_val, size=(128, 32), progress=False)
    assert float(row["flow.epe_noc_vs_zero"]) == pytest.approx(
        float(row["flow.epe_noc"]) / z["flow.epe_noc"], rel=1e-6)
    assert float(row["flow.mag_true"]) == pytest.approx(z["flow.epe_noc"], rel=1e-5)
    assert 0 <= float(row["flow.grad_fraction"]) <= 1
    line = train.diagnosis_line({k: float(v) for k, v in row.items()})
    assert "of zero flow's" in line and "px vs true" in line


def test_right_image_use_tells_a_matcher_from_a_layout_predictor(small_val):
    """The ground truth does not depend on the right image (a pure layout predictor: 0); OpenCV
    SGBM matches, so with the left image as the right one it finds (almost) zero disparity (1)."""
    truth = disparity_diagnostics(GroundTruthPredictor(), small_val, (128, 32))
    assert truth["disp.right_use"] == 0.0
    sgbm = disparity_diagnostics(make_predictor("sgbm"), small_val, (416, 128))
    assert sgbm["disp.right_use"] > 0.8


def test_stage2_validation_logs_the_right_image_use(tmp_path, small_val):
    config = small_config(steps=2)
    for stage in (1, 2):
        train.run_stage(stage, config, RAW, small_val, tmp_path / "run", progress=False,
                        log=lambda m: None)
    import csv
    with open(tmp_path / "run" / "stage2" / "val.csv", newline="") as f:
        row = list(csv.DictReader(f))[-1]
    assert 0 <= float(row["disp.right_use"]) < 10
    line = train.diagnosis_line({k: float(v) for k, v in row.items()})
    assert "use of the right image" in line


def test_the_demo_report_states_each_replan(tmp_path):
    from udf_lib.demo import _plan_lines

    folder = tmp_path / "stage1"
    folder.mkdir()
    plan = budget.StagePlan(stage=1, budget_s=600.0, factor=0.5, scheduled_steps=1600,
                            planned_steps=800, step_seconds={"208x64x8": 0.45}, validation_s=8.0,
                            validations=5, predicted_s=550.0, measure_s=12.0)
    (folder / "plan.json").write_text(json.dumps(plan.to_dict()))
    replan = budget.Replan(step=500, slowdown=1.35, seconds_left=220.0, factor=0.71,
                           steps_before=800, steps_after=713)
    (folder / "replans.json").write_text(json.dumps([replan.to_dict()]))
    lines = _plan_lines([train.StageResult(1, folder, 713, True, {})])
    assert any("plan 800 of 1600" in line for line in lines)
    assert any("step 500" in line and "1.35x" in line and "800 -> 713" in line for line in lines)


def test_the_demo_report_sums_up_many_replans(tmp_path):
    from udf_lib.demo import _plan_lines

    folder = tmp_path / "stage1"
    folder.mkdir()
    records = [budget.Replan(step=25 * (i + 2), slowdown=s, seconds_left=300.0 - 10 * i,
                             factor=f, steps_before=b, steps_after=a)
               for i, (s, f, b, a) in enumerate([(1.3, 0.8, 769, 627), (1.1, 1.1, 627, 660),
                                                  (1.8, 0.9, 660, 610), (0.9, 1.06, 610, 606)])]
    (folder / "replans.json").write_text(json.dumps([x.to_dict() for x in records]))
    lines = _plan_lines([train.StageResult(1, folder, 606, True, {})])
    assert len([x for x in lines if "re-planned" in x]) == 1
    line = next(x for x in lines if "re-planned" in x)
    assert "4 times between steps 50 and 125" in line and "0.90-1.80x" in line
    assert "769 -> 606 steps" in line and "stage1/replans.json" in line
