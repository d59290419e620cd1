"""`udf adapt` (udf_lib.adapt.job): the files of `udf predict` from the adapted networks, the
adapted checkpoint, the logs and pictures, and one error line for each bad input (rendered
frames only)."""
import csv

import cv2
import numpy as np
import pytest

from udf_lib.checkpoints import load_checkpoint
from udf_lib.cli import main
from udf_lib.data.kitti import read_disparity_png
from udf_lib.demo import DATA_SAMPLES

K15 = DATA_SAMPLES / "kitti2015"
LEFT = K15 / "image_2" / "000001_10.png"
RIGHT = K15 / "image_3" / "000001_10.png"
CALIB = K15 / "calib_cam_to_cam" / "000001.txt"


def test_a_stereo_pair_adapts_the_disparity_and_writes_what_predict_writes(tmp_path, capsys):
    out = tmp_path / "adapted"
    assert main(["adapt", str(LEFT), "--right", str(RIGHT), "--calib", str(CALIB), "--steps",
                 "2", "--out", str(out), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "one stereo pair, with a camera" in text and "stereo terms on disp; 2 steps" in text
    assert sorted(p.name for p in out.iterdir()) == ["adapt", "depth", "depth_color", "disp_0",
                                                     "disp_color"]
    adapt = out / "adapt"
    assert sorted(p.name for p in adapt.iterdir()) == ["before_after", "checkpoint.pt",
                                                       "guard.csv", "loss.csv", "loss.png"]
    with open(adapt / "loss.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["step"] for r in rows] == ["1", "2"] and {"total", "st"} <= set(rows[0])
    picture = cv2.imread(str(adapt / "before_after" / "000001_10.png"))
    assert picture.shape == (2 * 128, 2 * 416, 3)       # the images, the disparity before|after
    ckpt = load_checkpoint(adapt / "checkpoint.pt")
    assert ckpt["adapted"]["steps"] == 2 and ckpt["adapted"]["networks"] == ["disp"]
    shipped = load_checkpoint(DATA_SAMPLES / "checkpoints" / "stage3.pt")
    for k, v in shipped["models"]["flow"].items():       # the flow network is not adapted
        assert np.array_equal(ckpt["models"]["flow"][k].numpy(), v.float().numpy())
    again = tmp_path / "again"                            # the checkpoint predicts what it wrote
    assert main(["predict", str(LEFT), "--right", str(RIGHT), "--checkpoint",
                 str(adapt / "checkpoint.pt"), "--out", str(again), "--no-progress"]) == 0
    assert np.array_equal(read_disparity_png(out / "disp_0" / "000001_10.png")[0],
                          read_disparity_png(again / "disp_0" / "000001_10.png")[0])
    assert not [p for p in tmp_path.iterdir() if ".partial-" in p.name]


@pytest.mark.parametrize("args, message", [
    ([str(LEFT)], "needs its right image"),
    ([str(LEFT), "--right", str(RIGHT), "--checkpoint",
      str(DATA_SAMPLES / "checkpoints" / "stage1.pt")], "nothing to adapt"),
    ([str(LEFT), "--right", str(RIGHT), "--fx", "100"], "--fx and --baseline go together"),
    ([str(LEFT), "--right", str(RIGHT), "--set", "networks.flow.width=0.5"],
     "udf adapt changes only the keys of loss.*, options.*, alignment.*"),
    ([str(LEFT), "--right", str(RIGHT), "--set", "loss.lambda_smm=5"], "lambda_smm"),
    ([str(LEFT), "--right", str(RIGHT), "--size", "16x16"], "needs at least 32x32"),
])
def test_bad_inputs_end_in_one_line(tmp_path, capsys, args, message):
    out = tmp_path / "out"
    assert main(["adapt", *args, "--steps", "1", "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not out.exists()


def test_a_budget_of_no_time_is_refused(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["adapt", str(LEFT), "--right", str(RIGHT), "--seconds", "0", "--out",
              str(tmp_path / "out")])
    err = capsys.readouterr().err.strip()
    assert "--seconds: must be a finite number of seconds > 0" in err
    assert len(err.splitlines()) == 1


def test_a_full_output_folder_is_refused_before_any_step(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "mine.txt").write_text("keep me")
    assert main(["adapt", str(LEFT), "--right", str(RIGHT), "--steps", "1", "--out", str(out),
                 "--no-progress"]) == 2
    assert "not an empty folder" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["mine.txt"]


def test_a_side_by_side_video_adapts_every_network_and_predicts_every_pair(tmp_path, capsys):
    drive = DATA_SAMPLES / "raw" / "2011_09_26" / "2011_09_26_drive_0001_sync"
    video = tmp_path / "drive.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (2 * 416, 128))
    for name in ("0000000000.png", "0000000001.png", "0000000002.png"):
        left = cv2.imread(str(drive / "image_02" / "data" / name))
        right = cv2.imread(str(drive / "image_03" / "data" / name))
        writer.write(np.concatenate([left, right], axis=1))
    writer.release()
    out = tmp_path / "out"
    assert main(["adapt", str(video), "--side-by-side", "--calib",
                 str(drive.parent / "calib_cam_to_cam.txt"), "--steps", "1", "--out", str(out),
                 "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "2 pair(s) (two stereo pairs, with a camera)" in text
    assert "stage 3 terms on flow, disp, pose; 1 steps" in text
    assert sorted(p.name for p in (out / "flow").iterdir()) == ["0000000000.png",
                                                                 "0000000001.png"]
    assert len((out / "poses.txt").read_text().splitlines()) == 3
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]   # scratch removed


def test_adapting_at_another_size_records_it_in_the_checkpoint(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["adapt", str(LEFT), "--right", str(RIGHT), "--size", "208x64", "--steps", "1",
                 "--out", str(out), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "1 steps in" in text and "on 208x64" in text
    assert load_checkpoint(out / "adapt" / "checkpoint.pt")["config"]["data"]["size"] == [208, 64]
    assert main(["adapt", str(LEFT), "--right", str(RIGHT), "--size", "210x64", "--steps", "1",
                 "--out", str(tmp_path / "odd"), "--no-progress"]) == 2
    assert "multiples of 8" in capsys.readouterr().err


def test_set_changes_the_adaptation_terms_and_the_checkpoint_records_them(tmp_path, capsys):
    out = tmp_path / "adapted"
    assert main(["adapt", str(LEFT), "--right", str(RIGHT), "--steps", "1", "--set",
                 "options.stereo_census_weight=0.5", "--out", str(out), "--no-progress"]) == 0
    with open(out / "adapt" / "loss.csv") as f:
        row = next(csv.DictReader(f))
    assert float(row["st_census"]) > 0                     # the census term was trained on
    ckpt = load_checkpoint(out / "adapt" / "checkpoint.pt")
    assert ckpt["config"]["options"]["stereo_census_weight"] == 0.5
