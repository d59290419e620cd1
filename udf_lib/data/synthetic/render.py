"""Rendering: shaded views of a world and a stereo pair of frames with exact ground truth.

* **A view.** The centre ray of every pixel gives the ground truth and the colour; pixels on a
  primitive boundary or a strong colour step (> ``_AA_THRESHOLD`` in display units to a
  4-neighbour) get the mean of their centre and two more sub-samples (a box filter). Texture is
  pre-filtered, so a sub-sample on its centre's primitive takes the centre's radiance, unless
  the pixel holds a colour step; only the others are shaded.
  Texture needs no supersampling: it is pre-filtered by the pixel footprint (:mod:`.texture`).
  A hit is lit by the sun unless a shadow ray finds a primitive (:mod:`.light`, :mod:`.raycast`);
  surfaces fade into the backdrop between ``haze_start`` and ``draw_distance``, the one
  view-dependent effect (at most about 1/60 of a colour's contrast per metre of camera motion,
  beyond 100 m). The sensor then makes the image (:mod:`.camera`).
* **Ground truth** (pixel centres, left camera unless stated). ``depth`` is the ray parameter
  (``d = K^-1 [u, v, 1]``: the z-depth); disparity ``baseline fx / depth``. Flow F12: the frame-1
  surface point moves with its object (static: identity; moving car: its rigid motion) and is
  projected into camera 2. ``flow_occ_valid`` (KITTI ``flow_occ``): the moved point is in front of
  camera 2 (z > 0.1 m) and the flow fits the PNG format (|u|, |v| < 500 px); pixels whose point
  leaves the view or is occluded are kept, as in KITTI. ``flow_noc_valid``: also inside the
  frame-2 image and visible there -- a ray from camera 2 towards the moved point must hit the same
  primitive no nearer than 0.1 % of its depth (exact visibility, no depth-map tolerance).
  ``disp_occ_valid`` is everywhere true (the backdrop has finite depth); ``disp_noc_valid``: the
  point lies in the right image and a ray from the right camera reaches it unoccluded.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from .camera import check_size, develop, kitti_intrinsics, pair_exposure
from .layout import CROWN, SPHERE, Prims, rigid
from .light import irradiance, to_linear
from .materials import backdrop_colour, box_albedo, crown_albedo, ground_albedo
from .raycast import BACKDROP, GROUND, Rays, camera_directions, scatter_order, shadowed, trace
from .texture import footprint
from .world import World

__all__ = ["Sample", "render_sample", "render_stereo"]

_AA_THRESHOLD = 0.3   # display-colour step between neighbours that triggers supersampling
_AA_OFFSETS = np.array([[-1 / 3, -1 / 6], [1 / 3, 1 / 6]])   # + the centre: 3 samples a pixel
_GID_BACKDROP, _GID_GROUND = 0, 1
_F = np.float32
#: hits shaded at once: numpy's temporaries of a block stay in the CPU cache (measured 3-4x
#: faster value noise at 16k points than at 53k on this 2-core machine)
_CHUNK = 16384


@dataclass
class _Flat:
    """A block of rays, flattened to ``(N,)`` arrays: the ray parameter ``t`` of the first hit
    and what it hit (``idx``: a primitive >= 0, ``GROUND`` or ``BACKDROP``), the ray direction
    ``(dx, dy, dz)`` in world axes and its norm, and one pixel's angle (rad, ``1 / fx``)."""

    t: np.ndarray
    idx: np.ndarray
    dx: np.ndarray
    dy: np.ndarray
    dz: np.ndarray
    norm_d: np.ndarray
    pix_angle: float

    @classmethod
    def of(cls, rays: Rays, K: np.ndarray, t: np.ndarray, idx: np.ndarray) -> "_Flat":
        return cls(t.ravel(), idx.ravel(), rays.dx.ravel(), rays.dy.ravel(), rays.dz.ravel(),
                   np.sqrt(rays.d2.ravel()), 1.0 / K[0, 0])


@dataclass
class _Hits:
    """The rays of a block that hit a primitive: their flat indices ``m`` ``(M,)`` and
    primitives ``k``; the hit ``(lx, ly, lz)`` in the primitive's frame (m, float32), its half
    sizes ``half`` ``(M, 3)`` and a sphere's radius ``r``; the face (0, 1, 2: across the local
    x, y, z axis) and its side ``sign``; the world normal ``(nx, ny, nz)`` and its cosine to
    the sun."""

    m: np.ndarray
    k: np.ndarray
    lx: np.ndarray
    ly: np.ndarray
    lz: np.ndarray
    half: np.ndarray
    r: np.ndarray
    face: np.ndarray
    sign: np.ndarray
    nx: np.ndarray
    ny: np.ndarray
    nz: np.ndarray
    cos_sun: np.ndarray


def _surface_hits(prims: Prims, origin: np.ndarray, flat: _Flat, sun: np.ndarray) -> _Hits:
    """The hits on primitives in their primitive's frame: face, world normal, cosine to the
    ``sun`` (unit vector, float32)."""
    m = np.flatnonzero(flat.idx >= 0)
    k = flat.idx[m]
    rel = (prims.centre - origin)[k].astype(_F)
    tm = flat.t[m]
    vx, vy, vz = (tm * flat.dx[m] - rel[:, 0], tm * flat.dy[m] - rel[:, 1],
                  tm * flat.dz[m] - rel[:, 2])
    cs, sn = np.cos(prims.yaw[k]).astype(_F), np.sin(prims.yaw[k]).astype(_F)
    lx, ly, lz = vx * cs - vz * sn, vy, vx * sn + vz * cs
    half = prims.half[k].astype(_F)
    rx, ry, rz = np.abs(lx) / half[:, 0], np.abs(ly) / half[:, 1], np.abs(lz) / half[:, 2]
    face = np.where((rx >= ry) & (rx >= rz), 0, np.where(ry >= rz, 1, 2))
    sign = np.sign(np.where(face == 0, lx, np.where(face == 1, ly, lz))).astype(_F)
    # world normals: local x = (cs, 0, -sn), y = (0, 1, 0), z = (sn, 0, cs)
    nx = np.where(face == 0, cs, np.where(face == 2, sn, 0)) * sign
    ny = np.where(face == 1, sign, 0).astype(_F)
    nz = np.where(face == 0, -sn, np.where(face == 2, cs, 0)) * sign
    sphere = prims.kind[k] == SPHERE
    r = half[:, 0]
    nx = np.where(sphere, vx / r, nx)
    ny = np.where(sphere, vy / r, ny)
    nz = np.where(sphere, vz / r, nz)
    cos_sun = nx * sun[0] + ny * sun[1] + nz * sun[2]
    return _Hits(m, k, lx, ly, lz, half, r, face, sign, nx, ny, nz, cos_sun)


def _haze(world: World, origin: np.ndarray, flat: _Flat
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The hits that fade into the backdrop (flat indices ``(H,)``; the backdrop itself among
    them), their haze weights in ``(0, 1]`` and the backdrop's linear radiance ``(3, H)``
    there."""
    cfg, t, dx, dy, dz = world.config, flat.t, flat.dx, flat.dy, flat.dz
    dist = t * np.sqrt(dx * dx + dz * dz)
    haze = np.clip((dist - cfg.haze_start) / (cfg.draw_distance - cfg.haze_start), 0, 1)
    haze[flat.idx == BACKDROP] = 1.0
    hazy = np.flatnonzero(haze > 0)
    th = t[hazy].astype(np.float64)
    back = to_linear(backdrop_colour(world, origin[0] + th * dx[hazy], origin[1] + th * dy[hazy],
                                     origin[2] + th * dz[hazy],
                                     footprint(t[hazy] * flat.norm_d[hazy], 1.0, flat.pix_angle)),
                     cfg.gamma)
    return hazy, haze[hazy], back


def _ground_radiance(world: World, origin: np.ndarray, flat: _Flat, g: np.ndarray,
                     sun: np.ndarray, lit: np.ndarray) -> np.ndarray:
    """Linear radiance ``(3, G)`` of the ground hits ``g`` (flat indices), lit by the ``sun``
    where ``lit`` (``(G,)`` float32, 1 or 0) and by the sky."""
    tg = flat.t[g].astype(np.float64)
    rho = footprint(flat.t[g] * flat.norm_d[g], flat.dy[g] / flat.norm_d[g], flat.pix_angle)
    albedo = ground_albedo(world, origin[0] + tg * flat.dx[g], origin[2] + tg * flat.dz[g], rho)
    return to_linear(albedo, world.config.gamma) * irradiance(world.light,
                                                               np.full(g.size, -sun[1]), lit)


def _surface_albedo(world: World, prims: Prims, hits: _Hits, rho: np.ndarray) -> np.ndarray:
    """Albedo ``(3, M)`` float32 (display values) of the primitive hits, by material, texture
    pre-filtered by the pixel footprint ``rho`` (m)."""
    k, face = hits.k, hits.face
    la = np.where(face == 0, hits.lz, hits.lx)
    lb = np.where(face == 1, hits.lz, hits.half[:, 1] - hits.ly)
    albedo = np.empty((3, k.size), _F)
    mats = prims.mat[k]
    for mat in np.unique(mats):
        sel = np.flatnonzero(mats == mat)
        ks = k[sel]
        if mat == CROWN:
            albedo[:, sel] = crown_albedo(world, hits.lx[sel], hits.ly[sel], hits.lz[sel],
                                          hits.r[sel], prims.colour[ks], rho[sel])
        else:
            albedo[:, sel] = box_albedo(world, int(mat), la[sel], lb[sel], face[sel],
                                        hits.sign[sel], hits.lx[sel], hits.lz[sel],
                                        hits.half[sel], prims.colour[ks], prims.param[ks],
                                        prims.gid[ks], rho[sel])
    return albedo


def _surface_radiance(world: World, prims: Prims, flat: _Flat, hits: _Hits, lit: np.ndarray
                      ) -> np.ndarray:
    """Linear radiance ``(3, M)`` of the primitive hits, lit by the sun where ``lit`` (``(M,)``
    float32, 1 or 0) and by the sky."""
    m = hits.m
    cos_inc = (hits.nx * flat.dx[m] + hits.ny * flat.dy[m] + hits.nz * flat.dz[m]) / flat.norm_d[m]
    rho = footprint(flat.t[m] * flat.norm_d[m], cos_inc, flat.pix_angle)
    albedo = _surface_albedo(world, prims, hits, rho)
    return to_linear(np.clip(albedo, 0, 1), world.config.gamma) * irradiance(world.light,
                                                                              hits.cos_sun, lit)


def _shade(world: World, prims: Prims, origin: np.ndarray, rays: Rays, K: np.ndarray,
           t: np.ndarray, idx: np.ndarray, sun_test) -> tuple[np.ndarray, np.ndarray]:
    """Linear radiance ``(3,) + t.shape`` float32 of the first hits (lit, shadowed, hazy), and
    whether each hit sees the sun. ``sun_test(need)`` returns that visibility (``t.shape``,
    bool) for the hits where ``need`` (surfaces facing the sun) is true."""
    shape = t.shape
    sun = world.light.sun.astype(_F)
    flat = _Flat.of(rays, K, t, idx)
    hits = _surface_hits(prims, origin, flat, sun)
    need = flat.idx == GROUND
    need[hits.m] = hits.cos_sun > 0
    lit_map = sun_test(need.reshape(shape)) if world.config.shadows else np.ones(shape, bool)
    lit = lit_map.ravel().astype(_F)
    out = np.zeros((3, flat.t.size), _F)
    hazy, hz, back = _haze(world, origin, flat)
    g = np.flatnonzero(flat.idx == GROUND)
    out[:, g] = _ground_radiance(world, origin, flat, g, sun, lit[g])
    out[:, hits.m] = _surface_radiance(world, prims, flat, hits, lit[hits.m])
    out[:, hazy] = out[:, hazy] * (1 - hz) + back * hz
    return out.reshape((3,) + shape), lit_map


@dataclass
class _View:
    image: np.ndarray     # (H, W, 3) float32 in [0, 1]
    depth: np.ndarray     # (H, W) float32 metres, at pixel centres
    gid: np.ndarray       # (H, W) int64 primitive id (0 backdrop, 1 ground)
    obj: np.ndarray       # (H, W) uint8 moving-object index


def _gid_of(prims: Prims, idx: np.ndarray) -> np.ndarray:
    return np.where(idx >= 0, prims.gid[np.maximum(idx, 0)],
                    np.where(idx == GROUND, _GID_GROUND, _GID_BACKDROP))


@functools.lru_cache(maxsize=8)
def _pixel_grid(size: tuple[int, int], K_bytes: bytes):
    """Pixel-centre coordinates ``u, v`` ``(H, W)`` float64 and their camera directions ``(H, W,
    3)`` for intrinsics ``K`` (as bytes): the same for every view of a size (read-only)."""
    w, h = size
    K = np.frombuffer(K_bytes).reshape(3, 3)
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    out = (u, v, camera_directions(K, u, v))
    for x in out:
        x.flags.writeable = False
    return out


def _render_view(world: World, prims: Prims, pose: np.ndarray, K: np.ndarray,
                 size: tuple[int, int], camera: int, frame: int, gain: float = 1.0) -> _View:
    """One camera image (``camera`` 0 left, 1 right) with adaptive anti-aliasing, and its
    ground truth at pixel centres (module docstring); ``gain``: the relative exposure."""
    w, h = size
    R, origin = pose[:3, :3], pose[:3, 3]
    u, v, d_cam = _pixel_grid(size, K.tobytes())
    rays = Rays.from_camera(d_cam, R, u, v, grid=True)
    t, idx = trace(world, prims, origin, R, K, size, rays)
    radiance, lit = np.empty((3, h, w), _F), np.empty((h, w), bool)
    step = max(1, _CHUNK // w)
    for r0 in range(0, h, step):           # blocks of rows: the temporaries stay in the cache
        rows = slice(r0, r0 + step)
        block, tb, ib = rays.rows(rows), t[rows], idx[rows]
        radiance[:, rows], lit[rows] = _shade(world, prims, origin, block, K, tb, ib,
                                              lambda need: ~shadowed(world, prims, origin,
                                                                     block, tb, ib, need))
    tone = np.sqrt(np.minimum(radiance, 1.0))                      # about display values
    geometric, colour = np.zeros((h, w), bool), np.zeros((h, w), bool)
    for a, b in (((slice(None), slice(1, None)), (slice(None), slice(None, -1))),
                 ((slice(1, None), slice(None)), (slice(None, -1), slice(None)))):
        step = idx[a] != idx[b]
        geometric[a] |= step
        geometric[b] |= step
        step = np.abs(tone[(slice(None),) + a] - tone[(slice(None),) + b]).max(0) > _AA_THRESHOLD
        colour[a] |= step
        colour[b] |= step
    ys, xs = np.nonzero(geometric | colour)
    if ys.size:
        n_sub = len(_AA_OFFSETS)
        su = (xs[:, None] + _AA_OFFSETS[:, 0]).ravel()
        sv = (ys[:, None] + _AA_OFFSETS[:, 1]).ravel()
        order = scatter_order(su, sv, size)
        sub = Rays.from_camera(camera_directions(K, su[order], sv[order]), R, su[order],
                               sv[order], grid=False, size=size)
        st, sidx = trace(world, prims, origin, R, K, size, sub)
        # Sub-samples on their pixel centre's primitive take the centre's radiance (texture is
        # pre-filtered), except in pixels of a colour step; the others are shaded.
        other = sidx != np.repeat(idx[ys, xs], n_sub)[order]
        shade = np.flatnonzero(other | np.repeat(colour[ys, xs], n_sub)[order])
        scol = np.repeat(radiance[:, ys, xs], n_sub, axis=1)[:, order]
        parent_lit = np.repeat(lit[ys, xs], n_sub)[order]
        for c0 in range(0, shade.size, _CHUNK):
            sel = shade[c0:c0 + _CHUNK]
            part, po, pt, pidx, plit = sub.take(sel), other[sel], st[sel], sidx[sel], \
                parent_lit[sel]
            scol[:, sel] = _shade(world, prims, origin, part, K, pt, pidx, lambda need: np.where(
                po, ~shadowed(world, prims, origin, part, pt, pidx, need & po), plit))[0]
        back = np.empty_like(scol)
        back[:, order] = scol
        radiance[:, ys, xs] = (radiance[:, ys, xs] + back.reshape(3, -1, n_sub).sum(-1)) \
            / (n_sub + 1)
    image = develop(world.config, world.sensor, radiance.transpose(1, 2, 0), camera, frame, gain)
    obj = np.where(idx >= 0, prims.obj[np.maximum(idx, 0)], 0).astype(np.uint8)
    return _View(image, t, _gid_of(prims, idx), obj)


def _visible(world: World, prims: Prims, pose: np.ndarray, K: np.ndarray, size: tuple[int, int],
             points: np.ndarray, gid: np.ndarray) -> np.ndarray:
    """Whether camera-frame ``points`` ``(N, 3)`` (z > 0, inside the image) are seen by the camera
    at ``pose``: a ray towards each must first hit primitive ``gid`` no nearer than 0.1 %."""
    z = points[:, 2]
    u = K[0, 0] * points[:, 0] / z + K[0, 2]
    v = K[1, 1] * points[:, 1] / z + K[1, 2]
    order = scatter_order(u, v, size)
    d_cam = points[order] / z[order, None]  # z = 1: the ray parameter of the point is its depth
    rays = Rays.from_camera(d_cam, pose[:3, :3], u[order], v[order], grid=False, size=size)
    t, idx = trace(world, prims, pose[:3, 3], pose[:3, :3], K, size, rays)
    seen = np.empty(len(points), bool)
    seen[order] = (_gid_of(prims, idx) == gid[order]) & (t >= z[order] * (1 - 1e-3))
    return seen


@dataclass
class Sample:
    """A stereo pair of frames ``frame`` (1) and ``frame + 1`` (2) with exact ground truth.

    Images ``(H, W, 3)`` float32 in [0, 1]; maps ``(H, W)``; all ground truth at pixel centres of
    the left camera unless named ``_right``. Flow channel 0 is u, 1 is v (pixels).
    """
    left1: np.ndarray
    right1: np.ndarray
    left2: np.ndarray
    right2: np.ndarray
    depth1: np.ndarray           # float32 metres (z-depth)
    depth2: np.ndarray
    disp1: np.ndarray            # float32 px, baseline fx / depth1
    disp1_right: np.ndarray      # float32 px, disparity of the right image of frame 1
    flow: np.ndarray             # (H, W, 2) float32 F12
    flow_occ_valid: np.ndarray   # bool: flow defined (KITTI flow_occ)
    flow_noc_valid: np.ndarray   # bool: also in view and visible in frame 2 (KITTI flow_noc)
    disp_occ_valid: np.ndarray   # bool: disparity defined (everywhere)
    disp_noc_valid: np.ndarray   # bool: visible in the right image
    obj_map: np.ndarray          # uint8, 0 background, k > 0 moving object k
    K: np.ndarray                # (3, 3) float64 at the output size
    baseline: float
    T12: np.ndarray              # (4, 4) float64, X2 = T12 X1
    pose1: np.ndarray            # (4, 4) camera-to-world of the left camera, frame 1
    pose2: np.ndarray


def _right_pose(pose: np.ndarray, baseline: float) -> np.ndarray:
    return pose @ rigid(np.eye(3), np.array([baseline, 0.0, 0.0]))


def render_stereo(world: World, frame: int, size: tuple[int, int] = (416, 128)
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Left and right images ``(H, W, 3)`` float32 in [0, 1] of one frame."""
    size = check_size(size)
    K, pose, prims = kitti_intrinsics(size), world.camera_pose(frame), world.scene(frame)
    left = _render_view(world, prims, pose, K, size, 0, frame).image
    right = _render_view(world, prims, _right_pose(pose, world.config.baseline), K, size, 1,
                         frame).image
    return left, right


def render_sample(world: World, frame: int, size: tuple[int, int] = (416, 128)) -> Sample:
    """Render frames ``frame`` and ``frame + 1`` of the left and right cameras with all ground
    truth (see the module docstring for the definitions of the validity masks). Frame 2's images
    get the pair's exposure change (``WorldConfig.pair_exposure_jitter``; none by default)."""
    size = check_size(size)
    world.check_frame(frame + 1)
    w, h = size
    K, b = kitti_intrinsics(size), world.config.baseline
    pose1, pose2 = world.camera_pose(frame), world.camera_pose(frame + 1)
    scene1, scene2 = world.scene(frame), world.scene(frame + 1)
    l1 = _render_view(world, scene1, pose1, K, size, 0, frame)
    r1 = _render_view(world, scene1, _right_pose(pose1, b), K, size, 1, frame)
    gain = pair_exposure(world.config, frame)          # frame 2's exposure change (images only)
    l2 = _render_view(world, scene2, pose2, K, size, 0, frame + 1, gain)
    r2 = _render_view(world, scene2, _right_pose(pose2, b), K, size, 1, frame + 1, gain)
    T12 = np.linalg.inv(pose2) @ pose1
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    x1 = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1) \
        * l1.depth[..., None].astype(np.float64)
    x2 = x1 @ T12[:3, :3].T + T12[:3, 3]
    first = world.traffic.first_gid
    car_of = np.where(l1.gid >= first, (l1.gid - first) // 2, -1)     # moving car of a pixel
    for i in np.unique(car_of[car_of >= 0]):
        car = world.cars[i]
        M = np.linalg.inv(pose2) @ world.car_pose(car, frame + 1) \
            @ np.linalg.inv(world.car_pose(car, frame)) @ pose1
        on = car_of == i
        x2[on] = x1[on] @ M[:3, :3].T + M[:3, 3]
    for on, P1, P2 in world.people_motion(l1.gid, frame):     # pedestrians, cyclists (opt-in)
        M = np.linalg.inv(pose2) @ P2 @ np.linalg.inv(P1) @ pose1
        x2[on] = x1[on] @ M[:3, :3].T + M[:3, 3]
    z2 = x2[..., 2]
    zc = np.maximum(z2, 1e-3)
    u2, v2 = K[0, 0] * x2[..., 0] / zc + K[0, 2], K[1, 1] * x2[..., 1] / zc + K[1, 2]
    flow = np.stack([u2 - u, v2 - v], -1)
    occ = (z2 > 0.1) & np.all(np.abs(flow) < 500.0, axis=-1)
    inside = occ & (u2 >= 0) & (u2 <= w - 1) & (v2 >= 0) & (v2 <= h - 1)
    noc = np.zeros((h, w), bool)
    noc[inside] = _visible(world, scene2, pose2, K, size, x2[inside], l1.gid[inside])
    disp1 = (b * K[0, 0] / l1.depth).astype(np.float32)
    in_right = u - disp1 >= 0
    xr = x1 - np.array([b, 0.0, 0.0])
    disp_noc = np.zeros((h, w), bool)
    disp_noc[in_right] = _visible(world, scene1, _right_pose(pose1, b), K, size, xr[in_right],
                                  l1.gid[in_right])
    return Sample(l1.image, r1.image, l2.image, r2.image, l1.depth, l2.depth, disp1,
                  (b * K[0, 0] / r1.depth).astype(np.float32),
                  np.where(occ[..., None], flow, 0.0).astype(np.float32), occ, noc,
                  np.ones((h, w), bool), disp_noc, l1.obj, K, float(b), T12, pose1, pose2)
