"""The drive and its layout: the road, its cross streets and zones, and the static objects.

World frame = KITTI's camera convention at the start of the drive: x right, y *down*, z forward;
the ground is the plane ``y = camera_height``. The road is a winding centreline ``x = f(z)``
with road coordinates ``(s, off)`` (arc length, signed lateral offset, + = right). Its cross
section, from the centreline outwards: ``lanes`` lanes each way, a parking strip, a kerb, a
tiled sidewalk, then grass, hedges, trees, poles and buildings. City zones (continuous rows of
buildings, dense parking) alternate with open land (sparse houses set back, few parked cars).

Objects are primitives: yaw-oriented boxes and spheres, as parallel arrays (:class:`Prims`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import WorldConfig

__all__ = ["Road", "Prims", "Builder", "Layout", "BUILDING", "CAR_BODY", "CAR_CABIN", "TRUNK",
           "POLE", "CROWN", "HEDGE", "SIGN", "FIXTURE", "BOX", "SPHERE", "car_parts",
           "yaw_matrix", "rigid"]

BOX, SPHERE = 0, 1
# Materials of the primitives (materials.py colours them; SIGN and FIXTURE: the street
# furniture of furniture.py).
BUILDING, CAR_BODY, CAR_CABIN, TRUNK, POLE, CROWN, HEDGE, SIGN, FIXTURE = range(9)

_CAR_COLOURS = np.array([[0.75, 0.75, 0.78], [0.12, 0.13, 0.16], [0.6, 0.08, 0.08],
                         [0.1, 0.22, 0.5], [0.88, 0.88, 0.84], [0.38, 0.4, 0.43],
                         [0.18, 0.33, 0.22], [0.62, 0.5, 0.3], [0.9, 0.75, 0.15]])
#: ``WorldConfig.car_palette = "muted"``: real traffic's paints (display values) and their
#: shares: white and cream, silver, light and dark grey, black, dark blue, dark red, dark green,
#: beige, and a few bright red, blue and yellow cars
_MUTED_COLOURS = np.array([[0.88, 0.88, 0.86], [0.8, 0.79, 0.74], [0.68, 0.69, 0.71],
                           [0.55, 0.56, 0.58], [0.3, 0.31, 0.33], [0.08, 0.085, 0.095],
                           [0.1, 0.15, 0.3], [0.4, 0.07, 0.08], [0.12, 0.2, 0.15],
                           [0.45, 0.38, 0.3], [0.7, 0.1, 0.08], [0.15, 0.3, 0.65],
                           [0.85, 0.7, 0.15]])
_MUTED_SHARES = np.cumsum([0.16, 0.04, 0.18, 0.08, 0.14, 0.16, 0.09, 0.06, 0.03, 0.03, 0.015,
                           0.01, 0.005])
#: (brick, plaster, concrete) facade colours; the material kind is param[2]
_FACADES = (np.array([[0.55, 0.27, 0.2], [0.62, 0.36, 0.26], [0.45, 0.25, 0.22]]),
            np.array([[0.92, 0.88, 0.78], [0.85, 0.76, 0.66], [0.95, 0.94, 0.9], [0.78, 0.82, 0.8],
                      [0.92, 0.8, 0.62], [0.97, 0.96, 0.94]]),
            np.array([[0.7, 0.7, 0.68], [0.58, 0.59, 0.58], [0.78, 0.76, 0.7]]))


def yaw_matrix(yaw: float) -> np.ndarray:
    """Rotation about the (down-pointing) y axis; yaw > 0 turns the z axis towards +x."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rigid(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The ``(4, 4)`` rigid transform of rotation ``R`` and translation ``t``."""
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


class Road:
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
        z = np.asarray(z, dtype=np.float64)
        return sum(a * (np.sin(k * z + p) - np.sin(p))
                   for a, k, p in zip(self.amp, self.k, self.phase))

    def _df(self, z: np.ndarray) -> np.ndarray:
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
class Prims:
    """Primitives (boxes and spheres) as parallel arrays; local frame: x across, z along."""
    kind: np.ndarray      # BOX or SPHERE
    centre: np.ndarray    # (N, 3) world
    yaw: np.ndarray       # (N,)
    half: np.ndarray      # (N, 3) half sizes (boxes) / radius in [:, 0] (spheres)
    mat: np.ndarray       # material
    colour: np.ndarray    # (N, 3) base colour (display values)
    param: np.ndarray     # (N, 4) material parameters (buildings: window cell width, style,
    #                       facade kind, texture offset; car bodies: plate seed)
    gid: np.ndarray       # unique id of the primitive in the world (>= 2)
    obj: np.ndarray       # moving-object index k (0 = static)

    def take(self, idx: np.ndarray) -> "Prims":
        return Prims(*(getattr(self, f)[idx] for f in self.__dataclass_fields__))

    @staticmethod
    def concat(parts: list["Prims"]) -> "Prims":
        return Prims(*(np.concatenate([getattr(p, f) for p in parts])
                       for f in Prims.__dataclass_fields__))


class Builder:
    """Collects primitives row by row; ``build`` turns them into :class:`Prims` arrays."""

    def __init__(self) -> None:
        self.rows: list[tuple] = []

    def add(self, kind: int, centre, yaw: float, half, mat: int, colour,
            param=(0.0, 0.0, 0.0, 0.0), obj: int = 0, gid: int = -1) -> None:
        self.rows.append((kind, centre, yaw, half, mat, colour, param, gid, obj))

    def build(self, first_gid: int = 2) -> Prims:
        """Arrays of the rows; rows added with ``gid = -1`` are numbered from ``first_gid``."""
        n = len(self.rows)
        cols = list(zip(*self.rows)) if n else [()] * 9
        gid = np.array(cols[7], np.int64).reshape(n)
        auto = gid < 0
        gid[auto] = first_gid + np.arange(int(auto.sum()))

        def col(i: int, dtype: type, *shape: int) -> np.ndarray:
            return np.array(cols[i], dtype).reshape(n, *shape)

        return Prims(col(0, np.int64), col(1, float, 3), col(2, float), col(3, float, 3),
                     col(4, np.int64), col(5, float, 3), col(6, float, 4), gid, col(8, np.int64))


def car_parts(b: Builder, x: float, z: float, yaw: float, g: float, colour, obj: int = 0,
              length: float = 4.2, gid: int = -1, plate: float = 0.0) -> None:
    """A car whose ground centre is ``(x, g, z)``: body (0-0.95 m) and cabin (0.95-1.45 m);
    with ``gid >= 0`` the body gets ``gid`` and the cabin ``gid + 1``. ``plate`` seeds the
    characters of its number plates."""
    back = yaw_matrix(yaw) @ np.array([0.0, 0.0, -0.15 * length])
    b.add(BOX, (x, g - 0.475, z), yaw, (0.9, 0.475, length / 2), CAR_BODY, colour,
          (plate, 0.0, 0.0, 0.0), obj=obj, gid=gid)
    b.add(BOX, (x + back[0], g - 1.2, z + back[2]), yaw, (0.78, 0.25, 0.28 * length), CAR_CABIN,
          colour, obj=obj, gid=gid + 1 if gid >= 0 else -1)


def car_colour(rng: np.random.Generator, palette: str | float = "default") -> np.ndarray:
    """A car's paint, one of a palette with a small random tint (a factor 0.9-1.08).

    ``palette`` (``WorldConfig.car_palette``): "default", "muted" or the fraction of muted
    cars. Every palette makes the same two draws of ``rng`` (a palette index in [0, 9) and the
    tint), so it changes no other random draw of the world: the muted colour is picked by the
    uniform number ``q = (index + tint fraction) / 9`` that the two draws make together, and
    a car is muted where ``frac(7919 q)`` is below the fraction.
    """
    i, tint = rng.integers(len(_CAR_COLOURS)), rng.uniform(0.9, 1.08)
    share = {"default": 0.0, "muted": 1.0}.get(palette, palette)
    q = (i + (tint - 0.9) / 0.18) / len(_CAR_COLOURS)
    if share <= 0 or (q * 7919.0) % 1.0 >= share:
        return np.clip(_CAR_COLOURS[i] * tint, 0, 1)
    j = min(int(np.searchsorted(_MUTED_SHARES, q * _MUTED_SHARES[-1], side="right")),
            len(_MUTED_COLOURS) - 1)
    lo = _MUTED_SHARES[j - 1] if j else 0.0
    w = (q * _MUTED_SHARES[-1] - lo) / (_MUTED_SHARES[j] - lo)       # position in the share
    return np.clip(_MUTED_COLOURS[j] * (0.9 + 0.18 * w), 0, 1)


class Layout:
    """Road, cross streets, zones and the static primitives of one world.

    Attributes:
        lanes: lanes per direction; ``road_edge = lanes * lane_width`` is the offset of the
            road's edge, ``park_edge``, ``kerb_edge`` and ``walk_edge`` those of the parking
            strip, the kerb and the sidewalk beyond it.
        camera_offset: lateral offset of the camera's lane centre (the innermost right lane).
    """

    def __init__(self, cfg: WorldConfig, rng: np.random.Generator) -> None:
        self.config = cfg
        self.road = Road(cfg, rng)
        self.ground_y = cfg.camera_height
        self.lanes = int(rng.choice(cfg.lanes_per_direction))
        lw = cfg.lane_width
        self.road_edge = self.lanes * lw
        self.park_edge = self.road_edge + 2.0
        self.kerb_edge = self.park_edge + 0.25
        self.walk_edge = self.kerb_edge + 3.0
        self.camera_offset = 0.5 * lw
        self.intersections = self._draw_intersections(rng)
        self.zones = self._draw_zones(rng)
        self.static = self._draw_static(rng)

    def _draw_intersections(self, rng: np.random.Generator) -> np.ndarray:
        lo, hi = self.config.intersection_spacing
        s, out = rng.uniform(40.0, hi), []
        while s < self.config.length + 200:
            out.append(s)
            s += rng.uniform(lo, hi)
        return np.array(out)

    def _draw_zones(self, rng: np.random.Generator) -> tuple[np.ndarray, bool]:
        lo, hi = self.config.zone_length
        starts, s = [-np.inf], rng.uniform(0.3, 1.0) * hi
        while s < self.config.length + 200:
            starts.append(s)
            s += rng.uniform(lo, hi)
        return np.array(starts), bool(rng.uniform() < self.config.city_fraction)

    def in_city(self, s: float) -> bool:
        """Whether road coordinate ``s`` lies in a city zone."""
        starts, first_city = self.zones
        zone = int(np.searchsorted(starts, s, side="right")) - 1
        return (zone % 2 == 0) == first_city

    def near_intersection(self, s: float, margin: float) -> bool:
        return bool(np.any(np.abs(self.intersections - s) < margin))

    def place(self, s: float, off: float) -> tuple[float, float, float]:
        """World ``x, z`` and road heading of road coordinates ``(s, off)``."""
        x, z, psi = self.road.frame_at(np.array(s), np.array(off))
        return float(x), float(z), float(psi)

    def _draw_static(self, rng: np.random.Generator) -> Prims:
        """The static primitives: on each side of the road (left, then right) the buildings,
        the trees, the hedges, the poles and the parked cars, drawn from ``rng`` in that
        order, along ``s`` from -150 m to 200 m beyond the drive's end."""
        b = Builder()
        span = (-150.0, self.config.length + 200.0)
        for side in (-1.0, 1.0):
            self._add_buildings(b, rng, side, span)
            self._add_trees(b, rng, side, span)
            self._add_hedges(b, rng, side, span)
            self._add_poles(b, rng, side, span)
            self._add_parked_cars(b, rng, side, span)
        return b.build(first_gid=2)

    def _add_buildings(self, b: Builder, rng: np.random.Generator, side: float,
                       span: tuple[float, float]) -> None:
        """Buildings along one side (``side`` -1 left, +1 right; ``span``: the range of
        ``s``): continuous rows in city zones, sparse houses set back in open land, none at
        cross streets."""
        cfg, g, walk = self.config, self.ground_y, self.walk_edge
        s_lo, s_hi = span
        s = s_lo + rng.uniform(0, 10)
        while s < s_hi:
            length = rng.uniform(8.0, 22.0)
            mid = s + length / 2
            if self.near_intersection(mid, length / 2 + 6.0):
                s += 4.0
                continue
            city = self.in_city(mid)
            if not city and rng.uniform() < 0.5:               # open land: sparse houses
                s += length + rng.uniform(10.0, 40.0)
                continue
            if city:
                depth, height = rng.uniform(8.0, 14.0), rng.choice([rng.uniform(6, 11),
                                                                   rng.uniform(10, 20)])
                setback = walk + rng.uniform(0.1, 1.5)
            else:
                length, depth, height = min(length, 12.0), rng.uniform(7, 10), rng.uniform(4, 7)
                setback = walk + rng.uniform(3.0, 14.0)
            kind = int(rng.choice(3, p=(0.35, 0.4, 0.25)))
            colour = _FACADES[kind][rng.integers(len(_FACADES[kind]))] * rng.uniform(0.85, 1.1)
            x, z, psi = self.place(mid, side * (setback + depth / 2))
            b.add(BOX, (x, g - height / 2, z), psi, (depth / 2, height / 2, length / 2),
                  BUILDING, np.clip(colour, 0, 1),
                  (rng.uniform(2.0, 3.4), rng.integers(0, 4), kind, rng.uniform(0, 1000)))
            s += length + rng.uniform(*cfg.building_gap) + (0.0 if city else 15.0)

    def _add_trees(self, b: Builder, rng: np.random.Generator, side: float,
                   span: tuple[float, float]) -> None:
        """Trees (a trunk box and a crown sphere) along one side: a street row at the
        sidewalk's edge and, outside city zones, a back row 6-14 m beyond it."""
        g, walk = self.ground_y, self.walk_edge
        s_lo, s_hi = span
        for row, spacing in ((walk - 1.0, (6.0, 18.0)), (walk + 6.0, (5.0, 14.0))):
            s = s_lo + rng.uniform(0, 20)
            while s < s_hi:
                back = row > walk
                if not self.near_intersection(s, 7.0) and not (back and self.in_city(s)):
                    x, z, psi = self.place(s, side * (row + rng.uniform(-0.3, 0.3)
                                                      + back * rng.uniform(0, 8)))
                    trunk_h, r = rng.uniform(2.4, 4.0), rng.uniform(1.6, 3.2)
                    b.add(BOX, (x, g - trunk_h / 2, z), psi, (0.15, trunk_h / 2, 0.15),
                          TRUNK, (0.36, 0.27, 0.18))
                    green = np.array([rng.uniform(0.16, 0.3), rng.uniform(0.3, 0.46),
                                      rng.uniform(0.08, 0.18)])
                    b.add(SPHERE, (x, g - trunk_h - 0.8 * r, z), 0.0, (r, r, r), CROWN,
                          green)
                s += rng.uniform(*spacing)

    def _add_hedges(self, b: Builder, rng: np.random.Generator, side: float,
                    span: tuple[float, float]) -> None:
        """Hedges (0.8-1.8 m high) behind the sidewalk of one side, in open land only."""
        g, walk = self.ground_y, self.walk_edge
        s_lo, s_hi = span
        s = s_lo + rng.uniform(0, 15)
        while s < s_hi:
            length = rng.uniform(4.0, 15.0)
            if not self.in_city(s) and not self.near_intersection(s + length / 2,
                                                                  length / 2 + 5.0):
                x, z, psi = self.place(s + length / 2, side * (walk + 0.8))
                h = rng.uniform(0.8, 1.8)
                green = np.array([rng.uniform(0.14, 0.26), rng.uniform(0.28, 0.42),
                                  rng.uniform(0.08, 0.16)])
                b.add(BOX, (x, g - h / 2, z), psi, (0.5, h / 2, length / 2), HEDGE, green)
            s += length + rng.uniform(2.0, 12.0)

    def _add_poles(self, b: Builder, rng: np.random.Generator, side: float,
                   span: tuple[float, float]) -> None:
        """Poles (5.5-8 m high, every 18-40 m) beside the kerb of one side."""
        g = self.ground_y
        s_lo, s_hi = span
        s = s_lo + rng.uniform(0, 30)
        while s < s_hi:
            if not self.near_intersection(s, 6.0):
                x, z, psi = self.place(s, side * (self.kerb_edge + 0.4))
                h = rng.uniform(5.5, 8.0)
                b.add(BOX, (x, g - h / 2, z), psi, (0.08, h / 2, 0.08), POLE,
                      (0.5, 0.52, 0.55))
            s += rng.uniform(18.0, 40.0)

    def _add_parked_cars(self, b: Builder, rng: np.random.Generator, side: float,
                         span: tuple[float, float]) -> None:
        """Parked cars in the parking strip of one side, either way round, denser in city
        zones (``parked_density``), none at cross streets."""
        cfg, g = self.config, self.ground_y
        s_lo, s_hi = span
        s = s_lo + rng.uniform(0, 10)
        while s < s_hi:
            busy = cfg.parked_density[0] if self.in_city(s) else cfg.parked_density[1]
            if rng.uniform() < busy and not self.near_intersection(s, 8.0):
                x, z, psi = self.place(s, side * (self.road_edge + 1.05))
                yaw = psi + (np.pi if rng.uniform() < 0.5 else 0.0)
                car_parts(b, x, z, yaw, g, car_colour(rng, cfg.car_palette),
                          length=rng.uniform(3.8, 4.8),
                          plate=rng.uniform(0, 1000))
            s += rng.uniform(5.4, 7.2)
