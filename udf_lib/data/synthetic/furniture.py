"""Street furniture: posts, street lamps, bollards and signs along the kerbs, and their look.

Thin vertical structure (posts, sign poles, lamps, bollards) is common on real streets and is
where stereo and flow networks fail first: a few pixels wide, in front of a distant background,
with large depth steps on both sides. ``WorldConfig.street_furniture`` (items per metre of kerb,
per side; 0 = none, the default) places such items on the sidewalk just beyond the kerb, drawn
from a generator of their own (``default_rng([seed, FURNITURE_STREAM])``), so the rest of the
world is the same with and without them.

Every item is made of yaw-oriented boxes of the ray caster (:mod:`.raycast`), static and rigid,
so the exact ground truth (depth, disparity, flow, occlusion, masks) holds on them unchanged:

* a post: 0.06-0.15 m wide, 2.5-4 m tall, plain metal or painted in red and white bands;
* a sign: a post with a plate of 0.5-0.9 m at its top whose face carries a printed pattern in
  real sign colours (a red ring with digit-like blobs, a white arrow on blue, yellow/black or
  red/white stripes, a red triangle, a panel with rows of text-like blobs); the back is grey;
* a street lamp: a 4.5-7 m pole, an arm over the road and a head with a bright diffuser below;
* bollards: groups of one to four posts 0.1-0.2 m wide, 1 m tall, with a reflective band.

The plate is a box, so a round sign is a disc printed on a square plate.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .layout import BOX, FIXTURE, POLE, SIGN, Builder, Prims
from .texture import fbm, hash01

if TYPE_CHECKING:
    from .layout import Layout

__all__ = ["FURNITURE_STREAM", "street_furniture", "sign_albedo", "fixture_albedo"]

#: second seed word of the furniture's own generator, ``default_rng([seed, FURNITURE_STREAM])``
FURNITURE_STREAM = 0x5F17
_F = np.float32
#: printed patterns of sign plates (param[0])
RING, ARROW, STRIPES, TRIANGLE, PANEL = range(5)
#: fixture kinds (param[0] of FIXTURE boxes)
BOLLARD, LAMP_HEAD, BANDED_POST = range(3)
_METAL = np.array([[0.55, 0.56, 0.58], [0.35, 0.36, 0.38], [0.18, 0.2, 0.19], [0.2, 0.3, 0.24]])
_PLATE_T = 0.015                      # half thickness of a sign plate (m)


def street_furniture(layout: "Layout", seed: int, first_gid: int) -> Prims:
    """The furniture of a world: on each side (left, then right) items every ``1 +
    Exp(1 / density - 1)`` metres of ``s`` (mean spacing ``1 / density``), none within 6 m of a
    cross street, each a post, a sign, a lamp or a group of bollards (probabilities 0.25, 0.4,
    0.15, 0.2), on the sidewalk 0.45-0.9 m beyond the kerb. ``first_gid``: the gid of the first
    box (the static primitives' ids come before)."""
    density = layout.config.street_furniture
    rng = np.random.default_rng([seed, FURNITURE_STREAM])
    b = Builder()
    if density <= 0:
        return b.build(first_gid)
    gap = max(1.0 / density - 1.0, 0.05)
    makers = (_post, _sign, _lamp, _bollards)
    for side in (-1.0, 1.0):
        s = -150.0 + rng.uniform(0.0, 1.0 / density)
        while s < layout.config.length + 200.0:
            kind = int(rng.choice(4, p=(0.25, 0.4, 0.15, 0.2)))
            off = layout.kerb_edge + rng.uniform(0.45, 0.9)
            if not layout.near_intersection(s, 6.0):
                makers[kind](b, layout, rng, side, s, off)
            s += 1.0 + rng.exponential(gap)
    return b.build(first_gid)


def _upright(b: Builder, layout: "Layout", s: float, off: float, width: float, height: float,
             mat: int, colour, param=(0.0, 0.0, 0.0, 0.0)) -> None:
    """A vertical box ``width x height x width`` standing on the ground at ``(s, off)``."""
    x, z, psi = layout.place(s, off)
    b.add(BOX, (x, layout.ground_y - height / 2, z), psi, (width / 2, height / 2, width / 2),
          mat, colour, param)


def _post(b: Builder, layout: "Layout", rng: np.random.Generator, side: float, s: float,
          off: float) -> None:
    """A plain metal post or one painted in red and white bands."""
    width, height = rng.uniform(0.06, 0.15), rng.uniform(2.5, 4.0)
    if rng.uniform() < 0.3:
        _upright(b, layout, s, side * off, width, height, FIXTURE, (0.75, 0.1, 0.08),
                 (BANDED_POST, rng.uniform(0.2, 0.4), 0.0, 0.0))
    else:
        _upright(b, layout, s, side * off, width, height, POLE,
                 _METAL[rng.integers(len(_METAL))] * rng.uniform(0.9, 1.1))


def _sign(b: Builder, layout: "Layout", rng: np.random.Generator, side: float, s: float,
          off: float) -> None:
    """A post with a printed plate at its top. The plate faces the camera's traffic (its printed
    face towards -s) on the right and either way on the left."""
    width, height = rng.uniform(0.06, 0.1), rng.uniform(2.4, 3.4)
    _upright(b, layout, s, side * off, width, height, POLE, _METAL[0] * rng.uniform(0.9, 1.1))
    pattern = int(rng.choice(5, p=(0.25, 0.2, 0.15, 0.15, 0.25)))
    pw = rng.uniform(0.5, 0.9)
    ph = pw if pattern in (RING, ARROW, TRIANGLE) else float(np.clip(pw * rng.uniform(0.6, 1.2),
                                                                     0.5, 0.9))
    facing = -1.0 if side > 0 or rng.uniform() < 0.5 else 1.0
    x, z, psi = layout.place(s + facing * (width / 2 + _PLATE_T + 0.005), side * off)
    b.add(BOX, (x, layout.ground_y - height + ph / 2, z), psi, (pw / 2, ph / 2, _PLATE_T), SIGN,
          (0.55, 0.56, 0.58), (pattern, rng.uniform(0, 1000), rng.integers(0, 4), facing))


def _lamp(b: Builder, layout: "Layout", rng: np.random.Generator, side: float, s: float,
          off: float) -> None:
    """A lamp pole, an arm of 1-2 m over the road at its top and a head below the arm's end."""
    width, height, arm = rng.uniform(0.12, 0.15), rng.uniform(4.5, 7.0), rng.uniform(1.0, 2.0)
    colour = _METAL[rng.integers(len(_METAL))] * rng.uniform(0.9, 1.1)
    _upright(b, layout, s, side * off, width, height, POLE, colour)
    g = layout.ground_y
    x, z, psi = layout.place(s, side * (off - arm / 2))
    b.add(BOX, (x, g - height + 0.04, z), psi, (arm / 2, 0.04, 0.04), POLE, colour)
    x, z, psi = layout.place(s, side * (off - arm + 0.25))
    b.add(BOX, (x, g - height + 0.15, z), psi, (0.3, 0.07, 0.14), FIXTURE, colour,
          (LAMP_HEAD, 0.0, 0.0, 0.0))


def _bollards(b: Builder, layout: "Layout", rng: np.random.Generator, side: float, s: float,
              off: float) -> None:
    """One to four bollards 1.2-1.8 m apart along the kerb, with a reflective band."""
    width, height = rng.uniform(0.1, 0.2), rng.uniform(0.9, 1.1)
    colour = (_METAL[rng.integers(len(_METAL))] if rng.uniform() < 0.7
              else np.array([0.85, 0.85, 0.82])) * rng.uniform(0.9, 1.1)
    step, n = rng.uniform(1.2, 1.8), int(rng.integers(1, 5))
    for i in range(n):
        _upright(b, layout, s + i * step, side * off, width, height, FIXTURE, colour,
                 (BOLLARD, 0.0, 0.0, 0.0))


def _inside(sd: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """Coverage in [0, 1] of a shape of signed distance ``sd`` (m, < 0 inside), box-filtered
    over the footprint ``rho`` (m)."""
    return np.clip(0.5 - sd / np.maximum(rho, 1e-4), 0.0, 1.0).astype(_F)


def _blobs(px, py, r, rho, seed: int, key, cw: float, ch: float) -> np.ndarray:
    """Digit-like blobs: cells of ``cw x ch`` (units of ``r``) filled at random, with gaps
    between characters and rows, a different layout per integer ``key``; faded to their mean
    coverage 0.3 once a cell is under 3 footprints wide."""
    a, c = px / (cw * r), py / (ch * r)
    ca, cc = np.floor(a), np.floor(c)
    fa, fc = a - ca, c - cc
    on = (hash01(seed, ca, cc, key) < 0.55) & (fa > 0.15) & (fa < 0.85) & (fc > 0.15) \
        & (fc < 0.85)
    fade = np.clip(cw * r / (3.0 * rho) - 0.5, 0.0, 1.0)
    return (on * fade + 0.3 * (1.0 - fade)).astype(_F)


def _pattern(pattern, px, py, hx, hy, variant, seed: int, key, rho):
    """Print of the sign face: ``(3, N)`` albedo at plate coordinates ``px`` (across) and ``py``
    (up), metres from the plate centre; ``hx, hy`` the half sizes; ``variant`` (0-3) picks
    the direction or colours, ``key`` (integers) the plate's blobs."""
    r = np.minimum(hx, hy)
    white, red, black = np.array([0.92, 0.92, 0.9], _F), np.array([0.75, 0.08, 0.07], _F), \
        np.array([0.07, 0.07, 0.08], _F)
    blue, yellow = np.array([0.08, 0.25, 0.62], _F), np.array([0.95, 0.75, 0.08], _F)
    n = px.size
    out = np.empty((3, n), _F)

    def paint(base, layers):
        col = np.broadcast_to(np.asarray(base, _F).reshape(3, -1), (3, n)).copy()
        for colour, cov in layers:
            col += (np.asarray(colour, _F).reshape(3, -1) - col) * cov[None]
        return col

    d = np.hypot(px, py)
    inner = (np.abs(px) < 0.5 * r) & (np.abs(py) < 0.32 * r)
    ring = paint(np.array([0.6, 0.6, 0.6], _F), [
        (red, _inside(d - 0.97 * r, rho)),
        (white, _inside(d - 0.74 * r, rho)),
        (black, _blobs(px, py, r, rho, seed, key, 0.25, 0.65) * inner)])
    ang = np.floor(variant) * (np.pi / 2)
    qx, qy = px * np.cos(ang) - py * np.sin(ang), px * np.sin(ang) + py * np.cos(ang)
    shaft = np.maximum(np.abs(qx) - 0.14 * r, np.abs(qy + 0.25 * r) - 0.45 * r)
    head = np.maximum(np.maximum(-qy - 0.2 * r, qy - 0.75 * r) * 1.0,
                      (np.abs(qx) - 0.9 * (0.75 * r - qy)) / 1.35)
    arrow = paint(blue, [(white, _inside(np.minimum(shaft, head), rho)),
                         (white, 1.0 - _inside(np.maximum(np.abs(px) - hx, np.abs(py) - hy)
                                               + 0.03, rho))])
    period = 0.18 * r + 0.1
    f = (px + py * np.where(variant >= 2, 1.0, -1.0)) / period
    stripe_sd = (np.abs(f - np.floor(f) - 0.5) - 0.25) * period / np.sqrt(2.0)
    dark = np.where((variant % 2 >= 1)[None], red[:, None], black[:, None])
    light = np.where((variant % 2 >= 1)[None], white[:, None], yellow[:, None])
    stripes = paint(light, [(dark, _inside(stripe_sd, rho))])
    tri_sd = np.maximum(-py - 0.5 * r, (np.abs(px) * 0.866 + py * 0.5) - 0.5 * r)
    triangle = paint(white, [(red, _inside(tri_sd - 0.4 * r, rho)),
                             (white, _inside(tri_sd - 0.2 * r, rho)),
                             (black, _inside(np.hypot(px, py + 0.05 * r) - 0.17 * r, rho))])
    panel_bg = np.stack([blue, np.array([0.1, 0.38, 0.2], _F), np.array([0.42, 0.43, 0.45], _F),
                         np.array([0.3, 0.3, 0.32], _F)], 1)[:, np.floor(variant).astype(int) % 4]
    border = np.maximum(np.abs(px) - (hx - 0.04), np.abs(py) - (hy - 0.04))
    text = (np.abs(px) < hx - 0.08) & (np.abs(py) < hy - 0.08)
    panel = paint(panel_bg, [(white, _inside(np.abs(border + 0.0125) - 0.0125, rho)),
                             (white, _blobs(px, py, np.full(n, 0.5, _F), rho, seed + 1, key,
                                            0.16, 0.3) * text)])
    for k, img in enumerate((ring, arrow, stripes, triangle, panel)):
        sel = pattern == k
        out[:, sel] = img[:, sel]
    return out


def sign_albedo(la, lb, face, sign, lx, half, param, gid, rho, seed: int, tc: float
                ) -> np.ndarray:
    """Albedo ``(3, N)`` of sign plates: the printed pattern (``param``: pattern, pattern seed,
    colour variant, printed face's side) on the printed face, grey metal elsewhere."""
    hx, hy = half[:, 0], half[:, 1]
    metal = np.array([0.55, 0.56, 0.58], _F)[:, None] \
        * (1 + tc * 0.08 * fbm(la, lb, rho, 0.3, 3, seed + 50))[None]
    printed = np.flatnonzero((face == 2) & (sign == param[:, 3]))
    out = metal.astype(_F)
    if printed.size:
        p = printed
        px, py = lx[p], lb[p] - hy[p]
        out[:, p] = _pattern(param[p, 0].astype(int), px, py, hx[p], hy[p], param[p, 2],
                             seed + 51, gid[p] * 1000 + param[p, 1].astype(np.int64), rho[p])
    return out


def fixture_albedo(lb, face, sign, half, colour, param, rho, seed: int, tc: float
                   ) -> np.ndarray:
    """Albedo ``(3, N)`` of fixtures (``param[:, 0]``): bollards with a reflective white band
    near the top, lamp heads with a bright diffuser underneath, posts in bands of ``param[:,
    1]`` metres alternating with white."""
    col = colour.T.astype(_F)
    kind, height = param[:, 0].astype(int), 2 * half[:, 1]
    white = np.array([0.92, 0.92, 0.9], _F)[:, None]
    band = _inside(np.abs(lb - 0.8 * height) - 0.05, rho) * (kind == BOLLARD)
    period = np.maximum(param[:, 1], 0.05)
    f = lb / (2 * period)
    stripe = _inside((np.abs(f - np.floor(f) - 0.5) - 0.25) * 2 * period, rho) \
        * (kind == BANDED_POST)
    diffuser = ((kind == LAMP_HEAD) & (face == 1) & (sign > 0)).astype(_F)
    cov = np.maximum(np.maximum(band, stripe), diffuser)
    out = col + (white - col) * cov[None]
    return np.where((kind == LAMP_HEAD)[None] & (diffuser == 0)[None], col * 0.8, out)
