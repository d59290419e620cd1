"""A procedural stereo-video world with exact ground truth (issue 3): KITTI-like driving scenes
rendered by vectorised ray casting in numpy.

Modelling choices (every one of them is a parameter of :class:`WorldConfig`):

* **Coordinates.** World frame = KITTI camera convention: x right, y *down*, z forward at the
  start of the drive. The ground is the plane ``y = camera_height`` (1.65 m, KITTI); the left
  camera centre is always at ``y = 0``. Camera poses are camera-to-world ``(4, 4)``; the relative
  pose of a frame pair is ``T12 = inv(pose2) @ pose1`` (``X2 = T12 X1``, conventions.md).
* **Road.** A winding centreline ``x = f(z)``, a sum of three sinusoids whose slope amplitudes
  add up to about 0.7 (headings up to about 35 degrees, curve radii down to about 45 m). Four
  lanes of 3.2 m (two per direction, solid centre line, dashed lane lines, solid edge lines),
  a parking strip, a curb, tiled sidewalks, grass beyond. Cross streets at random intervals.
  Road coordinates ``(s, off)`` (arc length, signed lateral offset, + = right) of a ground point
  are its nearest centreline point, found by two Newton steps on tabulated ``f``.
* **Camera.** Drives the inner right lane (``off = +1.6`` m) at ``speed`` m per frame (1.0),
  heading along the road tangent, with a small smooth pitch / roll wobble (+-0.4 / 0.25 degrees)
  so that the ego-motion is not a pure yaw. KITTI intrinsics (fx = fy = 721.5377, cx 609.5593,
  cy 172.854 at 1242x375) scaled to any output size as ``scale_intrinsics`` does (fx, cx by
  ``W/1242``; fy, cy by ``H/375``). The right camera is the left one moved by +0.54 m along its x.
* **Zones.** City blocks (continuous rows of buildings 6-20 m tall, dense parked cars) alternate
  with open land (sparse low houses set back 16-30 m, few parked cars, grass), like KITTI's
  *city* and *residential / road* drives; zones are 150-350 m long.
* **Objects.** Yaw-oriented boxes and spheres: buildings (windows, floors, shop fronts, varied
  colours and window grids), tree trunks (boxes) with spherical crowns, poles, parked cars and
  moving cars (a body and a cabin box each). Moving cars drive the other same-direction lane
  (slower than the camera: it overtakes them), the camera's lane ahead of it (faster: they pull
  away), both oncoming lanes, and cross streets (crossing in front of the camera, timed to pass
  through gaps in the traffic of all four lanes, so that no two cars ever intersect). They turn
  with the road, so their rigid motion includes rotation. Only moving cars get an object index in
  ``obj_map`` (``k = index mod 255 + 1``); parked cars are static background.
* **Backdrop.** A vertical cylinder of radius ``backdrop_margin`` + the extent of the drive,
  centred on the drive, textured with hills and sky: every ray hits something, so depth, flow and
  disparity are defined at every pixel (the backdrop is static, far, and moves with the camera
  motion like any static point).
* **Textures** are functions of each surface's own coordinates (ground: road coordinates and
  world x, z; box faces: face coordinates in the box frame; spheres: the local 3-D point), so they
  move with their surface. They are piecewise flat (hashed cells, quantised low-frequency waves)
  with structured edges, which keeps PNGs small and photometric matching well posed. Shading is
  Lambertian with a light fixed in each object's frame: one constant factor per box face, a
  smooth factor on spheres; nothing depends on the viewpoint except a distance haze (below).
* **Draw distance and haze.** Each frame draws the primitives within ``draw_distance`` (160 m)
  of the camera; surfaces fade linearly into the backdrop colour between ``haze_start`` (100 m)
  and ``draw_distance`` (horizontal distance to the camera), so objects never pop in. This is the
  one view-dependent effect; it changes a colour by at most about 1/60 of its contrast per metre
  of camera motion, and only beyond 100 m.
* **Anti-aliasing.** Adaptive supersampling: the centre ray of each pixel is the exact ground
  truth and the colour of flat regions; pixels on a primitive boundary or a colour step
  (> 0.08 to a 4-neighbour) are re-rendered as the mean of a 2 x 2 grid of sub-samples (box
  filter). Images cost about 2 rays per pixel, and flat regions stay flat (small PNGs).
* **Ground truth** (all at pixel centres of the output resolution, left camera unless stated):
  ``depth`` is the ray parameter (``d = K^-1 [u, v, 1]``, so it is the z-depth); disparity
  ``baseline fx / depth``. Flow F12: the frame-1 surface point moves with its object (static:
  identity; moving car: its own rigid motion) and is projected into camera 2.
  ``flow_occ_valid`` (KITTI's ``flow_occ``): the moved point is in front of camera 2
  (z > 0.1 m) and the flow fits the PNG format (|u|, |v| < 500 px); pixels whose point leaves the
  view or is occluded are *kept*, as in KITTI. ``flow_noc_valid``: also inside the frame-2 image
  and visible there -- a ray is cast from camera 2 towards the moved point and must hit the same
  primitive no nearer than 0.1 % of its depth (exact visibility, no depth-map tolerance).
  ``disp_occ_valid`` is everywhere true (the backdrop has finite depth); ``disp_noc_valid``: the
  point lies in the right image and a ray from the right camera reaches it unoccluded.

Determinism: the world is drawn from ``numpy.random.default_rng(seed)`` once; rendering is pure
numpy arithmetic, so the same seed and size give the same bytes on the same platform.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["WorldConfig", "World", "Sample", "make_world", "render_sample", "render_stereo",
           "kitti_intrinsics"]

#: KITTI's rectified intrinsics at the full 1242 x 375 resolution (most raw drives).
KITTI_FULL_SIZE = (1242, 375)
KITTI_FX, KITTI_CX, KITTI_CY = 721.5377, 609.5593, 172.854

_NEAR = 0.05         # metres: a hit must be this far along the ray
_AA_THRESHOLD = 0.08  # colour step between neighbours that triggers supersampling
_AA_OFFSETS = np.array([[-0.25, -0.25], [0.25, -0.25], [-0.25, 0.25], [0.25, 0.25]])
_BACKDROP, _GROUND = -2, -1   # primitive index of the backdrop and the ground in the hit buffers
_GID_BACKDROP, _GID_GROUND = 0, 1
# Materials of the primitives.
_BUILDING, _CAR_BODY, _CAR_CABIN, _TRUNK, _POLE, _CROWN = range(6)
_BOX_EDGES = np.array([(0, 1), (2, 3), (4, 5), (6, 7), (0, 2), (1, 3), (4, 6), (5, 7),
                       (0, 4), (1, 5), (2, 6), (3, 7)])
_CORNER_SIGNS = np.array([[(i >> 2) & 1, (i >> 1) & 1, i & 1] for i in range(8)]) * 2.0 - 1.0


@dataclass
class WorldConfig:
    """Every modelling parameter of the synthetic world (lengths in metres, angles in degrees).

    Attributes:
        seed: seed of the world; the same seed gives the same world and the same bytes.
        length: length of road (and of the longest drive) in metres; frames beyond
            ``length / speed`` are refused.
        speed: camera speed, metres per frame (KITTI: about 1 m per frame at 10 Hz).
        camera_height: height of the camera centre above the ground (KITTI 1.65 m).
        camera_offset: lateral offset of the camera from the centreline (+ = right lane).
        baseline: stereo baseline (udf and the original code use 0.54 m).
        wobble_pitch, wobble_roll: amplitudes of the smooth pitch and roll oscillation.
        curve_slopes, curve_wavelengths: the road ``x = sum_k A_k sin(2 pi z / L_k + phi_k)``
            has slope amplitudes ``curve_slopes`` (``A_k = slope_k L_k / 2 pi``).
        lane_width: width of each of the four lanes.
        intersection_spacing: range of the distance between cross streets.
        building_gap: range of the gap between consecutive buildings of a row.
        moving_spacing: mean distance between moving cars of a lane.
        zone_length: range of the length of the alternating city and open-land zones.
        city_fraction: probability that the drive starts in a city zone.
        draw_distance, haze_start: see the module docstring.
        backdrop_margin: distance of the backdrop cylinder beyond the farthest road point.
    """
    seed: int = 0
    length: float = 1500.0
    speed: float = 1.0
    camera_height: float = 1.65
    camera_offset: float = 1.6
    baseline: float = 0.54
    wobble_pitch: float = 0.4
    wobble_roll: float = 0.25
    curve_slopes: tuple[float, float, float] = (0.35, 0.22, 0.13)
    curve_wavelengths: tuple[float, float, float] = (300.0, 170.0, 110.0)
    lane_width: float = 3.2
    intersection_spacing: tuple[float, float] = (120.0, 260.0)
    building_gap: tuple[float, float] = (0.0, 6.0)
    moving_spacing: float = 45.0
    zone_length: tuple[float, float] = (150.0, 350.0)
    city_fraction: float = 0.5
    draw_distance: float = 160.0
    haze_start: float = 100.0
    backdrop_margin: float = 1500.0

    def __post_init__(self) -> None:
        if self.length <= 0 or self.speed <= 0:
            raise ValueError(f"WorldConfig: length and speed must be > 0, got {self.length}, "
                             f"{self.speed}")
        if not 0 < self.haze_start < self.draw_distance:
            raise ValueError("WorldConfig: need 0 < haze_start < draw_distance, got "
                             f"{self.haze_start}, {self.draw_distance}")


def kitti_intrinsics(size: tuple[int, int]) -> np.ndarray:
    """KITTI's ``K`` scaled to ``size = (W, H)`` (``scale_intrinsics`` semantics): ``(3, 3)``."""
    w, h = _check_size(size)
    sx, sy = w / KITTI_FULL_SIZE[0], h / KITTI_FULL_SIZE[1]
    return np.array([[KITTI_FX * sx, 0.0, KITTI_CX * sx],
                     [0.0, KITTI_FX * sy, KITTI_CY * sy],
                     [0.0, 0.0, 1.0]])


def _check_size(size: tuple[int, int]) -> tuple[int, int]:
    if len(size) != 2 or min(size) < 2 or any(int(s) != s for s in size):
        raise ValueError(f"size must be (W, H) with integers >= 2, got {size!r}")
    return int(size[0]), int(size[1])


def _yaw_matrix(yaw: float) -> np.ndarray:
    """Rotation about the (down-pointing) y axis; yaw > 0 turns the z axis towards +x."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rigid(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def _hash(seed: int, *cells: np.ndarray) -> np.ndarray:
    """Deterministic pseudo-random value in [0, 1) per integer cell (an integer hash)."""
    h = np.full(np.shape(cells[0]), (seed * 0x9E3779B1 + 0x7F4A7C15) & 0xFFFFFFFF, np.uint32)
    for c in cells:
        h = h ^ np.asarray(c, dtype=np.int64).astype(np.uint32)
        h = h * np.uint32(0x85EBCA6B)
        h = h ^ (h >> np.uint32(13))
        h = h * np.uint32(0xC2B2AE35)
        h = h ^ (h >> np.uint32(16))
    return h.astype(np.float32) * np.float32(1.0 / 4294967296.0)


def _waves(a: np.ndarray, b: np.ndarray, phase: float, scale: float) -> np.ndarray:
    """Smooth low-frequency pattern in [0, 1] of surface coordinates (a, b), period ~scale."""
    k = 2.0 * np.pi / scale
    first = (k * (0.8 * a + 0.6 * b) + phase).astype(np.float32)
    second = (1.37 * k * (-0.45 * a + 0.9 * b) + 2.1 * phase).astype(np.float32)
    return 0.5 + 0.25 * np.sin(first) + 0.25 * np.sin(second)


class _Road:
    """The tabulated centreline ``x = f(z)``: point, heading and arc length along it."""

    def __init__(self, cfg: WorldConfig, rng: np.random.Generator) -> None:
        self.amp = [s * L / (2 * np.pi) for s, L in zip(cfg.curve_slopes, cfg.curve_wavelengths)]
        self.k = [2 * np.pi / L for L in cfg.curve_wavelengths]
        self.phase = rng.uniform(0, 2 * np.pi, 3)
        self.z = np.arange(-300.0, cfg.length + 300.0, 0.25)
        self.x = self._f(self.z)
        slope = self._df(self.z)
        self.heading = np.arctan(slope)
        ds = np.sqrt(1 + slope ** 2)
        self.s = np.concatenate([[0.0], np.cumsum(0.5 * (ds[1:] + ds[:-1]) * 0.25)])
        self.s -= np.interp(0.0, self.z, self.s)

    def _f(self, z: np.ndarray) -> np.ndarray:
        """Centreline ``x = f(z)``, with ``f(0) = 0``."""
        z = np.asarray(z, dtype=np.float64)
        return sum(a * (np.sin(k * z + p) - np.sin(p))
                   for a, k, p in zip(self.amp, self.k, self.phase))

    def _df(self, z: np.ndarray) -> np.ndarray:
        """Slope ``f'(z)``."""
        return sum(a * k * np.cos(k * z + p) for a, k, p in zip(self.amp, self.k, self.phase))

    def frame_at(self, s: np.ndarray, off: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World ``(x, z)`` of road coordinates ``(s, off)`` and the road heading there."""
        z = np.interp(s, self.s, self.z)
        x, psi = self._f(z), np.interp(z, self.z, self.heading)
        return x + off * np.cos(psi), z - off * np.sin(psi), psi

    def coords(self, x: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Road coordinates ``(s, off)`` of world points: two Newton steps to the foot point."""
        zc = z
        for _ in range(2):
            xc = np.interp(zc, self.z, self.x)
            psi = np.interp(zc, self.z, self.heading)
            along = (x - xc) * np.sin(psi) + (z - zc) * np.cos(psi)
            zc = np.clip(zc + along * np.cos(psi), self.z[0], self.z[-1])
        xc = np.interp(zc, self.z, self.x)
        psi = np.interp(zc, self.z, self.heading)
        along = (x - xc) * np.sin(psi) + (z - zc) * np.cos(psi)
        off = (x - xc) * np.cos(psi) - (z - zc) * np.sin(psi)
        return np.interp(zc, self.z, self.s) + along, off


@dataclass
class _Prims:
    """Primitives (boxes and spheres) as parallel arrays; local frame: x across, z along."""
    kind: np.ndarray      # 0 box, 1 sphere
    centre: np.ndarray    # (N, 3) world
    yaw: np.ndarray       # (N,)
    half: np.ndarray      # (N, 3) half sizes (boxes) / radius in [:, 0] (spheres)
    mat: np.ndarray       # material
    colour: np.ndarray    # (N, 3) base colour
    param: np.ndarray     # (N, 2) material parameters (window grid of buildings, ...)
    gid: np.ndarray       # unique id of the primitive in the world (>= 2)
    obj: np.ndarray       # moving-object index k (0 = static)

    def take(self, idx: np.ndarray) -> "_Prims":
        return _Prims(*(getattr(self, f)[idx] for f in self.__dataclass_fields__))

    @staticmethod
    def concat(parts: list["_Prims"]) -> "_Prims":
        return _Prims(*(np.concatenate([getattr(p, f) for p in parts])
                        for f in _Prims.__dataclass_fields__))


class _Builder:
    """Collects primitives row by row; ``build`` turns them into :class:`_Prims` arrays."""

    def __init__(self) -> None:
        self.rows: list[tuple] = []

    def add(self, kind: int, centre, yaw: float, half, mat: int, colour, param=(0.0, 0.0),
            obj: int = 0, gid: int = -1) -> None:
        self.rows.append((kind, centre, yaw, half, mat, colour, param, gid, obj))

    def build(self, first_gid: int = 2) -> _Prims:
        """Arrays of the rows; rows added with ``gid = -1`` are numbered from ``first_gid``."""
        n = len(self.rows)
        cols = list(zip(*self.rows)) if n else [()] * 9
        gid = np.array(cols[7], np.int64).reshape(n)
        auto = gid < 0
        gid[auto] = first_gid + np.arange(int(auto.sum()))
        def col(i: int, dtype: type, *shape: int) -> np.ndarray:
            return np.array(cols[i], dtype).reshape(n, *shape)

        return _Prims(col(0, np.int64), col(1, float, 3), col(2, float), col(3, float, 3),
                      col(4, np.int64), col(5, float, 3), col(6, float, 2), gid, col(8, np.int64))


_CAR_COLOURS = np.array([[0.75, 0.75, 0.78], [0.15, 0.16, 0.2], [0.55, 0.1, 0.1],
                         [0.12, 0.25, 0.5], [0.85, 0.85, 0.8], [0.4, 0.42, 0.45],
                         [0.2, 0.35, 0.25], [0.6, 0.5, 0.3]])
_FACADES = np.array([[0.72, 0.66, 0.56], [0.62, 0.55, 0.5], [0.8, 0.78, 0.7], [0.55, 0.45, 0.38],
                     [0.68, 0.7, 0.72], [0.75, 0.6, 0.45], [0.5, 0.52, 0.5], [0.82, 0.72, 0.6]])


def _car_parts(b: _Builder, x: float, z: float, yaw: float, g: float, colour, obj: int = 0,
               length: float = 4.2, gid: int = -1) -> None:
    """A car whose ground centre is ``(x, g, z)``: body (0-0.95 m) and cabin (0.95-1.45 m);
    with ``gid >= 0`` the body gets ``gid`` and the cabin ``gid + 1``."""
    back = _yaw_matrix(yaw) @ np.array([0.0, 0.0, -0.15 * length])
    b.add(0, (x, g - 0.475, z), yaw, (0.9, 0.475, length / 2), _CAR_BODY, colour, obj=obj,
          gid=gid)
    b.add(0, (x + back[0], g - 1.2, z + back[2]), yaw, (0.78, 0.25, 0.28 * length), _CAR_CABIN,
          colour, obj=obj, gid=gid + 1 if gid >= 0 else -1)


def _crossing_is_clear(lane_cars: np.ndarray, cross_at: float, t_pass: float, v: float,
                       clearance: float = 3.6) -> bool:
    """Whether a car crossing the road at road coordinate ``cross_at`` with speed ``v`` (m per
    frame, reaching the centreline at frame ``t_pass``) meets none of the ``lane_cars``
    ``(K, 3) = (lane offset, speed, s at frame 0)`` while it is in their lane. ``clearance``:
    half a car length plus half a car width plus a margin, metres."""
    off, vl, s0 = lane_cars.T
    t_in = t_pass + off / v                        # frame at which it is in each lane
    dt = clearance / abs(v)
    a, b = s0 + vl * (t_in - dt), s0 + vl * (t_in + dt)
    meets = (np.minimum(a, b) - clearance <= cross_at) & (cross_at <= np.maximum(a, b) + clearance)
    return not bool(meets.any())


@dataclass
class _MovingCar:
    lane_off: float       # lateral offset of its lane (cross street cars: along the cross street)
    s0: float             # road coordinate at frame 0 (cross street cars: offset at frame 0)
    v: float              # metres per frame along its path (negative: towards -s)
    colour: np.ndarray
    k: int                # object index in obj_map
    gid: int              # gid of its body; its cabin has gid + 1
    cross_s: float | None = None   # set for a car on the cross street at road coordinate cross_s


class World:
    """The seeded world: road, static primitives, moving cars, backdrop and camera path."""

    def __init__(self, config: WorldConfig | None = None) -> None:
        self.config = cfg = config or WorldConfig()
        rng = np.random.default_rng(cfg.seed)
        self.road = _Road(cfg, rng)
        self.ground_y = cfg.camera_height
        self.texture_seed = int(rng.integers(0, 2 ** 31))
        self.texture_phase = rng.uniform(0, 2 * np.pi, 8)
        self.wobble_phase = rng.uniform(0, 2 * np.pi, 2)
        self.intersections = self._draw_intersections(rng)
        self.zones = self._draw_zones(rng)
        self.static = self._draw_static(rng)
        self.cars = self._draw_moving(rng, int(self.static.gid.max(initial=1)) + 1)
        self._static_radius = np.linalg.norm(self.static.half, axis=1)
        ends = np.stack(self.road.frame_at(np.array([0.0, cfg.length / 2, cfg.length]),
                                           np.zeros(3))[:2], axis=1)
        self.backdrop_centre = ends[1]
        self.backdrop_radius = float(np.linalg.norm(ends - ends[1], axis=1).max()
                                     + cfg.backdrop_margin)

    @property
    def n_frames(self) -> int:
        """Number of frames of the drive (frames ``0 .. n_frames - 1``)."""
        return int(self.config.length / self.config.speed)

    # ---- world generation -----------------------------------------------------------------
    def _draw_intersections(self, rng: np.random.Generator) -> np.ndarray:
        lo, hi = self.config.intersection_spacing
        s, out = rng.uniform(40.0, hi), []
        while s < self.config.length + 200:
            out.append(s)
            s += rng.uniform(lo, hi)
        return np.array(out)

    def _draw_zones(self, rng: np.random.Generator) -> tuple[np.ndarray, bool]:
        """Starts of the zones along the road (city and open land alternate) and whether the
        first zone is city."""
        lo, hi = self.config.zone_length
        starts, s = [-np.inf], rng.uniform(0.3, 1.0) * hi
        while s < self.config.length + 200:
            starts.append(s)
            s += rng.uniform(lo, hi)
        return np.array(starts), bool(rng.uniform() < self.config.city_fraction)

    def _in_city(self, s: float) -> bool:
        starts, first_city = self.zones
        zone = int(np.searchsorted(starts, s, side="right")) - 1
        return (zone % 2 == 0) == first_city

    def _near_intersection(self, s: float, margin: float) -> bool:
        return bool(np.any(np.abs(self.intersections - s) < margin))

    def _place(self, s: float, off: float) -> tuple[float, float, float]:
        x, z, psi = self.road.frame_at(np.array(s), np.array(off))
        return float(x), float(z), float(psi)

    def _draw_static(self, rng: np.random.Generator) -> _Prims:
        cfg, g, b = self.config, self.ground_y, _Builder()
        s_lo, s_hi = -150.0, cfg.length + 200.0
        for side in (-1.0, 1.0):
            s = s_lo + rng.uniform(0, 10)
            while s < s_hi:                                   # buildings
                length = rng.uniform(8.0, 22.0)
                mid = s + length / 2
                if self._near_intersection(mid, length / 2 + 6.0):
                    s += 4.0
                    continue
                city = self._in_city(mid)
                if not city and rng.uniform() < 0.6:               # open land: sparse houses
                    s += length + rng.uniform(10.0, 40.0)
                    continue
                if city:
                    depth, height = rng.uniform(8.0, 14.0), rng.choice([rng.uniform(6, 11),
                                                                       rng.uniform(10, 20)])
                    setback = rng.uniform(12.2, 14.5)
                else:
                    length, depth, height = min(length, 12.0), rng.uniform(7, 10), rng.uniform(4, 7)
                    setback = rng.uniform(16.0, 30.0)
                x, z, psi = self._place(mid, side * (setback + depth / 2))
                colour = _FACADES[rng.integers(len(_FACADES))] * rng.uniform(0.85, 1.1)
                b.add(0, (x, g - height / 2, z), psi, (depth / 2, height / 2, length / 2),
                      _BUILDING, np.clip(colour, 0, 1), (rng.uniform(2.8, 4.2),
                                                          rng.integers(0, 4)))
                s += length + rng.uniform(*cfg.building_gap) + (0.0 if city else 15.0)
            s = s_lo + rng.uniform(0, 20)
            while s < s_hi:                                   # trees
                if not self._near_intersection(s, 7.0):
                    x, z, psi = self._place(s, side * rng.uniform(10.6, 11.2))
                    trunk_h, r = rng.uniform(2.2, 3.2), rng.uniform(1.4, 2.4)
                    b.add(0, (x, g - trunk_h / 2, z), psi, (0.15, trunk_h / 2, 0.15), _TRUNK,
                          (0.36, 0.27, 0.18))
                    green = np.array([rng.uniform(0.18, 0.32), rng.uniform(0.33, 0.48),
                                      rng.uniform(0.1, 0.2)])
                    b.add(1, (x, g - trunk_h - 0.8 * r, z), 0.0, (r, r, r), _CROWN, green)
                s += rng.uniform(9.0, 30.0)
            s = s_lo + rng.uniform(0, 30)
            while s < s_hi:                                   # poles
                if not self._near_intersection(s, 6.0):
                    x, z, psi = self._place(s, side * 8.9)
                    h = rng.uniform(5.5, 8.0)
                    b.add(0, (x, g - h / 2, z), psi, (0.08, h / 2, 0.08), _POLE, (0.5, 0.52, 0.55))
                s += rng.uniform(22.0, 45.0)
            s = s_lo + rng.uniform(0, 10)
            while s < s_hi:                                   # parked cars
                busy = 0.4 if self._in_city(s) else 0.12
                if rng.uniform() < busy and not self._near_intersection(s, 8.0):
                    x, z, psi = self._place(s, side * 7.45)
                    yaw = psi + (np.pi if rng.uniform() < 0.5 else 0.0)
                    _car_parts(b, x, z, yaw, g, _CAR_COLOURS[rng.integers(len(_CAR_COLOURS))],
                               length=rng.uniform(3.8, 4.8))
                s += rng.uniform(5.6, 7.5)
        return b.build(first_gid=2)

    def _draw_moving(self, rng: np.random.Generator, first_gid: int) -> list[_MovingCar]:
        cfg, lw, cars = self.config, self.config.lane_width, []
        # (lane offset, speed in m/frame): the far same-direction lane is overtaken by the camera,
        # cars in the camera's lane start ahead and pull away, two oncoming lanes.
        lanes = [(1.5 * lw, 0.55 * cfg.speed), (0.5 * lw, 1.3 * cfg.speed),
                 (-0.5 * lw, -0.9 * cfg.speed), (-1.5 * lw, -0.7 * cfg.speed)]
        span = cfg.length + 400.0
        for off, v in lanes:
            s = -200.0 + rng.uniform(0, cfg.moving_spacing) if off < 0 or v < cfg.speed \
                else 20.0 + rng.uniform(0, 15)
            s_end = span if v > 0 else span + abs(v) * cfg.length / cfg.speed
            while s < s_end:
                cars.append(_MovingCar(off, s, v, _CAR_COLOURS[rng.integers(len(_CAR_COLOURS))],
                                       0, 0))
                s += rng.exponential(cfg.moving_spacing) + 10.0
        lane_cars = np.array([(c.lane_off, c.v, c.s0) for c in cars]).reshape(-1, 3)
        for s_i in self.intersections:        # crossing cars pass the road before the camera
            for direction in (-1.0, 1.0) if rng.uniform() < 0.5 else (rng.choice([-1.0, 1.0]),):
                v = direction * rng.uniform(0.5, 0.8)
                lane = 1.6 * (1 if direction > 0 else -1)
                t_pass = s_i / cfg.speed - rng.uniform(14.0, 40.0)
                for _ in range(12):           # find a gap in the traffic of all four lanes
                    if _crossing_is_clear(lane_cars, s_i + lane, t_pass, v):
                        cars.append(_MovingCar(lane, -v * t_pass, v,
                                               _CAR_COLOURS[rng.integers(len(_CAR_COLOURS))], 0,
                                               0, cross_s=float(s_i)))
                        break
                    t_pass -= rng.uniform(2.0, 6.0)
        for i, c in enumerate(cars):
            c.k, c.gid = i % 255 + 1, first_gid + 2 * i
        return cars

    # ---- poses ------------------------------------------------------------------------------
    def _check_frame(self, frame: int) -> None:
        if not 0 <= frame < self.n_frames:
            raise ValueError(f"frame must be in [0, {self.n_frames - 1}] for a world of length "
                             f"{self.config.length} m, got {frame}")

    def camera_pose(self, frame: int) -> np.ndarray:
        """Camera-to-world pose ``(4, 4)`` of the left camera at ``frame``."""
        self._check_frame(frame)
        cfg = self.config
        x, z, psi = self._place(frame * cfg.speed, cfg.camera_offset)
        phase = self.wobble_phase
        pitch = np.radians(cfg.wobble_pitch) * np.sin(2 * np.pi * frame / 37.0 + phase[0])
        roll = np.radians(cfg.wobble_roll) * np.sin(2 * np.pi * frame / 23.0 + phase[1])
        cp, sp, cr, sr = np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)
        Rx = np.array([[1.0, 0, 0], [0, cp, -sp], [0, sp, cp]])
        Rz = np.array([[cr, -sr, 0], [sr, cr, 0], [0, 0, 1.0]])
        return _rigid(_yaw_matrix(psi) @ Rx @ Rz, np.array([x, 0.0, z]))

    def trajectory(self, n: int, start: int = 0) -> np.ndarray:
        """Camera-to-world poses ``(n, 4, 4)`` of frames ``start .. start + n - 1``."""
        return np.stack([self.camera_pose(start + i) for i in range(n)])

    def car_pose(self, car: _MovingCar, frame: int) -> np.ndarray:
        """Object-to-world pose ``(4, 4)`` of a moving car (origin: centre of its ground print)."""
        if car.cross_s is None:
            x, z, psi = self._place(car.s0 + car.v * frame, car.lane_off)
            yaw = psi if car.v > 0 else psi + np.pi
        else:
            x0, z0, psi = self._place(car.cross_s + car.lane_off, 0.0)
            along = car.s0 + car.v * frame
            x, z = x0 + along * np.cos(psi), z0 - along * np.sin(psi)
            yaw = psi + (np.pi / 2 if car.v > 0 else -np.pi / 2)
        return _rigid(_yaw_matrix(yaw), np.array([x, self.ground_y, z]))

    def scene(self, frame: int) -> _Prims:
        """The primitives drawn at ``frame``: static ones and moving cars near the camera."""
        centre = self.camera_pose(frame)[[0, 2], 3]
        reach = self.config.draw_distance
        d = np.linalg.norm(self.static.centre[:, [0, 2]] - centre, axis=1)
        parts = [self.static.take(np.flatnonzero(d < reach + self._static_radius))]
        b, s_cam = _Builder(), frame * self.config.speed
        for car in self.cars:     # cheap pre-filter by road coordinate (the road never folds back)
            s_car = car.s0 + car.v * frame if car.cross_s is None else car.cross_s
            if abs(s_car - s_cam) > 2 * reach + 60.0:
                continue
            M = self.car_pose(car, frame)
            if np.hypot(*(M[[0, 2], 3] - centre)) < reach + 3.0:
                _car_parts(b, M[0, 3], M[2, 3], float(np.arctan2(M[0, 2], M[2, 2])),
                           self.ground_y, car.colour, obj=car.k, gid=car.gid)
        parts.append(b.build())
        return _Prims.concat(parts)


def make_world(seed: int = 0, **overrides) -> World:
    """Shorthand for ``World(WorldConfig(seed=seed, **overrides))``."""
    return World(WorldConfig(seed=seed, **overrides))


# ---- ray casting ------------------------------------------------------------------------------
@dataclass
class _Rays:
    """Rays from one camera centre: world directions (float32) and their pixel coordinates.

    Grid rays go through the ``H x W`` pixel centres (arrays of shape ``(H, W)``), so a pixel box
    is a pair of slices. Scattered rays are 1-D, sorted by ``v`` so that a band of rows is a
    slice.
    """
    dx: np.ndarray
    dy: np.ndarray
    dz: np.ndarray
    u: np.ndarray
    v: np.ndarray
    grid: bool
    iy: np.ndarray = field(init=False)
    d2: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        with np.errstate(divide="ignore"):
            self.iy = (1.0 / self.dy).astype(np.float32)
        self.d2 = self.dx * self.dx + self.dy * self.dy + self.dz * self.dz

    @staticmethod
    def from_camera(d_cam: np.ndarray, R: np.ndarray, u: np.ndarray, v: np.ndarray,
                    grid: bool) -> "_Rays":
        """``d_cam``: ``(..., 3)`` camera-frame directions with z = 1 (ray parameter = depth)."""
        d = (d_cam @ R.T).astype(np.float32)
        return _Rays(d[..., 0], d[..., 1], d[..., 2], u, v, grid)

    def select(self, u0: float, u1: float, v0: float, v1: float):
        """Index of the rays whose pixel lies in ``[u0, u1] x [v0, v1]`` (conservative)."""
        if self.grid:
            rows, cols = self.u.shape
            r0, r1 = max(int(np.floor(v0)), 0), min(int(np.ceil(v1)) + 1, rows)
            c0, c1 = max(int(np.floor(u0)), 0), min(int(np.ceil(u1)) + 1, cols)
            return (slice(r0, r1), slice(c0, c1)) if r0 < r1 and c0 < c1 else None
        i0, i1 = np.searchsorted(self.v, [v0, v1], side="left")[0], \
            np.searchsorted(self.v, v1, side="right")
        if i0 >= i1:
            return None
        band = self.u[i0:i1]
        idx = i0 + np.flatnonzero((band >= u0) & (band <= u1))
        return idx if idx.size else None


def _camera_directions(K: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``d = K^-1 [u, v, 1]``: ``(..., 3)`` camera-frame directions with z = 1."""
    return np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1)


def _screen_boxes(prims: _Prims, origin: np.ndarray, R: np.ndarray, K: np.ndarray
                  ) -> np.ndarray:
    """Pixel bounding boxes ``(N, 4) = u0, u1, v0, v1`` of the primitives seen from a camera
    (NaN where a primitive lies wholly behind the near plane); boxes are clipped at the near
    plane edge by edge, so a primitive beside the camera gets a tight box too."""
    n = len(prims.kind)
    half = prims.half.copy()
    sphere = prims.kind == 1
    half[sphere] = prims.half[sphere, :1]
    c, s = np.cos(prims.yaw), np.sin(prims.yaw)
    local = _CORNER_SIGNS[None] * half[:, None, :]                       # (N, 8, 3)
    world = np.empty_like(local)
    world[..., 0] = local[..., 0] * c[:, None] + local[..., 2] * s[:, None]
    world[..., 1] = local[..., 1]
    world[..., 2] = -local[..., 0] * s[:, None] + local[..., 2] * c[:, None]
    cam = (world + (prims.centre - origin)[:, None, :]) @ R              # (N, 8, 3)
    near = 0.1
    a, b = cam[:, _BOX_EDGES[:, 0]], cam[:, _BOX_EDGES[:, 1]]           # (N, 12, 3)
    with np.errstate(divide="ignore", invalid="ignore"):
        f = (near - a[..., 2]) / (b[..., 2] - a[..., 2])
    crossing = (f > 0) & (f < 1)
    clip = a + np.where(crossing, f, np.nan)[..., None] * (b - a)
    pts = np.concatenate([np.where((cam[..., 2] >= near)[..., None], cam, np.nan), clip], axis=1)
    z = np.maximum(pts[..., 2], near)
    u = K[0, 0] * pts[..., 0] / z + K[0, 2]
    v = K[1, 1] * pts[..., 1] / z + K[1, 2]
    out = np.full((n, 4), np.nan)
    seen = ~np.all(np.isnan(u), axis=1)
    uu, vv = u[seen], v[seen]
    out[seen] = np.stack([np.nanmin(uu, 1), np.nanmax(uu, 1), np.nanmin(vv, 1),
                          np.nanmax(vv, 1)], axis=1)
    return out


def _trace(world: World, prims: _Prims, origin: np.ndarray, R: np.ndarray, K: np.ndarray,
           size: tuple[int, int], rays: _Rays) -> tuple[np.ndarray, np.ndarray]:
    """First hit of every ray: ray parameter ``t`` (float32) and primitive index (int32;
    ``_GROUND`` and ``_BACKDROP`` for the ground and the backdrop)."""
    dx, dz = rays.dx.astype(np.float64), rays.dz.astype(np.float64)
    ox, oz = origin[0] - world.backdrop_centre[0], origin[2] - world.backdrop_centre[1]
    a = dx * dx + dz * dz
    b = ox * dx + oz * dz
    c = ox * ox + oz * oz - world.backdrop_radius ** 2
    t = ((-b + np.sqrt(b * b - a * c)) / a).astype(np.float32)
    idx = np.full(t.shape, _BACKDROP, np.int32)
    tg = (world.ground_y - origin[1]) * rays.iy
    ground = (rays.dy > 0) & (tg < t)
    t[ground], idx[ground] = tg[ground], _GROUND
    w, h = size
    boxes = _screen_boxes(prims, origin, R, K)
    visible = np.flatnonzero((boxes[:, 1] >= -1) & (boxes[:, 0] <= w) & (boxes[:, 3] >= -1)
                             & (boxes[:, 2] <= h))
    # Python floats are weak scalars for numpy: the per-ray arithmetic stays float32.
    rel, half = (-(prims.centre - origin)).tolist(), prims.half.tolist()
    cos, sin, kind = np.cos(prims.yaw).tolist(), np.sin(prims.yaw).tolist(), prims.kind.tolist()
    for i in visible.tolist():
        sel = rays.select(*boxes[i])
        if sel is None:
            continue
        ddx, ddy, ddz, tb = rays.dx[sel], rays.dy[sel], rays.dz[sel], t[sel]
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            if kind[i] == 0:
                cs, sn = cos[i], sin[i]
                vx, vy, vz = rel[i]
                hx, hy, hz = half[i]
                olx, olz = vx * cs - vz * sn, vx * sn + vz * cs
                dlx, dlz = ddx * cs - ddz * sn, ddx * sn + ddz * cs
                inv = 1.0 / dlx
                t1, t2 = (-hx - olx) * inv, (hx - olx) * inv
                tn, tf = np.minimum(t1, t2), np.maximum(t1, t2)
                iy = rays.iy[sel]
                t1, t2 = (-hy - vy) * iy, (hy - vy) * iy
                tn, tf = np.maximum(tn, np.minimum(t1, t2)), np.minimum(tf, np.maximum(t1, t2))
                inv = 1.0 / dlz
                t1, t2 = (-hz - olz) * inv, (hz - olz) * inv
                tn, tf = np.maximum(tn, np.minimum(t1, t2)), np.minimum(tf, np.maximum(t1, t2))
                hit = (tn <= tf) & (tn > _NEAR) & (tn < tb)
            else:
                ocx, ocy, ocz = rel[i]
                bb = ddx * ocx + ddy * ocy + ddz * ocz
                aa = rays.d2[sel]
                disc = bb * bb - aa * (ocx * ocx + ocy * ocy + ocz * ocz - half[i][0] ** 2)
                tn = (-bb - np.sqrt(np.maximum(disc, 0.0))) / aa
                hit = (disc > 0) & (tn > _NEAR) & (tn < tb)
        if hit.any():
            t[sel] = np.where(hit, tn, tb)
            idx[sel] = np.where(hit, np.int32(i), idx[sel])
    return t, idx


# ---- textures and shading ---------------------------------------------------------------------
_LIGHT = np.array([0.4, -0.8, 0.3]) / np.linalg.norm([0.4, -0.8, 0.3])   # in each object's frame


def _backdrop_colour(world: World, px: np.ndarray, py: np.ndarray, pz: np.ndarray) -> np.ndarray:
    """Hills and sky on the backdrop cylinder; ``(3, ...)`` float32."""
    ph, rb = world.texture_phase, world.backdrop_radius
    theta = np.arctan2(px - world.backdrop_centre[0], pz - world.backdrop_centre[1])
    height = world.ground_y - py
    ridge = rb * (0.04 + 0.02 * np.sin(3 * theta + ph[0]) + 0.012 * np.sin(7 * theta + ph[1])
                  + 0.006 * np.sin(17 * theta + ph[2]))
    band = np.floor(4 * _waves(theta * rb / 60.0, height / 25.0, ph[3], 9.0)) / 4
    rgb = [np.array(c, np.float32).reshape((3,) + (1,) * px.ndim)
           for c in ([0.42, 0.48, 0.46], [0.8, 0.85, 0.9], [0.5, 0.64, 0.88])]
    hills = rgb[0] * (0.9 + 0.12 * band)
    sky = np.where(height < 2.2 * ridge, rgb[1], rgb[2])
    return np.where(height < ridge, hills, sky)


def _ground_colour(world: World, x: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Road, markings, parking strip, curb, sidewalk tiles, cross streets and grass: ``(3, N)``."""
    cfg, seed, ph = world.config, world.texture_seed, world.texture_phase
    s, off = world.road.coords(x, z)
    a, lw = np.abs(off), cfg.lane_width
    road_edge, park_edge = 2 * lw, 2 * lw + 2.0
    curb_edge, walk_edge = park_edge + 0.25, park_edge + 3.25
    ints = world.intersections
    near = ints[np.clip(np.searchsorted(ints, s), 1, len(ints) - 1) - 1]
    nxt = ints[np.clip(np.searchsorted(ints, s), 0, len(ints) - 1)]
    cross = (np.minimum(np.abs(s - near), np.abs(s - nxt)) < 4.5) & (a >= road_edge)
    asphalt = 0.3 + 0.05 * np.floor(3 * _waves(s, off, ph[4], 23.0)) / 3 \
        + 0.03 * _hash(seed, np.floor(s / 6.0), np.floor(off / 3.2))
    tone = np.where(a < road_edge, asphalt, 0.0)
    mark = (a < 0.1) | ((np.abs(a - lw) < 0.07) & (np.mod(s, 9.0) < 3.5)) \
        | (np.abs(a - road_edge + 0.2) < 0.08)
    tone = np.where((a < road_edge) & mark, 0.8, tone)
    parking = (a >= road_edge) & (a < park_edge)
    slots = np.mod(s, 5.8) < 0.12
    tone = np.where(parking, np.where(slots, 0.68, 0.36 + 0.04 * _hash(seed + 1, np.floor(s / 5.8),
                                                                     np.sign(off))), tone)
    tone = np.where((a >= park_edge) & (a < curb_edge), 0.62, tone)
    walk = (a >= curb_edge) & (a < walk_edge)
    fs, fo = s / 1.5, off / 1.5
    tile = 0.5 + 0.05 * np.floor(3 * _hash(seed + 2, np.floor(fs), np.floor(fo)))
    tone = np.where(walk, tile, tone)
    grey = (a < walk_edge) | cross
    tone = np.where(cross, 0.31 + 0.04 * np.floor(3 * _waves(x, z, ph[5], 19.0)) / 3, tone)
    q = np.floor(2 * _waves(x, z, ph[6], 45.0)) / 2
    grass = (np.array([0.27, 0.38, 0.18], np.float32)[:, None] * (1 - q)
             + np.array([0.38, 0.42, 0.25], np.float32)[:, None] * q)
    earth = _hash(seed + 3, np.floor(x / 9.0), np.floor(z / 9.0)) < 0.12
    grass = np.where(earth, np.array([0.42, 0.36, 0.27], np.float32)[:, None], grass)
    warm = np.where(walk, np.float32(0.97), np.float32(1.0))
    paved = np.stack([tone, tone * warm, tone * warm * warm + 0.01]).astype(np.float32)
    return np.where(grey, paved, grass)


def _box_texture(mat: int, la: np.ndarray, lb: np.ndarray, face: np.ndarray, sign: np.ndarray,
                 lx: np.ndarray, lz: np.ndarray, half: np.ndarray, colour: np.ndarray,
                 param: np.ndarray, gid: np.ndarray, seed: int) -> np.ndarray:
    """Colour ``(3, N)`` of box faces of one material; ``la, lb`` face coordinates (metres,
    ``lb`` = height above the box bottom on side faces), ``face`` 0/1/2 = x/y/z face."""
    col = colour.T.astype(np.float32)
    side = face != 1
    if mat == _BUILDING:
        wc, style = param[:, 0], param[:, 1]
        top = 2 * half[:, 1]
        fa, fl = la / wc, (lb - 3.4) / 3.0
        cell_a, cell_f = np.floor(fa), np.floor(fl)
        fa, ff = fa - cell_a, fl - cell_f
        out = col * (0.96 + 0.06 * _hash(seed + 4, cell_f, gid))
        window = (fa > 0.22) & (fa < 0.78) & (ff > 0.25) & (ff < 0.8) & (lb > 3.4) \
            & (lb < top - 1.0)
        glass = 0.14 + 0.16 * _hash(seed + 5, np.floor(cell_a / 3), np.floor(cell_f / 2), gid)
        glass_rgb = np.stack([glass * 0.85, glass * 0.92, glass * 1.05])
        cornice = (style >= 2) & (ff < 0.07) & (lb > 3.4)
        pillar = (style == 1) & (fa < 0.06)
        shop_a = la / (2 * wc) - np.floor(la / (2 * wc))
        shop = (lb < 3.4) & (lb > 0.4) & (lb < 2.8) & (shop_a > 0.1) & (shop_a < 0.85)
        out = np.where(cornice | pillar, col * 0.72, out)
        out = np.where(lb < 3.4, col * 0.8, out)
        out = np.where(window | shop, glass_rgb, out)
        out = np.where(lb > top - 0.4, col * 0.6, out)
        return np.where(side, out, np.float32(0.33))
    if mat == _CAR_BODY:
        out = np.where(lb < 0.32, np.float32(0.07), col)
        lamp = (face == 2) & (np.abs(lx) > 0.5 * half[:, 0]) & (np.abs(lx) < 0.85 * half[:, 0]) \
            & (lb > 0.55) & (lb < 0.72)
        front = np.where(sign > 0, np.array([0.95, 0.92, 0.75], np.float32)[:, None],
                         np.array([0.7, 0.1, 0.1], np.float32)[:, None])
        door = (face == 0) & (np.abs(np.abs(lz) - 0.3) < 0.03)
        out = np.where(lamp, front, np.where(door, col * 0.6, out))
        return out
    if mat == _CAR_CABIN:
        pillar = ((face == 0) & ((np.abs(lz) > 0.85 * half[:, 2]) | (np.abs(lz) < 0.06))) \
            | ((face == 2) & (np.abs(lx) > 0.85 * half[:, 0]))
        glass = np.array([0.1, 0.12, 0.15], np.float32)[:, None]
        return np.where(side & ~pillar, glass, col)
    if mat == _TRUNK:
        return col * (0.8 + 0.25 * _hash(seed + 6, np.floor((lx + lz) * 8.0), gid))
    return col * np.where(lb > 2 * half[:, 1] - 0.6, np.float32(0.7), np.float32(1.0))  # pole


def _shade(world: World, prims: _Prims, origin: np.ndarray, rays: _Rays, t: np.ndarray,
           idx: np.ndarray) -> np.ndarray:
    """Colour ``(3,) + t.shape`` float32 of the first hits, with distance haze."""
    cfg, seed = world.config, world.texture_seed
    t, idx = t.ravel(), idx.ravel()
    dx, dy, dz = rays.dx.ravel(), rays.dy.ravel(), rays.dz.ravel()
    out = np.zeros((3, t.size), np.float32)
    dist = t * np.sqrt(dx * dx + dz * dz)
    haze = np.clip((dist - cfg.haze_start) / (cfg.draw_distance - cfg.haze_start), 0, 1)
    haze[idx == _BACKDROP] = 1.0
    hazy = np.flatnonzero(haze > 0)
    th = t[hazy].astype(np.float64)
    back = _backdrop_colour(world, origin[0] + th * dx[hazy], origin[1] + th * dy[hazy],
                            origin[2] + th * dz[hazy])
    g = np.flatnonzero(idx == _GROUND)
    tg = t[g].astype(np.float64)
    out[:, g] = _ground_colour(world, origin[0] + tg * dx[g], origin[2] + tg * dz[g])
    m = np.flatnonzero(idx >= 0)
    k = idx[m]
    rel = (prims.centre - origin)[k].astype(np.float32)
    tm = t[m]
    vx, vy, vz = tm * dx[m] - rel[:, 0], tm * dy[m] - rel[:, 1], tm * dz[m] - rel[:, 2]
    cs, sn = np.cos(prims.yaw[k]).astype(np.float32), np.sin(prims.yaw[k]).astype(np.float32)
    lx, ly, lz = vx * cs - vz * sn, vy, vx * sn + vz * cs
    half = prims.half[k].astype(np.float32)
    rx, ry, rz = np.abs(lx) / half[:, 0], np.abs(ly) / half[:, 1], np.abs(lz) / half[:, 2]
    face = np.where((rx >= ry) & (rx >= rz), 0, np.where(ry >= rz, 1, 2))
    sign = np.sign(np.where(face == 0, lx, np.where(face == 1, ly, lz)))
    light = _LIGHT.astype(np.float32)
    lambert = np.where(face == 0, light[0], np.where(face == 1, light[1], light[2])) * sign
    sphere = prims.kind[k] == 1
    lambert[sphere] = 0.6
    shade = 0.55 + 0.45 * np.maximum(0.0, lambert)
    la = np.where(face == 0, lz, lx)
    lb = np.where(face == 1, lz, half[:, 1] - ly)
    colour = np.empty((3, k.size), np.float32)
    mats = prims.mat[k]
    for mat in np.unique(mats):
        sel = np.flatnonzero(mats == mat)
        ks = k[sel]
        if mat == _CROWN:
            cell = [np.floor(c[sel] / 0.9) for c in (lx, ly, lz)]
            tone = 0.85 + 0.2 * np.floor(2 * _hash(seed + 7, *cell, prims.gid[ks]))
            colour[:, sel] = prims.colour[ks].T.astype(np.float32) * tone
        else:
            colour[:, sel] = _box_texture(int(mat), la[sel], lb[sel], face[sel], sign[sel],
                                          lx[sel], lz[sel], half[sel], prims.colour[ks],
                                          prims.param[ks], prims.gid[ks], seed)
    out[:, m] = colour * shade
    hz = haze[hazy]
    out[:, hazy] = out[:, hazy] * (1 - hz) + back * hz
    np.clip(out, 0.0, 1.0, out=out)
    return out.reshape((3,) + rays.dx.shape)


# ---- views and samples ------------------------------------------------------------------------
@dataclass
class _View:
    image: np.ndarray     # (H, W, 3) float32 in [0, 1]
    depth: np.ndarray     # (H, W) float32 metres, at pixel centres
    gid: np.ndarray       # (H, W) int64 primitive id (0 backdrop, 1 ground)
    obj: np.ndarray       # (H, W) uint8 moving-object index


def _gid_of(prims: _Prims, idx: np.ndarray) -> np.ndarray:
    return np.where(idx >= 0, prims.gid[np.maximum(idx, 0)],
                    np.where(idx == _GROUND, _GID_GROUND, _GID_BACKDROP))


def _render_view(world: World, prims: _Prims, pose: np.ndarray, K: np.ndarray,
                 size: tuple[int, int]) -> _View:
    """One camera image with adaptive anti-aliasing and its ground truth at pixel centres.

    The centre ray of every pixel gives the ground truth and the colour of flat regions; a pixel
    whose primitive differs from a 4-neighbour's or whose colour differs from one by more than
    ``_AA_THRESHOLD`` is re-rendered as the mean of a 2 x 2 grid of sub-samples (a box filter
    over the pixel), which costs about a quarter of the rays of full supersampling.
    """
    w, h = size
    R, origin = pose[:3, :3], pose[:3, 3]
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    rays = _Rays.from_camera(_camera_directions(K, u, v), R, u, v, grid=True)
    t, idx = _trace(world, prims, origin, R, K, size, rays)
    colour = _shade(world, prims, origin, rays, t, idx)
    edge = np.zeros((h, w), bool)
    for a, b in (((slice(None), slice(1, None)), (slice(None), slice(None, -1))),
                 ((slice(1, None), slice(None)), (slice(None, -1), slice(None)))):
        step = (idx[a] != idx[b]) | (np.abs(colour[(slice(None),) + a]
                                            - colour[(slice(None),) + b]).max(0) > _AA_THRESHOLD)
        edge[a] |= step
        edge[b] |= step
    ys, xs = np.nonzero(edge)
    if ys.size:
        su = (xs[:, None] + _AA_OFFSETS[:, 0]).ravel()
        sv = (ys[:, None] + _AA_OFFSETS[:, 1]).ravel()
        order = np.argsort(sv, kind="stable")
        sub = _Rays.from_camera(_camera_directions(K, su[order], sv[order]), R, su[order],
                                sv[order], grid=False)
        st, sidx = _trace(world, prims, origin, R, K, size, sub)
        scol = np.empty((3, su.size), np.float32)
        scol[:, order] = _shade(world, prims, origin, sub, st, sidx)
        colour[:, ys, xs] = scol.reshape(3, -1, len(_AA_OFFSETS)).mean(-1)
    obj = np.where(idx >= 0, prims.obj[np.maximum(idx, 0)], 0).astype(np.uint8)
    return _View(np.ascontiguousarray(colour.transpose(1, 2, 0)), t, _gid_of(prims, idx), obj)


def _visible(world: World, prims: _Prims, pose: np.ndarray, K: np.ndarray, size: tuple[int, int],
             points: np.ndarray, gid: np.ndarray) -> np.ndarray:
    """Whether camera-frame ``points`` ``(N, 3)`` (z > 0, inside the image) are seen by the camera
    at ``pose``: a ray towards each must first hit primitive ``gid`` no nearer than 0.1 %."""
    z = points[:, 2]
    u = K[0, 0] * points[:, 0] / z + K[0, 2]
    v = K[1, 1] * points[:, 1] / z + K[1, 2]
    order = np.argsort(v, kind="stable")
    d_cam = points[order] / z[order, None]  # z = 1: the ray parameter of the point is its depth
    rays = _Rays.from_camera(d_cam, pose[:3, :3], u[order], v[order], grid=False)
    t, idx = _trace(world, prims, pose[:3, 3], pose[:3, :3], K, size, rays)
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
    return pose @ _rigid(np.eye(3), np.array([baseline, 0.0, 0.0]))


def render_stereo(world: World, frame: int, size: tuple[int, int] = (416, 128)
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Left and right images ``(H, W, 3)`` float32 in [0, 1] of one frame."""
    size = _check_size(size)
    K, pose, prims = kitti_intrinsics(size), world.camera_pose(frame), world.scene(frame)
    left = _render_view(world, prims, pose, K, size).image
    right = _render_view(world, prims, _right_pose(pose, world.config.baseline), K, size).image
    return left, right


def render_sample(world: World, frame: int, size: tuple[int, int] = (416, 128)) -> Sample:
    """Render frames ``frame`` and ``frame + 1`` of the left and right cameras with all ground
    truth (see the module docstring for the definitions of the validity masks)."""
    size = _check_size(size)
    world._check_frame(frame + 1)
    w, h = size
    K, b = kitti_intrinsics(size), world.config.baseline
    pose1, pose2 = world.camera_pose(frame), world.camera_pose(frame + 1)
    scene1, scene2 = world.scene(frame), world.scene(frame + 1)
    l1 = _render_view(world, scene1, pose1, K, size)
    r1 = _render_view(world, scene1, _right_pose(pose1, b), K, size)
    l2 = _render_view(world, scene2, pose2, K, size)
    r2 = _render_view(world, scene2, _right_pose(pose2, b), K, size)
    T12 = np.linalg.inv(pose2) @ pose1
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    x1 = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1) \
        * l1.depth[..., None].astype(np.float64)
    x2 = x1 @ T12[:3, :3].T + T12[:3, 3]
    first = world.cars[0].gid if world.cars else int(l1.gid.max()) + 1
    car_of = np.where(l1.gid >= first, (l1.gid - first) // 2, -1)     # moving car of a pixel
    for i in np.unique(car_of[car_of >= 0]):
        car = world.cars[i]
        M = np.linalg.inv(pose2) @ world.car_pose(car, frame + 1) \
            @ np.linalg.inv(world.car_pose(car, frame)) @ pose1
        on = car_of == i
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
