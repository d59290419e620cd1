"""Street furniture and the pair exposure change of the synthetic world (both opt-in).

The furniture is checked against analytic geometry (a ray-box intersection computed here, in
float64) and against the photometric identity of the ground truth (the right image warped by the
disparity reproduces the left one on the furniture's pixels); the exposure change against the
images and ground truth of the same pair rendered without it.
"""
from __future__ import annotations

import numpy as np
import pytest
import torch

from udf_lib.data import synthetic as syn
from udf_lib.data.synthetic.camera import pair_exposure
from udf_lib.data.synthetic.layout import FIXTURE, POLE, SIGN, yaw_matrix
from udf_lib.warp import backward_warp

SIZE = (416, 128)
LENGTH = 300.0
GT_FIELDS = ("depth1", "depth2", "disp1", "disp1_right", "flow", "flow_occ_valid",
             "flow_noc_valid", "disp_occ_valid", "disp_noc_valid", "obj_map", "T12")


@pytest.fixture(scope="module")
def plain() -> syn.World:
    return syn.make_world(seed=1, length=LENGTH, **syn.IDEAL_CAMERA)


@pytest.fixture(scope="module")
def furnished() -> syn.World:
    return syn.make_world(seed=1, length=LENGTH, street_furniture=0.08, **syn.IDEAL_CAMERA)


def _furniture(plain: syn.World, furnished: syn.World):
    """The furniture's primitives: those the furnished world has beyond the plain one's."""
    return furnished.static.take(np.arange(len(plain.static.gid), len(furnished.static.gid)))


def test_defaults_change_nothing(plain, furnished):
    """The fields at their defaults give the same bytes; switching the furniture on adds
    primitives after the others and leaves every other random draw as it was."""
    explicit = syn.make_world(seed=1, length=LENGTH, street_furniture=0.0,
                              pair_exposure_jitter=0.0, car_shape=False, car_palette="default",
                              tree_crowns="sphere", asphalt_grain=0.0, sky_exposure=1.0,
                              **syn.IDEAL_CAMERA)
    a, b = syn.render_sample(plain, 30, (160, 64)), syn.render_sample(explicit, 30, (160, 64))
    for name in GT_FIELDS + ("left1", "right1", "left2", "right2"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    n = len(plain.static.gid)
    assert len(furnished.static.gid) > n
    for f in ("kind", "centre", "yaw", "half", "mat", "colour", "param", "gid"):
        assert np.array_equal(getattr(plain.static, f), getattr(furnished.static, f)[:n]), f
    assert plain.texture_seed == furnished.texture_seed
    assert np.array_equal(plain.light.sun, furnished.light.sun)
    assert plain.sensor.exposure == furnished.sensor.exposure
    assert np.array_equal(plain.traffic.s_cam, furnished.traffic.s_cam)
    assert len(plain.cars) == len(furnished.cars)
    assert furnished.traffic.first_gid > furnished.static.gid.max()      # ids stay unique


def test_furniture_items_have_street_sizes(plain, furnished):
    """Thin posts, signs with plates, lamps and bollards, about ``density`` items a metre."""
    fur = _furniture(plain, furnished)
    width, height = 2 * fur.half[:, 0], 2 * fur.half[:, 1]
    upright = (fur.mat != SIGN) & (height > 0.5)
    assert np.all((width[upright] >= 0.06 - 1e-9) & (width[upright] <= 0.2 + 1e-9))
    posts = upright & (fur.mat == POLE) & (height < 4.01)
    assert posts.sum() > 20 and np.all(height[posts] >= 2.4 - 1e-9)
    bollards = upright & (fur.mat == FIXTURE) & (height < 1.2)
    assert bollards.sum() > 5 and np.all(height[bollards] > 0.85)
    plates = fur.mat == SIGN
    assert plates.sum() > 10
    assert np.all((width[plates] >= 0.5 - 1e-9) & (width[plates] <= 0.9 + 1e-9))
    assert len(np.unique(fur.param[plates, 0])) >= 4                   # several patterns
    lamps = upright & (height > 4.4)
    assert lamps.sum() > 3
    # items (a group of bollards counts once per bollard) per metre of kerb and side
    per_metre = (upright.sum()) / (2 * (LENGTH + 350.0))
    assert 0.04 < per_metre < 0.12, per_metre


def _box_depth(K, pose, size, centre, yaw, half) -> np.ndarray:
    """Analytic ray parameter (= z-depth) of the left camera's pixel-centre rays where they enter
    a yaw-oriented box, ``inf`` where they miss it: the slab test in float64."""
    w, h = size
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    d = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)
    Rl = yaw_matrix(yaw).T                                  # world -> box frame
    dl = d @ (Rl @ pose[:3, :3]).T
    ol = Rl @ (pose[:3, 3] - centre)
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (-half - ol) / dl, (half - ol) / dl
    tn, tf = np.minimum(t1, t2).max(-1), np.maximum(t1, t2).min(-1)
    return np.where((tn <= tf) & (tn > 0.05), tn, np.inf)


def _near_post(world: syn.World, fur, lo: float, hi: float):
    """The first frame and thin furniture post (not a plate) whose centre lies ``lo``-``hi``
    metres ahead of the camera, inside the image, off the road to the right."""
    thin = np.flatnonzero((fur.mat != SIGN) & (2 * fur.half[:, 1] > 2.0)
                          & (2 * fur.half[:, 0] < 0.2))
    for frame in range(5, world.n_frames - 2):
        pose = world.camera_pose(frame)
        cam = (fur.centre[thin] - pose[:3, 3]) @ pose[:3, :3]
        ok = np.flatnonzero((cam[:, 2] > lo) & (cam[:, 2] < hi) & (cam[:, 0] > 1.5)
                            & (cam[:, 0] < 0.7 * cam[:, 2]))
        if ok.size:
            return frame, thin[ok[0]]
    raise AssertionError("no furniture post ahead")


def test_post_ground_truth_is_exact(plain, furnished):
    """On a post's pixels the depth is the analytic ray-box distance, the disparity
    baseline * fx / Z, and the right image warped by it reproduces the left one."""
    fur = _furniture(plain, furnished)
    frame, i = _near_post(furnished, fur, 6.0, 15.0)
    s = syn.render_sample(furnished, frame, SIZE)
    tb = _box_depth(s.K, s.pose1, SIZE, fur.centre[i], fur.yaw[i], fur.half[i])
    hit = np.isfinite(tb)
    assert hit.sum() > 40, hit.sum()
    # nothing behind the post shows through it; where it is not hidden by nearer things (tree
    # crowns, parked cars) the depth is the post's own
    assert np.all(s.depth1[hit] <= tb[hit] * (1 + 1e-4) + 1e-4)
    on = hit & (np.abs(s.depth1 - tb) < 1e-4 * tb)
    assert on.sum() > max(40, 0.3 * hit.sum()), (on.sum(), hit.sum())
    np.testing.assert_allclose(s.disp1[on], s.baseline * s.K[0, 0] / tb[on], rtol=1e-4)
    # the plain world has no post there: its depth is farther (the background behind it)
    p = syn.render_sample(plain, frame, SIZE)
    assert np.median(p.depth1[on] - tb[on]) > 1.0
    # photometric identity on the interior pixels of the post (both neighbours on it too)
    inner = on & np.roll(on, 1, 1) & np.roll(on, -1, 1) & s.disp_noc_valid
    assert inner.sum() > 15, inner.sum()
    right = torch.from_numpy(s.right1).permute(2, 0, 1)[None].double()
    left = torch.from_numpy(s.left1).permute(2, 0, 1).double()
    disp = torch.from_numpy(s.disp1)[None, None].double()
    mask = torch.from_numpy(inner)

    def error(flow_x: torch.Tensor) -> float:
        warped, _ = backward_warp(right, torch.cat([flow_x, torch.zeros_like(flow_x)], 1))
        return (warped[0] - left).abs().mean(0)[mask].mean().item()

    exact = error(-disp)
    assert exact < 0.02, exact
    assert error(-disp * 0.7) > 2 * exact + 0.01, "the post stands out from its background"
    # and the flow: frame 2 warped by F12 reproduces frame 1 on the post's visible pixels
    moved = torch.from_numpy(inner & s.flow_noc_valid)
    assert moved.sum() > 15, moved.sum()
    flow = torch.from_numpy(s.flow).permute(2, 0, 1)[None].double()
    warped, _ = backward_warp(torch.from_numpy(s.left2).permute(2, 0, 1)[None].double(), flow)
    mae = (warped[0] - left).abs().mean(0)[moved].mean().item()
    assert mae < 0.02, mae
    assert np.abs(s.flow[inner & s.flow_noc_valid]).max() > 1.0      # the post moves in view


def test_sign_plates_carry_printed_detail(plain, furnished):
    """A sign plate close to the camera shows dark and bright print, not a flat colour."""
    fur = _furniture(plain, furnished)
    plates = np.flatnonzero((fur.mat == SIGN) & (fur.param[:, 3] < 0))     # facing the camera
    seen_at = []                                  # (distance, frame, plate) of plates in view
    for frame in range(5, furnished.n_frames - 2):
        pose = furnished.camera_pose(frame)
        cam = (fur.centre[plates] - pose[:3, 3]) @ pose[:3, :3]
        ok = np.flatnonzero((cam[:, 2] > 4.0) & (np.abs(cam[:, 0]) < 0.75 * cam[:, 2]))
        seen_at += [(cam[j, 2], frame, plates[j]) for j in ok]
    distance, frame, i = min(seen_at)
    assert distance < 14.0, distance
    s = syn.render_sample(furnished, frame, SIZE)
    inner = fur.half[i] * np.array([0.8, 0.8, 1.0])          # the plate's inner part
    tb = _box_depth(s.K, s.pose1, SIZE, fur.centre[i], fur.yaw[i], inner)
    seen = np.isfinite(tb) & (np.abs(s.depth1 - tb) < 1e-3 * tb)
    grey = s.left1 @ np.array([0.299, 0.587, 0.114])
    vals = grey[seen]
    assert vals.size > 40, vals.size
    assert np.percentile(vals, 95) - np.percentile(vals, 5) > 0.25


def test_pair_exposure_jitter_changes_frame2_images_only():
    """Frame 2's left and right images get the same exposure factor; frame 1 and the ground
    truth stay as they were; each pair draws its own factor, the same on every render."""
    base = syn.make_world(seed=4, length=LENGTH, **syn.IDEAL_CAMERA)
    jit = syn.make_world(seed=4, length=LENGTH, pair_exposure_jitter=0.3, **syn.IDEAL_CAMERA)
    frame = next(f for f in range(40, 200) if abs(np.log(pair_exposure(jit.config, f))) > 0.2)
    a, b = syn.render_sample(base, frame, (160, 64)), syn.render_sample(jit, frame, (160, 64))
    for name in GT_FIELDS:
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert np.array_equal(a.left1, b.left1) and np.array_equal(a.right1, b.right1)
    gain = pair_exposure(jit.config, frame)
    for name in ("left2", "right2"):        # display ~ linear ** (1 / 2.2); the sky saturates
        ratio = getattr(b, name).mean() / getattr(a, name).mean()
        assert abs(np.log(ratio)) > 0.2 * abs(np.log(gain)), (name, ratio, gain)
        assert (ratio > 1) == (gain > 1)
    # linear values below saturation scale by the gain (display = linear ** (1 / gamma))
    lin_a, lin_b = a.left2 ** 2.2, b.left2 ** 2.2
    ok = (lin_a > 0.02) & (lin_a * max(gain, 1.0) < 0.95)
    np.testing.assert_allclose(lin_b[ok] / lin_a[ok], gain, rtol=2e-3)
    gains = [pair_exposure(jit.config, f) for f in range(10)]
    assert len(set(gains)) == 10 and gains == [pair_exposure(jit.config, f)
                                               for f in range(10)]
    assert pair_exposure(base.config, 40) == 1.0


def test_world_overrides_parse_and_check_the_new_fields():
    out = syn.world_overrides("street_furniture=0.06; pair_exposure_jitter=0.1")
    assert out == {"street_furniture": 0.06, "pair_exposure_jitter": 0.1}
    assert isinstance(out["street_furniture"], float)
    for bad in ("street_furniture=-0.1", "pair_exposure_jitter=nan", "street_furniture=x"):
        with pytest.raises(ValueError):
            syn.world_overrides(bad)
