"""Tree crowns of clustered foliage (``WorldConfig.tree_crowns = "clusters"``, off by default).

A real tree's crown is not a ball: it is clumps of leaves with gaps between them, where the sky
and the street behind show through, and branches in the gaps. :func:`cluster_crowns` replaces
each crown sphere of :mod:`.layout` (radius ``r``, on a trunk) by

* 5-12 spheres of radius 0.35-0.55 ``r`` (each its own shade of the crown's green, 0.85-1.12),
  their centres 0.3-0.95 ``r`` from the crown's centre in random directions (the upper half
  favoured, nothing below 1.2 m above the ground), so the clumps overlap in places and leave
  gaps in others;
* a trunk extension (0.7 of the trunk's width) from the trunk's top to the crown's centre and
  2-3 horizontal branches (0.07-0.12 m thick) from it out towards clumps.

They are drawn from a generator of their own, ``default_rng([seed, TREE_STREAM])``, so the rest
of the world is unchanged; the spheres share the crown's id (gid), the branches the trunk's, so
every other primitive keeps its id. All are spheres and yaw-oriented boxes of the ray caster,
static and rigid: the exact ground truth holds on them.
"""
from __future__ import annotations

import numpy as np

from .layout import BOX, CROWN, SPHERE, TRUNK, Builder, Prims

__all__ = ["TREE_STREAM", "cluster_crowns"]

#: second seed word of the trees' own generator, ``default_rng([seed, TREE_STREAM])``
TREE_STREAM = 0x7EE5
_MIN_HEIGHT = 1.2          # metres above the ground: no clump hangs lower


def _add_cluster(b: Builder, rng: np.random.Generator, crown: tuple, trunk: tuple | None,
                 ground: float) -> None:
    """Add the clumps and branches of one crown (``crown``, ``trunk``: their ``(centre, half,
    colour, gid)``, or no trunk; ``ground``: the ground's y, m) to ``b``."""
    centre, half, colour, gid = crown
    r, n = float(half[0]), int(rng.integers(5, 13))
    d = rng.normal(size=(n, 3))
    d[:, 1] = -np.abs(d[:, 1]) * rng.choice([1.0, -0.6], n, p=(0.7, 0.3))   # y down: up
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    radius = r * rng.uniform(0.35, 0.55, n)
    offset = d * (r * rng.uniform(0.3, 0.95, n) - 0.4 * radius)[:, None]
    pos = centre + offset
    pos[:, 1] = np.minimum(pos[:, 1], ground - _MIN_HEIGHT - radius)
    shade = rng.uniform(0.85, 1.12, n)
    for p, rad, k in zip(pos, radius, shade):
        b.add(SPHERE, p, 0.0, (rad, rad, rad), CROWN, np.clip(colour * k, 0, 1), gid=gid)
    if trunk is None:
        return
    t_centre, t_half, t_colour, t_gid = trunk
    top = t_centre[1] - t_half[1]
    w = 0.7 * float(t_half[0])
    if top > centre[1] + 0.1:                              # a stem up into the crown
        b.add(BOX, (t_centre[0], 0.5 * (top + centre[1]), t_centre[2]), 0.0,
              (w, 0.5 * (top - centre[1]), w), TRUNK, t_colour, gid=t_gid)
    m = int(rng.integers(2, 4))
    for j in rng.choice(n, m, replace=False):
        dx, dz = pos[j, 0] - t_centre[0], pos[j, 2] - t_centre[2]
        reach = float(np.hypot(dx, dz)) - 0.5 * radius[j]
        if reach < 0.3:
            continue
        y = float(np.clip(pos[j, 1] + 0.3 * radius[j], centre[1], top))
        th = rng.uniform(0.035, 0.06)
        u = np.array([dx, dz]) / np.hypot(dx, dz)
        b.add(BOX, (t_centre[0] + 0.5 * reach * u[0], y, t_centre[2] + 0.5 * reach * u[1]),
              float(np.arctan2(dx, dz)), (th, th, 0.5 * reach), TRUNK, t_colour, gid=t_gid)


def cluster_crowns(prims: Prims, seed: int) -> Prims:
    """``prims`` with every crown sphere replaced by clumps and branches (module docstring), in
    its place; the other primitives unchanged and in their order. A crown's trunk is the
    :data:`TRUNK` box right before it (as :mod:`.layout` builds trees)."""
    crowns = np.flatnonzero((prims.mat == CROWN) & (prims.kind == SPHERE))
    if crowns.size == 0:
        return prims
    rng = np.random.default_rng([seed, TREE_STREAM])
    b, key = Builder(), []
    for i in crowns.tolist():
        crown = (prims.centre[i], prims.half[i], prims.colour[i], int(prims.gid[i]))
        j = i - 1
        trunk = (prims.centre[j], prims.half[j], prims.colour[j], int(prims.gid[j])) \
            if j >= 0 and prims.mat[j] == TRUNK else None
        ground = (prims.centre[j, 1] + prims.half[j, 1]) if trunk is not None \
            else prims.centre[i, 1] + 4.0 * prims.half[i, 0]
        before = len(b.rows)
        _add_cluster(b, rng, crown, trunk, ground)
        count = len(b.rows) - before
        key.append(i + np.arange(1, count + 1) / (count + 1))      # between i and i + 1
    keep = np.ones(len(prims.kind), bool)
    keep[crowns] = False
    others = np.flatnonzero(keep)
    order = np.argsort(np.concatenate([others.astype(float)] + key), kind="stable")
    return Prims.concat([prims.take(others), b.build()]).take(order)
