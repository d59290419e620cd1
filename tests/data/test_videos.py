"""Stereo videos (udf_lib.data.videos): opening, reading, side-by-side splitting, decoding once
into a folder of frames. Videos are written with cv2.VideoWriter: MJPG in .avi (lossy: compared
with a tolerance) and, where this OpenCV can write it, lossless PNG-in-AVI (compared exactly)."""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from udf_lib.data import videos
from udf_lib.data.datasets import FramePairs
from udf_lib.data.kitti import read_image
from udf_lib.data.videos import (SOURCE_RECORD, VideoError, count_frames, extract_stereo_video,
                                 frame_count, open_video, read_frames, split_side_by_side,
                                 video_pair_in)
from udf_lib.demo import DATA_SAMPLES

DRIVE = DATA_SAMPLES / "raw" / "2011_09_26" / "2011_09_26_drive_0001_sync"


def write_video(path: Path, rgb_frames, fourcc: str = "MJPG") -> Path:
    """``rgb_frames`` ((H, W, 3) uint8 RGB) as a 10 fps video."""
    h, w = rgb_frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), 10, (w, h))
    assert writer.isOpened(), fourcc
    for frame in rgb_frames:
        writer.write(np.ascontiguousarray(frame[:, :, ::-1]))
    writer.release()
    return path


def drive_frames(count: int = 4) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """The first ``count`` left and right frames (416x128 RGB) of rendered drive 1."""
    names = sorted((DRIVE / "image_02" / "data").iterdir())[:count]
    return ([read_image(p) for p in names],
            [read_image(DRIVE / "image_03" / "data" / p.name) for p in names])


def mean_error(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a.astype(np.float64) - b.astype(np.float64)).mean())


def lossless_fourcc(tmp_path: Path) -> str:
    """A lossless codec this OpenCV writes and reads back exactly, else skip."""
    frame = np.random.default_rng(0).integers(0, 256, (16, 32, 3), dtype=np.uint8)
    for fourcc in ("MPNG", "FFV1"):
        path = tmp_path / f"probe_{fourcc}.avi"
        writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), 10, (32, 16))
        if not writer.isOpened():
            continue
        writer.write(frame[:, :, ::-1].copy())
        writer.release()
        back = list(read_frames(path)) if path.is_file() else []
        if len(back) == 1 and np.array_equal(back[0], frame):
            return fourcc
    pytest.skip("no lossless video codec in this OpenCV build")


# ------------------------------------------------------------------------------ reading


def test_frames_come_out_in_order_as_rgb(tmp_path):
    """Pure red, green, blue, white frames: the RGB order and the count survive MJPG."""
    colours = [(255, 0, 0), (0, 255, 0), (0, 0, 255), (255, 255, 255)]
    frames = [np.full((32, 48, 3), c, dtype=np.uint8) for c in colours]
    path = write_video(tmp_path / "colours.avi", frames)
    back = list(read_frames(path))
    assert len(back) == 4 == count_frames(path) == frame_count(path)
    for got, colour in zip(back, colours):
        assert got.shape == (32, 48, 3) and got.dtype == np.uint8
        np.testing.assert_allclose(got.reshape(-1, 3).mean(0), colour, atol=6)


def test_a_video_that_does_not_open_is_one_line(tmp_path):
    with pytest.raises(VideoError, match=r"missing\.avi: no such video file"):
        open_video(tmp_path / "missing.avi")
    (tmp_path / "broken.mp4").write_bytes(b"this is no video " * 100)
    with pytest.raises(VideoError, match=r"broken\.mp4: OpenCV cannot open this video") as e:
        open_video(tmp_path / "broken.mp4")
    assert "\n" not in str(e.value)


def test_side_by_side_split_puts_the_left_half_in_left():
    frame = np.arange(4 * 6 * 3, dtype=np.uint8).reshape(4, 6, 3)
    left, right = split_side_by_side(frame)
    np.testing.assert_array_equal(left, frame[:, :3])
    np.testing.assert_array_equal(right, frame[:, 3:])
    assert left.flags.c_contiguous and right.flags.c_contiguous
    with pytest.raises(VideoError, match=r"sbs\.mp4: a side-by-side video must have an even "
                                         r"width .* got 7x4"):
        split_side_by_side(np.zeros((4, 7, 3), np.uint8), "sbs.mp4")


def test_a_folder_of_two_videos(tmp_path):
    assert video_pair_in(tmp_path) is None
    (tmp_path / "left.mp4").write_bytes(b"x")
    (tmp_path / "Right.AVI").write_bytes(b"x")
    assert video_pair_in(tmp_path) == (tmp_path / "left.mp4", tmp_path / "Right.AVI")
    (tmp_path / "left.mkv").write_bytes(b"x")
    with pytest.raises(VideoError, match="found left.mkv, left.mp4, Right.AVI"):
        video_pair_in(tmp_path)


# ------------------------------------------------------------------------------ decoding


def test_side_by_side_video_decodes_into_left_and_right_frames(tmp_path):
    """The left half goes to left/ (close to the left camera's frame, far from the right's),
    the right half to right/; PNG names in frame order, the original resolution; the folder
    trains as a plain folder; no temporary folder stays."""
    lefts, rights = drive_frames()
    sbs = write_video(tmp_path / "sbs.avi", [np.concatenate([a, b], 1)
                                             for a, b in zip(lefts, rights)])
    out = extract_stereo_video(tmp_path / "run" / "frames", sbs, side_by_side=True,
                               progress=False)
    names = [f"{i:010d}.png" for i in range(4)]
    assert sorted(p.name for p in (out / "left").iterdir()) == names
    assert sorted(p.name for p in (out / "right").iterdir()) == names
    for i, name in enumerate(names):
        got_l, got_r = read_image(out / "left" / name), read_image(out / "right" / name)
        assert got_l.shape == got_r.shape == (128, 416, 3)
        # MJPG: about 4 grey levels off on these textured frames; the other camera's ~28
        assert mean_error(got_l, lefts[i]) < 8 and mean_error(got_r, rights[i]) < 8
        assert mean_error(got_l, rights[i]) > 3 * mean_error(got_l, lefts[i])
        assert mean_error(got_r, lefts[i]) > 3 * mean_error(got_r, rights[i])
    record = json.loads((out / SOURCE_RECORD).read_text())
    assert record["side_by_side"] and record["frames"] == 4 and record["size"] == [416, 128]
    assert record["left"] == str(sbs.resolve()) and record["right"] is None
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == ["frames"]
    assert len(FramePairs(out, (64, 32), fx=100.0, baseline=0.5)) == 3


def test_two_lossless_videos_decode_exactly(tmp_path):
    fourcc = lossless_fourcc(tmp_path)
    lefts, rights = drive_frames(3)
    left = write_video(tmp_path / "left.avi", lefts, fourcc)
    right = write_video(tmp_path / "right.avi", rights, fourcc)
    out = extract_stereo_video(tmp_path / "frames", left, right, progress=False)
    for i in range(3):
        np.testing.assert_array_equal(read_image(out / "left" / f"{i:010d}.png"), lefts[i])
        np.testing.assert_array_equal(read_image(out / "right" / f"{i:010d}.png"), rights[i])


def test_an_extracted_folder_is_reused_and_another_videos_refused(tmp_path, monkeypatch):
    lefts, rights = drive_frames(3)
    left = write_video(tmp_path / "left.avi", lefts)
    right = write_video(tmp_path / "right.avi", rights)
    out = extract_stereo_video(tmp_path / "frames", left, right, progress=False)
    before = {p: p.stat().st_mtime_ns for p in out.rglob("*")}

    def no_decoding(*args, **kwargs):
        raise AssertionError("decoded again")

    monkeypatch.setattr(videos, "_write_frames", no_decoding)
    assert extract_stereo_video(out, left, right, progress=False) == out
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*")} == before
    with pytest.raises(VideoError, match=r"frames: holds frames of other videos than .*"
                                         r"right\.avi and .*left\.avi; pass --overwrite"):
        extract_stereo_video(out, right, left, progress=False)
    monkeypatch.undo()
    extract_stereo_video(out, right, left, progress=False, replace=True)
    assert mean_error(read_image(out / "left" / "0000000000.png"), rights[0]) < 8


@pytest.mark.parametrize("case, message", [
    ("counts", r"left\.avi: 4 frames, but .*right\.avi has 3; the left and right videos must "
               r"have the same number of frames"),
    ("counts_right", r"right\.avi: 4 frames, but .*left\.avi has 3"),
    ("sizes", r"right\.avi: 208x64 frames, but .*left\.avi has 416x128; the left and right "
              r"videos must have one size"),
    ("one_frame", r"left\.avi: 1 frame\(s\); training needs a video of at least two frames"),
])
def test_bad_videos_are_refused_in_one_line_and_leave_nothing(tmp_path, case, message):
    lefts, rights = drive_frames(4)
    n_left, n_right = {"counts": (4, 3), "counts_right": (3, 4), "one_frame": (1, 1)}.get(
        case, (2, 2))
    rights = [cv2.resize(r, (208, 64)) for r in rights] if case == "sizes" else rights
    left = write_video(tmp_path / "left.avi", lefts[:n_left])
    right = write_video(tmp_path / "right.avi", rights[:n_right])
    with pytest.raises(VideoError, match=message) as e:
        extract_stereo_video(tmp_path / "out" / "frames", left, right, progress=False)
    assert "\n" not in str(e.value)
    assert list((tmp_path / "out").iterdir()) == []     # no frames folder, no temporary one
