"""Variety of the camera's own motion (opt-in): creeping, long standing stretches, lane changes.

``WorldConfig.camera_creep``, ``parked_stretches`` and ``lane_changes`` are probabilities per
stretch of road (the stretches of constant cruise speed of :func:`.motion.speed_profile`); all 0
by default, and then nothing here is used. The plan is drawn from a generator of its own
(``default_rng([seed, EGO_STREAM])``), so the rest of the world keeps its random draws:

* **creep**: the first 8-25 m of a stretch at 0.1-0.4 m/frame; the camera brakes for it in
  advance (``deceleration``), so it does creep there (nearly static pairs with a small baseline);
* **parked**: a stop of 20-60 standing frames at the start of a stretch that lies 30 m or more
  from every cross street (zero ego-motion while the traffic and the people move);
* **lane change** (avenues only): 5-20 m into a stretch the camera moves smoothly (a cubic
  smoothstep over 35-50 m) to the neighbouring lane, drives there 20-60 m and moves back, never
  within 20 m of a cross street. Its heading turns with the path's slope, so the poses stay
  those of a car; cars of the neighbouring lane that would meet it (or the lead cars, which
  follow its path) are taken off the road.

The stereo ground truth stays exact: the camera's poses remain rigid, ``T12`` and the flow are
computed from them as before.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .config import WorldConfig
    from .layout import Layout

__all__ = ["EGO_STREAM", "EgoPlan", "ego_plan"]

#: second seed word of the camera-motion plan's generator, ``default_rng([seed, EGO_STREAM])``
EGO_STREAM = 0xE60


def ego_plan(layout: "Layout") -> "EgoPlan | None":
    """The plan of a world whose config switches any camera-motion variety on, else None."""
    cfg = layout.config
    if cfg.camera_creep > 0 or cfg.parked_stretches > 0 or cfg.lane_changes > 0:
        return EgoPlan(layout)
    return None


def _smooth(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _smooth_slope(x: np.ndarray) -> np.ndarray:
    return np.where((x > 0) & (x < 1), 6.0 * x * (1.0 - x), 0.0)


class EgoPlan:
    """The creeping segments, parked stops and lane changes of a drive (module docstring).

    Attributes:
        creep: ``(start, speed)`` of each creeping segment (m, m/frame).
        changes: ``(a, l1, c, l2)`` of each lane change: over to the neighbouring lane on
            ``[a, a + l1]``, back on ``[c, c + l2]`` (road coordinates, m).
        stop_s: road coordinates of every stop (the cross streets' and the parked ones).
    """

    def __init__(self, layout: "Layout") -> None:
        self.layout, self.config = layout, layout.config
        self.rng = np.random.default_rng([self.config.seed, EGO_STREAM])
        self.creep: list[tuple[float, float]] = []
        self.changes: list[tuple[float, float, float, float]] = []
        self.stop_s = np.zeros(0)

    def apply(self, bounds: np.ndarray, cruise: np.ndarray, stops: np.ndarray,
              stand: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The stretches' ``bounds`` and ``cruise`` speeds with the creeping segments split
        off, and the ``stops`` with their ``stand`` frames with the parked stops merged in;
        draws the lane changes of the stretches."""
        cfg, rng, ints = self.config, self.rng, self.layout.intersections
        starts = np.concatenate([[0.0], bounds])
        new_b, new_c, extra_s, extra_n = [], [], [], []
        for i, (s0, v) in enumerate(zip(starts, cruise)):
            end = starts[i + 1] if i + 1 < len(starts) else np.inf
            if rng.uniform() < cfg.camera_creep:
                length, speed = rng.uniform(8.0, 25.0), rng.uniform(0.1, 0.4)
                if s0 + length < end:
                    new_b.append(s0 + length)
                    new_c.append(speed)
                    self.creep.append((float(s0), float(speed)))
            new_b.append(end)
            new_c.append(v)
            far = np.all(np.abs(ints - s0) > 30.0) and np.all(np.abs(stops - s0) > 30.0)
            if rng.uniform() < cfg.parked_stretches and i > 0 and far:
                extra_s.append(s0)
                extra_n.append(int(rng.integers(20, 61)))
            if rng.uniform() < cfg.lane_changes and self.layout.lanes == 2:
                self._lane_change(s0, end)
        order = np.argsort(np.concatenate([stops, extra_s]), kind="stable")
        self.stop_s = np.concatenate([stops, extra_s])[order]
        stand = np.concatenate([stand, np.array(extra_n, dtype=stand.dtype)])[order]
        return np.array(new_b[:-1]), np.array(new_c), self.stop_s, stand

    def _lane_change(self, s0: float, end: float) -> None:
        """Draw a lane change starting in the stretch ``[s0, end)``, moved past a cross street
        that it would come within 20 m of (up to three times), if it then fits before the
        drive's end and after the previous change."""
        rng, ints = self.rng, self.layout.intersections
        a, l1, stay, l2 = (s0 + rng.uniform(5.0, 20.0), rng.uniform(35.0, 50.0),
                           rng.uniform(20.0, 60.0), rng.uniform(35.0, 50.0))
        after = self.changes[-1][2] + self.changes[-1][3] + 10.0 if self.changes else -np.inf
        for _ in range(3):
            stop = a + l1 + stay + l2
            hit = ints[(ints > a - 20.0) & (ints < stop + 20.0)]
            if hit.size == 0:
                break
            a = float(hit.max()) + 20.0 + rng.uniform(0.0, 10.0)
        if hit.size == 0 and a >= after and a < end and stop < self.config.length + 100.0:
            self.changes.append((float(a), float(l1), float(a + l1 + stay), float(l2)))

    def brake(self, s: float, target: float) -> float:
        """The speed limit ``target`` lowered so the camera reaches each creeping segment ahead
        at its speed (braking at ``deceleration``)."""
        dec = self.config.deceleration
        for start, speed in self.creep:
            if start > s:
                target = min(target, float(np.sqrt(speed ** 2 + 2.0 * dec * (start - s))))
        return target

    def shift(self, s) -> np.ndarray:
        """The camera path's lateral shift from its lane at road coordinates ``s`` (m)."""
        s = np.asarray(s, dtype=np.float64)
        out = np.zeros(s.shape)
        for a, l1, c, l2 in self.changes:
            out += self.config.lane_width * (_smooth((s - a) / l1) - _smooth((s - c) / l2))
        return out

    def heading(self, s) -> np.ndarray:
        """The camera path's heading relative to the road (rad) at ``s``: ``atan(shift')``."""
        s = np.asarray(s, dtype=np.float64)
        slope = np.zeros(s.shape)
        for a, l1, c, l2 in self.changes:
            slope += self.config.lane_width * (_smooth_slope((s - a) / l1) / l1
                                               - _smooth_slope((s - c) / l2) / l2)
        return np.arctan(slope)


def min_lag_gap(s_ext: np.ndarray, metres: float = 8.0) -> int:
    """The fewest frames ``d`` over which the camera (``s_ext`` per frame) always travels at
    least ``metres``, plus one (lags are fractional): lead cars ``d`` frames apart never come
    closer than ``metres``."""
    for d in range(1, len(s_ext)):
        if np.min(s_ext[d:] - s_ext[:-d]) >= metres:
            return d + 1
    return len(s_ext)


def clear_lane(traffic, cars: list, frames: np.ndarray) -> list:
    """``cars`` without the lane cars that would meet the camera or a lead car while these are
    in their lane (lane changes): closer than 8 m along and 2 m across at some frame."""
    plan = traffic.plan
    if plan is None or not plan.changes:
        return cars
    paths = [traffic.s_cam] + [traffic.car_s(c, frames) for c in cars if c.kind == "lead"]
    keep = []
    for c in cars:
        if c.kind == "lane":
            s = traffic.car_s(c, frames)
            if any(np.any((np.abs(p - s) < 8.0)
                          & (np.abs(traffic.camera_off(p) - c.lane_off) < 2.0)) for p in paths):
                continue
        keep.append(c)
    return keep
