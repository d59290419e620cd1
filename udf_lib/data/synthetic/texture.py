"""Procedural texture primitives: hashes, band-limited value noise and anti-aliased lines.

Every texture of the world is a function of a surface's own coordinates ``(a, b)`` (metres), so
it moves with its surface and the ground truth stays exact. Every function also takes the
*footprint* ``rho`` of the pixel on the surface (metres per pixel, :func:`footprint`), and
removes what the pixel cannot resolve: a noise octave of wavelength ``lambda`` fades out between
``lambda = 3 rho`` and ``1.5 rho`` (leaving its mean), a line narrower than the footprint becomes
its box-filtered coverage. Texture is thus pre-filtered, like a camera's optics: a far surface
does not alias into flicker between frames, and a near one shows detail down to the pixel.

Arrays are float32, any shape (all inputs broadcast); values of :func:`fbm` are zero-mean in
about ``[-1, 1]``.
"""
from __future__ import annotations

import functools

import numpy as np

__all__ = ["hash01", "value_noise", "fbm", "lines", "cells", "footprint"]

_TABLE_SIZE = 256
_F = np.float32
#: A fixed table of uniform values for the value noise: a constant of the package (seeded), so
#: that every world and every machine shares it; worlds differ by their coordinate offsets.
_TABLE = np.random.default_rng(20190127).random(_TABLE_SIZE * _TABLE_SIZE).astype(np.float32)
#: the table with its first row and column repeated after the last: neighbours without wrapping
_WRAPPED = np.pad(_TABLE.reshape(_TABLE_SIZE, _TABLE_SIZE), ((0, 1), (0, 1)), mode="wrap").ravel()
#: per cell (row-major in the wrapped table) its corners (v00, v10, v01, v11), contiguous,
#: viewed as one 16-byte value so that a single ``np.take`` gathers all four
_QUADS16 = np.stack([_WRAPPED[:-_TABLE_SIZE - 2], _WRAPPED[1:-_TABLE_SIZE - 1],
                     _WRAPPED[_TABLE_SIZE + 1:-1], _WRAPPED[_TABLE_SIZE + 2:]],
                    axis=1).copy().view(np.complex128).ravel()   # 16 bytes a cell: fast take


def hash01(seed: int, *cells: np.ndarray) -> np.ndarray:
    """Deterministic pseudo-random value in [0, 1) per integer cell (an integer hash)."""
    h = np.full(np.shape(cells[0]), (seed * 0x9E3779B1 + 0x7F4A7C15) & 0xFFFFFFFF, np.uint32)
    for c in cells:
        h = h ^ np.asarray(c, dtype=np.int64).astype(np.uint32)
        h = h * np.uint32(0x85EBCA6B)
        h = h ^ (h >> np.uint32(13))
        h = h * np.uint32(0xC2B2AE35)
        h = h ^ (h >> np.uint32(16))
    return h.astype(np.float32) * np.float32(1.0 / 4294967296.0)


def _flat32(*arrays):
    """The arrays as flat float32 (broadcast to a common shape where they differ), and that
    shape."""
    shape = np.shape(arrays[0])
    if any(np.shape(x) != shape for x in arrays):
        shape = np.broadcast_shapes(*(np.shape(x) for x in arrays))
        arrays = [np.broadcast_to(x, shape) for x in arrays]
    return (*(np.asarray(x, np.float32).ravel() for x in arrays), shape)


def value_noise(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smooth value noise in [0, 1] with unit cell size: the fixed table interpolated with a
    smoothstep at ``(a, b)`` (the table repeats every 256 units)."""
    a, b, shape = _flat32(a, b)
    fa, fb = np.floor(a), np.floor(b)
    i = (fb.astype(np.int32) & (_TABLE_SIZE - 1)) * (_TABLE_SIZE + 1) \
        + (fa.astype(np.int32) & (_TABLE_SIZE - 1))
    ta, tb = a - fa, b - fb
    ta, tb = ta * ta * (3 - 2 * ta), tb * tb * (3 - 2 * tb)
    q = np.take(_QUADS16, i).view(np.float32).reshape(-1, 4)  # a cell's corners: one gather
    top = q[:, 0] + (q[:, 1] - q[:, 0]) * ta
    return (top + (q[:, 2] + (q[:, 3] - q[:, 2]) * ta - top) * tb).reshape(shape)


def _fade(wavelength: float, rho: np.ndarray) -> np.ndarray:
    """1 where an octave of ``wavelength`` is resolved (>= 3 footprints), 0 below 1.5."""
    return np.clip(_F(wavelength / 1.5) / rho - _F(1.0), 0.0, 1.0)


@functools.lru_cache(maxsize=512)
def _offsets(seed: int, octaves: int) -> tuple[float, ...]:
    """Coordinate offsets of the octaves of one use of the noise (independent patterns)."""
    return tuple((37.0 * hash01(seed, np.arange(2 * octaves)) * _TABLE_SIZE).tolist())


def fbm(a: np.ndarray, b: np.ndarray, rho: np.ndarray, scale: float, octaves: int,
        seed: int, gain: float = 0.55, stretch: float = 1.0) -> np.ndarray:
    """Fractal (multi-octave) value noise, zero-mean, about ``[-1, 1]``, band-limited by ``rho``.

    Args:
        a, b: surface coordinates, metres.
        rho: pixel footprint on the surface, metres (see the module docstring).
        scale: wavelength of the coarsest octave, metres; each next octave halves it.
        octaves: number of octaves.
        seed: offsets the coordinates, so that each use of the noise is independent.
        gain: amplitude ratio of consecutive octaves.
        stretch: the ``b`` wavelength is ``stretch`` times the ``a`` one (streaks, grain).
    """
    a, b, rho, shape = _flat32(a, b, rho)
    total = np.zeros(a.size, np.float32)
    amp, norm = 1.0, 0.0
    off = _offsets(seed, octaves)
    for k in range(octaves):
        wavelength = scale / 2.0 ** k
        fade = _fade(wavelength * min(1.0, stretch), rho)
        norm += amp
        live = np.flatnonzero(fade > 0)
        if live.size == 0:
            break
        if live.size < 0.7 * a.size:         # fine octaves: only the points that resolve them
            n = value_noise(a[live] * _F(1 / wavelength) + off[2 * k],
                            b[live] * _F(1 / (wavelength * stretch)) + off[2 * k + 1])
            total[live] += (amp * 2.0) * fade[live] * (n - 0.5)
        else:
            n = value_noise(a * _F(1 / wavelength) + off[2 * k],
                            b * _F(1 / (wavelength * stretch)) + off[2 * k + 1])
            total += (amp * 2.0) * fade * (n - 0.5)
        amp *= gain
    return (total * np.float32(1.7 / norm)).reshape(shape)


def lines(coord: np.ndarray, period: float, width: float, rho: np.ndarray) -> np.ndarray:
    """Coverage in [0, 1] of lines of ``width`` every ``period`` (centred on multiples of the
    period) along ``coord``, box-filtered over the footprint ``rho``; beyond a footprint of half
    a period it tends to the mean coverage ``width / period``."""
    d = np.abs(coord / period - np.floor(coord / period + 0.5)) * period
    cov = np.clip((0.5 * width - d) / rho + 0.5, 0.0, 1.0)
    k = np.clip(2.0 * rho / period - 0.5, 0.0, 1.0)
    return (cov * (1 - k) + (width / period) * k).astype(np.float32)


def cells(a: np.ndarray, b: np.ndarray, size_a: float, size_b: float, rho: np.ndarray,
          seed: int, stagger: float = 0.0) -> np.ndarray:
    """A random value in [0, 1] per rectangular cell (tiles, bricks, panels; rows offset by
    ``stagger`` cells), fading to 0.5 where a cell is smaller than two footprints."""
    row = np.floor(b / size_b)
    col = np.floor(a / size_a + stagger * row)
    k = np.clip(min(size_a, size_b) / rho * 0.5 - 1.0, 0.0, 1.0)
    return (0.5 + (hash01(seed, col, row) - 0.5) * k).astype(np.float32)


def footprint(dist: np.ndarray, cos_incidence: np.ndarray, pixel_angle: float) -> np.ndarray:
    """Pixel footprint on a surface, metres: ``dist * pixel_angle`` across the ray, stretched
    by the slant ``1 / cos`` along it; the geometric mean of the two (``pixel_angle = 1 / fx``)."""
    return (dist * pixel_angle / np.sqrt(np.maximum(np.abs(cos_incidence), 0.05))
            ).astype(np.float32)
