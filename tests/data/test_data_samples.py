"""``data_samples/`` is what the commands of ``data_samples/README.md`` render.

The evaluation set ``kitti2015/`` ships; ``raw/`` and ``odometry/`` are rendered on first use
and verified against ``data_samples/manifest.json`` (:mod:`udf_lib.data.samples`; the module
fixture below renders them where they are missing).

A few files of each part are re-rendered into ``tmp_path`` through ``udf_lib.cli.main`` with the
README's arguments (plus ``--only``) and compared with the shipped ones, with tolerances that
hold on any CPU. The renderer is numpy float arithmetic whose transcendental functions (sin,
exp, sqrt, ...) use different SIMD kernels on AVX2 and AVX-512 machines; their results differ in
the last bits (measured: the last printed digit of a pose, 1e-16 relative). A rounding that
lands on the other side of a quantisation step then moves a PNG value by one step. So:

* text files (poses, calibrations, times): the same tokens; numbers equal to a relative
  ``1e-9`` (float64 round-off is ~1e-16; a wrong world differs at 1e-2 or more);
* ``.npy`` arrays: same dtype and shape, values equal to a relative ``1e-5`` (float32) but on
  at most 0.05 % of them (a ray that grazes an edge may hit the other surface);
* PNGs: same dtype and shape; at most 0.5 % of the values differ, nearly all by one
  quantisation step (1/255 of an 8-bit image, 1/64 px of a flow, 1/256 px of a disparity); at
  most 0.05 % by more (a last bit can move a hit across the edge of a texture cell, a window or
  an anti-aliasing decision, where the colour jumps). A different world, a different noise draw or a moved object changes most values by
  many steps. The PNG *bytes* also depend on the zlib level and version of the encoder, which
  carry no information about the world.
"""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from udf_lib.cli import main
from udf_lib.data import samples as data_samples
from udf_lib.folders import MARKER

SAMPLES = Path(__file__).resolve().parents[2] / "data_samples"


@pytest.fixture(scope="module", autouse=True)
def rendered_parts():
    """The parts not in the repository, rendered (and verified) on first use."""
    data_samples.ensure_samples(root=SAMPLES, progress=False)
DRIVE = "raw/2011_09_26/2011_09_26_drive_{:04d}_sync"
#: the eight training drives: drive d is rendered from seed 0 (d = 1) or d + 1, 25 frames each
RAW_SEEDS = {1: 0, 2: 3, 3: 4, 4: 5, 5: 6, 6: 7, 7: 8, 8: 9}


def _render(tmp_path: Path, *args: str) -> Path:
    out = tmp_path / args[0]
    assert main(["render", args[0], str(out), "--size", "416x128", *args[1:], "--no-progress"]) == 0
    return out


#: share of PNG values that may differ at all, and by more than one quantisation step (see the
#: module docstring)
PNG_STEP_SHARE, PNG_JUMP_SHARE = 0.005, 0.0005
TEXT_RTOL, NPY_RTOL = 1e-9, 1e-5


def _same_text(shipped: Path, fresh: Path) -> None:
    a, b = shipped.read_text().split(), fresh.read_text().split()
    assert len(a) == len(b), f"{shipped}: {len(a)} tokens, a fresh render has {len(b)}"
    for x, y in zip(a, b):
        try:
            fx, fy = float(x), float(y)
        except ValueError:
            assert x == y, f"{shipped}: {x!r} != {y!r} in a fresh render"
            continue
        assert abs(fx - fy) <= TEXT_RTOL * max(abs(fx), abs(fy), 1e-12), \
            f"{shipped}: {x} != {y} in a fresh render"


def _same(shipped: Path, fresh: Path) -> None:
    assert shipped.is_file(), f"missing shipped file {shipped}"
    if shipped.suffix == ".png":
        a = cv2.imread(str(shipped), cv2.IMREAD_UNCHANGED)
        b = cv2.imread(str(fresh), cv2.IMREAD_UNCHANGED)
        assert a is not None and b is not None
        assert a.dtype == b.dtype and a.shape == b.shape, shipped
        diff = np.abs(a.astype(np.int64) - b.astype(np.int64))
        assert (diff > 1).mean() <= PNG_JUMP_SHARE, \
            f"{shipped}: values differ by up to {diff.max()} from a fresh render"
        assert (diff > 0).mean() <= PNG_STEP_SHARE, \
            f"{shipped}: {100 * (diff > 0).mean():.2f} % of values differ from a fresh render"
    elif shipped.suffix == ".npy":
        a, b = np.load(shipped), np.load(fresh)
        assert a.dtype == b.dtype and a.shape == b.shape, shipped
        close = np.isclose(a, b, rtol=NPY_RTOL, atol=0)
        assert close.mean() >= 1 - PNG_JUMP_SHARE, f"{shipped} differs from a fresh render"
    else:
        _same_text(shipped, fresh)


def test_comparison_can_fail(tmp_path):
    """The tolerant comparison still refuses a different world: a changed digit, a PNG moved by
    two steps or one step on many pixels."""
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    a.write_text("1 0.5 0 0\n")
    b.write_text("1 0.5000001 0 0\n")
    with pytest.raises(AssertionError):
        _same(a, b)
    img = np.full((8, 8, 3), 100, np.uint8)
    cv2.imwrite(str(tmp_path / "a.png"), img)
    cv2.imwrite(str(tmp_path / "b.png"), img + 1)
    with pytest.raises(AssertionError, match="% of values"):
        _same(tmp_path / "a.png", tmp_path / "b.png")
    one = img.copy()
    one[0, 0, 0] += 2
    cv2.imwrite(str(tmp_path / "c.png"), one)
    with pytest.raises(AssertionError, match="up to 2"):
        _same(tmp_path / "a.png", tmp_path / "c.png")


def _tracked(folder: Path) -> list[Path]:
    """The files of ``folder`` that are part of the repository (not rendered on first use)."""
    rendered = {SAMPLES / part for part in data_samples.PARTS if part not in data_samples.SHIPPED}
    return [p for p in folder.rglob("*") if p.is_file()
            and not any(r in p.parents for r in rendered)]


def test_sizes_and_counts():
    # the repository holds at most 60 MB of data and checkpoints together; checkpoints 20 MB
    assert sum(p.stat().st_size for p in _tracked(SAMPLES)) <= 60 * 10 ** 6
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


def test_every_part_matches_the_manifest():
    """The manifest lists exactly the files of every part, and each file's statistics match."""
    manifest = json.loads((SAMPLES / data_samples.MANIFEST).read_text())
    assert sorted(manifest) == sorted(data_samples.PARTS)
    for part in data_samples.PARTS:
        data_samples.verify_part(SAMPLES / part, manifest[part], part)
    assert data_samples.RAW_SEEDS == RAW_SEEDS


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
    fresh = sorted(p.relative_to(out) for p in out.rglob("*")
                   if p.is_file() and p.name != MARKER)      # the render's completeness marker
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
