"""A sweep's report (udf_lib.sweep.report) from logs written by hand: the best score, its
step and the last score of each run, its table row and the figure."""
from __future__ import annotations

from pathlib import Path

import matplotlib.image

from udf_lib.sweep import RunRecord, parse_axis, run_summary, sweep_runs, write_report
from udf_lib.train_config import TrainConfig


def write_stage(folder: Path, epe_by_step: dict[int, float], steps: int) -> Path:
    folder.mkdir(parents=True)
    log = ["step,width,elapsed_s,total"] + [f"{s},64,{1.5 * s},0.5" for s in range(1, steps + 1)]
    (folder / "log.csv").write_text("\n".join(log) + "\n")
    val = ["step,flow.epe_noc,flow.epe_all"] + [f"{s},{v},{v + 1}" for s, v in epe_by_step.items()]
    (folder / "val.csv").write_text("\n".join(val) + "\n")
    return folder


def test_the_summary_is_the_lowest_score_its_step_and_the_last(tmp_path):
    stage = write_stage(tmp_path / "stage1", {2: 5.0, 4: 3.0, 6: 4.0}, steps=6)
    s = run_summary(stage, 1)
    assert (s["steps"], s["train_s"], s["best"], s["best_step"], s["last"]) == (6, 9.0, 3.0, 4,
                                                                                 4.0)
    assert s["curve"] == [[2, 3.0, 5.0], [4, 6.0, 3.0], [6, 9.0, 4.0]]
    empty = run_summary(tmp_path / "nothing", 1)
    assert (empty["steps"], empty["best"], empty["curve"]) == (0, None, [])


def test_the_report_has_a_row_per_run_and_a_figure(tmp_path):
    runs = sweep_runs(TrainConfig.preset("tutorial"), [parse_axis("loss.lambda_sm=2,10,50")])
    records = []
    for run, best in zip(runs, (3.0, 2.0)):
        folder = tmp_path / run.name
        summary = run_summary(write_stage(folder / "stage1", {2: 5.0, 4: best}, 4), 1)
        records.append(RunRecord(run, folder, "trained", summary, wall_s=12.0, returncode=0))
    records.append(RunRecord(runs[2], tmp_path / runs[2].name, "failed", returncode=1))
    md, png, js = write_report(records, 1, {"max steps": 4}, tmp_path, "udf sweep ...")
    rows = [line for line in md.read_text().splitlines() if line.startswith("| loss")]
    assert rows[0] == "| loss.lambda_sm=2 | 4 | 6 | 12 | 3.000 | 4 | 3.000 |"
    assert rows[1] == "| loss.lambda_sm=10 | 4 | 6 | 12 | 2.000 | 4 | 2.000 |"
    assert rows[2].startswith("| loss.lambda_sm=50 | failed (exit 1")
    assert matplotlib.image.imread(png).shape[2] in (3, 4)
    assert '"status": "failed"' in js.read_text()
