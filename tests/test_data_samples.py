"""The shipped ``data_samples/`` are what the commands of ``data_samples/README.md`` render.

A few files of each part are re-rendered into ``tmp_path`` through ``udf_lib.cli.main`` with the
README's arguments (plus ``--only``) and compared with the shipped ones: text and ``.npy`` files
byte for byte, PNGs by their decoded content (exact: same dtype, shape and every value). PNG
*bytes* also depend on the zlib compression level and version of the encoder, which carry no
information about the world; the pixels are what must be reproduced.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from udf_lib.cli import main

SAMPLES = Path(__file__).resolve().parents[1] / "data_samples"
DRIVE = "raw/2011_09_26/2011_09_26_drive_{:04d}_sync"
#: the eight training drives: drive d is rendered from seed 0 (d = 1) or d + 1, 25 frames each
RAW_SEEDS = {1: 0, 2: 3, 3: 4, 4: 5, 5: 6, 6: 7, 7: 8, 8: 9}


def _render(tmp_path: Path, *args: str) -> Path:
    out = tmp_path / args[0]
    assert main(["render", args[0], str(out), "--size", "416x128", *args[1:], "--no-progress"]) == 0
    return out


def _same(shipped: Path, fresh: Path) -> None:
    assert shipped.is_file(), f"missing shipped file {shipped}"
    if shipped.suffix == ".png":
        a = cv2.imread(str(shipped), cv2.IMREAD_UNCHANGED)
        b = cv2.imread(str(fresh), cv2.IMREAD_UNCHANGED)
        assert a is not None and b is not None
        assert a.dtype == b.dtype and a.shape == b.shape, shipped
        assert np.array_equal(a, b), f"{shipped} differs from a fresh render"
    else:
        assert shipped.read_bytes() == fresh.read_bytes(), f"{shipped} differs from a fresh render"


def test_sizes_and_counts():
    files = [p for p in SAMPLES.rglob("*") if p.is_file()]
    world = [p for p in files if "checkpoints" not in p.relative_to(SAMPLES).parts]
    assert sum(p.stat().st_size for p in world) <= 40 * 2 ** 20
    # the trained checkpoints have their own budget (issue "Results": 20 MB at most)
    shipped = sorted((SAMPLES / "checkpoints").glob("*.pt"))
    assert [p.name for p in shipped] == ["stage1.pt", "stage2.pt", "stage3.pt", "stereo_only.pt"]
    assert sum(p.stat().st_size for p in shipped) <= 20 * 10 ** 6
    drives = sorted(p.name for p in (SAMPLES / "raw" / "2011_09_26").iterdir() if p.is_dir())
    assert drives == [DRIVE.format(d).split("/")[-1] for d in RAW_SEEDS]
    for d in RAW_SEEDS:
        for cam in ("image_02", "image_03"):
            assert len(list((SAMPLES / DRIVE.format(d) / cam / "data").glob("*.png"))) == 25
    for cam in ("image_2", "image_3"):
        assert len(list((SAMPLES / "kitti2015" / cam).glob("*_1[01].png"))) == 40
        assert len(list((SAMPLES / "odometry/sequences/00" / cam).glob("*.png"))) == 900
    for folder in ("disp_occ_0", "disp_noc_0", "flow_occ", "flow_noc", "obj_map", "depth"):
        assert len(list((SAMPLES / "kitti2015" / folder).iterdir())) == 20, folder


@pytest.mark.parametrize("drive,frames", [(1, (0, 24)), (8, (13,))])
def test_raw_drives_reproduce(tmp_path, drive, frames):
    out = _render(tmp_path, "raw", "--seed", str(RAW_SEEDS[drive]), "--count", "25",
                  "--drive", str(drive), "--only", ",".join(map(str, frames)))
    sync = DRIVE.format(drive).removeprefix("raw/")
    for rel in ("2011_09_26/calib_cam_to_cam.txt", f"{sync}/image_02/timestamps.txt"):
        _same(SAMPLES / "raw" / rel, out / rel)
    for i in frames:
        for cam in ("image_02", "image_03"):
            rel = f"{sync}/{cam}/data/{i:010d}.png"
            _same(SAMPLES / "raw" / rel, out / rel)


def test_kitti2015_set_reproduces(tmp_path):
    out = _render(tmp_path, "kitti2015", "--seed", "1", "--count", "20", "--only", "0,13")
    fresh = sorted(p.relative_to(out) for p in out.rglob("*") if p.is_file())
    assert len(fresh) == 2 * 12      # 4 images + 5 ground-truth PNGs + calib, depth, pose
    for rel in fresh:
        _same(SAMPLES / "kitti2015" / rel, out / rel)


@pytest.mark.parametrize("frames", ["0,450,899"])
def test_odometry_sequence_reproduces(tmp_path, frames):
    out = _render(tmp_path, "odometry", "--seed", "2", "--count", "900", "--only", frames)
    for rel in ("poses/00.txt", "sequences/00/calib.txt", "sequences/00/times.txt"):
        _same(SAMPLES / "odometry" / rel, out / rel)
    for i in frames.split(","):
        for cam in ("image_2", "image_3"):
            rel = f"sequences/00/{cam}/{int(i):06d}.png"
            _same(SAMPLES / "odometry" / rel, out / rel)
