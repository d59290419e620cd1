"""The street-look fields of the synthetic world (all opt-in): car silhouettes, the muted car
palette, clustered tree crowns, fine asphalt grain, the sky's exposure, and the street preset.

Each is checked against the world without it (same seed: what must not change does not) and,
for the new geometry, against analytic ray casts in float64 (the depth of every car or tree
pixel is the nearest of its parts' ray-box / ray-sphere distances, the disparity ``b fx / Z``,
the flow the projection of the object's rigid motion).
"""
from __future__ import annotations

import colorsys

import numpy as np
import pytest
import torch
from test_street import GT_FIELDS, _box_depth

from udf_lib.data import synthetic as syn
from udf_lib.data.synthetic.cars import GLASS, TYRE, car_variant
from udf_lib.data.synthetic.layout import BOX, CAR_BODY, CAR_CABIN, CROWN, SPHERE, TRUNK
from udf_lib.data.synthetic.presets import STREET_WORLD, STREET_WORLD_TEXT, street_world
from udf_lib.warp import backward_warp

SIZE = (416, 128)
SMALL = (160, 64)
LENGTH = 300.0
NEW_DEFAULTS = dict(car_shape=False, car_palette="default", tree_crowns="sphere",
                    asphalt_grain=0.0, sky_exposure=1.0)


def _world(seed: int = 2, **kw) -> syn.World:
    return syn.make_world(seed=seed, length=LENGTH, **syn.IDEAL_CAMERA, **kw)


def _sphere_depth(K, pose, size, centre, radius) -> np.ndarray:
    """Analytic ray parameter (= z-depth) where the left camera's pixel-centre rays enter a
    sphere, ``inf`` where they miss it (float64)."""
    w, h = size
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    d = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)
    d = d @ pose[:3, :3].T
    oc = pose[:3, 3] - centre
    a, b = (d * d).sum(-1), d @ oc
    disc = b * b - a * (oc @ oc - radius ** 2)
    t = (-b - np.sqrt(np.maximum(disc, 0))) / a
    return np.where((disc > 0) & (t > 0.05), t, np.inf)


def _union_depth(K, pose, size, prims, idx) -> np.ndarray:
    """The nearest analytic entry of the pixel rays into primitives ``idx`` of ``prims``."""
    out = np.full(size[::-1], np.inf)
    for i in idx:
        if prims.kind[i] == SPHERE:
            t = _sphere_depth(K, pose, size, prims.centre[i], prims.half[i, 0])
        else:
            t = _box_depth(K, pose, size, prims.centre[i], prims.yaw[i], prims.half[i])
        out = np.minimum(out, t)
    return out


def _ahead(pose: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Camera-frame coordinates ``(N, 3)`` of world ``points``."""
    return (points - pose[:3, 3]) @ pose[:3, :3]


def _warp_error(s: syn.Sample, mask: np.ndarray) -> float:
    """Mean absolute error of frame 2 warped by the ground-truth flow against frame 1 on
    ``mask``."""
    flow = torch.from_numpy(s.flow).permute(2, 0, 1)[None].double()
    warped, _ = backward_warp(torch.from_numpy(s.left2).permute(2, 0, 1)[None].double(), flow)
    left = torch.from_numpy(s.left1).permute(2, 0, 1).double()
    return (warped[0] - left).abs().mean(0)[torch.from_numpy(mask)].mean().item()


def _same_world_but(a: syn.World, b: syn.World) -> None:
    """What an opt-in look field must not change: the draws of light, sensor, texture, traffic."""
    assert a.texture_seed == b.texture_seed and a.asphalt_tone == b.asphalt_tone
    assert np.array_equal(a.light.sun, b.light.sun) and a.sensor.exposure == b.sensor.exposure
    assert np.array_equal(a.traffic.s_cam, b.traffic.s_cam)
    assert len(a.cars) == len(b.cars) and a.traffic.first_gid == b.traffic.first_gid
    assert [c.plate for c in a.cars] == [c.plate for c in b.cars]


# ---- defaults ---------------------------------------------------------------------------------
def test_new_fields_at_their_defaults_change_no_byte():
    a = syn.render_sample(_world(1), 30, SMALL)
    b = syn.render_sample(_world(1, **NEW_DEFAULTS), 30, SMALL)
    for name in GT_FIELDS + ("left1", "right1", "left2", "right2"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


# ---- car_shape --------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def shaped() -> syn.World:
    return _world(2, car_shape=True, lead_cars=(1, 1))


@pytest.fixture(scope="module")
def boxy() -> syn.World:
    return _world(2, lead_cars=(1, 1))


def _near_car(world: syn.World, lo: float, hi: float):
    """The first frame and moving car whose centre lies ``lo``-``hi`` m ahead, in view."""
    for frame in range(3, world.n_frames - 2):
        pose = world.camera_pose(frame)
        for i, car in enumerate(world.cars):
            p = _ahead(pose, world.car_pose(car, frame)[None, :3, 3])[0]
            if lo < p[2] < hi and abs(p[0]) < 0.5 * p[2]:
                return frame, i
    raise AssertionError("no car ahead")


def test_shaped_cars_keep_ids_colours_and_every_other_draw(shaped, boxy):
    _same_world_but(shaped, boxy)
    assert np.array_equal(np.unique(shaped.static.gid), np.unique(boxy.static.gid))
    other = ~np.isin(boxy.static.mat, (CAR_BODY, CAR_CABIN))
    keep = ~np.isin(shaped.static.mat, (CAR_BODY, CAR_CABIN))
    for f in ("kind", "centre", "half", "mat", "gid"):
        assert np.array_equal(getattr(boxy.static, f)[other], getattr(shaped.static, f)[keep])
    parts = shaped.static.take(np.flatnonzero(~keep))
    assert len(parts.kind) >= 4 * (~other).sum()                     # 8-9 parts instead of 2
    assert np.all(parts.kind == BOX) and np.all(parts.param[:, 2] > 0)
    for gid in np.unique(parts.gid):                   # a car's parts share its ids and colour
        same = parts.gid == gid
        assert len(np.unique(parts.colour[same], axis=0)) == 1
        assert len(np.unique(parts.mat[same])) == 1
    glass = parts.mat == CAR_CABIN
    assert np.all(parts.centre[glass, 1] < parts.centre[~glass, 1].max())
    height = shaped.ground_y - (parts.centre[:, 1] - parts.half[:, 1])      # top above ground
    assert 1.4 < height.max() <= 1.86 and np.all(height[parts.param[:, 2] == TYRE] < 0.5)
    variants = {car_variant(p) for p in parts.param[:, 0]}
    assert variants == {0, 1, 2}


def test_shaped_car_ground_truth_is_exact(shaped, boxy):
    """On a moving car's pixels: depth = the nearest analytic part, disparity b fx / Z, flow =
    the projection of its rigid motion, one object index for all its parts; and a silhouette
    unlike the two-box car's."""
    frame, i = _near_car(shaped, 6.0, 16.0)
    car = shaped.cars[i]
    s = syn.render_sample(shaped, frame, SIZE)
    scene = shaped.scene(frame)
    parts = np.flatnonzero(scene.obj == car.k)
    assert len(parts) >= 6 and set(scene.gid[parts]) == {car.gid, car.gid + 1}
    tb = _union_depth(s.K, s.pose1, SIZE, scene, parts)
    mine = s.obj_map == car.k
    assert mine.sum() > 150, mine.sum()
    np.testing.assert_allclose(s.depth1[mine], tb[mine], rtol=1e-4)
    np.testing.assert_allclose(s.disp1[mine], s.baseline * s.K[0, 0] / tb[mine], rtol=1e-4)
    assert np.all(s.depth1[np.isfinite(tb)] <= tb[np.isfinite(tb)] * (1 + 1e-4))
    h, w = s.depth1.shape
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    x1 = np.stack([(u - s.K[0, 2]) / s.K[0, 0], (v - s.K[1, 2]) / s.K[1, 1], np.ones_like(u)],
                  -1)[mine] * s.depth1[mine, None].astype(np.float64)
    M = np.linalg.inv(s.pose2) @ shaped.car_pose(car, frame + 1) \
        @ np.linalg.inv(shaped.car_pose(car, frame)) @ s.pose1
    x2 = x1 @ M[:3, :3].T + M[:3, 3]
    expect = np.stack([s.K[0, 0] * x2[:, 0] / x2[:, 2] + s.K[0, 2] - u[mine],
                       s.K[1, 1] * x2[:, 1] / x2[:, 2] + s.K[1, 2] - v[mine]], -1)
    np.testing.assert_allclose(s.flow[mine], expect, atol=2e-3)
    assert _warp_error(s, mine & s.flow_noc_valid) < 0.02
    b = syn.render_sample(boxy, frame, SIZE)
    assert ((b.obj_map == car.k) != mine).sum() > 0.05 * mine.sum()   # another silhouette
    assert np.abs(b.left1 - s.left1)[mine].mean() > 0.005


def test_shaped_cars_show_glass_and_the_ground_below(shaped, boxy):
    """A moving car close by: its cab's glass is dark, and the road shows under it between the
    tyres, where the two-box car's body reaches the ground."""
    frame, i = _near_car(shaped, 6.0, 16.0)
    car = shaped.cars[i]
    s, b = syn.render_sample(shaped, frame, SIZE), syn.render_sample(boxy, frame, SIZE)
    scene = shaped.scene(frame)
    parts = np.flatnonzero(scene.obj == car.k)
    glass = parts[scene.param[parts, 2] == GLASS]
    tg = _union_depth(s.K, s.pose1, SIZE, scene, glass)
    seen = np.isfinite(tg) & (np.abs(s.depth1 - tg) < 1e-4 * tg)
    grey = s.left1 @ np.array([0.299, 0.587, 0.114])
    assert seen.sum() > 20 and np.median(grey[seen]) < 0.5
    h, w = s.depth1.shape
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    rays = np.stack([(u - s.K[0, 2]) / s.K[0, 0], (v - s.K[1, 2]) / s.K[1, 1], np.ones_like(u)],
                    -1)
    y = (rays * s.depth1[..., None]) @ s.pose1[:3, :3].T + s.pose1[:3, 3]
    ground = np.abs(y[..., 1] - shaped.ground_y) < 1e-3
    under = (b.obj_map == car.k) & (s.obj_map != car.k) & ground
    assert under.sum() > 10, under.sum()


# ---- car_palette ------------------------------------------------------------------------------
def _saturation(colours: np.ndarray) -> np.ndarray:
    return np.array([colorsys.rgb_to_hsv(*c)[1] for c in colours])


def test_muted_palette_changes_only_the_paint():
    base, muted, half = _world(3), _world(3, car_palette="muted"), _world(3, car_palette=0.5)
    _same_world_but(base, muted)
    for f in ("kind", "centre", "yaw", "half", "mat", "param", "gid"):
        assert np.array_equal(getattr(base.static, f), getattr(muted.static, f)), f
    cars = np.flatnonzero(base.static.mat == CAR_BODY)
    a = np.concatenate([base.static.colour[cars], [c.colour for c in base.cars]])
    m = np.concatenate([muted.static.colour[cars], [c.colour for c in muted.cars]])
    h = np.concatenate([half.static.colour[cars], [c.colour for c in half.cars]])
    assert len(a) > 60
    sat_a, sat_m = _saturation(a), _saturation(m)
    assert np.mean(sat_m < 0.25) > 0.6 and np.mean(sat_a < 0.25) < 0.6      # mostly neutral
    vivid = lambda c, sat: (sat > 0.6) & (c.max(1) > 0.55)
    assert np.mean(vivid(m, sat_m)) < 0.08 < np.mean(vivid(a, sat_a))       # few bright ones
    assert sat_m.mean() < 0.75 * sat_a.mean()
    kept = np.all(h == a, axis=1)
    assert np.all(kept | np.all(h == m, axis=1)) and 0.3 < kept.mean() < 0.7
    s0, s1 = syn.render_sample(base, 30, SMALL), syn.render_sample(muted, 30, SMALL)
    for name in GT_FIELDS:
        assert np.array_equal(getattr(s0, name), getattr(s1, name)), name


# ---- tree_crowns ------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def clustered() -> syn.World:
    return _world(4, tree_crowns="clusters")


def test_crown_clusters_replace_each_sphere(clustered):
    plain = _world(4)
    _same_world_but(plain, clustered)
    assert np.array_equal(np.unique(plain.static.gid), np.unique(clustered.static.gid))
    p, c = plain.static, clustered.static
    rest_p, rest_c = ~np.isin(p.mat, (CROWN, TRUNK)), ~np.isin(c.mat, (CROWN, TRUNK))
    for f in ("kind", "centre", "yaw", "half", "mat", "colour", "param", "gid"):
        assert np.array_equal(getattr(p, f)[rest_p], getattr(c, f)[rest_c]), f
    trunks = np.flatnonzero(p.mat == TRUNK)
    for t in trunks:                                       # the trunks stay, with their ids
        same = np.flatnonzero((c.gid == p.gid[t]) & (c.mat == TRUNK))
        assert any(np.array_equal(c.centre[j], p.centre[t]) for j in same)
    for gid in p.gid[p.mat == CROWN]:
        crown = np.flatnonzero((p.gid == gid))[0]
        parts = np.flatnonzero((c.gid == gid) & (c.mat == CROWN))
        assert 5 <= len(parts) <= 12
        r = p.half[crown, 0]
        radius = c.half[parts, 0]
        assert np.all((radius >= 0.35 * r - 1e-9) & (radius <= 0.55 * r + 1e-9))
        dist = np.linalg.norm(c.centre[parts] - p.centre[crown], axis=1)
        assert np.all(dist + radius <= 1.3 * r)
    assert (c.mat == TRUNK).sum() > 2.5 * (p.mat == TRUNK).sum()          # stems and branches


def test_crown_gaps_show_the_background_and_depth_is_exact(clustered):
    plain, c = _world(4), clustered.static
    crowns = np.flatnonzero(plain.static.mat == CROWN)
    best = None
    for frame in range(3, clustered.n_frames - 2, 3):
        cam = _ahead(clustered.camera_pose(frame), plain.static.centre[crowns])
        ok = np.flatnonzero((cam[:, 2] > 9.0) & (cam[:, 2] < 18.0)
                            & (np.abs(cam[:, 0]) < 0.6 * cam[:, 2]))
        if ok.size:
            best = frame, crowns[ok[0]]
            break
    assert best is not None
    frame, crown = best
    s = syn.render_sample(clustered, frame, SIZE)
    q = syn.render_sample(plain, frame, SIZE)
    ball = _sphere_depth(s.K, s.pose1, SIZE, plain.static.centre[crown],
                         plain.static.half[crown, 0])
    gid = plain.static.gid[crown]
    tree = np.flatnonzero(np.isin(c.gid, (gid, gid - 1)))
    tb = _union_depth(s.K, s.pose1, SIZE, c, tree)
    seen = np.isfinite(tb) & (np.abs(s.depth1 - tb) < 1e-4 * tb)
    assert seen.sum() > 80, seen.sum()
    assert np.all(s.depth1[np.isfinite(tb)] <= tb[np.isfinite(tb)] * (1 + 1e-4))
    np.testing.assert_allclose(s.disp1[seen], s.baseline * s.K[0, 0] / tb[seen], rtol=1e-4)
    assert _warp_error(s, seen & s.flow_noc_valid) < 0.03
    # inside the old crown's outline, where the plain world shows the ball, the clusters leave
    # gaps: the background (farther than the ball's far side) shows through
    on_ball = np.isfinite(ball) & (np.abs(q.depth1 - ball) < 1e-4 * ball)
    far = s.depth1 > ball + 2.2 * plain.static.half[crown, 0]
    assert on_ball.sum() > 100 and (far & on_ball).mean() > 0.05 * on_ball.mean()
    assert not np.any(far & on_ball & seen)


# ---- asphalt_grain and sky_exposure -----------------------------------------------------------
def _box_blur(g: np.ndarray, k: int) -> np.ndarray:
    t = torch.from_numpy(g)[None, None]
    return torch.nn.functional.avg_pool2d(t, k, 1, k // 2, count_include_pad=False)[0, 0].numpy()


def _lane_albedo(world: syn.World, off: np.ndarray) -> np.ndarray:
    """Grey albedo of the road at ``s`` = 20-80 m (every 4 cm, rows) and offsets ``off`` (m,
    columns), seen with a footprint of 2 cm."""
    from udf_lib.data.synthetic.materials import ground_albedo
    S, O = np.meshgrid(np.arange(20.0, 80.0, 0.04), off, indexing="ij")
    x, z, _ = world.layout.road.frame_at(S.ravel(), O.ravel())
    albedo = ground_albedo(world, x, z, np.full(x.size, 0.02, np.float32))
    return albedo.mean(0).reshape(S.shape)


def test_asphalt_grain_evens_the_road_and_keeps_the_markings():
    """The camera's lane (no markings): the 1 m blocks' means vary much less, the grain within
    them stays; the centre line is as bright as before; the images change, the truth not."""
    base, fine = _world(5), _world(5, asphalt_grain=1.0)
    _same_world_but(base, fine)
    lane = np.linspace(0.3, 2.66, 60)                     # 60 columns: blocks of 25 x 20
    blocks = lambda t: t[:1500].reshape(60, 25, 3, 20).transpose(0, 2, 1, 3).reshape(180, -1)
    ta, tb = blocks(_lane_albedo(base, lane)), blocks(_lane_albedo(fine, lane))
    assert tb.mean(1).std() < 0.4 * ta.mean(1).std(), (ta.mean(1).std(), tb.mean(1).std())
    grain = (tb - tb.mean(1, keepdims=True)).std()
    assert 0.01 < grain < (ta - ta.mean(1, keepdims=True)).std() * 1.5, grain
    line_a, line_b = _lane_albedo(base, np.zeros(1)), _lane_albedo(fine, np.zeros(1))
    assert line_a.mean() > 0.5 and abs(line_b.mean() - line_a.mean()) < 0.05
    a, b = syn.render_sample(base, 40, SMALL), syn.render_sample(fine, 40, SMALL)
    for name in GT_FIELDS:
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert np.abs(a.left1 - b.left1).mean() > 0.003


def test_sky_exposure_brightens_only_the_sky():
    base, bright = _world(6), _world(6, sky_exposure=2.0)
    a, b = syn.render_sample(base, 30, SIZE), syn.render_sample(bright, 30, SIZE)
    for name in GT_FIELDS:
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    sky = (a.depth1 > 1000) & (np.arange(SIZE[1])[:, None] < 0.45 * SIZE[1])
    assert sky.sum() > 500
    assert b.left1[sky].mean() > a.left1[sky].mean() + 0.03
    assert (b.left1[sky] >= 1.0).mean() > (a.left1[sky] >= 1.0).mean() + 0.1    # clips
    near_sky = _box_blur((a.depth1 > 1000).astype(np.float64), 5) > 0
    assert np.array_equal(a.left1[~near_sky], b.left1[~near_sky])


# ---- overrides and the preset -----------------------------------------------------------------
def test_overrides_parse_and_check_the_look_fields():
    out = syn.world_overrides("car_shape=1; car_palette=muted; tree_crowns=clusters;"
                              "asphalt_grain=0.7; sky_exposure=1.5")
    assert out == dict(car_shape=True, car_palette="muted", tree_crowns="clusters",
                       asphalt_grain=0.7, sky_exposure=1.5)
    assert syn.world_overrides("car_palette=0.3") == {"car_palette": 0.3}
    for bad in ("car_shape=2", "car_palette=pink", "car_palette=1.5", "tree_crowns=cones",
                "asphalt_grain=-0.1", "asphalt_grain=nan", "sky_exposure=0", "car_shape=yes"):
        with pytest.raises(ValueError):
            syn.world_overrides(bad)
    with pytest.raises(ValueError):
        syn.WorldConfig(car_palette=True)


def test_street_preset_turns_the_look_on():
    cfg = street_world(seed=7)
    assert cfg.seed == 7 and cfg.car_shape and cfg.tree_crowns == "clusters"
    assert cfg.car_palette == "muted" and cfg.asphalt_grain > 0 and cfg.sky_exposure > 1
    assert 0.04 <= cfg.street_furniture <= 0.08 and cfg.pair_exposure_jitter > 0
    assert syn.world_overrides(STREET_WORLD_TEXT) == STREET_WORLD
    assert syn.STREET_WORLD is STREET_WORLD


def test_a_named_world_expands_and_takes_fields_on_top():
    from udf_lib.data.synthetic import STREET_WORLD
    from udf_lib.data.synthetic.config import world_overrides

    assert world_overrides("street") == STREET_WORLD
    mixed = world_overrides("street;saturation=0.6")
    assert mixed["saturation"] == 0.6 and mixed["car_shape"] is True
    assert world_overrides("saturation=0.6;street")["saturation"] == STREET_WORLD["saturation"]
    with pytest.raises(ValueError, match="named world"):
        world_overrides("streets")
