"""Car silhouettes (``WorldConfig.car_shape``, off by default): the two-box car made real.

:func:`.layout.car_parts` builds a car of two boxes, a body 0-0.95 m and a cabin 0.95-1.45 m
above the ground. With ``car_shape`` on, :func:`shape_cars` replaces every such pair (parked cars
in the static primitives, moving cars in each frame's scene) by the parts of a real silhouette,
heights in metres above the ground, lengths in fractions of the car's length ``L``:

* a lower body 0.15-0.8 m (0.2-0.9 m for vans), the whole length, carrying the lamps, grille,
  number plates and the painted wheels (:func:`.materials.box_albedo`); the bonnet is its top;
* a rear deck on it, up to the cab's sill (0.95 m; vans 1.05 m), from the windscreen's foot to
  the boot lid (sedans) or the tail (hatchbacks, vans): the boot is higher than the bonnet;
* a cab of window glass with pillars (sides, front, back), set back, up to the roof (1.44 m;
  vans 1.85 m), and a lower glass step before it (the windscreen's slope, two steps) and
  behind it on sedans (the rear window);
* four tyres, boxes 0.22 m wide 0-0.35 m high (vans 0.4 m), 0.1 m inside the body's sides:
  below the body's sill, with the road showing between them.

The variant (sedan 0.45, hatchback 0.35, van 0.2) comes from the car's plate seed, which the
world already draws, so no random draw changes. Every part is a yaw-oriented box of the ray
caster, rigid with its car: the parts of the body share the body's id (gid), those of glass the
cabin's (gid + 1), and all the car's object index, so the object masks and the exact ground
truth (depth, disparity, flow, occlusion) hold as for the two-box car.
"""
from __future__ import annotations

import numpy as np

from .layout import BOX, CAR_BODY, CAR_CABIN, Builder, Prims, yaw_matrix

__all__ = ["BODY", "DECK", "GLASS", "STEP", "TYRE", "SEDAN", "HATCHBACK", "VAN", "car_variant",
           "car_profile", "shape_cars"]

#: kinds of the shaped parts, in ``param[:, 2]`` (0: a part of a two-box car): the lower body,
#: the rear deck, the cab's glass (paint on its roof), a glass step (glass on top too), a tyre
BODY, DECK, GLASS, STEP, TYRE = 1, 2, 3, 4, 5
SEDAN, HATCHBACK, VAN = range(3)


def car_variant(plate: float) -> int:
    """The car's variant (sedan, hatchback, van: shares 0.45, 0.35, 0.2) from its plate seed
    (a number in [0, 1000))."""
    u = (plate * 0.6180339887) % 1.0
    return SEDAN if u < 0.45 else HATCHBACK if u < 0.8 else VAN


def car_profile(variant: int, length: float) -> list[tuple[int, int, float, float, float, float,
                                                           float, float]]:
    """The parts of a car of ``variant`` and ``length`` (m): ``(material, kind, z0, z1, y0, y1,
    half width, x)`` with ``z`` along the car (m, + = front, 0 = its centre), ``y`` the height
    above the ground (m) and ``x`` the part's centre across the car (m, + = right)."""
    L = length
    clear, sill, roof, belt = (0.2, 1.05, 1.85, 0.9) if variant == VAN else (0.15, 0.95, 1.44,
                                                                             0.8)
    wheel = 0.5 * L - 0.8
    parts = [(CAR_BODY, BODY, -0.5 * L, 0.5 * L, clear, belt, 0.9, 0.0)]
    parts += [(CAR_BODY, TYRE, z - 0.3, z + 0.3, 0.0, clear + 0.2, 0.11, x)
              for z in (wheel, -wheel) for x in (-0.69, 0.69)]
    if variant == SEDAN:
        parts += [(CAR_BODY, DECK, -0.5 * L + 0.04, 0.24 * L, belt, sill, 0.88, 0.0),
                  (CAR_CABIN, GLASS, -0.26 * L, 0.12 * L, sill, roof, 0.78, 0.0),
                  (CAR_CABIN, STEP, 0.12 * L, 0.2 * L, sill, sill + 0.22, 0.8, 0.0),
                  (CAR_CABIN, STEP, -0.34 * L, -0.26 * L, sill, sill + 0.2, 0.8, 0.0)]
    elif variant == HATCHBACK:
        parts += [(CAR_BODY, DECK, -0.5 * L + 0.02, 0.22 * L, belt, sill, 0.88, 0.0),
                  (CAR_CABIN, GLASS, -0.47 * L, 0.1 * L, sill, roof, 0.78, 0.0),
                  (CAR_CABIN, STEP, 0.1 * L, 0.19 * L, sill, sill + 0.24, 0.8, 0.0)]
    else:
        parts += [(CAR_BODY, DECK, -0.5 * L + 0.02, 0.3 * L, belt, sill, 0.9, 0.0),
                  (CAR_CABIN, GLASS, -0.49 * L, 0.2 * L, sill, roof, 0.86, 0.0),
                  (CAR_CABIN, STEP, 0.2 * L, 0.28 * L, sill, sill + 0.3, 0.88, 0.0)]
    return parts


def _add_shaped(b: Builder, prims: Prims, i: int) -> int:
    """Add the shaped parts of the car whose body is primitive ``i`` (its cabin: ``i + 1``) to
    ``b``; returns their number."""
    centre, yaw, half = prims.centre[i], float(prims.yaw[i]), prims.half[i]
    ground = centre[1] + half[1]                          # y is down: the body's bottom
    length, plate = 2.0 * half[2], float(prims.param[i, 0])
    R = yaw_matrix(yaw)
    parts = car_profile(car_variant(plate), length)
    for mat, kind, z0, z1, y0, y1, hx, x in parts:
        c = centre + R @ np.array([x, 0.0, 0.5 * (z0 + z1)])
        c[1] = ground - 0.5 * (y0 + y1)
        b.add(BOX, c, yaw, (hx, 0.5 * (y1 - y0), 0.5 * (z1 - z0)), mat, prims.colour[i],
              (plate, y0, kind, 0.0), obj=int(prims.obj[i]),
              gid=int(prims.gid[i] if mat == CAR_BODY else prims.gid[i + 1]))
    return len(parts)


def shape_cars(prims: Prims) -> Prims:
    """``prims`` with every two-box car (a :data:`CAR_BODY` box of a two-box car, then its
    :data:`CAR_CABIN` box) replaced by its shaped parts (module docstring), in its place; the
    other primitives unchanged and in their order. ``param`` of a part: plate seed, the part's
    bottom height above the ground (m), its kind (:data:`BODY` ...), 0."""
    n = len(prims.kind)
    body = np.flatnonzero((prims.mat == CAR_BODY) & (prims.param[:, 2] == 0))
    if body.size == 0:
        return prims
    if body[-1] + 1 >= n or np.any(prims.mat[body + 1] != CAR_CABIN):
        raise ValueError("shape_cars: every car body must be followed by its cabin")
    b, key = Builder(), []
    for i in body.tolist():
        count = _add_shaped(b, prims, i)
        key.append(i + np.arange(1, count + 1) / (count + 1))     # between i and i + 2
    keep = np.ones(n, bool)
    keep[body] = keep[body + 1] = False
    others = np.flatnonzero(keep)
    order = np.argsort(np.concatenate([others.astype(float)] + key), kind="stable")
    return Prims.concat([prims.take(others), b.build()]).take(order)
