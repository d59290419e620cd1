"""The seeded world of one drive: layout, traffic, light, sensor and the look of its materials.

Everything random is drawn here, once, from ``numpy.random.default_rng(config.seed)``, in a
fixed order; rendering is then a pure function of the world and the frame. Optional features
draw from generators of their own (the street furniture: ``default_rng([seed,
FURNITURE_STREAM])``, clustered tree crowns: ``default_rng([seed, TREE_STREAM])``) or none
(car shapes, the muted palette), so switching one on leaves everything else as it was.
"""
from __future__ import annotations

import numpy as np

from .camera import draw_sensor
from .cars import shape_cars
from .config import WorldConfig
from .furniture import street_furniture
from .layout import Builder, Layout, Prims, car_parts
from .light import draw_light
from .motion import MovingCar, Traffic
from .people import PEOPLE_GIDS, People
from .trees import cluster_crowns

__all__ = ["World", "make_world"]


class World:
    """The seeded world: road, static primitives, moving cars, light, sensor, backdrop and the
    camera's path.

    Attributes:
        config: the :class:`WorldConfig`.
        layout: road, cross streets, zones and static primitives (:class:`.layout.Layout`).
        traffic: the camera's speed profile and the moving cars (:class:`.motion.Traffic`).
        people: the pedestrians and cyclists (:class:`.people.People`), None unless
            ``pedestrians`` or ``cyclists`` is on.
        light: the drive's sun and sky (:class:`.light.Light`).
        sensor: the drive's exposure and the stereo cameras' gains (:class:`.camera.Sensor`).
    """

    def __init__(self, config: WorldConfig | None = None) -> None:
        self.config = cfg = config or WorldConfig()
        rng = np.random.default_rng(cfg.seed)
        self.layout = Layout(cfg, rng)
        self.ground_y = self.layout.ground_y
        self.texture_seed = int(rng.integers(0, 2 ** 31))
        self.texture_phase = rng.uniform(0, 2 * np.pi, 8)
        self.asphalt_tone = float(rng.uniform(0.3, 0.45))
        self.paving_tone = float(rng.uniform(0.55, 0.72))
        self.grass_colour = np.array([rng.uniform(0.24, 0.36), rng.uniform(0.34, 0.46),
                                      rng.uniform(0.14, 0.22)])
        self.hill_colour = np.array([0.32, 0.4, 0.3]) * rng.uniform(0.8, 1.15)
        self.cloudiness = float(rng.uniform(0.0, 1.0))
        self.light = draw_light(cfg, rng)
        self.sensor = draw_sensor(cfg, rng)
        self.static = self.layout.static
        if cfg.car_shape:               # the same ids and draws: nothing else changes
            self.static = self.layout.static = shape_cars(self.static)
        if cfg.tree_crowns == "clusters":
            self.static = self.layout.static = cluster_crowns(self.static, cfg.seed)
        if cfg.street_furniture > 0:    # after the static primitives' ids, before the cars'
            first = int(self.static.gid.max(initial=1)) + 1
            extra = street_furniture(self.layout, cfg.seed, first)
            self.static = self.layout.static = Prims.concat([self.static, extra])
        first = int(self.static.gid.max(initial=1)) + 1
        crowd = cfg.pedestrians > 0 or cfg.cyclists > 0     # people's gids before the cars'
        self.traffic = Traffic(self.layout, rng, first + (PEOPLE_GIDS if crowd else 0))
        self.people = People(self.layout, self.traffic, cfg.seed, first) if crowd else None
        self._static_radius = np.linalg.norm(self.static.half, axis=1)
        ends = np.stack(self.layout.road.frame_at(np.array([0.0, cfg.length / 2, cfg.length]),
                                                  np.zeros(3))[:2], axis=1)
        self.backdrop_centre = ends[1]
        self.backdrop_radius = float(np.linalg.norm(ends - ends[1], axis=1).max()
                                     + cfg.backdrop_margin)

    @property
    def n_frames(self) -> int:
        """Number of frames of the drive (frames ``0 .. n_frames - 1``)."""
        return self.traffic.n_frames

    @property
    def cars(self) -> list[MovingCar]:
        """The moving cars (lane, lead and crossing cars; :mod:`.motion`)."""
        return self.traffic.cars

    def check_frame(self, frame: int) -> None:
        """A ValueError unless ``frame`` is a frame of the drive."""
        if not 0 <= frame < self.n_frames:
            raise ValueError(f"frame must be in [0, {self.n_frames - 1}] for a world of length "
                             f"{self.config.length} m, got {frame}")

    def camera_pose(self, frame: int) -> np.ndarray:
        """Camera-to-world pose ``(4, 4)`` of the left camera at ``frame``."""
        self.check_frame(frame)
        return self.traffic.camera_pose(frame)

    def trajectory(self, n: int, start: int = 0) -> np.ndarray:
        """Camera-to-world poses ``(n, 4, 4)`` of frames ``start .. start + n - 1``."""
        return np.stack([self.camera_pose(start + i) for i in range(n)])

    def car_pose(self, car: MovingCar, frame: int) -> np.ndarray:
        """Object-to-world pose ``(4, 4)`` of a moving car (origin: centre of its ground print)."""
        return self.traffic.car_pose(car, frame)

    def people_motion(self, gid: np.ndarray, frame: int) -> list:
        """For each person (pedestrian or cyclist, :mod:`.people`) on a gid map of ``frame``:
        ``(pixels, pose at frame, pose at frame + 1)``; none when the world has no people."""
        return [] if self.people is None else self.people.motion(gid, frame)

    def speed(self, frame: int) -> float:
        """Metres the camera drives from ``frame`` to ``frame + 1`` (0 while it stands)."""
        s = self.traffic.s_cam
        return float(s[min(frame + 1, len(s) - 1)] - s[frame])

    def scene(self, frame: int) -> Prims:
        """The primitives drawn at ``frame``: static ones and moving cars near the camera."""
        centre = self.camera_pose(frame)[[0, 2], 3]
        reach = self.config.draw_distance
        d = np.linalg.norm(self.static.centre[:, [0, 2]] - centre, axis=1)
        parts = [self.static.take(np.flatnonzero(d < reach + self._static_radius))]
        b, s_cam = Builder(), float(self.traffic.s_cam[frame])
        for car in self.cars:     # cheap pre-filter by road coordinate (the road never folds back)
            if abs(self.traffic.road_s(car, frame) - s_cam) > 2 * reach + 60.0:
                continue
            M = self.car_pose(car, frame)
            if np.hypot(*(M[[0, 2], 3] - centre)) < reach + 3.0:
                car_parts(b, M[0, 3], M[2, 3], float(np.arctan2(M[0, 2], M[2, 2])),
                          self.ground_y, car.colour, obj=car.k, gid=car.gid, plate=car.plate)
        parts.append(shape_cars(b.build()) if self.config.car_shape else b.build())
        if self.people is not None:
            parts.append(self.people.prims(frame, centre, reach))
        return Prims.concat(parts)


def make_world(seed: int = 0, **overrides) -> World:
    """Shorthand for ``World(WorldConfig(seed=seed, **overrides))``."""
    return World(WorldConfig(seed=seed, **overrides))
