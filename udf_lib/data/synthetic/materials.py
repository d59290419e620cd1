"""Materials: the albedo of every surface, a function of its own surface coordinates.

Each material is structure (geometry-like patterns: markings, tiles, bricks, windows, wheels,
plates) plus stochastic texture at several octaves (:func:`texture.fbm`), every amplitude scaled
by ``texture_contrast``; all of it is pre-filtered by the pixel footprint ``rho`` (metres per
pixel on the surface), so detail reaches down to the pixel near the camera and fades to its mean
far away. Values are display-referred albedos in [0, 1] (``(3, N)`` float32); the renderer turns
them linear and lights them (:mod:`.light`).

* ground: asphalt with grain, blotches, repaired patches, cracks, tyre tracks and worn
  markings (``asphalt_grain``: fine, even grain instead of the blotches); parking strip with
  bays; stone kerb; paving slabs with grout; grass with earth;
* buildings: brick, plaster or concrete facades with window frames, glass with (view-
  independent) sky reflections and curtains, sills, shop fronts with signs, roofs;
* cars: paint with dirt, panel seams, wheels with rims, lights, grille and number plates; cabin
  glass (``car_shape``: the parts of :mod:`.cars`, tyres); tree trunks with bark, foliage on
  crowns and hedges, metal poles;
* street furniture: printed sign plates, bollards, banded posts, lamp heads (:mod:`.furniture`);
* the backdrop: textured hills and a sky with clouds (self-lit, not shaded; ``sky_exposure``
  scales the sky).
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .cars import BODY, STEP, TYRE
from .furniture import fixture_albedo, sign_albedo
from .layout import BUILDING, CAR_BODY, CAR_CABIN, FIXTURE, HEDGE, POLE, SIGN, TRUNK
from .texture import cells, fbm, hash01, lines, value_noise

if TYPE_CHECKING:
    from .world import World

__all__ = ["ground_albedo", "box_albedo", "crown_albedo", "backdrop_colour"]

_F = np.float32


def _rgb(*c: float) -> np.ndarray:
    return np.array(c, _F)[:, None]


def _mix(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``a (1 - w) + b w`` with ``w`` ``(N,)`` broadcast over the colour axis."""
    return a + (b - a) * w[None]


def ground_albedo(world: "World", x: np.ndarray, z: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """Road, markings, parking strip, kerb, sidewalk, cross streets and grass: ``(3, N)``."""
    lay = world.layout
    s, off = lay.road.coords(x, z)
    a = np.abs(off)
    ints = lay.intersections
    pos = np.searchsorted(ints, s)
    gap = np.minimum(np.abs(s - ints[np.clip(pos - 1, 0, len(ints) - 1)]),
                     np.abs(s - ints[np.clip(pos, 0, len(ints) - 1)]))
    cross = (gap < 4.5) & (a >= lay.road_edge)
    paved = (a < lay.walk_edge) | cross
    out = np.empty((3, x.size), _F)
    p, g = np.flatnonzero(paved), np.flatnonzero(~paved)
    out[:, p] = _paved(world, s[p], off[p], a[p], cross[p], rho[p])
    out[:, g] = _grass(world, x[g], z[g], rho[g])
    return out


def _paved(world: "World", s, off, a, cross, rho) -> np.ndarray:
    """Asphalt (grain, blotches, repaired patches, cracks, tyre tracks), worn markings, parking
    bays, kerb stones and paving slabs, at road coordinates ``(s, off)``, ``a = |off|``. Each
    pattern is computed on the points of its own surface only."""
    lay, tc, seed = world.layout, world.config.texture_contrast, world.texture_seed
    lw = world.config.lane_width
    grain = fbm(s, off, rho, 0.5, 6, seed + 1, gain=0.85)
    blotch = fbm(s, off, rho, 9.0, 2, seed + 2)
    tone = np.empty(s.shape, _F)
    asphalt = np.flatnonzero((a < lay.park_edge) | cross)
    sa, oa, aa, ra = s[asphalt], off[asphalt], a[asphalt], rho[asphalt]
    patch = np.clip((cells(sa, oa, 3.5, 1.7, ra, seed + 3) - 0.84) * 25.0, 0.0, 1.0)
    crack_n = value_noise(sa / 1.9 + 17.0, oa / 1.9 + 5.0)
    crack = np.clip(1.0 - np.abs(crack_n - 0.5) / 0.012, 0, 1) * np.clip(2.0 - ra / 0.04, 0, 1)
    lane_pos = np.mod(aa, lw) - 0.5 * lw
    tracks = np.exp(-((np.abs(lane_pos) - 0.8) / 0.3) ** 2) * (aa < lay.road_edge)
    if world.config.asphalt_grain > 0:
        t = world.asphalt_tone * (1 + tc * _fine_asphalt(world, sa, oa, ra, grain[asphalt],
                                                         blotch[asphalt], patch, crack, tracks))
    else:
        t = world.asphalt_tone * (1 + tc * (0.5 * grain[asphalt] + 0.3 * blotch[asphalt]
                                            - 0.2 * patch - 0.4 * crack - 0.12 * tracks))
    marked = np.flatnonzero(~cross[asphalt])            # markings: not on the cross streets
    sm, om, am, rm = sa[marked], oa[marked], aa[marked], ra[marked]
    wear = np.clip(0.8 + tc * 0.6 * fbm(sm, om, rm, 1.2, 2, seed + 4), 0.2, 1.0)
    centre = lines(om, 1e4, 0.2, rm)
    edge = lines(am - (lay.road_edge - 0.25), 1e4, 0.15, rm)
    dash = lines(am - lw, 1e4, 0.14, rm) * lines(sm - 1.75, 9.0, 3.5, rm) * (lay.lanes > 1)
    bays = lines(sm, 5.8, 0.12, rm) * (am >= lay.road_edge)
    mark = np.clip(centre + edge + dash + bays, 0, 1) * wear
    t[marked] += (0.82 - t[marked]) * mark
    tone[asphalt] = t
    kerb = np.flatnonzero((a >= lay.park_edge) & (a < lay.kerb_edge) & ~cross)
    tone[kerb] = 0.6 * (1 + tc * (0.1 * grain[kerb] - 0.3 * lines(s[kerb], 1.0, 0.02, rho[kerb])))
    walk = (a >= lay.kerb_edge) & ~cross
    w = np.flatnonzero(walk)
    sw, ow, rw = s[w], off[w], rho[w]
    slab = cells(sw, ow, 0.4, 0.4, rw, seed + 5, stagger=0.5)
    grout = np.maximum(lines(ow, 0.4, 0.015, rw), lines(sw + 0.2 * np.floor(ow / 0.4), 0.4,
                                                        0.015, rw))
    tone[w] = world.paving_tone * (1 + tc * (0.35 * (slab - 0.5) + 0.25 * grain[w]
                                             + 0.15 * blotch[w] - 0.5 * grout))
    warm = np.where(walk, _F(0.96), _F(1.0))
    return np.stack([tone, tone * warm, tone * warm * warm + 0.01]).astype(_F)


def _fine_asphalt(world: "World", s, off, rho, grain, blotch, patch, crack, tracks):
    """The asphalt's relative tone variation (before ``texture_contrast``) with
    ``asphalt_grain = w`` in (0, 1]: the original mix (``grain`` 0.5 m and finer, ``blotch``
    9 m, repaired ``patch`` es, ``crack`` s, tyre ``tracks``) weighted ``1 - w``, and fine even
    grain (chippings of 16 cm down to 2 cm, low amplitude), a third of the cracks and faint
    tyre tracks weighted ``w``."""
    w = world.config.asphalt_grain
    chips = fbm(s, off, rho, 0.16, 4, world.texture_seed + 9, gain=0.8)
    old = 0.5 * grain + 0.3 * blotch - 0.2 * patch - 0.4 * crack - 0.12 * tracks
    fine = 0.3 * chips + 0.08 * grain - 0.15 * crack - 0.05 * tracks
    return (1 - w) * old + w * fine


def _grass(world: "World", x, z, rho) -> np.ndarray:
    """Grass with blades, meadow patches and bare earth, at world ``(x, z)``."""
    tc, seed = world.config.texture_contrast, world.texture_seed
    blades = fbm(x, z, rho, 0.4, 5, seed + 6, gain=0.85)
    meadow = fbm(x, z, rho, 14.0, 3, seed + 7)
    earth = np.clip((fbm(x, z, rho, 6.0, 2, seed + 8) - 0.35) * 4.0, 0.0, 1.0)
    green = _mix(world.grass_colour[:, None].astype(_F), _rgb(0.42, 0.36, 0.27), earth)
    return green * (1 + tc * (0.8 * blades + 0.3 * meadow))[None]


def _glass(la: np.ndarray, lb: np.ndarray, rho: np.ndarray, seed: int, tc: float) -> np.ndarray:
    """Dark glass with a view-independent reflection of a bright sky above a darker street."""
    refl = np.clip(0.2 + 0.18 * fbm(la + 0.6 * lb, lb, rho, 3.0, 4, seed, gain=0.6) * tc, 0, 1)
    return np.stack([refl * 0.8, refl * 0.9, refl * 1.05])


def _facade(la, lb, col, kind, rho, seed, tc):
    """Wall colour of brick (0), plaster (1) or concrete (2) facades."""
    stain = fbm(la, lb, rho, 3.0, 3, seed + 10)
    streak = fbm(la, lb, rho, 0.5, 2, seed + 11, stretch=6.0)
    grain = fbm(la, lb, rho, 0.25, 4, seed + 12, gain=0.85)
    out = col * (1 + tc * (0.2 * stain + 0.15 * streak + 0.3 * grain))[None]
    b = np.flatnonzero(kind == 0)
    if b.size:
        la_b, lb_b, rho_b = la[b], lb[b], rho[b]
        bt = cells(la_b, lb_b, 0.24, 0.075, rho_b, seed + 13, stagger=0.5)
        row = np.floor(lb_b / 0.075)
        mortar = np.maximum(lines(lb_b, 0.075, 0.012, rho_b),
                            lines(la_b + 0.12 * np.mod(row, 2), 0.24, 0.012, rho_b))
        brick = col[:, b] * (1 + tc * 0.45 * (bt - 0.5))[None]
        brick = _mix(brick, _rgb(0.72, 0.7, 0.66), mortar * tc)
        out[:, b] = brick * (1 + tc * 0.08 * stain[b])[None]
    c = np.flatnonzero(kind == 2)
    if c.size:
        panel = cells(la[c], lb[c], 3.0, 1.5, rho[c], seed + 14)
        seam = np.maximum(lines(la[c], 3.0, 0.03, rho[c]), lines(lb[c], 1.5, 0.03, rho[c]))
        out[:, c] = out[:, c] * (1 + tc * (0.12 * (panel - 0.5) - 0.4 * seam))[None]
    return out


def _building(la, lb, face, half, col, param, gid, rho, seed, tc):
    wc, style, kind = param[:, 0], param[:, 1], param[:, 2]
    top = 2 * half[:, 1]
    fa, fl = la / wc, (lb - 3.4) / 3.0
    cell_a, cell_f = np.floor(fa), np.floor(fl)
    fa, ff = fa - cell_a, fl - cell_f
    wall = _facade(la + param[:, 3], lb, col, kind, rho, seed, tc)   # own patch of texture
    upper = (lb > 3.4) & (lb < top - 1.0)
    window = (fa > 0.22) & (fa < 0.78) & (ff > 0.25) & (ff < 0.8) & upper
    fw = 0.07 / (wc * 1.0)                                   # frame width in cell units
    inner = (fa > 0.22 + fw) & (fa < 0.78 - fw) & (ff > 0.25 + 0.07 / 3) & (ff < 0.8 - 0.07 / 3)
    frame_col = np.where(hash01(seed + 15, gid) < 0.6, _F(0.85), _F(0.25))
    sill = (ff > 0.2) & (ff < 0.25) & (fa > 0.19) & (fa < 0.81) & upper
    cornice = (style >= 2) & (ff < 0.07) & (lb > 3.4)
    pillar = (style == 1) & (fa < 0.06)
    shop_a = la / (2 * wc) - np.floor(la / (2 * wc))
    shop = (lb > 0.4) & (lb < 2.7) & (shop_a > 0.1) & (shop_a < 0.85)
    shop_frame = shop & ~((lb > 0.48) & (lb < 2.62) & (shop_a > 0.11) & (shop_a < 0.84))
    sign = (lb > 2.85) & (lb < 3.3) & (shop_a > 0.1) & (shop_a < 0.85) \
        & (hash01(seed + 19, np.floor(la / (2 * wc)), gid) < 0.7)
    sign_col = np.stack([hash01(seed + 20 + c, np.floor(la / (2 * wc)), gid) * 0.8 + 0.1
                         for c in range(3)])
    out = np.where((cornice | pillar)[None], wall * 0.75, wall)
    out = np.where((lb < 3.4)[None], wall * 0.82, out)
    out = np.where(sill[None], _rgb(0.78, 0.76, 0.72), out)
    out = np.where(window[None], frame_col[None], out)
    pane = np.flatnonzero(inner | shop)                        # glass: computed where seen
    glass = _glass(la[pane], lb[pane], rho[pane], seed + 16, tc)
    curtain = (hash01(seed + 17, cell_a[pane], cell_f[pane], gid[pane]) < 0.35) \
        & (ff[pane] > 0.52) & inner[pane]
    glass = np.where(curtain[None], _rgb(0.55, 0.5, 0.42) * (0.8 + 0.3 * hash01(
        seed + 18, cell_a[pane], cell_f[pane], gid[pane]))[None], glass)
    out[:, pane] = glass
    out = np.where(shop_frame[None], _rgb(0.2, 0.2, 0.22), out)
    out = np.where(sign[None], sign_col, out)
    out = np.where((lb > top - 0.4)[None], wall * 0.6, out)
    roof = _rgb(0.3, 0.3, 0.32) * (1 + tc * 0.2 * fbm(la, lb, rho, 2.0, 4, seed + 23))[None]
    return np.where((face != 1)[None], out, roof)


def _car_body(la, lb, face, sign, lx, lz, half, col, param, rho, seed, tc):
    hx, hz = half[:, 0], half[:, 2]
    dirt = np.clip((0.6 - lb) / 0.4, 0, 1) * np.clip(0.5 + fbm(la, lb, rho, 0.6, 4, seed + 30),
                                                     0, 1)
    out = _mix(col, _rgb(0.35, 0.32, 0.28), 0.6 * tc * dirt)
    seam = (face == 0) & (lb > 0.3) & (lines(lz, 1e4, 0.02, rho) + lines(np.abs(lz) - 1.1, 1e4,
                                                                         0.02, rho) > 0.5)
    out = np.where(seam[None], out * 0.55, out)
    out = np.where((lb < 0.25)[None], _rgb(0.05, 0.05, 0.05), out)
    # wheels on the sides: tyre, rim, hub
    wz = np.where(lz > 0, hz - 0.8, -(hz - 0.8))
    r = np.sqrt((lz - wz) ** 2 + (lb - 0.33) ** 2)
    side = face == 0
    spokes = 0.5 + 0.15 * np.cos(5 * np.arctan2(lb - 0.33, lz - wz))
    out = np.where((side & (r < 0.33))[None], _rgb(0.06, 0.06, 0.06), out)
    out = np.where((side & (r < 0.2))[None], (spokes * np.ones_like(r))[None].repeat(3, 0), out)
    out = np.where((side & (r < 0.06))[None], _rgb(0.3, 0.3, 0.3), out)
    # front and back: lamps, grille, number plate with characters
    end = face == 2
    lamp = end & (np.abs(lx) > 0.5 * hx) & (np.abs(lx) < 0.85 * hx) & (lb > 0.55) & (lb < 0.72)
    lamp_col = np.where(sign > 0, _rgb(0.95, 0.92, 0.75), _rgb(0.75, 0.1, 0.08))
    grille = end & (sign > 0) & (np.abs(lx) < 0.42 * hx) & (lb > 0.5) & (lb < 0.72)
    grille_col = _rgb(0.12, 0.12, 0.13) * (1 + 0.8 * lines(lb, 0.05, 0.015, rho))[None]
    plate = end & (np.abs(lx) < 0.26) & (lb > 0.3) & (lb < 0.42)
    chars = (np.abs(lx) < 0.22) & (lb > 0.32) & (lb < 0.4) \
        & (cells(lx + param[:, 0], lb, 0.03, 0.02, rho, seed + 31) > 0.55)
    out = np.where(lamp[None], lamp_col, out)
    out = np.where(grille[None], grille_col, out)
    out = np.where(plate[None], _rgb(0.9, 0.9, 0.86), out)
    return np.where((plate & chars)[None], _rgb(0.08, 0.08, 0.1), out)


def _shaped_car(mat, la, lb, face, sign, lx, lz, half, col, param, rho, seed, tc):
    """Albedo of the parts of shaped cars (:mod:`.cars`; ``param[:, 1]`` the part's bottom
    height above the ground, m, ``param[:, 2]`` its kind): the lower body as a two-box car's
    body at the same heights above the ground, paint on the deck and the roof, tyres, and glass
    with pillars at the cab's edges (0.07 m on the sides, 0.09 m at the front and back)."""
    kind = param[:, 2]
    if mat == CAR_CABIN:
        hx, hz = half[:, 0], half[:, 2]
        pillar = ((face == 0) & ((np.abs(lz) > hz - 0.07) | ((hz > 0.7) & (np.abs(lz) < 0.05)))) \
            | ((face == 2) & (np.abs(lx) > hx - 0.09))
        glass = ~pillar & ((face != 1) | (kind == STEP))
        return np.where(glass[None], _glass(la, lb, rho, seed + 32, tc) * 0.7, col)
    out = col * (1 + tc * 0.06 * fbm(la, lb, rho, 0.8, 3, seed + 37))[None]
    out = np.where((kind == TYRE)[None], _rgb(0.06, 0.06, 0.065), out)
    b = np.flatnonzero(kind == BODY)
    if b.size:
        out[:, b] = _car_body(la[b], lb[b] + param[b, 1].astype(_F), face[b], sign[b], lx[b],
                              lz[b], half[b], col[:, b], param[b], rho[b], seed, tc)
    return out


def box_albedo(world: "World", mat: int, la, lb, face, sign, lx, lz, half, colour, param, gid,
               rho) -> np.ndarray:
    """Albedo ``(3, N)`` of box faces of one material. ``la, lb``: face coordinates (metres;
    ``lb`` = height above the box bottom on side faces); ``face`` 0/1/2 = x/y/z face; ``sign``
    the face's side; ``lx, lz`` the hit in the box frame; per-hit ``half, colour, param, gid``
    of its box; ``rho`` the footprint."""
    seed, tc = world.texture_seed, world.config.texture_contrast
    col = colour.T.astype(_F)
    if mat == BUILDING:
        return _building(la, lb, face, half, col, param, gid, rho, seed, tc)
    if mat in (CAR_BODY, CAR_CABIN) and world.config.car_shape:
        return _shaped_car(mat, la, lb, face, sign, lx, lz, half, col, param, rho, seed, tc)
    if mat == CAR_BODY:
        return _car_body(la, lb, face, sign, lx, lz, half, col, param, rho, seed, tc)
    if mat == CAR_CABIN:
        pillar = ((face == 0) & ((np.abs(lz) > 0.85 * half[:, 2]) | (np.abs(lz) < 0.06))) \
            | ((face == 2) & (np.abs(lx) > 0.85 * half[:, 0]))
        return np.where(((face != 1) & ~pillar)[None], _glass(la, lb, rho, seed + 32, tc) * 0.7,
                        col)
    if mat == TRUNK:
        return col * (1 + tc * 0.35 * fbm(la, lb, rho, 0.4, 4, seed + 33, stretch=4.0))[None]
    if mat == HEDGE:
        return _foliage(col, la, lb, rho, seed + 34, tc)
    if mat == POLE:
        metal = col * (1 + tc * 0.1 * fbm(la, lb, rho, 0.5, 3, seed + 35))[None]
        return np.where((lb > 2 * half[:, 1] - 0.6)[None], metal * 0.7, metal)
    if mat == SIGN:
        return sign_albedo(la, lb, face, sign, lx, half, param, gid, rho, seed, tc)
    if mat == FIXTURE:
        return fixture_albedo(lb, face, sign, half, colour, param, rho, seed, tc)
    raise ValueError(f"unknown box material {mat}")


def _foliage(col: np.ndarray, a: np.ndarray, b: np.ndarray, rho: np.ndarray, seed: int,
             tc: float) -> np.ndarray:
    """Leaves: clumps (coarse octaves) of bright and dark speckles (fine octaves)."""
    clumps = fbm(a, b, rho, 1.5, 3, seed, gain=0.6)
    leaves = fbm(a, b, rho, 0.25, 4, seed + 1, gain=0.8)
    gaps = np.clip((-clumps - 0.2) * 3.0, 0, 1)
    tone = 1 + tc * (0.5 * clumps + 1.1 * leaves - 0.6 * gaps)
    return col * np.clip(tone, 0.1, 2.6)[None]


def crown_albedo(world: "World", lx, ly, lz, radius, colour, rho) -> np.ndarray:
    """Foliage of tree crowns (spheres): ``lx, ly, lz`` the hit relative to the centre."""
    a = np.arctan2(lx, lz) * radius
    return _foliage(colour.T.astype(_F), a, ly, rho, world.texture_seed + 36,
                    world.config.texture_contrast)


def backdrop_colour(world: "World", px: np.ndarray, py: np.ndarray, pz: np.ndarray,
                    rho: np.ndarray) -> np.ndarray:
    """Hills with woods and a sky with clouds on the backdrop cylinder; ``(3, N)`` display
    colour (self-lit)."""
    ph, rb, tc = world.texture_phase, world.backdrop_radius, world.config.texture_contrast
    theta = np.arctan2(px - world.backdrop_centre[0], pz - world.backdrop_centre[1])
    arc = theta * rb
    height = world.ground_y - py
    ridge = rb * (0.04 + 0.02 * np.sin(3 * theta + ph[0]) + 0.012 * np.sin(7 * theta + ph[1])
                  + 0.006 * np.sin(17 * theta + ph[2]))
    woods = fbm(arc, height, rho, 120.0, 4, world.texture_seed + 40, gain=0.65)
    hills = world.hill_colour[:, None].astype(_F) * (1 + tc * 0.35 * woods)[None]
    up = np.clip(height / (3.0 * ridge), 0.0, 1.0)
    sky = _mix(_rgb(0.95, 0.97, 0.99), _rgb(0.55, 0.7, 0.95), up)
    cloud = np.clip(fbm(arc / 3.0, height, rho, 900.0, 3, world.texture_seed + 41) * 1.5
                    - 0.2, 0, 1) * world.cloudiness
    sky = _mix(sky, _rgb(0.95, 0.95, 0.96), cloud * (0.3 + 0.7 * tc))
    if world.config.sky_exposure != 1.0:       # linear factor: display ** gamma is linear
        sky = sky * _F(world.config.sky_exposure ** (1.0 / world.config.gamma))
    return np.where((height < ridge)[None], hills, sky)
