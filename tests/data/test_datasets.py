"""Tests of udf_lib.data.datasets on tiny folders written with udf_lib.data.kitti."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from udf_lib.data import kitti
from udf_lib.data.kitti import KittiFormatError
from udf_lib.data.datasets import (
    DatasetError,
    Kitti2012Eval,
    Kitti2015Eval,
    OdometryPairs,
    OdometrySequence,
    RawPairs,
    mirror_intrinsics,
    stereo_mirror_swap,
    training_pairs,
)

W, H = 64, 32
K_A = np.array([[40.0, 0.0, 21.0], [0.0, 42.0, 15.0], [0.0, 0.0, 1.0]])
K_B = np.array([[50.0, 0.0, 30.5], [0.0, 50.0, 14.5], [0.0, 0.0, 1.0]])


def random_image(rng: np.random.Generator, w: int = W, h: int = H) -> np.ndarray:
    return rng.integers(0, 256, (h, w, 3), dtype=np.uint8)


def make_raw(root: Path, drives: dict[str, dict[int, int]], seed: int = 0) -> None:
    """``drives = {date: {drive number: frame count}}``; date 0 gets K_A, baseline 0.5, the
    next K_B, baseline 0.6."""
    rng = np.random.default_rng(seed)
    for (date, by_drive), K, b in zip(drives.items(), (K_A, K_B), (0.5, 0.6)):
        kitti.write_calib_cam_to_cam(root / date / "calib_cam_to_cam.txt", K, b, (W, H))
        for drive, frames in by_drive.items():
            folder = root / date / f"{date}_drive_{drive:04d}_sync"
            for i in range(frames):
                for cam in ("image_02", "image_03"):
                    kitti.write_image(folder / cam / "data" / f"{i:010d}.png", random_image(rng))


@pytest.fixture
def raw_root(tmp_path: Path) -> Path:
    make_raw(tmp_path / "raw", {"2011_09_26": {1: 3, 5: 4}, "2011_09_28": {2: 2}})
    return tmp_path / "raw"


def frame_path(root: Path, date: str, drive: int, cam: int, i: int) -> Path:
    drive_folder = root / date / f"{date}_drive_{drive:04d}_sync"
    return drive_folder / f"image_0{cam}" / "data" / f"{i:010d}.png"


# ----------------------------------------------------------------------------------- RawPairs


def test_raw_pairs_count_shapes_calib(raw_root: Path) -> None:
    ds = RawPairs(raw_root, size=(32, 16))
    assert len(ds) == 2 + 3 + 1  # consecutive pairs of drives with 3, 4 and 2 frames
    for i in range(len(ds)):
        item = ds[i]
        for key in ("L1", "R1", "L2", "R2"):
            assert item[key].shape == (3, 16, 32) and item[key].dtype == torch.float32
            assert 0.0 <= item[key].min() and item[key].max() <= 1.0
        assert item["K"].dtype == torch.float32 and item["baseline"].shape == ()
        K, b = (K_A, 0.5) if i < 5 else (K_B, 0.6)  # the calibration of the drive's date
        expected = K * np.array([[0.5], [0.5], [1.0]])
        np.testing.assert_allclose(item["K"].numpy(), expected, rtol=1e-6)
        assert item["baseline"].item() == pytest.approx(b, rel=1e-6)
        assert not item["mirrored"] and not item["time_swapped"]


def test_raw_pairs_images_are_consecutive_frames_resized_like_opencv(raw_root: Path) -> None:
    date = "2011_09_26"
    # A non-integer factor: at exactly 1/2, bilinear and area averaging coincide.
    ds_down, ds_up, ds_same = (RawPairs(raw_root, size=s) for s in ((40, 20), (96, 48), None))
    item_down, item_up, item_same = ds_down[3], ds_up[3], ds_same[3]  # drive 5, frames 1 -> 2
    for key, cam, i in (("L1", 2, 1), ("R1", 3, 1), ("L2", 2, 2), ("R2", 3, 2)):
        rgb = kitti.read_image(frame_path(raw_root, date, 5, cam, i)).astype(np.float32) / 255
        np.testing.assert_array_equal(item_same[key].permute(1, 2, 0).numpy(), rgb)
        area = cv2.resize(rgb, (40, 20), interpolation=cv2.INTER_AREA)
        np.testing.assert_allclose(item_down[key].permute(1, 2, 0).numpy(), area, atol=1e-6)
        linear = cv2.resize(rgb, (96, 48), interpolation=cv2.INTER_LINEAR)
        np.testing.assert_allclose(item_up[key].permute(1, 2, 0).numpy(), linear, atol=1e-6)
    np.testing.assert_allclose(item_same["K"].numpy(), K_A, rtol=1e-7)


def test_raw_pairs_K_scaled_anisotropically(raw_root: Path) -> None:
    K = RawPairs(raw_root, size=(48, 8))[0]["K"].numpy()
    expected = [[40.0 * 0.75, 0.0, 21.0 * 0.75], [0.0, 42.0 * 0.25, 15.0 * 0.25], [0, 0, 1]]
    np.testing.assert_allclose(K, expected, rtol=1e-6)


def test_gap_in_frame_numbers_breaks_pairs(raw_root: Path) -> None:
    for cam in (2, 3):
        frame_path(raw_root, "2011_09_26", 5, cam, 2).unlink()  # drive 5 keeps frames 0, 1, 3
    assert len(RawPairs(raw_root, size=None)) == 2 + 1 + 1


def test_a_standing_camera_repeats_the_first_pair_and_leaves_the_other_coins(raw_root: Path
                                                                             ) -> None:
    """data.standing: an item made a standing camera has (L2, R2) equal to (L1, R1) (with the
    photometric augmentation: equal up to each image's own noise); every other item, and the
    mirror and time-order coins of all, are those of the same dataset without it; the share of
    standing items follows the probability; a probability outside [0, 1) is refused."""
    kwargs = dict(size=(32, 16), augment=True, seed=3)
    plain, standing = RawPairs(raw_root, **kwargs), RawPairs(raw_root, standing=0.5, **kwargs)
    noisy = RawPairs(raw_root, standing=0.5, photometric=True, **kwargs)
    count = total = 0
    for epoch in range(12):
        for ds in (plain, standing, noisy):
            ds.set_epoch(epoch)
        for i in range(len(plain)):
            a, b, c = plain[i], standing[i], noisy[i]
            assert not a["standing"] and bool(b["standing"]) == bool(c["standing"])
            assert (a["mirrored"], a["time_swapped"]) == (b["mirrored"], b["time_swapped"])
            total += 1
            if not b["standing"]:
                assert all(torch.equal(a[k], b[k]) for k in ("L1", "R1", "L2", "R2", "K"))
                continue
            count += 1
            assert torch.equal(b["L1"], a["L1"]) and torch.equal(b["R1"], a["R1"])
            assert torch.equal(b["L2"], b["L1"]) and torch.equal(b["R2"], b["R1"])
            assert not torch.equal(c["L2"], c["L1"])                 # each its own noise
            assert (c["L2"] - c["L1"]).abs().mean() < 0.05
    assert 0.3 * total < count < 0.7 * total, (count, total)
    for bad in (-0.1, 1.0):
        with pytest.raises(ValueError, match="standing must be a probability"):
            RawPairs(raw_root, standing=bad, **kwargs)


def flags(ds: RawPairs) -> list[tuple[bool, bool]]:
    return [(bool(ds[i]["mirrored"]), bool(ds[i]["time_swapped"])) for i in range(len(ds))]


def test_augmentation_reproducible_and_epoch_dependent(raw_root: Path) -> None:
    a = RawPairs(raw_root, size=(32, 16), augment=True, seed=3)
    b = RawPairs(raw_root, size=(32, 16), augment=True, seed=3)
    for i in range(len(a)):
        for key, value in a[i].items():
            assert torch.equal(value, b[i][key]), key
    by_epoch = []
    for epoch in range(4):
        a.set_epoch(epoch)
        by_epoch.append(flags(a))
    assert len({tuple(f) for f in by_epoch}) > 1  # the epoch changes the draws
    a.set_epoch(0)
    assert flags(a) == by_epoch[0]  # and returning to an epoch repeats them
    other = RawPairs(raw_root, size=(32, 16), augment=True, seed=4)
    assert flags(other) != by_epoch[0]
    every = [f for epoch_flags in by_epoch for f in epoch_flags]
    assert {m for m, _ in every} == {True, False} and {t for _, t in every} == {True, False}


def test_time_swap_can_be_switched_off_keeping_the_mirror_draws(raw_root: Path) -> None:
    both = RawPairs(raw_root, size=(32, 16), augment=True, seed=3)
    mirror_only = RawPairs(raw_root, size=(32, 16), augment=True, seed=3, time_swap=False)
    swapped_somewhere = False
    for epoch in range(4):
        both.set_epoch(epoch)
        mirror_only.set_epoch(epoch)
        for (m1, t1), (m2, t2) in zip(flags(both), flags(mirror_only)):
            assert m1 == m2 and not t2
            swapped_somewhere |= t1
    assert swapped_somewhere


def find_item(ds: RawPairs, index: int, mirrored: bool, time_swapped: bool) -> dict:
    for epoch in range(100):
        ds.set_epoch(epoch)
        item = ds[index]
        if bool(item["mirrored"]) == mirrored and bool(item["time_swapped"]) == time_swapped:
            return item
    raise AssertionError("no epoch with the wanted augmentation")


def test_time_swap_really_swaps(raw_root: Path) -> None:
    plain = RawPairs(raw_root, size=(32, 16))[2]
    aug = RawPairs(raw_root, size=(32, 16), augment=True)
    swapped = find_item(aug, 2, mirrored=False, time_swapped=True)
    for new, old in (("L1", "L2"), ("R1", "R2"), ("L2", "L1"), ("R2", "R1")):
        assert torch.equal(swapped[new], plain[old]), new
    assert torch.equal(swapped["K"], plain["K"])
    untouched = find_item(aug, 2, mirrored=False, time_swapped=False)
    assert all(torch.equal(untouched[k], plain[k]) for k in ("L1", "R1", "L2", "R2", "K"))


def test_mirror_swap_images(raw_root: Path) -> None:
    plain = RawPairs(raw_root, size=(32, 16))[1]
    both = find_item(RawPairs(raw_root, size=(32, 16), augment=True), 1, True, True)
    for new, old in (("L1", "R2"), ("R1", "L2"), ("L2", "R1"), ("R2", "L1")):
        assert torch.equal(both[new], plain[old].flip(-1)), new


def point_image(u: int, v: int) -> np.ndarray:
    image = np.zeros((H, W, 3), np.uint8)
    image[v, u] = 255
    return image


def bright_pixel(image: torch.Tensor) -> tuple[int, int]:
    v, u = np.unravel_index(int(image.sum(0).argmax()), image.shape[1:])
    return int(u), int(v)


# Two scene points, one per frame, in left-camera coordinates (metres): (x, y, z).
# With fx = 40, cx = 21, fy = 42, cy = 15, baseline 0.5 they project to integer pixels.
POINTS = {"1": np.array([0.9, -10 / 21, 4.0]), "2": np.array([1.2, 10 / 42, 2.0])}


def project(K: np.ndarray, X: np.ndarray) -> np.ndarray:
    p = K @ X
    return p[:2] / p[2]


@pytest.fixture
def point_root(tmp_path: Path) -> Path:
    """A drive of 2 frames, each showing one bright scene point in both cameras."""
    root = tmp_path / "points"
    date = "2011_09_26"
    kitti.write_calib_cam_to_cam(root / date / "calib_cam_to_cam.txt", K_A, 0.5, (W, H))
    for t, X in POINTS.items():
        frame = int(t) - 1
        for cam, offset in ((2, 0.0), (3, 0.5)):  # the right camera is at +baseline along x
            u, v = np.round(project(K_A, X - [offset, 0.0, 0.0])).astype(int)
            kitti.write_image(frame_path(root, date, 1, cam, frame), point_image(u, v))
    return root


def test_point_scene_is_a_valid_stereo_pair(point_root: Path) -> None:
    item = RawPairs(point_root, size=None)[0]
    K, b = item["K"].double().numpy(), item["baseline"].item()
    for t, X in POINTS.items():
        np.testing.assert_allclose(bright_pixel(item[f"L{t}"]), project(K, X), atol=1e-9)
        np.testing.assert_allclose(bright_pixel(item[f"R{t}"]), project(K, X - [b, 0, 0]),
                                   atol=1e-9)


@pytest.mark.parametrize("time_swapped", [False, True])
def test_mirror_swap_is_a_valid_stereo_pair(point_root: Path, time_swapped: bool) -> None:
    """After the mirror-swap, the new left camera is the mirrored original right camera: it
    sees X' = mirror(X - b e_x) = (b - x, y, z) with the mirrored K, and the new right camera
    sits at +baseline from it (it sees mirror(X)): positive disparities."""
    ds = RawPairs(point_root, size=None, augment=True)
    item = find_item(ds, 0, mirrored=True, time_swapped=time_swapped)
    K, b = item["K"].double().numpy(), item["baseline"].item()
    assert b == pytest.approx(0.5)
    assert K[0, 2] == pytest.approx(W - 1 - 21.0)
    for t in "12":
        X = (POINTS[("2" if t == "1" else "1") if time_swapped else t] - [b, 0.0, 0.0]) \
            * [-1.0, 1.0, 1.0]
        uL, vL = bright_pixel(item[f"L{t}"])
        uR, vR = bright_pixel(item[f"R{t}"])
        assert vL == vR and uL - uR == pytest.approx(K[0, 0] * b / X[2])  # d > 0
        np.testing.assert_allclose((uL, vL), project(K, X), atol=1e-9)
        np.testing.assert_allclose((uR, vR), project(K, X - [b, 0, 0]), atol=1e-9)


def test_mirror_without_cx_reproduces_original_code(point_root: Path) -> None:
    ds = RawPairs(point_root, size=None, augment=True, mirror_cx=False)
    item = find_item(ds, 0, mirrored=True, time_swapped=False)
    K = item["K"].double().numpy()
    np.testing.assert_allclose(K, K_A, rtol=1e-7)  # K untouched, as in the original code
    X = (POINTS["1"] - [0.5, 0.0, 0.0]) * [-1.0, 1.0, 1.0]
    u_seen, _ = bright_pixel(item["L1"])
    assert u_seen - project(K, X)[0] == pytest.approx(W - 1 - 2 * 21.0)  # off by W-1-2cx


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_mirror_intrinsics_matches_flipped_projection(dtype: torch.dtype) -> None:
    """Projecting mirrored points with the mirrored K equals flipping the projections."""
    K = torch.tensor([[[40.0, 0.3, 21.0], [0.0, 42.0, 15.0], [0.0, 0.0, 1.0]],
                      [[50.0, 0.0, 30.5], [0.0, 50.0, 14.5], [0.0, 0.0, 1.0]]], dtype=dtype)
    X = torch.rand(2, 3, 5, dtype=dtype) + torch.tensor([[-0.5], [-0.5], [2.0]], dtype=dtype)
    Km = mirror_intrinsics(K, W)
    p = K @ X
    pm = Km @ (X * torch.tensor([[-1.0], [1.0], [1.0]], dtype=dtype))
    torch.testing.assert_close(pm[:, 0] / pm[:, 2], W - 1 - p[:, 0] / p[:, 2])
    torch.testing.assert_close(pm[:, 1] / pm[:, 2], p[:, 1] / p[:, 2])


def test_stereo_mirror_swap_batched() -> None:
    batch = {k: torch.rand(2, 3, 4, 6) for k in ("L1", "R1", "L2", "R2")}
    batch["K"] = torch.eye(3).repeat(2, 1, 1)
    out = stereo_mirror_swap(batch)
    assert torch.equal(out["L1"], batch["R1"].flip(-1))
    assert torch.equal(out["K"][:, 0, 2], torch.full((2,), 5.0))
    assert torch.equal(batch["K"][:, 0, 2], torch.zeros(2))  # the input is not modified


def test_dataloader_two_workers_reproducible(raw_root: Path) -> None:
    ds = RawPairs(raw_root, size=(32, 16), augment=True, seed=1)
    ds.set_epoch(2)
    serial = list(DataLoader(ds, batch_size=2, num_workers=0))
    parallel = list(DataLoader(ds, batch_size=2, num_workers=2))
    assert len(parallel) == 3 and parallel[0]["L1"].shape == (2, 3, 16, 32)
    for a, b in zip(serial, parallel):
        for key in a:
            assert torch.equal(a[key], b[key]), key


def test_raw_missing_right_frame_named(raw_root: Path) -> None:
    missing = frame_path(raw_root, "2011_09_26", 5, 3, 2)
    missing.unlink()
    with pytest.raises(DatasetError, match=str(missing)):
        RawPairs(raw_root)


def test_raw_missing_calib_named(raw_root: Path) -> None:
    (raw_root / "2011_09_28" / "calib_cam_to_cam.txt").unlink()
    with pytest.raises(DatasetError, match=r"2011_09_28/calib_cam_to_cam\.txt"):
        RawPairs(raw_root)


def test_raw_missing_folders(raw_root: Path, tmp_path: Path) -> None:
    drive = raw_root / "2011_09_28" / "2011_09_28_drive_0002_sync"
    for f in (drive / "image_03" / "data").iterdir():
        f.unlink()
    (drive / "image_03" / "data").rmdir()
    with pytest.raises(DatasetError, match=r"2011_09_28_drive_0002_sync/image_03/data"):
        RawPairs(raw_root)
    with pytest.raises(DatasetError, match="nowhere"):
        RawPairs(tmp_path / "nowhere")
    (tmp_path / "empty" / "2011_01_01").mkdir(parents=True)
    with pytest.raises(DatasetError, match="empty.*no DATE/DATE_drive_NNNN_sync"):
        RawPairs(tmp_path / "empty")
    with pytest.raises(FileNotFoundError):  # DatasetError is a FileNotFoundError
        RawPairs(tmp_path / "nowhere")


#: KITTI raw image sizes by date (S_rect_02 of the real calibration files).
KITTI_RAW_SIZES = {"2011_09_26": (1242, 375), "2011_09_28": (1224, 370),
                   "2011_09_29": (1238, 374), "2011_09_30": (1226, 370),
                   "2011_10_03": (1241, 376)}


def _write_smooth(path: Path, w: int, h: int, value: int) -> None:
    """A quickly written image of size w x h (a ramp: compresses fast at any level)."""
    ramp = (np.arange(w)[None, :, None] * 255 // w + value) % 256
    kitti.write_image(path, np.broadcast_to(ramp, (h, w, 3)).astype(np.uint8))


def test_raw_pairs_take_every_kitti_size_with_its_own_intrinsics(tmp_path: Path) -> None:
    """The five sizes of KITTI raw in one training set: every item at the training size, each
    drive's K scaled by its own size ratios; velodyne, oxts, grey images and the other
    calibration files of a KITTI download ignored."""
    root = tmp_path / "raw"
    Ks = {}
    for n, (date, (w, h)) in enumerate(sorted(KITTI_RAW_SIZES.items())):
        Ks[date] = np.array([[700.0 + n, 0.0, w / 2 - n], [0.0, 700.0 + n, h / 2 + n],
                             [0.0, 0.0, 1.0]])
        kitti.write_calib_cam_to_cam(root / date / "calib_cam_to_cam.txt", Ks[date],
                                     0.53 + 0.001 * n, (w, h))
        (root / date / "calib_velo_to_cam.txt").write_text("R: 1 0 0 0 1 0 0 0 1\n")
        drive = root / date / f"{date}_drive_{n + 1:04d}_sync"
        for i in range(2):
            for cam in ("image_02", "image_03", "image_00"):
                _write_smooth(drive / cam / "data" / f"{i:010d}.png", w, h, 40 * i + n)
        for junk in ("velodyne_points/data/0000000000.bin", "oxts/data/0000000000.txt"):
            (drive / junk).parent.mkdir(parents=True)
            (drive / junk).write_bytes(b"\x00" * 8)
    ds = RawPairs(root, size=(416, 128))
    assert len(ds) == 5
    for index, (date, (w, h)) in enumerate(sorted(KITTI_RAW_SIZES.items())):
        item = ds[index]
        assert item["L1"].shape == (3, 128, 416) and item["R2"].shape == (3, 128, 416)
        expected = Ks[date] * np.array([[416 / w], [128 / h], [1.0]])
        np.testing.assert_allclose(item["K"].numpy(), expected, rtol=1e-6)
        assert item["baseline"].item() == pytest.approx(0.53 + 0.001 * index, rel=1e-6)
        assert ds.pairs[index][0][0].endswith(f"{date}_drive_{index + 1:04d}_sync/image_02/data/"
                                              "0000000000.png")


def test_paper_split_leaves_out_the_kitti2015_drives(tmp_path: Path) -> None:
    make_raw(tmp_path / "raw", {"2011_09_26": {1: 3, 5: 4}, "2011_09_28": {2: 2, 1: 2}})
    everything = RawPairs(tmp_path / "raw", size=None)
    paper = RawPairs(tmp_path / "raw", size=None, split="paper")
    assert len(everything) == 2 + 3 + 1 + 1 and everything.excluded == []
    assert paper.excluded == ["2011_09_26_drive_0005_sync", "2011_09_28_drive_0002_sync"]
    kept = {Path(p[0][0]).parents[2].name for p in paper.pairs}
    assert kept == {"2011_09_26_drive_0001_sync", "2011_09_28_drive_0001_sync"}
    assert len(paper) == 2 + 1
    with pytest.raises(ValueError, match="unknown raw split 'eigen'"):
        RawPairs(tmp_path / "raw", split="eigen")
    make_raw(tmp_path / "only", {"2011_09_26": {5: 3}})
    with pytest.raises(DatasetError, match=r"1 left out by split='paper'"):
        RawPairs(tmp_path / "only", split="paper")


SHARED_MAPPING = (Path(__file__).resolve().parents[3] / "shared" / "reference"
                  / "kitti2015_train_mapping.txt")


@pytest.mark.skipif(not SHARED_MAPPING.is_file(),
                    reason=f"{SHARED_MAPPING}: KITTI's devkit mapping is not here (not part of "
                           "the repository)")
def test_the_embedded_drive_list_is_the_devkit_mapping() -> None:
    from udf_lib.data.splits import KITTI2015_TRAIN_DRIVES
    lines = SHARED_MAPPING.read_text().splitlines()
    assert len(lines) == 200
    drives = [line.split()[1] for line in lines if line.strip()]
    assert {d: drives.count(d) for d in set(drives)} == KITTI2015_TRAIN_DRIVES


def test_odometry_pairs_train_on_sequences_00_to_08(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    for seq in range(11):
        folder = tmp_path / "odo" / "sequences" / f"{seq:02d}"
        scale = np.array([[1 + seq / 10], [1 + seq / 10], [1.0]])
        kitti.write_odometry_calib(folder / "calib.txt", K_A * scale, 0.54)
        for i in range(2 + (seq == 4)):
            for cam in (2, 3):
                kitti.write_image(folder / f"image_{cam}" / f"{i:06d}.png", random_image(rng))
    ds = training_pairs(tmp_path / "odo", "odometry", size=(32, 16), augment=True)
    assert isinstance(ds, OdometryPairs) and len(ds) == 9 + 1
    seqs = [Path(p[0][0]).parents[1].name for p in ds.pairs]
    assert seqs == ["00", "01", "02", "03", "04", "04", "05", "06", "07", "08"]
    item = ds[-1]
    np.testing.assert_allclose(item["K"][0, 0].item(), K_A[0, 0] * 1.8 * 32 / W, rtol=1e-6)
    assert OdometryPairs(tmp_path / "odo", None, sequences=(9, 10)).sequences == ["09", "10"]
    with pytest.raises(DatasetError, match=r"sequences/11"):
        OdometryPairs(tmp_path / "odo", sequences=[11])
    make_raw(tmp_path / "raw", {"2011_09_26": {5: 3, 1: 2}})
    raw = training_pairs(tmp_path / "raw", "paper", None)
    assert type(raw) is RawPairs and raw.split == "paper" and len(raw) == 1


# ------------------------------------------------------------------------------ Kitti2015Eval


def make_kitti2015(root: Path, sizes: list[tuple[int, int]], extras: bool) -> dict[str, dict]:
    """Frames of the given (W, H) sizes in the kitti2015 layout; returns the written GT."""
    rng = np.random.default_rng(9)
    written = {}
    for n, (w, h) in enumerate(sizes):
        i = f"{n:06d}"
        for cam in (2, 3):
            for t in ("10", "11"):
                kitti.write_image(root / f"image_{cam}" / f"{i}_{t}.png", random_image(rng, w, h))
        flow = rng.integers(-64 * 20, 64 * 20, (h, w, 2)) / 64
        occ, noc = rng.random((h, w)) > 0.2, rng.random((h, w)) > 0.5
        disp = rng.integers(1, 256 * 40, (h, w)) / 256
        K = K_A * np.array([[w / W], [h / H], [1.0]])
        kitti.write_flow_png(root / "flow_occ" / f"{i}_10.png", flow, occ)
        kitti.write_flow_png(root / "flow_noc" / f"{i}_10.png", flow, occ & noc)
        kitti.write_disparity_png(root / "disp_occ_0" / f"{i}_10.png", disp, occ)
        kitti.write_disparity_png(root / "disp_noc_0" / f"{i}_10.png", disp, occ & noc)
        kitti.write_calib_cam_to_cam(root / "calib_cam_to_cam" / f"{i}.txt", K, 0.54, (w, h))
        gt = {"flow": flow, "occ": occ, "noc": occ & noc, "disp": disp, "K": K}
        if extras:
            gt["obj"] = rng.integers(0, 3, (h, w))
            gt["depth"] = rng.uniform(2, 50, (h, w)).astype(np.float32)
            T = np.eye(4)
            T[:3, 3] = [0.0, 0.01 * n, 0.8]
            gt["T12"] = T
            kitti.write_obj_map(root / "obj_map" / f"{i}_10.png", gt["obj"])
            kitti.write_depth_npy(root / "depth" / f"{i}_10.npy", gt["depth"])
            kitti.write_pose_matrix(root / "pose" / f"{i}.txt", T)
        written[i] = gt
    return written


def test_kitti2015_items_and_collate(tmp_path: Path) -> None:
    sizes = [(64, 32), (62, 30)]  # real KITTI frames differ in size too
    gt = make_kitti2015(tmp_path / "k15", sizes, extras=True)
    ds = Kitti2015Eval(tmp_path / "k15", size=(32, 16))
    assert len(ds) == 2 and ds.frame_ids == ["000000", "000001"]
    for n, (w, h) in enumerate(sizes):
        item, g = ds[n], gt[f"{n:06d}"]
        assert item["frame_id"] == f"{n:06d}"
        assert item["L1"].shape == (3, 16, 32)
        np.testing.assert_array_equal(item["flow_occ"], np.where(g["occ"][..., None], g["flow"], 0))
        np.testing.assert_array_equal(item["flow_occ_valid"], g["occ"])
        np.testing.assert_array_equal(item["flow_noc_valid"], g["noc"])
        np.testing.assert_array_equal(item["disp_occ"], np.where(g["occ"], g["disp"], 0))
        np.testing.assert_array_equal(item["disp_occ_valid"], g["occ"])
        np.testing.assert_array_equal(item["disp_noc_valid"], g["noc"])
        np.testing.assert_array_equal(item["obj_map"], g["obj"])
        np.testing.assert_array_equal(item["depth"], g["depth"])
        np.testing.assert_array_equal(item["T12"], g["T12"])
        np.testing.assert_array_equal(item["K_orig"], g["K"])
        expected_K = g["K"] * np.array([[32 / w], [16 / h], [1.0]])
        np.testing.assert_allclose(item["K"].numpy(), expected_K, rtol=1e-6)
        assert item["flow_occ"].shape == (h, w, 2) and item["disp_occ"].shape == (h, w)
    batch = next(iter(DataLoader(ds, batch_size=2, collate_fn=Kitti2015Eval.collate)))
    assert batch["L1"].shape == (2, 3, 16, 32) and batch["K"].shape == (2, 3, 3)
    assert batch["baseline"].shape == (2,)
    assert batch["frame_id"] == ["000000", "000001"]
    assert [d.shape for d in batch["disp_occ"]] == [(32, 64), (30, 62)]


def test_kitti2015_without_optional_folders(tmp_path: Path) -> None:
    make_kitti2015(tmp_path / "k15", [(64, 32)], extras=False)
    item = Kitti2015Eval(tmp_path / "k15", size=(32, 16))[0]
    assert item["obj_map"] is None and item["depth"] is None and item["T12"] is None
    batch = Kitti2015Eval.collate([item])
    assert batch["obj_map"] == [None]


def test_kitti2015_missing_files_named(tmp_path: Path) -> None:
    root = tmp_path / "k15"
    make_kitti2015(root, [(64, 32), (64, 32)], extras=True)
    (root / "depth" / "000001_10.npy").unlink()
    with pytest.raises(DatasetError, match=r"depth/000001_10\.npy"):
        Kitti2015Eval(root)
    kitti.write_depth_npy(root / "depth" / "000001_10.npy", np.ones((32, 64)))
    (root / "flow_noc" / "000000_10.png").unlink()
    with pytest.raises(DatasetError, match=r"flow_noc/000000_10\.png"):
        Kitti2015Eval(root)
    kitti.write_flow_png(root / "flow_noc" / "000000_10.png", np.zeros((32, 64, 2)))
    (root / "image_3" / "000001_11.png").unlink()
    with pytest.raises(DatasetError, match=r"image_3/000001_11\.png"):
        Kitti2015Eval(root)
    kitti.write_image(root / "image_3" / "000001_11.png", random_image(np.random.default_rng()))
    Kitti2015Eval(root)  # complete again
    for f in (root / "calib_cam_to_cam").iterdir():
        f.unlink()
    (root / "calib_cam_to_cam").rmdir()
    with pytest.raises(DatasetError, match=r"k15/calib_cam_to_cam: missing folder"):
        Kitti2015Eval(root)


# ------------------------------------------------------------------------------ Kitti2012Eval


def kitti2012_from_kitti2015(k15: Path, k12: Path, gt: dict[str, dict]) -> None:
    """The frames of a kitti2015 folder in the kitti2012 layout (copies; calib/ with P0..P3)."""
    renames = {"image_2": "colored_0", "image_3": "colored_1", "disp_occ_0": "disp_occ",
               "disp_noc_0": "disp_noc", "flow_occ": "flow_occ", "flow_noc": "flow_noc"}
    for old, new in renames.items():
        (k12 / new).mkdir(parents=True)
        for f in (k15 / old).iterdir():
            (k12 / new / f.name).write_bytes(f.read_bytes())
    for i, g in gt.items():
        kitti.write_odometry_calib(k12 / "calib" / f"{i}.txt", g["K"], 0.54, velo_to_cam=False)


def test_kitti2012_items_equal_the_kitti2015_items(tmp_path: Path) -> None:
    gt = make_kitti2015(tmp_path / "k15", [(64, 32), (62, 30)], extras=False)
    kitti2012_from_kitti2015(tmp_path / "k15", tmp_path / "k12", gt)
    (tmp_path / "k12" / "image_0").mkdir()     # KITTI's grey images: ignored
    a, b = Kitti2015Eval(tmp_path / "k15", (32, 16)), Kitti2012Eval(tmp_path / "k12", (32, 16))
    assert b.frame_ids == a.frame_ids == ["000000", "000001"] and b.optional == []
    for n in range(2):
        x, y = a[n], b[n]
        assert set(x) == set(y)
        for key in x:
            if key in ("K", "baseline", "K_orig"):
                np.testing.assert_allclose(np.asarray(y[key]), np.asarray(x[key]), rtol=1e-12)
            elif x[key] is None:
                assert y[key] is None, key
            elif isinstance(x[key], str):
                assert x[key] == y[key]
            else:
                np.testing.assert_array_equal(np.asarray(y[key]), np.asarray(x[key]), key)


def test_kitti2012_missing_files_named(tmp_path: Path) -> None:
    gt = make_kitti2015(tmp_path / "k15", [(64, 32), (64, 32)], extras=False)
    root = tmp_path / "k12"
    kitti2012_from_kitti2015(tmp_path / "k15", root, gt)
    (root / "colored_1" / "000001_11.png").unlink()
    with pytest.raises(DatasetError, match=r"colored_1/000001_11\.png"):
        Kitti2012Eval(root)
    (root / "colored_1" / "000001_11.png").write_bytes(
        (root / "colored_1" / "000001_10.png").read_bytes())
    (root / "calib" / "000000.txt").unlink()
    with pytest.raises(DatasetError, match=r"calib/000000\.txt"):
        Kitti2012Eval(root)
    with pytest.raises(DatasetError, match=r"kitti2012 dataset root"):
        Kitti2012Eval(tmp_path / "nowhere")


# --------------------------------------------------------------------------- OdometrySequence


def make_odometry(root: Path, frames: int, with_poses: bool) -> np.ndarray:
    """Sequence 03 with known relative motions; returns T_{i,i+1} of every pair."""
    rng = np.random.default_rng(10)
    folder = root / "sequences" / "03"
    kitti.write_odometry_calib(folder / "calib.txt", K_B, 0.54)
    for i in range(frames):
        for cam in (2, 3):
            kitti.write_image(folder / f"image_{cam}" / f"{i:06d}.png", random_image(rng))
    relative = np.tile(np.eye(4), (frames - 1, 1, 1))
    for T in relative:
        T[:3, :3], _ = cv2.Rodrigues(rng.normal(size=3) * 0.05)
        T[:3, 3] = rng.normal(size=3) * [0.1, 0.02, 1.0]
    # Camera-to-world poses: P_0 = I, X_i = T_{i,i+1}^-1 X_{i+1}, so P_{i+1} = P_i T_{i,i+1}^-1.
    poses = [np.eye(4)]
    for T in relative:
        poses.append(poses[-1] @ np.linalg.inv(T))
    if with_poses:
        kitti.write_odometry_poses(root / "poses" / "03.txt", np.stack(poses))
    return relative


def test_odometry_sequence_pairs_and_relative_poses(tmp_path: Path) -> None:
    relative = make_odometry(tmp_path / "odo", 4, with_poses=True)
    ds = OdometrySequence(tmp_path / "odo", 3, size=(32, 16))
    assert len(ds) == 3 and ds.poses.shape == (4, 4, 4)
    np.testing.assert_allclose(ds.poses[0], np.eye(4), atol=1e-12)
    for i in range(3):
        item = ds[i]
        assert item["index"].item() == i and item["L2"].shape == (3, 16, 32)
        np.testing.assert_allclose(item["T12"].numpy(), relative[i], atol=1e-6)
        np.testing.assert_allclose(item["K"].numpy(), K_B * [[0.5], [0.5], [1]], rtol=1e-6)
        assert item["baseline"].item() == pytest.approx(0.54, rel=1e-6)
    rgb = kitti.read_image(tmp_path / "odo" / "sequences" / "03" / "image_3" / "000002.png")
    area = cv2.resize(rgb.astype(np.float32) / 255, (32, 16), interpolation=cv2.INTER_AREA)
    np.testing.assert_allclose(ds[1]["R2"].permute(1, 2, 0).numpy(), area, atol=1e-6)
    batch = next(iter(DataLoader(ds, batch_size=3, num_workers=0)))
    assert batch["T12"].shape == (3, 4, 4)


def test_odometry_without_poses_and_errors(tmp_path: Path) -> None:
    make_odometry(tmp_path / "odo", 3, with_poses=False)
    ds = OdometrySequence(tmp_path / "odo", "03", size=None)
    assert ds.poses is None and "T12" not in ds[0] and ds[0]["L1"].shape == (3, H, W)
    with pytest.raises(DatasetError, match=r"sequences/04"):
        OdometrySequence(tmp_path / "odo", 4)
    kitti.write_odometry_poses(tmp_path / "odo" / "poses" / "03.txt", np.tile(np.eye(4), (2, 1, 1)))
    with pytest.raises(DatasetError, match=r"03\.txt: 2 poses, but frame 2"):
        OdometrySequence(tmp_path / "odo", 3)
    (tmp_path / "odo" / "sequences" / "03" / "calib.txt").unlink()
    with pytest.raises(DatasetError, match=r"sequences/03/calib\.txt"):
        OdometrySequence(tmp_path / "odo", 3)


def test_odometry_times_are_read_and_checked(tmp_path: Path) -> None:
    make_odometry(tmp_path / "odo", 4, with_poses=False)
    times = tmp_path / "odo" / "sequences" / "03" / "times.txt"
    times.write_text("".join(f"{i / 10:e}\n" for i in range(4)))
    np.testing.assert_allclose(OdometrySequence(tmp_path / "odo", 3).times, [0, 0.1, 0.2, 0.3])
    times.write_text("0.0\n0.1\n")
    with pytest.raises(DatasetError, match=r"times\.txt: 2 times, but frame 3"):
        OdometrySequence(tmp_path / "odo", 3)


# -------------------------------------------------------------- sizes that do not fit together


def test_images_of_another_size_than_their_calibration_are_refused(tmp_path: Path) -> None:
    """Images at another size than S_rect_02 used to be scored with the calibration as if it
    fitted (the rigid-flow EPE went from 1.73 to 7.07)."""
    make_kitti2015(tmp_path / "k15", [(64, 32)], extras=False)
    kitti.write_calib_cam_to_cam(tmp_path / "k15" / "calib_cam_to_cam" / "000000.txt", K_A, 0.54,
                                 (66, 32))
    with pytest.raises(KittiFormatError, match=r"image_2/000000_10.png: image size 64x32 differs "
                                               r"from 66x32 \(S_rect_02\) of the calibration "
                                               r".*calib_cam_to_cam/000000.txt"):
        Kitti2015Eval(tmp_path / "k15", size=(32, 16))[0]
    make_raw(tmp_path / "raw", {"2011_09_26": {1: 2}})
    kitti.write_calib_cam_to_cam(tmp_path / "raw" / "2011_09_26" / "calib_cam_to_cam.txt", K_A,
                                 0.5, (W, H + 2))
    with pytest.raises(KittiFormatError, match=f"0000000000.png: image size {W}x{H} differs"):
        RawPairs(tmp_path / "raw", size=(32, 16))[0]


@pytest.mark.parametrize("folder, name", [("flow_occ", "000000_10.png"),
                                          ("disp_noc_0", "000000_10.png"),
                                          ("obj_map", "000000_10.png"),
                                          ("depth", "000000_10.npy")])
def test_ground_truth_of_another_size_names_its_file(tmp_path: Path, folder: str,
                                                     name: str) -> None:
    """A map of the wrong size used to surface later as 'moving has shape ...', naming no file."""
    make_kitti2015(tmp_path / "k15", [(64, 32)], extras=True)
    path = tmp_path / "k15" / folder / name
    small = np.ones((30, 64))
    writers = {"flow_occ": lambda: kitti.write_flow_png(path, np.zeros((30, 64, 2))),
               "disp_noc_0": lambda: kitti.write_disparity_png(path, small),
               "obj_map": lambda: kitti.write_obj_map(path, small.astype(np.uint8)),
               "depth": lambda: kitti.write_depth_npy(path, small)}
    writers[folder]()
    with pytest.raises(KittiFormatError, match=f"{folder}/{name}: ground truth of 64x30 pixels "
                                               "for images of 64x32"):
        Kitti2015Eval(tmp_path / "k15", size=(32, 16))[0]


def test_image_cache_gives_the_files_values_and_stays_within_its_budget(raw_root: Path) -> None:
    """A cached dataset returns exactly what reading the files returns, item after item and
    after augmentation; a returned image may be changed without changing the cache; the cache
    never holds more than its budget (least recently used dropped)."""
    from udf_lib.data.datasets.common import ImageCache, load_image
    cached = RawPairs(raw_root, (64, 32), augment=True, seed=3)
    plain = RawPairs(raw_root, (64, 32), augment=True, seed=3, cache_bytes=0)
    for epoch in (0, 1):
        cached.set_epoch(epoch)
        plain.set_epoch(epoch)
        for i in (0, 1, 0):
            a, b = cached[i], plain[i]
            assert all(torch.equal(a[k], b[k]) for k in ("L1", "R1", "L2", "R2", "K"))
            a["L1"].zero_()                          # the caller's copy, not the cache's
    assert plain.cache.bytes == 0 and cached.cache.bytes > 0
    path = cached.pairs[0][0][0]
    one = load_image(path, (64, 32))[0]
    small = ImageCache(max_bytes=2 * one.numel() * one.element_size())
    for paths, _ in cached.pairs[:3]:
        for p in paths:
            small.get(p, (64, 32))
    assert small.bytes <= small.max_bytes and len(small._items) == 2
    assert torch.equal(small.get(path, (64, 32))[0], one)
    with pytest.raises(ValueError, match="max_bytes"):
        ImageCache(-1)


def test_one_size_check_for_datasets_and_evaluation() -> None:
    """``(W, H)``: two positive whole numbers (numpy's too, ``416.0`` counts), None passes."""
    from udf_lib.data.datasets.common import check_size

    assert check_size((np.int64(416), 128.0)) == (416, 128)
    assert check_size(None) is None
    for bad in ((416,), (0, 128), (416.5, 128), (float("nan"), 128), ("416", 128)):
        with pytest.raises(ValueError, match="positive integers"):
            check_size(bad)
