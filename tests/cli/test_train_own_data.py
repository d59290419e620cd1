"""`udf train` on one's own frames: plain folders and videos, the camera by --calib or --fx and
--baseline, recorded for --resume and later stages; every bad input one line."""
import json
import re
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from udf_lib.cli import main
from udf_lib.data import videos
from udf_lib.data.kitti import read_image
from udf_lib.demo import DATA_SAMPLES
from udf_lib.train_config import Phase, StageConfig, TrainConfig, config_to_dict

RAW = DATA_SAMPLES / "raw"
DRIVE = RAW / "2011_09_26" / "2011_09_26_drive_0001_sync"
CALIB = RAW / "2011_09_26" / "calib_cam_to_cam.txt"
#: The focal length (pixels of the 416x128 frames) and baseline (m) of the rendered drives.
FX, BASELINE = "241.67", "0.54"


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("udf train: error: "), err
    return lines[0]


def tiny_config_file(tmp_path: Path, steps: int = 3) -> Path:
    """The tutorial preset at 64 x 32 with quarter-width networks, ``steps`` steps per stage
    in batches of 2, no validation, not planned."""
    stage = StageConfig(steps, (Phase(0, 64, 32, 2),), val_every=0)
    config = TrainConfig.preset("tutorial")
    for path, value in {"data.size": (64, 32), "networks.flow.width": 0.25,
                        "networks.disp.width": 0.25, "networks.pose.width": 0.25,
                        "schedule.stage1": stage, "schedule.stage2": stage,
                        "schedule.stage3": stage, "runtime.bf16_stages": (),
                        "schedule.stage_minutes": None}.items():
        config = config.set(path, value)
    path = tmp_path / "tiny.json"
    path.write_text(json.dumps(config_to_dict(config)))
    return path


def plain_copy(out: Path, count: int = 4) -> Path:
    """The first ``count`` stereo frames of rendered drive 1 in ``out/left``, ``out/right``."""
    for cam, side in (("image_02", "left"), ("image_03", "right")):
        (out / side).mkdir(parents=True)
        for path in sorted((DRIVE / cam / "data").iterdir())[:count]:
            shutil.copy(path, out / side / path.name)
    return out


def write_video(path: Path, rgb_frames) -> Path:
    h, w = rgb_frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (w, h))
    assert writer.isOpened()
    for frame in rgb_frames:
        writer.write(np.ascontiguousarray(frame[:, :, ::-1]))
    writer.release()
    return path


def drive_frames(count: int):
    names = sorted((DRIVE / "image_02" / "data").iterdir())[:count]
    return ([read_image(p) for p in names],
            [read_image(DRIVE / "image_03" / "data" / p.name) for p in names])


def saved_data_config(run: Path, stage: int = 1) -> dict:
    return json.loads((run / f"stage{stage}" / "config.json").read_text())["data"]


def step_of(run: Path, stage: int = 1) -> int:
    return torch.load(run / f"stage{stage}" / "last.pt", weights_only=True)["step"]


# ------------------------------------------------------------------------------ training


def test_train_on_a_plain_folder_records_the_camera_for_resume_and_later_stages(tmp_path,
                                                                               capsys):
    plain = plain_copy(tmp_path / "plain")
    run = tmp_path / "run"
    base = ["train", "--config", str(tiny_config_file(tmp_path)), "--no-val", "--no-progress",
            "--out", str(run)]
    assert main(base + ["--stage", "1", "--data", str(plain), "--fx", FX, "--baseline",
                        BASELINE, "--max-steps", "2"]) == 0
    assert (run / "stage1" / "last.pt").is_file() and step_of(run) == 2
    data = saved_data_config(run)
    assert (data["split"], data["calib"], data["fx"], data["baseline"]) == \
        ("frames", None, 241.67, 0.54)
    assert json.loads((run / "run.json").read_text())["data"] == str(plain.resolve())
    # --resume without the camera flags: the run's recorded camera; another one is refused
    assert main(base + ["--stage", "1", "--data", str(plain), "--resume"]) == 0
    assert step_of(run) == 3 and "as " + str(run) + " recorded it" in capsys.readouterr().out
    assert main(base + ["--stage", "1", "--data", str(plain), "--resume", "--fx", "300",
                        "--baseline", BASELINE]) == 2
    assert "data.fx: 241.67 -> 300.0" in one_error_line(capsys)
    # stage 2 finds the camera too
    assert main(base + ["--stage", "2", "--data", str(plain), "--max-steps", "1"]) == 0
    assert saved_data_config(run, 2)["fx"] == 241.67 and step_of(run, 2) == 1


def test_train_on_a_side_by_side_video_decodes_it_once(tmp_path, capsys, monkeypatch):
    """The video is decoded into OUT/frames (left half -> left/), which --resume reuses
    without decoding again; --calib is recorded as an absolute path."""
    lefts, rights = drive_frames(4)
    video = write_video(tmp_path / "sbs.avi", [np.concatenate([a, b], 1)
                                               for a, b in zip(lefts, rights)])
    run = tmp_path / "run"
    args = ["train", "--stage", "1", "--config", str(tiny_config_file(tmp_path)), "--no-val",
            "--no-progress", "--out", str(run), "--data", str(video), "--side-by-side",
            "--calib", str(CALIB)]
    assert main(args + ["--max-steps", "1"]) == 0
    frames = run / "frames"
    names = sorted(p.name for p in (frames / "left").iterdir())
    assert names == [f"{i:010d}.png" for i in range(4)]
    first = read_image(frames / "left" / names[0]).astype(float)
    assert np.abs(first - lefts[0]).mean() < 8 < np.abs(first - rights[0]).mean()
    assert saved_data_config(run)["calib"] == str(CALIB.resolve())
    stamps = {p: p.stat().st_mtime_ns for p in frames.rglob("*")}

    def no_decoding(*a, **k):
        raise AssertionError("decoded again")

    monkeypatch.setattr(videos, "_write_frames", no_decoding)
    assert main(args + ["--resume"]) == 0
    assert step_of(run) == 3
    assert {p: p.stat().st_mtime_ns for p in frames.rglob("*")} == stamps


def test_config_show_and_help_list_the_camera(capsys):
    assert main(["config", "show", "tutorial"]) == 0
    lines = capsys.readouterr().out.splitlines()
    for key in ("data.calib", "data.fx", "data.baseline"):
        assert f"{key} = null" in lines
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for flag in ("--right PATH", "--side-by-side", "--calib FILE", "--fx PX", "--baseline M"):
        assert flag in text
    assert "left/ and right/" in text and "a video" in text


# ------------------------------------------------------------------------- every refusal


class OddWidthCapture:
    """A stand-in for cv2.VideoCapture of a side-by-side video 65 pixels wide (OpenCV's
    writers round widths to even numbers, so no real file of that kind can be written)."""

    def __init__(self, *args):
        self.left = 3

    def isOpened(self):
        return True

    def read(self):
        self.left -= 1
        return (True, np.zeros((32, 65, 3), np.uint8)) if self.left >= 0 else (False, None)

    def get(self, prop):
        return 3.0

    def release(self):
        pass


def _bad_input(tmp_path: Path, case: str, monkeypatch) -> list[str]:
    """The --data ... arguments of a bad input ``case`` built in ``tmp_path``."""
    camera = ["--fx", FX, "--baseline", BASELINE]
    plain = tmp_path / "plain"
    if case in ("missing_right", "folder_counts", "one_frame_folder", "no_camera",
                "other_size"):
        plain_copy(plain, 1 if case == "one_frame_folder" else 4)
    if case == "missing_right":
        (plain / "right" / "0000000001.png").unlink()
        (plain / "right" / "other.png").write_bytes((plain / "right" / "0000000002.png")
                                                    .read_bytes())
        return ["--data", str(plain)] + camera
    if case == "folder_counts":
        shutil.copy(DRIVE / "image_03" / "data" / "0000000009.png", plain / "right")
        return ["--data", str(plain)] + camera
    if case in ("one_frame_folder", "no_camera"):
        return ["--data", str(plain)] + (camera if case != "no_camera" else [])
    if case == "other_size":
        for path in plain.rglob("*.png"):
            cv2.imwrite(str(path), cv2.resize(cv2.imread(str(path)), (208, 64)))
        return ["--data", str(plain), "--calib", str(CALIB)]
    if case.startswith("kitti_"):
        flag = {"kitti_right": ["--right", str(tmp_path / "r.avi")],
                "kitti_sbs": ["--side-by-side"], "kitti_calib": ["--calib", str(CALIB)],
                "kitti_fx": camera}[case]
        (tmp_path / "r.avi").write_bytes(b"x")
        return ["--data", str(RAW)] + flag
    lefts, rights = drive_frames(4)
    if case == "broken_video":
        (tmp_path / "sbs.mp4").write_bytes(b"no video here " * 50)
        return ["--data", str(tmp_path / "sbs.mp4"), "--side-by-side"] + camera
    if case == "odd_width":
        (tmp_path / "sbs.avi").write_bytes(b"x")
        monkeypatch.setattr(videos.cv2, "VideoCapture", OddWidthCapture)
        return ["--data", str(tmp_path / "sbs.avi"), "--side-by-side"] + camera
    n = {"video_counts": (4, 3), "one_frame_video": (1, 1)}.get(case, (4, 4))
    if case == "video_sizes":
        rights = [cv2.resize(r, (208, 64)) for r in rights]
    left = write_video(tmp_path / "left.avi", lefts[:n[0]])
    right = write_video(tmp_path / "right.avi", rights[:n[1]])
    if case == "video_no_camera":
        return ["--data", str(left), "--right", str(right)]
    if case == "video_no_right":
        return ["--data", str(left)] + camera
    return ["--data", str(left), "--right", str(right)] + camera


@pytest.mark.parametrize("case, message", [
    ("missing_right", r"plain/right/0000000001\.png: missing right frame for .*plain/left/"
                      r"0000000001\.png"),
    ("folder_counts", r"plain/right: 5 frames, but .*plain/left has 4"),
    ("one_frame_folder", r"plain/left: 1 frame\(s\) .*at least two"),
    ("no_camera", r"plain: your own frames need the camera: --calib FILE .* or --fx PX "
                  r"--baseline M"),
    ("other_size", r"calib_cam_to_cam\.txt: a calibration of 416x128 images \(S_rect_02\), "
                   r"but the images are 208x64"),
    ("kitti_right", r"--right: for a video given as --data; .*raw is a KITTI layout"),
    ("kitti_sbs", r"--side-by-side: for a video given as --data; .*raw is a KITTI layout"),
    ("kitti_calib", r"--calib: .*raw is a KITTI layout, which has its own calibration"),
    ("kitti_fx", r"--fx: .*raw is a KITTI layout, which has its own calibration"),
    ("broken_video", r"sbs\.mp4: OpenCV cannot open this video"),
    ("odd_width", r"sbs\.avi: a side-by-side video must have an even width .* got 65x32"),
    ("video_counts", r"left\.avi: 4 frames, but .*right\.avi has 3; the left and right videos "
                     r"must have the same number of frames"),
    ("one_frame_video", r"left\.avi: 1 frame\(s\); training needs a video of at least two"),
    ("video_sizes", r"right\.avi: 208x64 frames, but .*left\.avi has 416x128"),
    ("video_no_camera", r"left\.avi: your own frames need the camera"),
    ("video_no_right", r"left\.avi: a video needs the right camera's video \(--right RIGHT\) "
                       r"or --side-by-side"),
])
def test_every_bad_own_input_is_one_line(tmp_path, capsys, monkeypatch, case, message):
    run = tmp_path / "run"
    argv = ["train", "--stage", "1", "--config", str(tiny_config_file(tmp_path)), "--no-val",
            "--no-progress", "--out", str(run)] + _bad_input(tmp_path, case, monkeypatch)
    assert main(argv) == 2
    line = one_error_line(capsys)
    assert re.search(message, line), line
    # refused before any training; only the frame counts of videos are known after decoding
    assert not (run / "stage1").exists() and not (run / "frames").exists()
    assert not run.exists() or case in ("video_counts", "one_frame_video")

