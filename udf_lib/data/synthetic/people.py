"""Pedestrians and cyclists (opt-in): people standing and walking on the sidewalks, crossing the
road at cross streets, and cyclists riding at the road's edge.

``WorldConfig.pedestrians`` (people per metre of sidewalk, per side) and ``cyclists`` (per metre
of road edge, per side) switch them on; both 0 by default. They are drawn from a generator of
their own (``default_rng([seed, PEOPLE_STREAM])``) after the traffic, so the rest of the world is
the same with and without them.

Every person is one rigid object of the ray caster's primitives (boxes and a sphere: legs,
torso, arms, neck, head; a cyclist also a bike of flat-box wheels and a tube frame), moving by
one rigid motion per frame, so the exact ground truth (flow, disparity, occlusion, masks) holds
on them as on the cars. People and cars never overlap: every mover (the camera's car
included) has a road-aligned footprint rectangle along its whole track, and a person whose
rectangle meets another's at any frame, or a static primitive below head height, is not drawn.

* **Walkers** walk a sidewalk lane (one lane next to the kerb furniture, one at the sidewalk's
  outer edge; one speed of 0.1-0.17 m/frame and direction per lane, so walkers of a lane never
  meet); one that reaches an obstacle stands before it.
* **Standers** stand between the lanes or by the kerb, turned any way (static: object index 0).
* **Crossers** wait at a corner of a cross street, cross the road on a crosswalk 3.9 m before
  or after it (in front of the camera while it stands at a stop there, otherwise before it
  arrives) and stand at the other corner.
* **Cyclists** ride 0.38 m inside the road's edge at 0.3-0.6 m/frame (one speed per side): on
  the right with the camera's traffic, on the left with the oncoming traffic.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .layout import BOX, POLE, SPHERE, TRUNK, Builder, Prims, rigid, yaw_matrix

if TYPE_CHECKING:
    from .layout import Layout
    from .motion import Traffic

__all__ = ["PEOPLE_STREAM", "PEOPLE_GIDS", "Person", "People"]

#: second seed word of the people's own generator, ``default_rng([seed, PEOPLE_STREAM])``
PEOPLE_STREAM = 0x9E0B
#: gids reserved for the people of a world (between the static primitives' and the cars')
PEOPLE_GIDS = 1 << 24
_PARTS = 16                     # gids per person
_SHIRTS = np.array([[0.75, 0.1, 0.1], [0.1, 0.2, 0.55], [0.85, 0.85, 0.82], [0.1, 0.1, 0.11],
                    [0.2, 0.45, 0.25], [0.9, 0.7, 0.15], [0.5, 0.5, 0.52], [0.55, 0.3, 0.6],
                    [0.3, 0.55, 0.75], [0.6, 0.35, 0.2]])
_TROUSERS = np.array([[0.1, 0.13, 0.25], [0.08, 0.08, 0.09], [0.35, 0.36, 0.38],
                      [0.55, 0.48, 0.35], [0.2, 0.25, 0.4]])
_SKIN = np.array([[0.85, 0.68, 0.55], [0.7, 0.5, 0.38], [0.45, 0.3, 0.22], [0.92, 0.76, 0.64]])
_PERSON = (0.3, 0.3)            # footprint half sizes (along, across its heading), metres
_BIKE = (0.95, 0.26)
_CAR = (2.35, 0.92)
_EGO = (2.6, 1.0)               # the camera's car, centred 1 m behind the camera


@dataclass
class Person:
    kind: str              # "walk", "stand", "cross" or "bike"
    s: float               # road coordinate at frame 0 (cross: of its crosswalk)
    off: float             # lateral offset at frame 0
    v: float               # m/frame, signed: along s (walk, bike) or across the road (cross)
    lo: float = -np.inf    # range of the moving coordinate (s, or off for "cross"): it
    hi: float = np.inf     # stands at the ends
    yaw: float = 0.0       # stand: yaw relative to the road heading
    parts: tuple = ()      # (kind, local centre, half sizes, material, colour) rows
    k: int = 0             # object index (0: a stander, static)
    gid: int = 0           # gid of its first part; part j has gid + j

    def coords(self, frame) -> tuple[np.ndarray, np.ndarray]:
        """Road coordinates ``(s, off)`` at (fractional) frames ``frame``."""
        t = np.asarray(frame, dtype=np.float64)
        if self.kind == "cross":
            return np.full(t.shape, self.s), np.clip(self.off + self.v * t, self.lo, self.hi)
        return np.clip(self.s + self.v * t, self.lo, self.hi), np.full(t.shape, self.off)


def _box(c, half, mat, colour) -> tuple:
    return (BOX, np.array(c, float), np.array(half, float), mat, np.asarray(colour, float))


def _pedestrian_parts(rng: np.random.Generator, height: float | None = None) -> tuple:
    """A person ``height`` metres tall (1.55-1.95, a tenth children of 1.1-1.4) in their own
    frame: origin on the ground between the feet, x across, y down, z forward."""
    h = height or (rng.uniform(1.1, 1.4) if rng.uniform() < 0.1 else rng.uniform(1.55, 1.95))
    shirt = _SHIRTS[rng.integers(len(_SHIRTS))] * rng.uniform(0.85, 1.1)
    trousers = _TROUSERS[rng.integers(len(_TROUSERS))] * rng.uniform(0.85, 1.15)
    skin = _SKIN[rng.integers(len(_SKIN))]
    wide = rng.uniform(0.9, 1.1) * 0.105 * h
    leg, arm = (0.075, 0.235 * h, 0.08), (0.05, 0.175 * h, 0.055)
    rows = [_box((-0.1 * side, -leg[1], 0.0), leg, TRUNK, trousers) for side in (-1, 1)]
    rows.append(_box((0.0, -0.645 * h, 0.0), (wide, 0.175 * h, 0.12), TRUNK, shirt))
    rows += [_box((side * (wide + 0.055), -0.625 * h, 0.0), arm, TRUNK, shirt)
             for side in (-1, 1)]
    rows.append(_box((0.0, -0.845 * h, 0.0), (0.045, 0.026 * h, 0.045), TRUNK, skin))
    r = 0.07 * h
    rows.append((SPHERE, np.array([0.0, -(h - r), 0.0]), np.array([r, r, r]), TRUNK, skin))
    return tuple(rows)


def _cyclist_parts(rng: np.random.Generator) -> tuple:
    """A rider on a bike (1.7 m long; flat-box wheels of 0.66 m, a frame of tubes, a handlebar
    0.44 m wide), riding towards local +z; origin on the ground below the bike's centre."""
    metal = np.array([[0.6, 0.1, 0.1], [0.1, 0.1, 0.12], [0.15, 0.3, 0.6], [0.7, 0.7, 0.72]]
                     )[rng.integers(4)]
    dark = np.array([0.06, 0.06, 0.07])
    rows = [_box((0.0, -0.33, z), (0.02, 0.33, 0.33), TRUNK, dark) for z in (-0.52, 0.52)]
    rows += [_box((0.0, -0.72, 0.02), (0.025, 0.025, 0.36), POLE, metal),      # top tube
             _box((0.0, -0.55, -0.3), (0.025, 0.22, 0.025), POLE, metal),      # seat tube
             _box((0.0, -0.62, 0.42), (0.025, 0.3, 0.025), POLE, metal),       # head tube, fork
             _box((0.0, -0.95, 0.42), (0.22, 0.015, 0.015), POLE, dark),       # handlebar
             _box((0.0, -0.9, -0.3), (0.07, 0.025, 0.12), TRUNK, dark)]        # saddle
    person = _pedestrian_parts(rng, rng.uniform(1.6, 1.9))
    shirt, trousers, skin = person[2][4], person[0][4], person[-1][4]
    h = -person[-1][1][1] / 0.93                                              # its height
    rows += [_box((side * 0.11, -0.62, -0.12), (0.07, 0.28, 0.08), TRUNK, trousers)
             for side in (-1, 1)]
    rows.append(_box((0.0, -1.2, -0.1), (0.18, 0.28, 0.12), TRUNK, shirt))
    rows += [_box((side * 0.21, -1.2, 0.17), (0.045, 0.045, 0.24), TRUNK, shirt)
             for side in (-1, 1)]
    r = 0.07 * h
    rows.append((SPHERE, np.array([0.0, -1.6 - r, 0.0]), np.array([r, r, r]), TRUNK, skin))
    return tuple(rows)


class _Occupancy:
    """Footprint rectangles of movers along their tracks ``(s(t), off(t))`` over the drive's
    frames (road-aligned: half sizes ``hs`` along the road, ``ho`` across)."""

    def __init__(self) -> None:
        self.s: list[np.ndarray] = []
        self.o: list[np.ndarray] = []
        self.half: list[tuple[float, float]] = []
        self.box = np.zeros((0, 4))          # (s_lo, s_hi, off_lo, off_hi) of each track

    def add(self, s: np.ndarray, o: np.ndarray, hs: float, ho: float) -> None:
        self.s.append(s)
        self.o.append(o)
        self.half.append((hs, ho))
        self.box = np.vstack([self.box, [s.min() - hs, s.max() + hs, o.min() - ho,
                                         o.max() + ho]])

    def clear(self, s: np.ndarray, o: np.ndarray, hs: float, ho: float) -> bool:
        """Whether a track meets none of the tracks added (at no frame do the rectangles
        overlap)."""
        b = self.box
        near = np.flatnonzero((b[:, 0] < s.max() + hs) & (b[:, 1] > s.min() - hs)
                              & (b[:, 2] < o.max() + ho) & (b[:, 3] > o.min() - ho))
        for i in near:
            hs_i, ho_i = self.half[i]
            if np.any((np.abs(self.s[i] - s) < hs + hs_i) & (np.abs(self.o[i] - o) < ho + ho_i)):
                return False
        return True


def _static_footprints(layout: "Layout") -> np.ndarray:
    """Road-coordinate boxes ``(N, 4) = (s_lo, s_hi, off_lo, off_hi)`` of the static primitives
    whose bottom is less than 2.1 m above the ground (what a person would walk into): the
    bounds of their four ground corners."""
    p = layout.static
    low = np.flatnonzero(layout.ground_y - (p.centre[:, 1] + p.half[:, 1]) < 2.1)
    if low.size == 0:
        return np.zeros((0, 4))
    hx, hz = p.half[low, 0], np.where(p.kind[low] == SPHERE, p.half[low, 0], p.half[low, 2])
    c, sn = np.cos(p.yaw[low]), np.sin(p.yaw[low])
    xs, zs = [], []
    for a, b in ((-1, -1), (-1, 1), (1, -1), (1, 1)):       # x axis (c, -s), z axis (s, c)
        xs.append(p.centre[low, 0] + a * hx * c + b * hz * sn)
        zs.append(p.centre[low, 2] - a * hx * sn + b * hz * c)
    s, off = layout.road.coords(np.concatenate(xs), np.concatenate(zs))
    s, off = s.reshape(4, -1), off.reshape(4, -1)
    return np.stack([s.min(0), s.max(0), off.min(0), off.max(0)], 1)


class People:
    """The pedestrians and cyclists of a world (module docstring).

    Attributes:
        people: every :class:`Person`; ``first_gid`` the gid of the first one's first part.
    """

    def __init__(self, layout: "Layout", traffic: "Traffic", seed: int, first_gid: int
                 ) -> None:
        self.layout, self.traffic, self.first_gid = layout, traffic, first_gid
        self.people = self._draw(np.random.default_rng([seed, PEOPLE_STREAM]))
        first_k = len(traffic.cars)
        for j, p in enumerate(self.people):
            p.gid = first_gid + _PARTS * j
            p.k = 0 if p.kind == "stand" else (first_k + j) % 255 + 1

    def pose(self, p: Person, frame) -> np.ndarray:
        """Object-to-world pose ``(4, 4)`` of a person at ``frame`` (origin on the ground)."""
        s, off = p.coords(frame)
        x, z, psi = self.layout.place(float(s), float(off))
        if p.kind == "cross":
            yaw = psi + (np.pi / 2 if p.v > 0 else -np.pi / 2)
        elif p.kind == "stand":
            yaw = psi + p.yaw
        else:
            yaw = psi if p.v > 0 else psi + np.pi
        return rigid(yaw_matrix(yaw), np.array([x, self.layout.ground_y, z]))

    def prims(self, frame: int, centre: np.ndarray, reach: float) -> Prims:
        """The parts of the people within ``reach`` metres of ``centre`` (world ``x, z``)."""
        b, s_cam = Builder(), float(self.traffic.s_cam[frame])
        for p in self.people:
            if abs(float(p.coords(frame)[0]) - s_cam) > reach + 60.0:
                continue
            M = self.pose(p, frame)
            if np.hypot(*(M[[0, 2], 3] - centre)) >= reach + 3.0:
                continue
            yaw = float(np.arctan2(M[0, 2], M[2, 2]))
            for j, (kind, c, half, mat, colour) in enumerate(p.parts):
                b.add(kind, M[:3, :3] @ c + M[:3, 3], yaw, half, mat, np.clip(colour, 0, 1),
                      obj=p.k, gid=p.gid + j)
        return b.build()

    def motion(self, gid: np.ndarray, frame: int):
        """For each person on a gid map ``(H, W)`` of ``frame``: its pixels and its poses at
        ``frame`` and ``frame + 1`` (a list of ``(mask, pose1, pose2)``)."""
        rel = gid - self.first_gid
        who = np.where((rel >= 0) & (rel < PEOPLE_GIDS), rel // _PARTS, -1)
        return [(who == i, self.pose(self.people[i], frame), self.pose(self.people[i], frame + 1))
                for i in np.unique(who[who >= 0])]

    # ---- drawing ------------------------------------------------------------------------------
    def _draw(self, rng: np.random.Generator) -> list[Person]:
        """Crossers, cyclists, walkers and standers, in that order, each kept only where its
        footprint meets no earlier mover's (the cars' and the camera's first) nor, on the
        sidewalk, a static primitive."""
        cfg, tr = self.layout.config, self.traffic
        frames = np.arange(tr.n_frames, dtype=np.float64)
        occ = _Occupancy()
        occ.add(tr.s_cam - 1.0, tr.camera_off(tr.s_cam), *_EGO)
        for car in tr.cars:
            if car.kind == "cross":
                occ.add(np.full(frames.shape, car.cross_s + car.lane_off),
                        car.s0 + car.v * frames, _CAR[1], _CAR[0])
            else:
                s = tr.car_s(car, frames)
                off = tr.camera_off(s) if car.kind == "lead" else np.full(s.shape, car.lane_off)
                occ.add(s, off, *_CAR)
        static = _static_footprints(self.layout)
        out: list[Person] = []
        if cfg.pedestrians > 0:
            out += self._crossers(rng, frames, occ)
        if cfg.cyclists > 0:
            out += self._cyclists(rng, frames, occ)
        if cfg.pedestrians > 0:
            for side in (-1.0, 1.0):
                out += self._walkers(rng, side, frames, occ, static)
            for side in (-1.0, 1.0):
                out += self._standers(rng, side, frames, occ, static)
        return out

    @staticmethod
    def _place(p: Person, frames: np.ndarray, occ: _Occupancy, half: tuple[float, float]
               ) -> bool:
        """Add ``p``'s track to ``occ`` if it meets no other; whether it did."""
        s, o = p.coords(frames)
        if not occ.clear(s, o, *half):
            return False
        occ.add(s, o, *half)
        return True

    def _crossers(self, rng: np.random.Generator, frames: np.ndarray, occ: _Occupancy
                  ) -> list[Person]:
        """At each cross street, Poisson(0.5 + 20 density) people (at most 4) crossing the
        road between its corners (``kerb_edge + 0.55`` either side), mid-road while the camera
        stands at a stop before it, otherwise 0-50 frames before it arrives (up to 8 tries,
        earlier each time, to find a gap in the traffic)."""
        lay, tr = self.layout, self.traffic
        corner, out = lay.kerb_edge + 0.55, []
        for s_i in lay.intersections:
            arrive = float(np.interp(s_i - 10.0, tr.s_cam, frames))
            stand = [fr for s, fr in zip(tr.stop_s, tr.standing)
                     if s_i - 25.0 < s < s_i and fr[1] - fr[0] >= 4]
            for _ in range(min(int(rng.poisson(0.5 + 20.0 * lay.config.pedestrians)), 4)):
                s_c = s_i + (-3.9 if rng.uniform() < 0.7 else 3.9) + rng.uniform(-0.4, 0.4)
                v = -rng.choice([-1.0, 1.0]) * rng.uniform(0.1, 0.17)
                parts = _pedestrian_parts(rng)
                t_mid = rng.uniform(*stand[0]) if stand else arrive - rng.uniform(0.0, 50.0)
                for _ in range(8):           # off(t_mid) = 0: mid-road at t_mid
                    p = Person("cross", s_c, -v * t_mid, v, -corner, corner, parts=parts)
                    if self._place(p, frames, occ, _PERSON):
                        out.append(p)
                        break
                    t_mid -= rng.uniform(8.0, 25.0)
        return out

    def _cyclists(self, rng: np.random.Generator, frames: np.ndarray, occ: _Occupancy
                  ) -> list[Person]:
        """Cyclists 0.38 m inside the road's edge, one speed (0.3-0.6 m/frame) per side, spaced
        ``3 + Exp(1 / density)`` m along the road wherever they will be within the draw
        distance of the camera during the drive."""
        lay, tr = self.layout, self.traffic
        cfg, out = lay.config, []
        for side in (-1.0, 1.0):
            v, off = side * rng.uniform(0.3, 0.6), side * (lay.road_edge - 0.38)
            rel = tr.s_cam - v * frames
            reach = cfg.draw_distance + 60.0
            s, s_end = rel.min() - reach + rng.uniform(0, 1 / cfg.cyclists), rel.max() + reach
            while s < s_end:
                p = Person("bike", s, off, v, parts=_cyclist_parts(rng))
                if self._place(p, frames, occ, _BIKE):
                    out.append(p)
                s += 3.0 + rng.exponential(1 / cfg.cyclists)
        return out

    def _walkers(self, rng: np.random.Generator, side: float, frames: np.ndarray,
                 occ: _Occupancy, static: np.ndarray) -> list[Person]:
        """Walkers of one side in two lanes (``kerb_edge + 1.27``, ``walk_edge - 0.32``) in
        opposite directions, each ``0.8 + Exp(1 / (0.35 density))`` m apart; a walker stands
        when it reaches a static primitive in its lane."""
        lay = self.layout
        cfg, out = lay.config, []
        gap, direction = 1.0 / (0.35 * cfg.pedestrians), rng.choice([-1.0, 1.0])
        for j, lane in enumerate((lay.kerb_edge + 1.27, lay.walk_edge - 0.32)):
            off, v = side * lane, direction * (-1) ** j * rng.uniform(0.1, 0.17)
            hit = static[(static[:, 2] < off + _PERSON[1]) & (static[:, 3] > off - _PERSON[1])]
            a, b = hit[:, 0] - _PERSON[0] - 0.05, hit[:, 1] + _PERSON[0] + 0.05
            drift = abs(v) * len(frames)
            s = -150.0 - drift + rng.uniform(0, gap)
            while s < cfg.length + 200.0 + drift:
                parts = _pedestrian_parts(rng)
                if not np.any((a < s) & (s < b)):
                    p = Person("walk", s, off, v, b[b <= s].max(initial=-np.inf),
                               a[a >= s].min(initial=np.inf), parts=parts)
                    if self._place(p, frames, occ, _PERSON):
                        out.append(p)
                s += 0.8 + rng.exponential(gap)
        return out

    def _standers(self, rng: np.random.Generator, side: float, frames: np.ndarray,
                  occ: _Occupancy, static: np.ndarray) -> list[Person]:
        """Standers of one side, ``0.8 + Exp(1 / (0.3 density))`` m apart, between the two
        walking lanes or by the kerb, turned any way, none within 6 m of a cross street."""
        lay = self.layout
        cfg, out = lay.config, []
        gap, hs, ho = 1.0 / (0.3 * cfg.pedestrians), *_PERSON
        s = -150.0 + rng.uniform(0, gap)
        while s < cfg.length + 200.0:
            a = lay.kerb_edge + (rng.uniform(1.87, 2.08) if rng.uniform() < 0.6 else 0.55)
            yaw, parts = rng.uniform(0, 2 * np.pi), _pedestrian_parts(rng)
            off = side * a
            blocked = np.any((static[:, 0] < s + hs) & (static[:, 1] > s - hs)
                             & (static[:, 2] < off + ho) & (static[:, 3] > off - ho))
            if not blocked and not lay.near_intersection(s, 6.0):
                p = Person("stand", s, off, 0.0, yaw=yaw, parts=parts)
                if self._place(p, frames, occ, _PERSON):
                    out.append(p)
            s += 0.8 + rng.exponential(gap)
        return out
