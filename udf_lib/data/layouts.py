"""Writers of the synthetic world in KITTI's own directory layouts.

* **raw** (what the paper trains on)::

    OUT/DATE/calib_cam_to_cam.txt
    OUT/DATE/DATE_drive_NNNN_sync/image_02/data/NNNNNNNNNN.png   left, one per frame
    OUT/DATE/DATE_drive_NNNN_sync/image_03/data/NNNNNNNNNN.png   right
    OUT/DATE/DATE_drive_NNNN_sync/image_0{2,3}/timestamps.txt     10 Hz

* **kitti2015** (the scene-flow training layout the paper evaluates on); pair ``i`` is frames
  ``f_i`` (``_10``) and ``f_i + 1`` (``_11``), the ``f_i`` spread evenly over the drive::

    OUT/image_2/NNNNNN_10.png, NNNNNN_11.png      left
    OUT/image_3/NNNNNN_10.png, NNNNNN_11.png      right
    OUT/disp_occ_0/NNNNNN_10.png, disp_noc_0/     left disparity of frame 10 (uint16 / 256)
    OUT/flow_occ/NNNNNN_10.png, flow_noc/         F12 of the left camera (16-bit KITTI flow)
    OUT/obj_map/NNNNNN_10.png                     0 background, k > 0 moving car k
    OUT/calib_cam_to_cam/NNNNNN.txt
    OUT/depth/NNNNNN_10.npy                       udf extra: float32 depth of frame 10, metres
    OUT/pose/NNNNNN.txt                           udf extra: T12 (4x4, X_11 = T12 X_10)

* **kitti2012** (KITTI 2012 stereo/flow training; the same pairs as kitti2015 for the same seed
  and count, without obj_map and the udf extras)::

    OUT/colored_0/NNNNNN_10.png, NNNNNN_11.png    left
    OUT/colored_1/NNNNNN_10.png, NNNNNN_11.png    right
    OUT/disp_occ/NNNNNN_10.png, disp_noc/         left disparity of frame 10 (uint16 / 256)
    OUT/flow_occ/NNNNNN_10.png, flow_noc/         F12 of the left camera (16-bit KITTI flow)
    OUT/calib/NNNNNN.txt                          P0..P3 (no Tr), as KITTI 2012

* **odometry**::

    OUT/sequences/SS/image_2/NNNNNN.png, image_3/NNNNNN.png, calib.txt, times.txt
    OUT/poses/SS.txt          3x4 camera-to-world of the left camera per line, frame 0 = identity

All files go through :mod:`udf_lib.data.kitti` (atomic writes, KITTI encodings). ``only``
restricts the rendering to some frame (or pair) indices -- the calibration, pose and time files
are always written whole -- so that a test can re-render a few files of a shipped set.
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np
from tqdm import tqdm

from ..fileio import atomic_write_text
from . import kitti
from .synthetic import (Sample, World, WorldConfig, kitti_intrinsics, render_sample,
                        render_stereo)

__all__ = ["LAYOUTS", "KITTI_FOLDERS", "owned_paths", "world_for", "kitti2015_frames",
           "PAIR_FOLDERS", "write_raw", "write_kitti2015", "write_kitti2012", "write_odometry"]

LAYOUTS = ("raw", "kitti2015", "kitti2012", "odometry")


#: The folders each scene-flow layout writes under OUT.
KITTI_FOLDERS = {
    "kitti2015": ("image_2", "image_3", "disp_occ_0", "disp_noc_0", "flow_occ", "flow_noc",
                  "obj_map", "calib_cam_to_cam", "depth", "pose"),
    "kitti2012": ("colored_0", "colored_1", "disp_occ", "disp_noc", "flow_occ", "flow_noc",
                  "calib"),
}


def owned_paths(layout: str, out: str | Path, drive: int = 1, sequence: int = 0,
                date: str = "2011_09_26") -> list[Path]:
    """What a writer of ``layout`` writes under ``out``, and nothing else: raw the drive folder
    (the date's ``calib_cam_to_cam.txt`` is shared by its drives), kitti2015 / kitti2012 their
    folders (:data:`KITTI_FOLDERS`), odometry ``sequences/SS`` and ``poses/SS.txt``."""
    out = Path(out)
    if layout == "raw":
        return [out / date / f"{date}_drive_{drive:04d}_sync"]
    if layout == "odometry":
        return [out / "sequences" / f"{sequence:02d}", out / "poses" / f"{sequence:02d}.txt"]
    return [out / folder for folder in KITTI_FOLDERS[layout]]


def world_for(seed: int, frames_needed: int,
              world: Mapping[str, Any] | None = None) -> World:
    """The world of ``seed``, with the default length unless ``frames_needed`` needs more (the
    drive's frames depend on its speed profile: the road grows by half until they suffice).
    ``world``: overrides of :class:`~udf_lib.data.synthetic.WorldConfig` fields (e.g.
    ``{"cruise_speed": (1.5, 2.8)}``; :func:`~udf_lib.data.synthetic.config.world_overrides`
    parses them from text)."""
    cfg = WorldConfig(seed=seed, **dict(world or {}))
    world = World(cfg)
    while world.n_frames < frames_needed:
        cfg = replace(cfg, length=cfg.length * 1.5)
        world = World(cfg)
    return world


def _clock(frame: int) -> str:
    """KITTI raw timestamp of a frame at 10 Hz, starting at 12:00:00."""
    t = frame / 10.0
    return f"2011-09-26 {12 + int(t // 3600):02d}:{int(t % 3600 // 60):02d}:{t % 60:012.9f}"


def _indices(count: int, only: Iterable[int] | None, what: str) -> list[int]:
    if count < 1:
        raise ValueError(f"count must be >= 1, got {count}")
    if only is None:
        return list(range(count))
    chosen = sorted(set(int(i) for i in only))
    bad = [i for i in chosen if not 0 <= i < count]
    if bad:
        raise ValueError(f"only: {what} indices must lie in [0, {count - 1}], got {bad}")
    return chosen


def _progress(items: list[int], desc: str, progress: bool):
    return tqdm(items, desc=desc, unit="frame" if "pair" not in desc else "pair",
                disable=not progress, dynamic_ncols=True)


def write_raw(out: str | Path, seed: int = 0, count: int = 200, size: tuple[int, int] = (416, 128),
              date: str = "2011_09_26", drive: int = 1, only: Sequence[int] | None = None,
              progress: bool = True,
              world: Mapping[str, Any] | None = None) -> Path:
    """Render ``count`` consecutive stereo frames in the KITTI raw layout; returns the drive
    folder ``OUT/DATE/DATE_drive_NNNN_sync``."""
    world = world_for(seed, count, world)
    root = Path(out) / date
    drive_dir = root / f"{date}_drive_{drive:04d}_sync"
    kitti.write_calib_cam_to_cam(root / "calib_cam_to_cam.txt", kitti_intrinsics(size),
                                 world.config.baseline, size)
    stamps = "".join(_clock(i) + "\n" for i in range(count))
    for cam in ("image_02", "image_03"):
        atomic_write_text(drive_dir / cam / "timestamps.txt", stamps)
    for i in _progress(_indices(count, only, "frame"), f"raw {date} drive {drive}", progress):
        left, right = render_stereo(world, i, size)
        kitti.write_image(drive_dir / "image_02" / "data" / f"{i:010d}.png", left)
        kitti.write_image(drive_dir / "image_03" / "data" / f"{i:010d}.png", right)
    return drive_dir


def kitti2015_frames(world: World, count: int) -> np.ndarray:
    """Frame-1 index of each of ``count`` pairs, spread evenly over the drive."""
    last = world.n_frames - 2
    return np.linspace(5, last, count).round().astype(int) if count > 1 else np.array([5])


#: The folders of the images and the ground truth both scene-flow layouts hold, by what they
#: hold (:data:`KITTI_FOLDERS` lists every folder).
PAIR_FOLDERS = {
    "kitti2015": {"left": "image_2", "right": "image_3", "disp_occ": "disp_occ_0",
                  "disp_noc": "disp_noc_0", "flow_occ": "flow_occ", "flow_noc": "flow_noc"},
    "kitti2012": {"left": "colored_0", "right": "colored_1", "disp_occ": "disp_occ",
                  "disp_noc": "disp_noc", "flow_occ": "flow_occ", "flow_noc": "flow_noc"},
}


def _write_pairs(layout: str, out: str | Path, seed: int, count: int, size: tuple[int, int],
                 only: Sequence[int] | None, progress: bool, world: Mapping[str, Any] | None,
                 extras: Callable[[Path, str, Sample], None]) -> Path:
    """Render ``count`` pairs of ``layout`` (``kitti2015``, ``kitti2012``) into ``out``: both
    frames of both cameras, the disparity and the flow (all and non-occluded pixels) of each
    pair; ``extras(root, name, sample)`` writes the layout's other files of a pair."""
    world = world_for(seed, 2 * count + 10, world)   # pairs at least 2 frames apart
    root = Path(out)
    folder = PAIR_FOLDERS[layout]
    frames = kitti2015_frames(world, count)
    for i in _progress(_indices(count, only, "pair"), f"{layout} pairs", progress):
        s = render_sample(world, int(frames[i]), size)
        name = f"{i:06d}"
        for cam, first, second in (("left", s.left1, s.left2), ("right", s.right1, s.right2)):
            kitti.write_image(root / folder[cam] / f"{name}_10.png", first)
            kitti.write_image(root / folder[cam] / f"{name}_11.png", second)
        for region, disp_valid, flow_valid in (("occ", s.disp_occ_valid, s.flow_occ_valid),
                                               ("noc", s.disp_noc_valid, s.flow_noc_valid)):
            kitti.write_disparity_png(root / folder[f"disp_{region}"] / f"{name}_10.png", s.disp1,
                                      disp_valid)
            kitti.write_flow_png(root / folder[f"flow_{region}"] / f"{name}_10.png", s.flow,
                                 flow_valid)
        extras(root, name, s)
    return root


def write_kitti2015(out: str | Path, seed: int = 1, count: int = 20,
                    size: tuple[int, int] = (416, 128), only: Sequence[int] | None = None,
                    progress: bool = True,
                    world: Mapping[str, Any] | None = None) -> Path:
    """Render ``count`` pairs with every ground truth in the KITTI 2015 layout (+ udf extras:
    ``depth/`` frame 1's depth in metres, ``pose/`` the pair's ``T12``)."""
    def extras(root: Path, name: str, s: Sample) -> None:
        kitti.write_obj_map(root / "obj_map" / f"{name}_10.png", s.obj_map)
        kitti.write_calib_cam_to_cam(root / "calib_cam_to_cam" / f"{name}.txt", s.K, s.baseline,
                                     size)
        kitti.write_depth_npy(root / "depth" / f"{name}_10.npy", s.depth1)
        kitti.write_pose_matrix(root / "pose" / f"{name}.txt", s.T12)

    return _write_pairs("kitti2015", out, seed, count, size, only, progress, world, extras)


def write_kitti2012(out: str | Path, seed: int = 1, count: int = 20,
                    size: tuple[int, int] = (416, 128), only: Sequence[int] | None = None,
                    progress: bool = True,
                    world: Mapping[str, Any] | None = None) -> Path:
    """Render ``count`` pairs with their ground truth in the KITTI 2012 layout: the pairs of
    :func:`write_kitti2015` for the same ``seed``, ``count`` and ``size``."""
    def extras(root: Path, name: str, s: Sample) -> None:
        kitti.write_odometry_calib(root / "calib" / f"{name}.txt", s.K, s.baseline,
                                   velo_to_cam=False)

    return _write_pairs("kitti2012", out, seed, count, size, only, progress, world, extras)


def write_odometry(out: str | Path, seed: int = 2, count: int = 1000,
                   size: tuple[int, int] = (416, 128), sequence: int = 0,
                   only: Sequence[int] | None = None, progress: bool = True,
                   world: Mapping[str, Any] | None = None) -> Path:
    """Render a ``count``-frame stereo sequence in the KITTI odometry layout; returns
    ``OUT/sequences/SS``."""
    world = world_for(seed, count, world)
    root = Path(out)
    seq = root / "sequences" / f"{sequence:02d}"
    poses = world.trajectory(count)
    kitti.write_odometry_poses(root / "poses" / f"{sequence:02d}.txt",
                               np.linalg.inv(poses[0]) @ poses)
    kitti.write_odometry_calib(seq / "calib.txt", kitti_intrinsics(size), world.config.baseline)
    times = "".join(f"{i / 10:.6e}\n" for i in range(count))
    atomic_write_text(seq / "times.txt", times)
    for i in _progress(_indices(count, only, "frame"), f"odometry {sequence:02d}", progress):
        left, right = render_stereo(world, i, size)
        kitti.write_image(seq / "image_2" / f"{i:06d}.png", left)
        kitti.write_image(seq / "image_3" / f"{i:06d}.png", right)
    return seq
