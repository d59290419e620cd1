"""``experiments/compare_recipes.py``: which checkpoint of a recipe it scores, what it refuses,
and that its tables put every figure in its recipe's column."""
from __future__ import annotations

import argparse
import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("compare_recipes",
                                              ROOT / "experiments" / "compare_recipes.py")
compare = importlib.util.module_from_spec(spec)
spec.loader.exec_module(compare)


def test_a_recipe_folder_is_an_export_or_a_training_run(tmp_path):
    (tmp_path / "export").mkdir()
    (tmp_path / "export" / "stage1.pt").write_bytes(b"x")
    (tmp_path / "run" / "stage1").mkdir(parents=True)
    (tmp_path / "run" / "stage1" / "best.pt").write_bytes(b"x")
    assert compare.stage_checkpoint(tmp_path / "export", 1) == tmp_path / "export" / "stage1.pt"
    assert compare.stage_checkpoint(tmp_path / "run", 1) == tmp_path / "run" / "stage1" / "best.pt"
    with pytest.raises(SystemExit, match=r"holds neither stage2.pt nor stage2/best.pt"):
        compare.stage_checkpoint(tmp_path / "run", 2)


def test_it_refuses_a_recipe_without_every_stage(tmp_path):
    (tmp_path / "stage1.pt").write_bytes(b"x")
    with pytest.raises(SystemExit, match=r"holds neither stage2.pt nor stage2/best.pt"):
        compare.main(["--recipe", f"half={tmp_path}"])


def test_it_names_the_command_that_renders_a_missing_test_set(tmp_path, monkeypatch):
    monkeypatch.setattr(compare, "TEST_SETS", {"street world": (tmp_path / "none", "bash x.sh")})
    with pytest.raises(SystemExit, match=r"none is not rendered; run `bash x.sh`"):
        compare.gather_test_sets(2, hidden=tmp_path)


def _result(epe_all: float, d1: float) -> dict:
    return {"flow.epe_noc": 1.0, "flow.epe_all": epe_all, "flow.fl_all": 0.2, "disp.d1_all": d1}


def test_the_table_puts_each_recipe_in_its_column_and_d1_from_stage_2():
    scores = {label: {stage: {"street world": _result(epe, 0.05 + stage / 100)}
                      for stage in compare.STAGES}
              for label, epe in (("a", 4.0), ("b", 5.0))}
    lines = compare.table(scores).splitlines()
    assert lines[2] == "| stage | test set | a | b |"
    assert lines[4] == "| 1 | street world | 1.00 / 4.00 / 20.0 % | 1.00 / 5.00 / 20.0 % |"
    assert lines[5] == ("| 2 | street world | 1.00 / 4.00 / 20.0 % / 7.0 % | "
                        "1.00 / 5.00 / 20.0 % / 7.0 % |")
    assert len(lines) == 4 + len(compare.STAGES)


def test_the_real_frame_table_leaves_stereo_empty_for_stage_1():
    rows = {"OpenCV": {"flow census": 0.2, "twice": 0.0, "stereo census": 0.22},
            "a, stage 1": {"flow census": 0.25, "twice": 0.43}}
    lines = compare.real_table(rows).splitlines()
    assert lines[-2:] == ["| OpenCV | 0.2000 | 0.00 | 0.2200 |",
                          "| a, stage 1 | 0.2500 | 0.43 | – |"]


@pytest.mark.parametrize("text", ["no_equals_sign", "=folder", "label="])
def test_a_recipe_argument_needs_a_label_and_a_folder(text):
    with pytest.raises(argparse.ArgumentTypeError, match="expected LABEL=FOLDER"):
        compare._recipe(text)
    assert compare._recipe("a=runs/x") == ("a", Path("runs/x"))


def test_two_checkpoints_never_share_a_cached_score(tmp_path):
    a, b = tmp_path / "a" / "stage1.pt", tmp_path / "b" / "stage1.pt"
    assert compare.cache_name(a) != compare.cache_name(b)
    assert compare.cache_name(a) == compare.cache_name(tmp_path / "a" / ".." / "a" / "stage1.pt")
