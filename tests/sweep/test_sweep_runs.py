"""udf sweep end to end at a tiny size: one udf train per value, the report, a bad value in one
line, and a sweep started again after an interruption keeping the run that finished."""
from __future__ import annotations

import json
from dataclasses import replace

import pytest

from udf_lib.cli import main
from udf_lib.demo import DATA_SAMPLES, demo_config
from udf_lib.folders import FolderError
from udf_lib.sweep import RUN_RECORD, SweepSettings, parse_axis, run_sweep, sweep_runs
from udf_lib.train_config import config_from_dict, config_to_dict


@pytest.fixture(scope="module")
def recipe(tmp_path_factory):
    """The smoke recipe (64 x 32, quarter-width networks), validating every 2 steps."""
    config = demo_config(fast=True).with_stage(1, steps=4, val_every=2, checkpoint_every=2)
    path = tmp_path_factory.mktemp("recipe") / "tiny.json"
    path.write_text(json.dumps(config_to_dict(config)))
    return path


def test_a_sweep_trains_each_value_and_reports_it(recipe, small_val, tmp_path, capsys):
    out = tmp_path / "sweep"
    assert main(["sweep", "--stage", "1", "--set", "loss.lambda_sm=2,10", "--max-steps", "4",
                 "--config", str(recipe), "--val", str(small_val), "--out", str(out),
                 "--no-progress"]) == 0
    md = (out / "sweep.md").read_text()
    for value in (2, 10):
        assert f"| loss.lambda_sm={value} | 4 |" in md
        run = json.loads((out / "runs" / f"loss.lambda_sm={value}" / "recipe.json").read_text())
        assert run["loss"]["lambda_sm"] == value
    report = json.loads((out / "sweep.json").read_text())
    assert [r["curve"][i][0] for r in report["runs"] for i in (0, 1)] == [2, 4, 2, 4]
    assert (out / "sweep.png").stat().st_size > 0
    assert "sweep.md" in capsys.readouterr().out


def test_a_value_that_is_not_a_number_ends_in_one_line(tmp_path, capsys):
    out = tmp_path / "sweep"
    assert main(["sweep", "--stage", "1", "--set", "loss.lambda_sm=2,ten", "--max-steps", "2",
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("udf sweep: error: --set loss.lambda_sm=ten:") and "\n" not in err
    assert not out.exists()


def test_an_interrupted_sweep_keeps_its_finished_run(recipe, small_val, tmp_path):
    base = config_from_dict(json.loads(recipe.read_text()))
    runs = sweep_runs(base, [parse_axis("loss.lambda_sm=2,10")])
    settings = SweepSettings(stage=1, data=DATA_SAMPLES / "raw", val=small_val, max_steps=2)
    out = tmp_path / "sweep"

    def interrupt(record):
        raise KeyboardInterrupt   # as Ctrl-C after the first run

    with pytest.raises(KeyboardInterrupt):
        run_sweep(runs, settings, out, progress=False, on_finished=interrupt)
    first, second = (out / "runs" / r.name for r in runs)
    assert (first / RUN_RECORD).is_file() and not (second / RUN_RECORD).exists()
    log_before = (first / "stage1" / "log.csv").read_bytes()
    records = run_sweep(runs, settings, out, progress=False, log=lambda m: None)
    assert [r.status for r in records] == ["kept", "trained"]
    assert (first / "stage1" / "log.csv").read_bytes() == log_before   # not trained again
    assert records[0].summary["steps"] == records[1].summary["steps"] == 2
    # the same run name with another budget is another run: refused, not mixed
    with pytest.raises(FolderError, match="other settings.*max_steps"):
        run_sweep(runs, SweepSettings(stage=1, data=DATA_SAMPLES / "raw", val=small_val,
                                      max_steps=3), out, progress=False)


def test_each_run_is_the_udf_train_command_of_its_budget(tmp_path, monkeypatch):
    """By steps: the recipe's schedule (--no-plan), resumed from last.pt where one exists; by
    time: planned unless --no-plan, and started afresh (a resumed clock would give more time);
    side by side, each job gets its share of the cores."""
    from udf_lib.sweep import RunRecord, runner

    run = sweep_runs(demo_config(fast=True), [parse_axis("loss.lambda_sm=2")])[0]
    record = RunRecord(run, tmp_path / run.name)
    steps = SweepSettings(stage=1, data=tmp_path, val=None, max_steps=5)
    cmd = runner._command(record, steps)
    assert cmd[cmd.index("--max-steps") + 1] == "5" and "--no-plan" in cmd
    assert "--overwrite" in cmd and "--no-val" in cmd
    (record.folder / "stage1").mkdir(parents=True)
    (record.folder / "stage1" / "last.pt").write_bytes(b"")
    assert "--resume" in runner._command(record, steps)
    timed = runner._command(record, SweepSettings(stage=1, data=tmp_path, val=tmp_path,
                                                  minutes=2.0))
    assert timed[timed.index("--minutes") + 1] == "2.0" and "--overwrite" in timed
    assert "--no-plan" not in timed
    assert "--no-plan" in runner._command(record, SweepSettings(stage=1, data=tmp_path,
                                                                val=None, minutes=2.0,
                                                                plan=False))
    monkeypatch.setattr(runner.os, "cpu_count", lambda: 8)
    assert runner._child_env(2)["OMP_NUM_THREADS"] == "4"
    assert runner._child_env(16)["OMP_NUM_THREADS"] == "1"


def test_a_run_made_by_hand_gives_its_stages_data_and_entry(tmp_path, monkeypatch):
    """A benchmark's run: its own data and validation folders, an entry command in place of
    ``python -m udf_lib.cli``, several stages (the sweep's --init for the first alone); the
    threads of each run when given."""
    from udf_lib.sweep import RunRecord, SweepRun, runner

    config = demo_config(fast=True)
    run = SweepRun("w", "w", (), 0, config, stages=(2, 3), data=tmp_path / "own",
                   val=tmp_path / "own_val", entry=("python3", "patched.py"))
    record = RunRecord(run, tmp_path / "w")
    settings = SweepSettings(stage=1, data=tmp_path, val=None, minutes=1.0,
                             init=tmp_path / "s1.pt")
    assert runner.run_stages(run, settings) == (2, 3)
    first, second = (runner._command(record, settings, s) for s in (2, 3))
    assert first[:4] == ["python3", "patched.py", "train", "--stage"] and first[4] == "2"
    assert first[first.index("--data") + 1] == str((tmp_path / "own").resolve())
    assert first[first.index("--val") + 1] == str((tmp_path / "own_val").resolve())
    assert "--init" in first and "--init" not in second   # stage 3 from OUT/stage2/best.pt
    assert runner._identity(run, settings)["entry"] == ["python3", "patched.py"]
    assert "entry" not in runner._identity(replace(run, entry=()), settings)
    monkeypatch.setattr(runner.os, "cpu_count", lambda: 8)
    assert runner._child_env(2, threads=1)["OMP_NUM_THREADS"] == "1"


def test_a_run_asked_for_more_stages_trains_only_those(tmp_path):
    """A run whose record holds stage 1 done, asked for stages 1 and 2: stage 2 is left; asked
    for stage 1 alone: kept with that summary (a record from before the stages were recorded
    one by one reads as its sweep's stage)."""
    from udf_lib.sweep import SweepRun, load_records, runner

    run = SweepRun("w", "w", (), 0, demo_config(fast=True), stages=(1,))
    settings = SweepSettings(stage=1, data=tmp_path, val=None, max_steps=2)
    folder = tmp_path / "runs" / "w"
    folder.mkdir(parents=True)
    summary = {"steps": 2, "curve": [[2, 1.0, 3.0]]}
    (folder / RUN_RECORD).write_text(json.dumps(
        {"identity": runner._identity(run, settings), "summary": summary, "wall_s": 1.0}))
    assert load_records([run], settings, tmp_path)[0].status == "kept"
    [more] = load_records([replace(run, stages=(1, 2))], settings, tmp_path)
    assert more.status == "pending" and more.stages_left == [2]
    assert more.summaries == {1: summary}
