"""The one reader of a stage's CSV logs (udf_lib.train.read_log), what writes them
(udf_lib.train.records.StageLog), and the notebooks' live training view built on them
(udf_lib.widgets.training)."""
from __future__ import annotations

import json

import matplotlib
import pytest
import torch

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from udf_lib.demo import DATA_SAMPLES, demo_config  # noqa: E402
from udf_lib.train import read_log  # noqa: E402
from udf_lib.train.records import StageLog  # noqa: E402
from udf_lib.train_config import Phase, config_from_dict  # noqa: E402
from udf_lib.widgets.training import draw_log, train_live  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_thread")

PHASE = Phase(0, 64, 32, 2)


def write_log(folder, rows, step=0, validations=(), main=True):
    log = StageLog(folder, 1, 10, step, main, validates=True, progress=False)
    for row in rows:
        log.step(row, {k: v for k, v in row.items() if k == "total"}, PHASE, 0.5)
    for step, metrics in validations:
        log.validation(step, metrics)
    log.close()


def test_read_log_gives_floats_and_no_rows_without_a_file(tmp_path):
    write_log(tmp_path, [{"step": 1, "width": 64, "total": 0.5},
                         {"step": 2, "width": 64, "total": 0.25}],
              validations=[(2, {"score": 1.5, "flow.epe_noc": 3.25})])
    rows = read_log(tmp_path / "log.csv")
    assert rows == [{"step": 1.0, "width": 64.0, "total": 0.5},
                    {"step": 2.0, "width": 64.0, "total": 0.25}]
    assert all(type(v) is float for r in rows for v in r.values())
    assert read_log(tmp_path / "val.csv") == [{"step": 2.0, "score": 1.5, "flow.epe_noc": 3.25}]
    assert read_log(tmp_path / "missing.csv") == []


def test_an_empty_cell_is_left_out_of_its_row_and_a_zero_is_kept(tmp_path):
    """The first row sets the columns: a cell a later row did not log is empty in the file and
    absent from that row (not 0), a key first logged later is not written, a logged 0 stays."""
    write_log(tmp_path, [{"step": 1, "total": 0.5, "con_gate": 0.0},
                         {"step": 2, "total": 0.25, "depth_gate": 1.0}])
    assert read_log(tmp_path / "log.csv") == [{"step": 1.0, "total": 0.5, "con_gate": 0.0},
                                              {"step": 2.0, "total": 0.25}]


def test_a_resumed_log_keeps_the_rows_up_to_its_step_and_other_ranks_write_nothing(tmp_path):
    write_log(tmp_path, [{"step": s, "total": 1.0 / s} for s in (1, 2, 3)],
              validations=[(2, {"score": 2.0}), (3, {"score": 1.0})])
    write_log(tmp_path, [{"step": 3, "total": 0.125}], step=2)   # resumed at step 2
    assert [(r["step"], r["total"]) for r in read_log(tmp_path / "log.csv")] == [
        (1.0, 1.0), (2.0, 0.5), (3.0, 0.125)]
    assert read_log(tmp_path / "val.csv") == [{"step": 2.0, "score": 2.0}]
    other = tmp_path / "rank1"
    other.mkdir()
    write_log(other, [{"step": 1, "total": 0.5}], validations=[], main=False)
    assert list(other.iterdir()) == []


def test_draw_log_marks_the_curriculum_switch_and_draws_the_logged_terms():
    rows = [{"step": float(s), "total": 1.0 / s, "width": 64.0 if s <= 20 else 128.0,
             "opt_ph": 0.1 * s} for s in range(1, 41)]
    fig, axes = plt.subplots(1, 2)
    try:
        draw_log(rows, axes, ["opt_ph", "opt_sm"], 1)   # opt_sm: not logged by this config
        labels = [[t.get_text() for t in ax.get_legend().get_texts()] for ax in axes]
        assert labels == [["total", "mean of 2 steps"], ["opt_ph"]]
        for ax in axes:   # one dashed line, at the first step of 128 px
            dashed = [line for line in ax.get_lines() if line.get_linestyle() == "--"]
            assert len(dashed) == 1 and list(dashed[0].get_xdata()) == [21.0, 21.0]
        assert axes[0].get_title() == "stage 1: total loss"
    finally:
        plt.close(fig)


def test_train_live_runs_the_stage_in_chunks_to_its_end(tmp_path, capsys):
    config = demo_config(fast=True).with_stage(1, steps=3, checkpoint_every=2)
    raw = DATA_SAMPLES / "raw"
    assert train_live(1, config, raw, tmp_path / "none", 0.0, 2, ["opt_ph"]) is None
    assert not (tmp_path / "none").exists()
    result = train_live(1, config, raw, tmp_path / "run", None, 2, ["opt_ph", "opt_sm"])
    assert result.finished and result.step == 3
    rows = read_log(result.folder / "log.csv")
    assert [r["step"] for r in rows] == [1.0, 2.0, 3.0] and "opt_ph" in rows[-1]


def test_train_live_plans_the_stage_to_its_budget(tmp_path, capsys):
    """With a budget, the stage is planned first (as `udf train` does): the plan is printed and
    kept, and the run trains the planned schedule, at most the preset's steps."""
    config = demo_config(fast=True).with_stage(1, steps=400, checkpoint_every=2)
    result = train_live(1, config, DATA_SAMPLES / "raw", tmp_path / "run", 3.0, 4, ["opt_ph"])
    plan = json.loads((result.folder / "plan.json").read_text())
    assert plan["scheduled_steps"] == 400 and 0 < plan["planned_steps"] <= 400
    assert "stage 1: plan " in capsys.readouterr().out
    ckpt = torch.load(result.folder / "last.pt", weights_only=True)
    assert config_from_dict(ckpt["config"]).stage(1).steps == plan["planned_steps"]
    assert len(read_log(result.folder / "log.csv")) == result.step > 0
    again = train_live(1, config, DATA_SAMPLES / "raw", tmp_path / "unplanned", 1.0, 4,
                       ["opt_ph"], plan=False)
    assert not (again.folder / "plan.json").exists()
