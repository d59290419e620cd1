"""The synthetic world's ground truth agrees with itself through the library's own geometry
(``udf_lib.geometry``, ``udf_lib.warp``), with analytic facts of the scene, and with what the
KITTI readers read back from the layouts."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from udf_lib.data import kitti
from udf_lib.data import synthetic as syn
from udf_lib.geometry import rigid_flow, scale_intrinsics
from udf_lib.warp import backward_warp

SIZE = (416, 128)


#: the camera model off: the photometric tests below check geometry, texture and light, which
#: sensor noise and the stereo cameras' gain difference would blur (tested on their own below)
NO_SENSOR = syn.IDEAL_CAMERA


@pytest.fixture(scope="module")
def world() -> syn.World:
    return syn.make_world(seed=3, length=600.0, **NO_SENSOR)


@pytest.fixture(scope="module")
def samples(world: syn.World) -> list[syn.Sample]:
    """Two pairs with moving cars in view (searched deterministically along the drive)."""
    out = []
    for frame in range(20, 580, 37):
        s = syn.render_sample(world, frame, SIZE)
        if (s.obj_map > 0).mean() > 0.01:
            out.append(s)
        if len(out) == 2:
            return out
    raise AssertionError("no frames with moving cars in view")


def _t(x: np.ndarray, dtype=torch.float64) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(x)).to(dtype)


def _batch_maps(samples, name):   # (B, 1, H, W)
    return torch.stack([_t(getattr(s, name))[None] for s in samples])


def _batch_images(samples, name, dtype=torch.float64):   # (B, 3, H, W)
    return torch.stack([_t(getattr(s, name), dtype).permute(2, 0, 1) for s in samples])


def test_shapes_types_and_ranges(samples):
    s = samples[0]
    w, h = SIZE
    for name in ("left1", "right1", "left2", "right2"):
        img = getattr(s, name)
        assert img.shape == (h, w, 3) and img.dtype == np.float32
        assert img.min() >= 0.0 and img.max() <= 1.0
    assert s.flow.shape == (h, w, 2) and s.flow.dtype == np.float32
    for name in ("depth1", "depth2", "disp1", "disp1_right"):
        assert getattr(s, name).shape == (h, w) and getattr(s, name).dtype == np.float32
    assert s.obj_map.dtype == np.uint8 and s.K.shape == (3, 3) and s.T12.shape == (4, 4)
    assert np.all(np.isfinite(s.depth1)) and s.depth1.min() > 0.05
    assert not np.any(s.flow_noc_valid & ~s.flow_occ_valid)
    assert 0.5 < s.flow_noc_valid.mean() < 1.0, "some, not all, pixels are occluded / leave view"
    assert 0.8 < s.disp_noc_valid.mean() < 1.0
    assert s.baseline == 0.54


def test_intrinsics_are_kitti_scaled():
    K_full = torch.tensor([[[syn.KITTI_FX, 0.0, syn.KITTI_CX], [0.0, syn.KITTI_FX, syn.KITTI_CY],
                            [0.0, 0.0, 1.0]]], dtype=torch.float64)
    K = scale_intrinsics(K_full, 416 / 1242, 128 / 375)[0].numpy()
    np.testing.assert_allclose(syn.kitti_intrinsics((416, 128)), K, rtol=1e-12)


def test_pose_conventions(world, samples):
    s = samples[0]
    np.testing.assert_allclose(s.pose2 @ s.T12, s.pose1, atol=1e-12)
    # the camera drives forward by its speed profile's step (measured on the centreline: on a
    # curve the lane 1.6 m beside it is up to 4 % longer or shorter), at constant height
    frame = int(np.argmin([np.abs(world.camera_pose(f) - s.pose1).max()
                           for f in range(world.n_frames - 1)]))
    forward = np.linalg.inv(s.T12)[:3, 3]
    step = world.speed(frame)
    assert 0.05 < step < 2.2
    assert abs(np.linalg.norm(forward) - step) < 0.05 * step and forward[2] > 0.9 * step
    assert abs(s.pose1[1, 3]) < 1e-12


def test_speed_profile_stands_accelerates_and_cruises():
    """KITTI-like motion: standing frames (zero ego-motion), speeds up to about 2 m/frame, and
    changes of speed within the configured acceleration and deceleration."""
    cfg = syn.WorldConfig(seed=4)
    world = syn.World(cfg)
    s = world.traffic.s_cam
    v = np.diff(s)
    assert np.all(v >= 0) and v.max() <= cfg.cruise_speed[1] + 1e-9
    assert (v == 0).sum() >= cfg.stop_frames[0] and world.traffic.standing
    assert v.max() > 1.5 and np.percentile(v[v > 0], 10) < 1.0
    dv = np.diff(v)
    assert dv.max() <= cfg.acceleration + 1e-9
    # braking: at most the deceleration, except the last, shorter step onto the stop line
    onto_stop = np.r_[v[2:], 0.0] == 0
    assert np.all((dv >= -cfg.deceleration - 1e-9) | (v[1:] == 0) | onto_stop)
    first, last = world.traffic.standing[0]
    pair = syn.render_sample(world, first, (96, 32))
    np.testing.assert_allclose(pair.T12, np.eye(4), atol=1e-12)
    static = pair.obj_map == 0
    assert np.abs(pair.flow[static & pair.flow_occ_valid]).max() < 1e-6
    with pytest.raises(ValueError, match="cruise_speed"):
        syn.WorldConfig(cruise_speed=(2.0, 1.0))


def test_camera_model_changes_images_not_ground_truth():
    """Noise, gains, white balance, vignetting, blur and exposure act on the images only."""
    plain = syn.render_sample(syn.make_world(seed=6, length=300.0, **NO_SENSOR), 40, (160, 64))
    real = syn.render_sample(syn.make_world(seed=6, length=300.0), 40, (160, 64))
    for name in ("depth1", "disp1", "flow", "flow_occ_valid", "flow_noc_valid",
                 "disp_noc_valid", "obj_map", "T12"):
        assert np.array_equal(getattr(plain, name), getattr(real, name)), name
    assert np.abs(plain.left1 - real.left1).mean() > 0.003
    # the two cameras differ (gain, white balance, their own noise): as KITTI's do
    w = syn.make_world(seed=6, length=300.0)
    assert not np.allclose(w.sensor.gains[0], w.sensor.gains[1])
    # the noise is a fixed draw per world, frame and camera: rendering again gives the same
    again = syn.render_sample(syn.make_world(seed=6, length=300.0), 40, (160, 64))
    assert np.array_equal(again.left1, real.left1)


def test_shadows_only_darken():
    """Direct sunlight only adds light: with shadows, a pixel is at most as bright as without
    them (except where the shadow's edge makes a pixel anti-aliased: its sub-samples sit
    elsewhere on the texture), and a visible share of the image lies in shadow."""
    lit = syn.render_stereo(syn.make_world(seed=2, length=400.0, shadows=False, **NO_SENSOR),
                            120, (208, 64))[0]
    shaded = syn.render_stereo(syn.make_world(seed=2, length=400.0, **NO_SENSOR), 120,
                               (208, 64))[0]
    assert ((shaded - lit).max(-1) > 1e-6).mean() < 0.01
    assert ((lit - shaded).max(-1) > 0.05).mean() > 0.02


def test_texture_everywhere():
    """Few flat pixels (KITTI: about a tenth at 416 x 128): the 5 x 5 standard deviation of the
    grey image exceeds 2/255 almost everywhere, and texture_contrast = 0 gives flat surfaces."""
    def flat(img):
        g = torch.from_numpy(img.mean(-1))[None, None].double()
        m = torch.nn.functional.avg_pool2d(g, 5, 1)
        sq = torch.nn.functional.avg_pool2d(g * g, 5, 1)
        return float(((sq - m * m).clamp(min=0).sqrt() < 2 / 255).double().mean())
    textured = syn.render_stereo(syn.make_world(seed=8, length=300.0, **NO_SENSOR), 60)[0]
    plain = syn.render_stereo(syn.make_world(seed=8, length=300.0, texture_contrast=0.0,
                                             **NO_SENSOR), 60)[0]
    assert flat(textured) < 0.3 < flat(plain)


def test_ground_pixels_lie_on_the_ground_plane(samples):
    """Back-projected ground pixels are at height 1.65 m below the camera in the world frame
    (an analytic truth independent of the flow code)."""
    s = samples[0]
    h, w = s.depth1.shape
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    rays = np.stack([(u - s.K[0, 2]) / s.K[0, 0], (v - s.K[1, 2]) / s.K[1, 1], np.ones_like(u)], -1)
    X = rays * s.depth1[..., None]
    Xw = X @ s.pose1[:3, :3].T + s.pose1[:3, 3]
    ground = (s.depth1 < 60) & (v > s.K[1, 2] + 5)
    below = Xw[ground, 1]
    on_plane = np.abs(below - 1.65) < 1e-3
    assert on_plane.mean() > 0.5     # most of the lower image is ground, the rest are objects
    assert np.all(below[~on_plane] < 1.65 + 1e-3), "nothing is below the ground"


@pytest.mark.parametrize("dtype, tol", [(torch.float64, 1e-3), (torch.float32, 2e-2)])
def test_rigid_flow_equals_gt_flow_on_static_visible_pixels(samples, dtype, tol):
    depth = _batch_maps(samples, "depth1").to(dtype)
    T = torch.stack([_t(s.T12) for s in samples]).to(dtype)
    K = torch.stack([_t(s.K) for s in samples]).to(dtype)
    rig = rigid_flow(depth, T, K).permute(0, 2, 3, 1).double().numpy()
    for s, r in zip(samples, rig):
        static = (s.obj_map == 0) & s.flow_noc_valid
        assert static.mean() > 0.4
        err = np.abs(r - s.flow)[static]
        assert err.max() < tol, err.max()


def test_moving_objects_differ_from_rigid_flow(samples):
    depth, T = _batch_maps(samples, "depth1"), torch.stack([_t(s.T12) for s in samples])
    K = torch.stack([_t(s.K) for s in samples])
    rig = rigid_flow(depth, T, K).permute(0, 2, 3, 1).numpy()
    for s, r in zip(samples, rig):
        moving = (s.obj_map > 0) & s.flow_noc_valid
        assert moving.sum() > 50
        diff = np.linalg.norm(r - s.flow, axis=-1)[moving]
        assert np.mean(diff > 0.1) > 0.95, np.percentile(diff, [5, 50])


def test_backward_warp_of_frame2_reproduces_frame1(samples):
    flow = torch.stack([_t(s.flow).permute(2, 0, 1) for s in samples])
    for dtype in (torch.float32, torch.float64):
        warped, inside = backward_warp(_batch_images(samples, "left2", dtype), flow.to(dtype))
        target = _batch_images(samples, "left1", dtype)
        for b, s in enumerate(samples):
            noc = torch.from_numpy(s.flow_noc_valid)
            assert bool(inside[b, 0][noc].all())
            mae = (warped[b] - target[b]).abs().mean(0)[noc].mean().item()
            assert mae < 0.02, mae
            # occluded pixels that stay in view: the visibility test means something
            occluded = torch.from_numpy(s.flow_occ_valid & ~s.flow_noc_valid) & (inside[b, 0] > 0)
            assert occluded.sum() > 200
            assert (warped[b] - target[b]).abs().mean(0)[occluded].mean().item() > 2 * mae


def test_warping_the_right_image_with_disparity_reproduces_the_left(samples):
    disp = _batch_maps(samples, "disp1")
    flow = torch.cat([-disp, torch.zeros_like(disp)], dim=1)
    warped, _ = backward_warp(_batch_images(samples, "right1"), flow)
    target = _batch_images(samples, "left1")
    for b, s in enumerate(samples):
        noc = torch.from_numpy(s.disp_noc_valid)
        mae = (warped[b] - target[b]).abs().mean(0)[noc].mean().item()
        assert mae < 0.02, mae
        shifted = (backward_warp(_batch_images(samples, "right1"), flow * 0.0)[0][b]
                   - target[b]).abs().mean(0)[noc].mean().item()
        assert shifted > 2 * mae, "the disparity matters"
        # pixels that are in the right image's view but hidden there: larger errors
        hidden = torch.from_numpy(~s.disp_noc_valid & (np.arange(s.disp1.shape[1]) >= s.disp1))
        assert hidden.sum() > 50
        assert (warped[b] - target[b]).abs().mean(0)[hidden].mean().item() > 2 * mae


def test_disparity_is_baseline_fx_over_depth(samples):
    for s in samples:
        np.testing.assert_allclose(s.disp1 * s.depth1, s.baseline * s.K[0, 0], rtol=1e-5)
        # left disparity agrees with the right image's own disparity where the point is visible
        h, w = s.disp1.shape
        ur = np.arange(w)[None, :] - s.disp1
        i0 = np.clip(np.floor(ur).astype(int), 0, w - 2)
        f = ur - i0
        rows = np.arange(h)[:, None]
        dr = (1 - f) * s.disp1_right[rows, i0] + f * s.disp1_right[rows, i0 + 1]
        ok = s.disp_noc_valid & (s.depth1 < 50)
        assert np.median(np.abs(dr - s.disp1)[ok]) < 0.01


def test_same_seed_same_bytes_different_seed_different_world():
    a = syn.render_sample(syn.make_world(seed=11, length=200.0), 40, (208, 64))
    b = syn.render_sample(syn.make_world(seed=11, length=200.0), 40, (208, 64))
    c = syn.render_sample(syn.make_world(seed=12, length=200.0), 40, (208, 64))
    for name in ("left1", "right2", "depth1", "flow", "flow_noc_valid", "obj_map", "T12"):
        assert getattr(a, name).tobytes() == getattr(b, name).tobytes(), name
    assert np.abs(a.left1 - c.left1).mean() > 0.02
    assert not np.allclose(a.T12, c.T12)


def test_crossing_cars_never_drive_through_other_cars():
    world = syn.make_world(seed=0, length=800.0, lead_cars=(2, 2))
    crossing = [c for c in world.cars if c.kind == "cross"]
    lane = [c for c in world.cars if c.kind != "cross"]
    assert crossing and any(c.kind == "lead" for c in lane)
    for car in crossing:
        t_centre = -car.s0 / car.v                    # frame at which it crosses the centreline
        for f in np.arange(np.floor(t_centre - 12 / abs(car.v)), t_centre + 12 / abs(car.v)):
            p = world.car_pose(car, int(f))[[0, 2], 3]
            for other in lane:
                q = world.car_pose(other, int(f))[[0, 2], 3]
                assert np.hypot(*(p - q)) > 3.0, (car, other, f)


def test_lead_cars_keep_their_distance():
    """Cars ahead in the camera's lane brake and stand before it, never closer than 6 m, and
    never closer than a car length to each other."""
    world = syn.make_world(seed=5, length=900.0, lead_cars=(2, 2))
    lead = [c for c in world.cars if c.kind == "lead"]
    assert len(lead) == 2
    frames = np.arange(world.n_frames)
    cam = world.traffic.s_cam
    ahead = [world.traffic.car_s(c, frames) for c in lead]
    assert np.min(ahead[0] - cam) >= 6.0 and np.min(ahead[1] - ahead[0]) >= 5.0
    # they follow the camera's profile: they stand too (before a stop, as the camera does)
    assert np.any(np.diff(ahead[0]) == 0) and np.any(np.diff(ahead[1]) == 0)


def test_bad_arguments_raise():
    w = syn.make_world(seed=0, length=100.0)
    with pytest.raises(ValueError, match="frame"):
        syn.render_sample(w, 99, (64, 32))       # frame + 1 is past the end of the road
    with pytest.raises(ValueError, match="size"):
        syn.render_sample(w, 0, (64,))
    with pytest.raises(ValueError, match="haze_start"):
        syn.WorldConfig(haze_start=200.0)


# ---- layouts ----------------------------------------------------------------------------------
def test_kitti2015_layout_round_trip(tmp_path):
    from udf_lib.cli import main
    from udf_lib.data import layouts

    size = (208, 64)
    assert main(["render", "kitti2015", str(tmp_path), "--size", "208x64", "--seed", "5",
                 "--count", "3", "--only", "1", "--no-progress"]) == 0
    world = layouts.world_for(5, 16)
    s = syn.render_sample(world, int(layouts.kitti2015_frames(world, 3)[1]), size)
    names = {"image_2": ["000001_10.png", "000001_11.png"], "image_3": ["000001_10.png",
             "000001_11.png"], "disp_occ_0": ["000001_10.png"], "disp_noc_0": ["000001_10.png"],
             "flow_occ": ["000001_10.png"], "flow_noc": ["000001_10.png"],
             "obj_map": ["000001_10.png"], "calib_cam_to_cam": ["000001.txt"],
             "depth": ["000001_10.npy"], "pose": ["000001.txt"]}
    for folder, files in names.items():
        assert sorted(p.name for p in (tmp_path / folder).iterdir()) == files, folder
    for name, img in (("image_2/000001_10.png", s.left1), ("image_2/000001_11.png", s.left2),
                      ("image_3/000001_10.png", s.right1), ("image_3/000001_11.png", s.right2)):
        np.testing.assert_array_equal(kitti.read_image(tmp_path / name),
                                      np.round(img * 255).astype(np.uint8))
    for folder, valid in (("flow_occ", s.flow_occ_valid), ("flow_noc", s.flow_noc_valid)):
        flow, v = kitti.read_flow_png(tmp_path / folder / "000001_10.png")
        np.testing.assert_array_equal(v, valid)
        assert np.abs(flow - s.flow)[valid].max() <= 1 / 64 + 1e-6
    for folder, valid in (("disp_occ_0", s.disp_occ_valid), ("disp_noc_0", s.disp_noc_valid)):
        disp, v = kitti.read_disparity_png(tmp_path / folder / "000001_10.png")
        np.testing.assert_array_equal(v, valid)
        assert np.abs(disp - s.disp1)[valid].max() <= 1 / 256 + 1e-6
    np.testing.assert_array_equal(kitti.read_obj_map(tmp_path / "obj_map/000001_10.png"),
                                  s.obj_map)
    np.testing.assert_array_equal(kitti.read_depth_npy(tmp_path / "depth/000001_10.npy"),
                                  s.depth1)
    np.testing.assert_allclose(kitti.read_pose_matrix(tmp_path / "pose/000001.txt"), s.T12,
                               atol=1e-12)
    calib = kitti.read_calib_cam_to_cam(tmp_path / "calib_cam_to_cam/000001.txt")
    np.testing.assert_allclose(calib.K, s.K, rtol=1e-9)
    assert abs(calib.baseline - 0.54) < 1e-9


def test_raw_and_odometry_layouts(tmp_path):
    from udf_lib.cli import main
    from udf_lib.data import layouts

    assert main(["render", "raw", str(tmp_path / "raw"), "--size", "96x32", "--count", "3",
                 "--seed", "4", "--no-progress"]) == 0
    drive = tmp_path / "raw/2011_09_26/2011_09_26_drive_0001_sync"
    for cam in ("image_02", "image_03"):
        assert sorted(p.name for p in (drive / cam / "data").iterdir()) == \
            [f"{i:010d}.png" for i in range(3)]
        assert len((drive / cam / "timestamps.txt").read_text().splitlines()) == 3
    calib = kitti.read_calib_cam_to_cam(tmp_path / "raw/2011_09_26/calib_cam_to_cam.txt")
    np.testing.assert_allclose(calib.K, syn.kitti_intrinsics((96, 32)), rtol=1e-9)
    left, right = syn.render_stereo(layouts.world_for(4, 3), 2, (96, 32))
    np.testing.assert_array_equal(kitti.read_image(drive / "image_03/data/0000000002.png"),
                                  np.round(right * 255).astype(np.uint8))

    assert main(["render", "odometry", str(tmp_path / "odo"), "--size", "96x32", "--count", "40",
                 "--only", "0,39", "--seed", "4", "--no-progress"]) == 0
    seq = tmp_path / "odo/sequences/00"
    assert sorted(p.name for p in (seq / "image_2").iterdir()) == ["000000.png", "000039.png"]
    assert (seq / "image_3/000039.png").is_file() and (seq / "calib.txt").is_file()
    poses = kitti.read_odometry_poses(tmp_path / "odo/poses/00.txt")
    assert poses.shape == (40, 4, 4)
    np.testing.assert_allclose(poses[0], np.eye(4), atol=1e-12)
    world = layouts.world_for(4, 40)
    P0 = world.camera_pose(0)
    for i in (1, 20, 39):    # relative poses T_{i,i+1} = P_{i+1}^-1 P_i are the world's T12
        T = np.linalg.inv(poses[i]) @ poses[i - 1]
        T_true = np.linalg.inv(world.camera_pose(i)) @ world.camera_pose(i - 1)
        np.testing.assert_allclose(T, T_true, atol=1e-6)
    np.testing.assert_allclose(poses[39], np.linalg.inv(P0) @ world.camera_pose(39), atol=1e-6)
    calib = kitti.read_odometry_calib(seq / "calib.txt")
    assert abs(calib.baseline - 0.54) < 1e-9
    with pytest.raises(SystemExit):
        main(["render", "raw", str(tmp_path / "bad"), "--size", "96by32"])
    assert main(["render", "raw", str(tmp_path / "bad"), "--count", "3", "--only", "5",
                 "--no-progress"]) == 2      # one error line (tests/cli/test_cli.py), nothing written
    assert not (tmp_path / "bad").exists()
