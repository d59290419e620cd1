"""The ray caster: first hits of camera rays, and shadow rays towards the sun.

Rays leave one camera centre; a primitive is tested only against the rays whose pixels lie in
its screen bounding box (boxes: slab test in the box frame; spheres: the quadratic), so a frame
costs about one test per pixel and primitive it covers. The ground plane and the backdrop
cylinder are hit analytically. Shadow rays start at the first hits and run towards the sun; a
primitive is tested only against the hits inside its bounding rectangle seen from the sun
(found strip by strip). What depends only on a frame's primitives and a camera pose (corners,
screen boxes, float32 frames, sun-plane bounds) is computed once per primitive set
(:func:`_memo`) and shared by a view's blocks, its anti-aliasing rays and the visibility rays
of the ground truth.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .layout import BOX, SPHERE, Prims

if TYPE_CHECKING:
    from .world import World

__all__ = ["Rays", "camera_directions", "scatter_order", "trace", "shadowed", "GROUND", "BACKDROP"]

NEAR = 0.05                    # metres: a hit must be this far along the ray
BACKDROP, GROUND = -2, -1      # primitive index of the backdrop and the ground in hit buffers
_SHADOW_EPS = 0.02             # metres: a shadow ray starts this far from its surface
_BOX_EDGES = np.array([(0, 1), (2, 3), (4, 5), (6, 7), (0, 2), (1, 3), (4, 6), (5, 7),
                       (0, 4), (1, 5), (2, 6), (3, 7)])
_CORNER_SIGNS = np.array([[(i >> 2) & 1, (i >> 1) & 1, i & 1] for i in range(8)]) * 2.0 - 1.0


@dataclass
class Rays:
    """Rays from one camera centre: world directions (float32) and their pixel coordinates.

    Grid rays go through the ``H x W`` pixel centres (arrays of shape ``(H, W)``), so a pixel box
    is a pair of slices. Scattered rays are 1-D, in the order of their pixel cells
    (:func:`scatter_order`), with ``cells[k]`` the index of the first ray of cell ``k`` (rows of
    ``W + 2`` cells, ``size = (W, H)``): a box's rays of one row are one contiguous range. The
    ray parameter ``t`` of a hit is its depth (directions have camera z = 1). Rays made by
    :meth:`rows` and :meth:`take` share their parent's ``iy`` and ``d2`` and find their cells
    when first traced (:func:`_cells_of`).
    """
    dx: np.ndarray
    dy: np.ndarray
    dz: np.ndarray
    u: np.ndarray
    v: np.ndarray
    grid: bool
    size: tuple[int, int] = (0, 0)
    iy: np.ndarray = field(init=False)
    d2: np.ndarray = field(init=False)
    cells: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        with np.errstate(divide="ignore"):
            self.iy = (1.0 / self.dy).astype(np.float32)
        self.d2 = self.dx * self.dx + self.dy * self.dy + self.dz * self.dz
        if not self.grid:
            w, h = self.size
            key = _cell_key(self.u, self.v, self.size)
            if key.size and np.any(key[1:] < key[:-1]):
                raise ValueError("scattered rays must come in scatter_order")
            self.cells = np.searchsorted(key, np.arange((h + 2) * (w + 2) + 1))

    @staticmethod
    def from_camera(d_cam: np.ndarray, R: np.ndarray, u: np.ndarray, v: np.ndarray,
                    grid: bool, size: tuple[int, int] = (0, 0)) -> "Rays":
        """``d_cam``: ``(..., 3)`` camera-frame directions with z = 1 (ray parameter = depth);
        scattered rays (``grid=False``) in :func:`scatter_order`, with the image ``size``."""
        d = (d_cam @ R.T).astype(np.float32)
        dx, dy, dz = (np.ascontiguousarray(d[..., i]) for i in range(3))   # fast to stream
        return Rays(dx, dy, dz, u, v, grid, size)

    def _part(self, sel, grid: bool) -> "Rays":
        """The rays ``sel`` (a block of rows or increasing indices), with the parent's derived
        arrays: the same values as a new :class:`Rays` of them, without recomputing."""
        out = object.__new__(Rays)
        out.dx, out.dy, out.dz, out.u, out.v, out.iy, out.d2 = (
            x[sel] for x in (self.dx, self.dy, self.dz, self.u, self.v, self.iy, self.d2))
        out.grid, out.size = grid, self.size
        return out

    def rows(self, rows: slice) -> "Rays":
        """The grid rays of a block of rows."""
        return self._part(rows, True)

    def take(self, idx: np.ndarray) -> "Rays":
        """The scattered rays ``idx`` (increasing), still in scatter order."""
        return self._part(idx, False)

    def select(self, u0: float, u1: float, v0: float, v1: float):
        """Grid rays whose pixel lies in ``[u0, u1] x [v0, v1]`` (conservative): a pair of
        slices, or None (scattered rays are selected in batches, :func:`_scattered_pairs`)."""
        rows, cols = self.u.shape
        r0, r1 = max(int(np.floor(v0)), 0), min(int(np.ceil(v1)) + 1, rows)
        c0, c1 = max(int(np.floor(u0)), 0), min(int(np.ceil(u1)) + 1, cols)
        return (slice(r0, r1), slice(c0, c1)) if r0 < r1 and c0 < c1 else None


def _cells_of(rays: Rays) -> np.ndarray:
    """``rays.cells`` of scattered rays, found on first use for rays made by :meth:`Rays.take`."""
    if "cells" not in rays.__dict__:
        w, h = rays.size
        rays.cells = np.searchsorted(_cell_key(rays.u, rays.v, rays.size),
                                     np.arange((h + 2) * (w + 2) + 1))
    return rays.cells


def _memo(prims: Prims, key: tuple, make):
    """``make()``, computed once per primitive set and ``key``: a frame's primitives do not
    change while it is rendered, so its views, their anti-aliasing rays and the visibility rays
    of its ground truth share their corners, screen boxes and float32 frames."""
    cache = prims.__dict__.setdefault("_raycast_memo", {})
    if key not in cache:
        cache[key] = make()
    return cache[key]


def _cell_key(u: np.ndarray, v: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Pixel cell of scattered rays: rows and columns shifted by one (sub-pixel offsets reach
    -1/2), ``row * (W + 2) + column``."""
    w, h = size
    col = np.clip(np.floor(u).astype(np.int64) + 1, 0, w + 1)
    row = np.clip(np.floor(v).astype(np.int64) + 1, 0, h + 1)
    return row * (w + 2) + col


def scatter_order(u: np.ndarray, v: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """The order in which scattered rays at pixel coordinates ``(u, v)`` enter :class:`Rays`."""
    return np.argsort(_cell_key(u, v, size), kind="stable")


def _scattered_pairs(rays: Rays, boxes: np.ndarray, ids: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Every ``(ray, primitive)`` pair of scattered rays inside the boxes of ``ids``: the cell
    ranges of each box row, then the exact bounds."""
    w, h = rays.size
    cols = w + 2
    b = boxes[ids]
    r0 = np.clip(np.floor(b[:, 2]).astype(np.int64) + 1, 0, h + 1)
    r1 = np.clip(np.floor(b[:, 3]).astype(np.int64) + 1, 0, h + 1)
    c0 = np.clip(np.floor(b[:, 0]).astype(np.int64) + 1, 0, w + 1)
    c1 = np.clip(np.floor(b[:, 1]).astype(np.int64) + 1, 0, w + 1)
    nrow = np.maximum(r1 - r0 + 1, 0)
    seg = np.repeat(np.arange(len(ids)), nrow)                     # (box, row) segments
    row = r0[seg] + np.arange(seg.size) - np.repeat(np.cumsum(nrow) - nrow, nrow)
    cells = _cells_of(rays)
    start = cells[row * cols + c0[seg]]
    count = cells[row * cols + c1[seg] + 1] - start
    rep = np.repeat(seg, count)
    ray = np.repeat(start, count) + np.arange(int(count.sum())) \
        - np.repeat(np.cumsum(count) - count, count)
    u, v = rays.u[ray], rays.v[ray]
    keep = (u >= b[rep, 0]) & (u <= b[rep, 1]) & (v >= b[rep, 2]) & (v <= b[rep, 3])
    return ray[keep], ids[rep[keep]]


def camera_directions(K: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``d = K^-1 [u, v, 1]``: ``(..., 3)`` camera-frame directions with z = 1."""
    return np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1)


def _corners(prims: Prims) -> np.ndarray:
    """World corners ``(N, 8, 3)`` of the primitives' boxes (a sphere's bounding cube), computed
    once per primitive set."""
    return _memo(prims, ("corners",), lambda: _box_corners(prims))


def _box_corners(prims: Prims) -> np.ndarray:
    half = prims.half.copy()
    sphere = prims.kind == SPHERE
    half[sphere] = prims.half[sphere, :1]
    c, s = np.cos(prims.yaw), np.sin(prims.yaw)
    local = _CORNER_SIGNS[None] * half[:, None, :]
    out = np.empty_like(local)
    out[..., 0] = local[..., 0] * c[:, None] + local[..., 2] * s[:, None]
    out[..., 1] = local[..., 1]
    out[..., 2] = -local[..., 0] * s[:, None] + local[..., 2] * c[:, None]
    return out + prims.centre[:, None, :]


def _screen_boxes(points: np.ndarray, edges: np.ndarray, origin: np.ndarray, R: np.ndarray,
                  K: np.ndarray) -> np.ndarray:
    """Pixel bounding boxes ``(N, 4) = u0, u1, v0, v1`` of convex point sets ``(N, M, 3)``
    (world) whose hull has ``edges``; NaN where a set lies wholly behind the near plane. Edges
    are clipped at the near plane, so a set beside the camera gets a tight box too."""
    cam = (points - origin) @ R                                          # (N, M, 3)
    near = 0.1
    a, b = cam[:, edges[:, 0]], cam[:, edges[:, 1]]
    with np.errstate(divide="ignore", invalid="ignore"):
        f = (near - a[..., 2]) / (b[..., 2] - a[..., 2])
    clip = a + np.where((f > 0) & (f < 1), f, np.nan)[..., None] * (b - a)
    pts = np.concatenate([np.where((cam[..., 2] >= near)[..., None], cam, np.nan), clip], axis=1)
    z = np.maximum(pts[..., 2], near)
    u = K[0, 0] * pts[..., 0] / z + K[0, 2]
    v = K[1, 1] * pts[..., 1] / z + K[1, 2]
    out = np.full((len(points), 4), np.nan)
    seen = ~np.all(np.isnan(u), axis=1)
    uu, vv = u[seen], v[seen]
    out[seen] = np.stack([np.nanmin(uu, 1), np.nanmax(uu, 1), np.nanmin(vv, 1),
                          np.nanmax(vv, 1)], axis=1)
    return out


def _in_view(boxes: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    w, h = size
    return np.flatnonzero((boxes[:, 1] >= -1) & (boxes[:, 0] <= w) & (boxes[:, 3] >= -1)
                          & (boxes[:, 2] <= h))


_MAX_PAIRS = 200_000   # (ray, primitive) pairs tested at once: bounds the memory of a batch
_BIG = 500            # a primitive with more rays than this is tested on its own


def _grid_counts(rays: Rays, boxes: np.ndarray, ids: np.ndarray):
    """Grid rays per screen box of primitives ``ids``, and where they start:
    ``(n, first, box width, row length)``."""
    b = boxes[ids]
    rows, cols = rays.u.shape
    r0 = np.clip(np.floor(b[:, 2]), 0, rows).astype(np.int64)
    r1 = np.clip(np.ceil(b[:, 3]) + 1, 0, rows).astype(np.int64)
    c0 = np.clip(np.floor(b[:, 0]), 0, cols).astype(np.int64)
    c1 = np.clip(np.ceil(b[:, 1]) + 1, 0, cols).astype(np.int64)
    bw = np.maximum(c1 - c0, 0)
    return np.maximum(r1 - r0, 0) * bw, r0 * cols + c0, bw, cols


def _split(rays: Rays, boxes: np.ndarray, ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``ids`` split into primitives with many rays (tested one by one) and with few (tested
    together in batches of pairs, which saves the per-primitive overhead)."""
    if not rays.grid:                        # scattered rays: always in batches
        return ids[:0], ids
    n = _grid_counts(rays, boxes, ids)[0]
    return ids[n > _BIG], ids[(n > 0) & (n <= _BIG)]


def _pairs(rays: Rays, boxes: np.ndarray, ids: np.ndarray):
    """Batches of ``(ray, primitive)`` pairs: ``(ray, prim)`` int64 arrays of flat ray indices
    and primitive indices, every ray whose pixel lies in the screen box of primitive ``ids``
    (the same rays as :meth:`Rays.select`), at most about ``_MAX_PAIRS`` a batch."""
    if not rays.grid:
        for start in range(0, len(ids), 64):
            ray, prim = _scattered_pairs(rays, boxes, ids[start:start + 64])
            if ray.size:
                yield ray, prim
        return
    n, first, bw, cols = _grid_counts(rays, boxes, ids)
    end = np.cumsum(n)
    start = 0
    while start < len(ids):
        stop = int(np.searchsorted(end, (end[start - 1] if start else 0) + _MAX_PAIRS,
                                   side="right"))
        stop = max(stop, start + 1)
        cnt = n[start:stop]
        total = int(cnt.sum())
        if total:
            rep = np.repeat(np.arange(start, stop), cnt)
            off = np.arange(total) - np.repeat(np.cumsum(cnt) - cnt, cnt)
            yield first[rep] + off // bw[rep] * cols + off % bw[rep], ids[rep]
        start = stop


def _prim_frames(prims: Prims, origin: np.ndarray, prim: np.ndarray):
    """Per pair: cos, sin of the yaw, the origin relative to the centre, the half sizes
    (float32), for the primitives ``prim`` (the per-primitive arrays once per origin)."""
    f32 = np.float32
    cs, sn, rel, half = _memo(prims, ("frames", origin.tobytes()), lambda: (
        np.cos(prims.yaw).astype(f32), np.sin(prims.yaw).astype(f32),
        (origin - prims.centre).astype(f32), prims.half.astype(f32)))
    return cs[prim], sn[prim], np.take(rel, prim, axis=0), np.take(half, prim, axis=0)


def _slabs(ox, oy, oz, dx, dy, dz, cs, sn, half, iy=None):
    """Entry and exit parameters ``(tn, tf)`` of rays ``o + t d`` (world axes, relative to the
    box centre) through yaw-oriented boxes (``cos, sin`` of the yaw, ``half`` sizes)."""
    hx, hy, hz = (half[:, 0], half[:, 1], half[:, 2]) if isinstance(half, np.ndarray) else half
    olx, olz = ox * cs - oz * sn, ox * sn + oz * cs
    dlx, dlz = dx * cs - dz * sn, dx * sn + dz * cs
    inv = 1.0 / dlx
    t1, t2 = (-hx - olx) * inv, (hx - olx) * inv
    tn, tf = np.minimum(t1, t2), np.maximum(t1, t2)
    inv = 1.0 / dy if iy is None else iy
    t1, t2 = (-hy - oy) * inv, (hy - oy) * inv
    tn, tf = np.maximum(tn, np.minimum(t1, t2)), np.minimum(tf, np.maximum(t1, t2))
    inv = 1.0 / dlz
    t1, t2 = (-hz - olz) * inv, (hz - olz) * inv
    return np.maximum(tn, np.minimum(t1, t2)), np.minimum(tf, np.maximum(t1, t2))


def trace(world: "World", prims: Prims, origin: np.ndarray, R: np.ndarray, K: np.ndarray,
          size: tuple[int, int], rays: Rays) -> tuple[np.ndarray, np.ndarray]:
    """First hit of every ray: ray parameter ``t`` (float32, the depth) and primitive index
    (int32; :data:`GROUND` and :data:`BACKDROP` for the ground and the backdrop)."""
    dx, dz = rays.dx.astype(np.float64), rays.dz.astype(np.float64)
    ox, oz = origin[0] - world.backdrop_centre[0], origin[2] - world.backdrop_centre[1]
    a = dx * dx + dz * dz
    b = ox * dx + oz * dz
    c = ox * ox + oz * oz - world.backdrop_radius ** 2
    t = ((-b + np.sqrt(b * b - a * c)) / a).astype(np.float32)
    idx = np.full(t.shape, BACKDROP, np.int32)
    tg = (world.ground_y - origin[1]) * rays.iy
    ground = (rays.dy > 0) & (tg < t)
    t[ground], idx[ground] = tg[ground], GROUND
    boxes = _memo(prims, ("boxes", origin.tobytes(), R.tobytes(), K.tobytes()),
                  lambda: _screen_boxes(_corners(prims), _BOX_EDGES, origin, R, K))
    big, small = _split(rays, boxes, _in_view(boxes, size))
    # Python floats are weak scalars for numpy: the per-ray arithmetic stays float32.
    # Per big primitive (the j-th of ``big``): position, half sizes, yaw and kind as floats.
    rel, half = (-(prims.centre[big] - origin)).tolist(), prims.half[big].tolist()
    cos, sin = np.cos(prims.yaw[big]).tolist(), np.sin(prims.yaw[big]).tolist()
    kind = prims.kind[big].tolist()
    for j, i in enumerate(big.tolist()):
        sel = rays.select(*boxes[i])
        if sel is None:
            continue
        ddx, ddy, ddz, tb = rays.dx[sel], rays.dy[sel], rays.dz[sel], t[sel]
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            if kind[j] == BOX:
                tn, tf = _slabs(*rel[j], ddx, ddy, ddz, cos[j], sin[j], half[j], rays.iy[sel])
                hit = (tn <= tf) & (tn > NEAR) & (tn < tb)
            else:
                ocx, ocy, ocz = rel[j]
                bb = ddx * ocx + ddy * ocy + ddz * ocz
                aa = rays.d2[sel]
                disc = bb * bb - aa * (ocx * ocx + ocy * ocy + ocz * ocz - half[j][0] ** 2)
                tn = (-bb - np.sqrt(np.maximum(disc, 0.0))) / aa
                hit = (disc > 0) & (tn > NEAR) & (tn < tb)
        t[sel] = np.where(hit, tn, tb)
        idx[sel] = np.where(hit, np.int32(i), idx[sel])
    tf_, if_ = t.ravel(), idx.ravel()                        # views: written in place
    fdx, fdy, fdz, fiy, fd2 = (x.ravel() for x in (rays.dx, rays.dy, rays.dz, rays.iy, rays.d2))
    for ray, prim in _pairs(rays, boxes, small):
        cs, sn, rel, half = _prim_frames(prims, origin, prim)
        ddx, ddy, ddz, tb = fdx[ray], fdy[ray], fdz[ray], tf_[ray]
        sphere = prims.kind[prim] == SPHERE
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            tn, tf = _slabs(rel[:, 0], rel[:, 1], rel[:, 2], ddx, ddy, ddz, cs, sn, half, fiy[ray])
            hit = (tn <= tf)
            if sphere.any():
                bb = ddx * rel[:, 0] + ddy * rel[:, 1] + ddz * rel[:, 2]
                aa = fd2[ray]
                disc = bb * bb - aa * ((rel * rel).sum(1) - half[:, 0] ** 2)
                ts = (-bb - np.sqrt(np.maximum(disc, 0.0))) / aa
                tn = np.where(sphere, ts, tn)
                hit = np.where(sphere, disc > 0, hit)
        hit &= (tn > NEAR) & (tn < tb)
        if not hit.any():
            continue
        ray, prim, tn = ray[hit], prim[hit], tn[hit]
        np.minimum.at(tf_, ray, tn)                          # per ray, the nearest hit
        won = tn == tf_[ray]                                 # (a tie: the later primitive)
        if_[ray[won]] = prim[won]
    return t, idx


def _shadow_test(prims: Prims, origin: np.ndarray, L: np.ndarray, px, py, pz, ray: np.ndarray,
                 prim: np.ndarray) -> np.ndarray:
    """Whether the shadow rays from hits ``ray`` (``px, py, pz``: hits relative to ``origin``)
    towards the sun ``L`` (float32) meet primitives ``prim``."""
    cs, sn, rel, half = _prim_frames(prims, origin, prim)
    qx, qy, qz = px[ray] + rel[:, 0], py[ray] + rel[:, 1], pz[ray] + rel[:, 2]
    sphere = prims.kind[prim] == SPHERE
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        tn, tf = _slabs(qx, qy, qz, L[0], L[1], L[2], cs, sn, half)
        hit = np.maximum(tn, _SHADOW_EPS) <= tf
        if sphere.any():
            bb = qx * L[0] + qy * L[1] + qz * L[2]
            disc = bb * bb - (qx * qx + qy * qy + qz * qz - half[:, 0] ** 2)
            hit = np.where(sphere, (disc > 0)
                           & (-bb - np.sqrt(np.maximum(disc, 0.0)) > _SHADOW_EPS), hit)
    return hit


_STRIPS = 16   # strips of the sun plane's b axis: a primitive's shadow candidates by strip


def _sun_bounds(prims: Prims, origin: np.ndarray, basis: np.ndarray):
    """Bounds ``lo, hi`` ``(N, 3)`` of the primitives' corners in the sun basis (rows ``a, b,
    c``), relative to ``origin``: once per primitive set and origin."""
    def make():
        corners = (_corners(prims) - origin) @ basis.T.astype(np.float64)   # (N, 8, 3)
        return corners.min(1), corners.max(1)
    return _memo(prims, ("sun", origin.tobytes(), basis.tobytes()), make)


def _sun_ranges(abc: np.ndarray, lo: np.ndarray, hi: np.ndarray):
    """Hits ``abc`` sorted by strip of ``b`` (:data:`_STRIPS` strips over their range), then by
    ``a``: the order, and per (primitive, strip) whose ``b`` range meets the strip the primitive
    and the range ``[i0, i1)`` of sorted hits with ``lo_a <= a <= hi_a``. A hit inside the
    rectangle lies in one of these ranges (the strip of a value is monotonic in it)."""
    b = abc[:, 1].astype(np.float64)
    b0, b1 = float(b.min()), float(b.max())
    scale = _STRIPS / max(b1 - b0, 1e-6)
    strip = np.minimum(((b - b0) * scale).astype(np.int64), _STRIPS - 1)
    order = np.lexsort((abc[:, 0], strip))
    a = abc[order, 0]
    bounds = np.searchsorted(strip[order], np.arange(_STRIPS + 1))
    ok = (hi[:, 1] >= b0) & (lo[:, 1] <= b1)
    s0 = np.clip(((lo[:, 1] - b0) * scale).astype(np.int64), 0, _STRIPS - 1)
    s1 = np.clip(((hi[:, 1] - b0) * scale).astype(np.int64), 0, _STRIPS - 1)
    prim, i0, i1 = [], [], []
    for k in range(_STRIPS):
        first, last = bounds[k], bounds[k + 1]
        ps = np.flatnonzero(ok & (s0 <= k) & (s1 >= k))
        if first == last or ps.size == 0:
            continue
        prim.append(ps)
        i0.append(first + np.searchsorted(a[first:last], lo[ps, 0], side="left"))
        i1.append(first + np.searchsorted(a[first:last], hi[ps, 0], side="right"))
    if not prim:
        return order, *(np.zeros(0, np.int64),) * 3
    prim, i0, i1 = np.concatenate(prim), np.concatenate(i0), np.concatenate(i1)
    live = i1 > i0
    return order, prim[live], i0[live], i1[live]


def shadowed(world: "World", prims: Prims, origin: np.ndarray, rays: Rays, t: np.ndarray,
             idx: np.ndarray, need: np.ndarray) -> np.ndarray:
    """Whether the first hits (``t``, ``idx`` of :func:`trace`) see the sun blocked by a
    primitive: a boolean array of ``t``'s shape, tested where ``need`` (surfaces facing the
    sun) is true. The sun direction is ``world.light.sun`` (unit, world frame, towards the sun).

    The hits are projected onto a plane perpendicular to the sun (coordinates ``a, b``) and
    along it (``c``); a primitive can only shade hits inside its projected bounding rectangle
    and below it (``c`` less than its highest corner's), found by sorted searches on ``a`` in
    strips of ``b`` (:func:`_sun_ranges`).
    """
    out = np.zeros(t.shape, bool)
    todo = np.flatnonzero(need)
    if todo.size == 0 or len(prims.kind) == 0:
        return out
    L = world.light.sun
    e1 = np.cross(L, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(L, e1)
    basis = np.stack([e1, e2, L]).astype(np.float32)                # (3, 3): rows a, b, c
    ft = t.ravel()[todo]
    hits = np.stack([ft * d.ravel()[todo] for d in (rays.dx, rays.dy, rays.dz)], 1)
    abc = hits @ basis.T                                            # (n, 3), relative to origin
    lo, hi = _sun_bounds(prims, origin, basis)
    order, pid, i0, i1 = _sun_ranges(abc, lo, hi)
    todo, hits, abc = todo[order], hits[order], abc[order]
    n = i1 - i0
    fidx = idx.ravel()[todo]
    Lf = L.astype(np.float32)
    lit_out = out.ravel()
    cuts = np.cumsum(n)
    start = 0
    while start < pid.size:                    # batches of (hit, primitive) pairs
        stop = max(int(np.searchsorted(cuts, (cuts[start - 1] if start else 0) + _MAX_PAIRS,
                                       side="right")), start + 1)
        cnt = n[start:stop]
        prim = np.repeat(pid[start:stop], cnt)
        ray = np.repeat(i0[start:stop], cnt) + np.arange(int(cnt.sum())) \
            - np.repeat(np.cumsum(cnt) - cnt, cnt)
        keep = (abc[ray, 1] >= lo[prim, 1]) & (abc[ray, 1] <= hi[prim, 1]) \
            & (abc[ray, 2] < hi[prim, 2]) & (fidx[ray] != prim)
        ray, prim = ray[keep], prim[keep]
        if ray.size:
            hit = _shadow_test(prims, origin, Lf, hits[:, 0], hits[:, 1], hits[:, 2], ray, prim)
            lit_out[todo[ray[hit]]] = True
        start = stop
    return out
