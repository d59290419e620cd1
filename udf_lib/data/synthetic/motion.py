"""Objects and their motion: the camera's speed profile and the traffic around it.

* **The camera** drives the innermost right lane. Its speed changes from stretch to stretch of
  road (``cruise_speed``, up to about 2 m/frame = 72 km/h); before some cross streets it brakes
  (``deceleration``), stands for a few frames (standing pairs: zero ego-motion) and accelerates
  again (``acceleration``). Position ``s`` per frame is the *speed profile*; the small pitch and
  roll wobble is a function of ``s``, so a standing camera stands still.
* **Lead cars** drive ahead in the camera's own lane: car ``j`` is where the camera will be
  ``lag_j`` frames later, plus 7 m. They brake, stand in the queue before a stop and pull away
  like the camera, never closer than 7 m (centre to centre) and never meeting each other (their
  lags differ by more than the longest stop plus 30 frames of acceleration).
* **Lane traffic** in the neighbouring lane (on avenues) and the oncoming lanes at one constant
  speed per lane (so cars of a lane never meet), overtaking or overtaken by the camera.
* **Crossing cars** on the cross streets, timed to pass through gaps in the traffic of every
  lane, while the camera stands before the crossing if it stops there (moving objects in front
  of a static camera), otherwise before it arrives.

All cars turn with the road, so their rigid motion includes rotation. Only moving cars get an
object index ``k`` (``obj_map``); parked cars are static background.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import WorldConfig
from .ego import EgoPlan, clear_lane, ego_plan, min_lag_gap
from .layout import Layout, rigid, yaw_matrix, car_colour

__all__ = ["MovingCar", "Traffic", "speed_profile"]

_STOP_BACK = 14.0     # metres before the cross street's centre where the camera stops
_LEAD_GAP = 7.0       # metres between a lead car and where the camera will be
_CLEARANCE = 3.6      # half a car length + half a car width + a margin


@dataclass
class MovingCar:
    kind: str             # "lane", "lead" or "cross"
    lane_off: float       # lateral offset of its lane (cross cars: of the cross street's lane)
    s0: float             # lane: s at frame 0; cross: offset along the cross street at frame 0
    v: float              # lane / cross: metres per frame (negative: towards -s)
    colour: np.ndarray
    plate: float          # seeds its number plates
    lag: float = 0.0      # lead cars: frames ahead of the camera
    cross_s: float = 0.0  # cross cars: road coordinate of their cross street
    k: int = 0            # object index in obj_map
    gid: int = 0          # gid of its body; its cabin has gid + 1


def speed_profile(cfg: WorldConfig, rng: np.random.Generator, stops: np.ndarray,
                  plan: EgoPlan | None = None) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """The camera's road coordinate ``s`` per frame ``(n,)`` until it reaches ``cfg.length``,
    and the ``(first, last)`` standing frames of each stop.

    ``stops``: road coordinates where the camera stops (sorted). Each frame the speed moves
    towards the stretch's cruise speed, or the braking speed ``sqrt(2 a d)`` at distance ``d``
    from the next stop, by at most ``acceleration`` / ``deceleration``. ``plan``: the
    camera-motion variety (:mod:`.ego`; creeping segments, parked stops), None by default.
    """
    lo, hi = cfg.stretch_length
    bounds, s = [], rng.uniform(lo, hi)
    while s < cfg.length + 100:
        bounds.append(s)
        s += rng.uniform(lo, hi)
    cruise = rng.uniform(*cfg.cruise_speed, len(bounds) + 1)
    bounds = np.array(bounds)
    stand = rng.integers(cfg.stop_frames[0], cfg.stop_frames[1] + 1, len(stops))
    if plan is not None:               # opt-in variety, from the plan's own generator
        bounds, cruise, stops, stand = plan.apply(bounds, cruise, stops, stand)
    s, v = 0.0, float(cruise[0])
    out, standing, nxt = [0.0], [], 0
    while s < cfg.length and len(out) < 100 * cfg.length:
        target = float(cruise[np.searchsorted(bounds, s)])
        d = stops[nxt] - s if nxt < len(stops) else np.inf
        target = min(target, np.sqrt(2.0 * cfg.deceleration * max(d, 0.0)))
        if plan is not None:
            target = plan.brake(s, target)
        v = float(np.clip(target, v - cfg.deceleration, v + cfg.acceleration))
        v = max(v, min(cfg.acceleration, d))    # creep up to the stop line, never backwards
        if v >= d:                               # reaches the stop: stand there
            s, v = float(stops[nxt]), 0.0
            first = len(out)
            out.extend([s] * (int(stand[nxt]) + 1))
            standing.append((first, len(out) - 1))
            nxt += 1
            continue
        s += v
        out.append(s)
    return np.array(out), standing


def _lane_is_clear(lane: np.ndarray, lead_s, cross_at: float, t_pass: float, v: float) -> bool:
    """Whether a car crossing the road at road coordinate ``cross_at`` with speed ``v`` (m per
    frame, at the centreline at frame ``t_pass``) meets none of the constant-speed ``lane``
    cars ``(K, 3) = (offset, speed, s0)`` nor the lead cars ``lead_s = [(offset, s(t))]``
    while it is in their lane (every car's ``s`` is monotonic in time)."""
    dt = _CLEARANCE / abs(v)
    off, vl, s0 = lane.T
    t_in = t_pass + off / v
    a, b = s0 + vl * (t_in - dt), s0 + vl * (t_in + dt)
    if np.any((np.minimum(a, b) - _CLEARANCE <= cross_at)
              & (cross_at <= np.maximum(a, b) + _CLEARANCE)):
        return False
    for off, s_of in lead_s:
        t_in = t_pass + off / v
        a, b = s_of(t_in - dt), s_of(t_in + dt)
        if min(a, b) - _CLEARANCE <= cross_at <= max(a, b) + _CLEARANCE:
            return False
    return True


class Traffic:
    """The camera's speed profile and every moving car of a world.

    Attributes:
        s_cam: ``(n_frames,)`` road coordinate of the camera per frame.
        standing: ``(first, last)`` standing frames of each stop.
        cars: the moving cars; ``first_gid`` the gid of the first one's body.
    """

    def __init__(self, layout: Layout, rng: np.random.Generator, first_gid: int) -> None:
        self.layout, cfg = layout, layout.config
        self.config = cfg
        go = rng.uniform(size=len(layout.intersections)) < cfg.stop_probability
        self.stops = layout.intersections[go] - _STOP_BACK
        self.plan = ego_plan(layout)        # None unless a camera-motion field is on
        self.s_cam, self.standing = speed_profile(cfg, rng, self.stops, self.plan)
        self.stop_s = self.stops if self.plan is None else self.plan.stop_s
        tail = max(self.s_cam[-1] - self.s_cam[-2], 0.5) if len(self.s_cam) > 1 else 1.0
        extra = np.arange(1, 2001)
        self._s_ext = np.concatenate([self.s_cam, self.s_cam[-1] + tail * extra])
        self.wobble_phase = rng.uniform(0, 2 * np.pi, 2)
        self._lag_extra = 0.0 if self.plan is None else float(min_lag_gap(self._s_ext))
        self.first_gid = first_gid
        self.cars = self._draw_cars(rng)
        for i, c in enumerate(self.cars):
            c.k, c.gid = i % 255 + 1, first_gid + 2 * i

    @property
    def n_frames(self) -> int:
        return len(self.s_cam)

    def camera_s(self, t) -> np.ndarray:
        """The camera's road coordinate at (fractional) frames ``t``, extended past the drive's
        end at its last speed and before its start at its first."""
        t = np.asarray(t, dtype=np.float64)
        first = self.s_cam[1] - self.s_cam[0] if len(self.s_cam) > 1 else 1.0
        return np.where(t < 0, self.s_cam[0] + first * t,
                        np.interp(t, np.arange(len(self._s_ext)), self._s_ext))

    def _draw_cars(self, rng: np.random.Generator) -> list[MovingCar]:
        cfg, lay, lw = self.config, self.layout, self.config.lane_width
        cars: list[MovingCar] = []
        lanes = [(-0.5 - i) * lw for i in range(lay.lanes)] + [(1.5 + i) * lw
                                                               for i in range(lay.lanes - 1)]
        frames = np.arange(self.n_frames)
        reach = cfg.draw_distance + 60.0
        for off in lanes:
            v = rng.uniform(*cfg.traffic_speed) * (1.0 if off > 0 else -1.0)
            rel = self.s_cam - v * frames              # s0 of a car beside the camera at frame f
            s, s_end = rel.min() - reach, rel.max() + reach
            s += rng.uniform(0, cfg.traffic_spacing)
            while s < s_end:
                cars.append(MovingCar("lane", off, s, v, car_colour(rng, cfg.car_palette),
                                      rng.uniform(0, 1000)))
                s += rng.exponential(cfg.traffic_spacing) + 9.0
        lag = rng.uniform(6.0, 25.0)
        for _ in range(int(rng.integers(cfg.lead_cars[0], cfg.lead_cars[1] + 1))):
            cars.append(MovingCar("lead", lay.camera_offset, 0.0, 0.0,
                                  car_colour(rng, cfg.car_palette),
                                  rng.uniform(0, 1000), lag=lag))
            lag += cfg.stop_frames[1] + rng.uniform(30.0, 60.0) + self._lag_extra
        cars = clear_lane(self, cars, frames)      # lane changes: the camera's lane is free
        lane = np.array([(c.lane_off, c.v, c.s0) for c in cars if c.kind == "lane"]
                        ).reshape(-1, 3)
        lead = [(c.lane_off, lambda t, c=c: float(self.car_s(c, t))) for c in cars
                if c.kind == "lead"]
        stands = {round(float(s), 6): fr for s, fr in zip(self.stop_s, self.standing)}
        for s_i in lay.intersections:
            arrive = float(np.interp(s_i - _STOP_BACK, self.s_cam, frames))
            stand = stands.get(round(float(s_i - _STOP_BACK), 6))
            for direction in (-1.0, 1.0) if rng.uniform() < 0.5 else (rng.choice([-1.0, 1.0]),):
                v = direction * rng.uniform(0.5, 0.8)
                lane_off = 1.6 * direction
                if stand is not None and stand[1] - stand[0] >= 6:
                    t_pass = rng.uniform(stand[0] + 2, stand[1] - 2)
                else:
                    t_pass = arrive - rng.uniform(14.0, 40.0)
                for _ in range(12):           # find a gap in the traffic of every lane
                    if _lane_is_clear(lane, lead, s_i + lane_off, t_pass, v):
                        cars.append(MovingCar("cross", lane_off, -v * t_pass, v,
                                              car_colour(rng, cfg.car_palette),
                                              rng.uniform(0, 1000), cross_s=float(s_i)))
                        break
                    t_pass -= rng.uniform(2.0, 6.0)
        return cars

    def camera_off(self, s) -> np.ndarray:
        """Lateral offset of the camera's path (and the lead cars') at road coordinates ``s``:
        its lane's centre, plus the lane changes' shift (:mod:`.ego`)."""
        s = np.asarray(s, dtype=np.float64)
        base = np.full(s.shape, self.layout.camera_offset)
        return base if self.plan is None else base + self.plan.shift(s)

    def car_s(self, car: MovingCar, frame) -> np.ndarray:
        """Road coordinate of a lane or lead car at (fractional) ``frame``."""
        if car.kind == "lead":
            return self.camera_s(np.asarray(frame, dtype=np.float64) + car.lag) + _LEAD_GAP
        return car.s0 + car.v * np.asarray(frame, dtype=np.float64)

    def camera_pose(self, frame: int) -> np.ndarray:
        """Camera-to-world pose ``(4, 4)`` of the left camera at ``frame``."""
        cfg, s = self.config, float(self.s_cam[frame])
        x, z, psi = self.layout.place(s, self.layout.camera_offset)
        if self.plan is not None:               # lane changes: off the lane centre, turned
            x, z, psi = self.layout.place(s, float(self.camera_off(s)))
            psi += float(self.plan.heading(s))
        phase = self.wobble_phase
        pitch = np.radians(cfg.wobble_pitch) * np.sin(2 * np.pi * s / 37.0 + phase[0])
        roll = np.radians(cfg.wobble_roll) * np.sin(2 * np.pi * s / 23.0 + phase[1])
        cp, sp, cr, sr = np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)
        Rx = np.array([[1.0, 0, 0], [0, cp, -sp], [0, sp, cp]])
        Rz = np.array([[cr, -sr, 0], [sr, cr, 0], [0, 0, 1.0]])
        return rigid(yaw_matrix(psi) @ Rx @ Rz, np.array([x, 0.0, z]))

    def car_pose(self, car: MovingCar, frame: int) -> np.ndarray:
        """Object-to-world pose ``(4, 4)`` of a moving car (origin: centre of its ground print)."""
        lay = self.layout
        if car.kind == "cross":
            x0, z0, psi = lay.place(car.cross_s + car.lane_off, 0.0)
            along = car.s0 + car.v * frame
            x, z = x0 + along * np.cos(psi), z0 - along * np.sin(psi)
            yaw = psi + (np.pi / 2 if car.v > 0 else -np.pi / 2)
        else:
            x, z, psi = lay.place(float(self.car_s(car, frame)), car.lane_off)
            yaw = psi if car.lane_off > 0 else psi + np.pi
            if car.kind == "lead" and self.plan is not None:    # it follows the camera's path
                s = float(self.car_s(car, frame))
                x, z, psi = lay.place(s, float(self.camera_off(s)))
                yaw = psi + float(self.plan.heading(s))
        return rigid(yaw_matrix(yaw), np.array([x, lay.ground_y, z]))

    def road_s(self, car: MovingCar, frame: int) -> float:
        """Road coordinate of a car (cross cars: their cross street's), for culling."""
        return car.cross_s if car.kind == "cross" else float(self.car_s(car, frame))
