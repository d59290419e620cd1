"""What a resumed or started stage checks before it continues: a damaged log.csv repaired to its
last complete row, a run without its config.json refused, the inputs of a stage refused before
anything is written (udf_lib.train.check_inputs)."""
from __future__ import annotations

import pytest

from udf_lib.data.datasets import DatasetError
from udf_lib.demo import DATA_SAMPLES, demo_config
from udf_lib.folders import FolderError, check_resume
from udf_lib.train import CheckpointError, check_inputs, read_log
from udf_lib.train.records import StageLog
from udf_lib.train_config import Phase

PHASE = Phase(0, 64, 32, 2)


def write_log(folder, rows, step=0):
    log = StageLog(folder, 1, 10, step, True, validates=False, progress=False)
    for row in rows:
        log.step(row, {"total": row["total"]}, PHASE, 0.5)
    log.close()


@pytest.mark.parametrize("cut", [5, 12])    # within the last cell; within the row
def test_a_log_cut_mid_row_is_repaired_to_its_last_complete_row(tmp_path, capsys, cut):
    """A kill while a row was written used to leave the cut row in the log; resumed, the run
    kept it (its cells empty or wrong) and glued nothing onto it silently."""
    write_log(tmp_path, [{"step": s, "total": 1.0 / s, "x": 2.5} for s in (1, 2, 3)])
    log = tmp_path / "log.csv"
    log.write_bytes(log.read_bytes()[:-cut])
    assert [r["step"] for r in read_log(log)] == [1.0, 2.0]      # the reader skips it too
    capsys.readouterr()
    write_log(tmp_path, [{"step": 3, "total": 0.125, "x": 1.0}], step=3)
    printed = capsys.readouterr().out.strip().splitlines()
    assert len(printed) == 1
    assert printed[0].startswith(f"{log}: 1 damaged row(s) at the end")
    assert printed[0].endswith("the log continues after step 2")
    assert [(r["step"], r["total"], r["x"]) for r in read_log(log)] == [
        (1.0, 1.0, 2.5), (2.0, 0.5, 2.5), (3.0, 0.125, 1.0)]
    assert log.read_text().count("\n") == 4                     # header and three whole rows


def test_an_intact_log_is_resumed_without_a_word(tmp_path, capsys):
    write_log(tmp_path, [{"step": s, "total": 1.0 / s} for s in (1, 2)])
    capsys.readouterr()
    write_log(tmp_path, [{"step": 3, "total": 0.125}], step=2)
    assert capsys.readouterr().out == ""
    assert [r["step"] for r in read_log(tmp_path / "log.csv")] == [1.0, 2.0, 3.0]


def test_resume_refuses_a_stage_without_its_config(tmp_path):
    """--resume with stage1/config.json deleted used to continue without checking the
    settings."""
    (tmp_path / "stage1").mkdir()
    (tmp_path / "stage1" / "last.pt").write_bytes(b"checkpoint")
    with pytest.raises(FolderError, match=r"stage1/last\.pt has no stage1/config\.json beside "
                                          r"it, so resume cannot check the run's settings"):
        check_resume(tmp_path, {}, tmp_path, None, (1,))
    check_resume(tmp_path, {}, tmp_path, None, (2,))     # another stage: nothing to continue


def test_check_inputs_refuses_what_the_stage_would_refuse_once_running(tmp_path):
    config = demo_config(fast=True)
    raw, val = DATA_SAMPLES / "raw", DATA_SAMPLES / "kitti2015"
    check_inputs(config, raw, val, tmp_path, (1,))
    with pytest.raises(DatasetError, match="missing folder"):
        check_inputs(config, raw, tmp_path / "none", tmp_path, (1,))
    with pytest.raises(DatasetError):
        check_inputs(config, tmp_path, val, tmp_path, (1,))
    with pytest.raises(CheckpointError, match=r"stage1/last\.pt: stage 2 starts from a "
                                              r"stage-1 checkpoint"):
        check_inputs(config, raw, None, tmp_path, (2,))
    check_inputs(config, raw, None, tmp_path, (1, 2, 3))         # stage 1 trained first
    with pytest.raises(CheckpointError, match="none.pt"):
        check_inputs(config, raw, None, tmp_path, (1,), init=tmp_path / "none.pt")
    check_inputs(config, raw, None, tmp_path, (2,), init=DATA_SAMPLES / "checkpoints" /
                 "stage1.pt")
    with pytest.raises(CheckpointError, match="holds no disp or pose network"):
        check_inputs(config, raw, None, tmp_path, (3,), init=DATA_SAMPLES / "checkpoints" /
                     "stage1.pt")
    assert list(tmp_path.iterdir()) == []
