"""Light: a sun and an ambient sky term per drive; Lambertian shading with cast shadows.

Each drive draws a sun elevation and azimuth (its time of day) and an ambient term. A surface
point with albedo ``rho`` (linear), normal ``n`` and sun visibility ``lit`` (0 in a cast shadow,
:func:`udf_lib.data.synthetic.raycast.shadowed`) receives

    E = ambient * sky_colour + lit * max(0, n . sun) * sun_colour,      radiance = rho * E,

normalised so that a sunlit ground is 1 (the camera's exposure scales it). Nothing here depends
on the viewpoint, so a static point has the same colour in every view: brightness constancy
holds except in the shadows of moving objects and in the haze beyond ``haze_start``. A low sun
is warmer (time of day) and casts longer shadows.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import WorldConfig

__all__ = ["Light", "draw_light", "irradiance", "to_linear"]


@dataclass(frozen=True)
class Light:
    """A drive's light.

    Attributes:
        sun: ``(3,)`` unit vector towards the sun, world frame (y down, so ``sun[1] < 0``).
        sun_colour, sky_colour: ``(3,)`` linear RGB of the sun's and the sky's light.
        ambient: the sky term relative to the sun.
        norm: ``1 / E`` of a sunlit ground, the normalisation of :func:`irradiance`.
    """
    sun: np.ndarray
    sun_colour: np.ndarray
    sky_colour: np.ndarray
    ambient: float
    norm: float


def draw_light(cfg: WorldConfig, rng: np.random.Generator) -> Light:
    """The light of a drive, drawn from the config's ranges."""
    elev = np.radians(rng.uniform(*cfg.sun_elevation))
    azim = np.radians(rng.uniform(*cfg.sun_azimuth))
    sun = np.array([np.cos(elev) * np.sin(azim), -np.sin(elev), np.cos(elev) * np.cos(azim)])
    warm = float(np.clip((np.radians(45.0) - elev) / np.radians(30.0), 0.0, 1.0))
    sun_colour = np.array([1.0, 0.96 - 0.08 * warm, 0.9 - 0.2 * warm])
    sky_colour = np.array([0.75, 0.85, 1.1]) * rng.uniform(0.9, 1.1, 3)
    ambient = float(rng.uniform(*cfg.ambient))
    ground = ambient * sky_colour.mean() + max(-sun[1], 0.0) * sun_colour.mean()
    return Light(sun, sun_colour, sky_colour, ambient, float(1.0 / ground))


def irradiance(light: Light, cos_sun: np.ndarray, lit: np.ndarray) -> np.ndarray:
    """``(3, N)`` float32 normalised irradiance of points with ``cos_sun = n . sun`` ``(N,)``
    and sun visibility ``lit`` ``(N,)`` in [0, 1] (module docstring)."""
    direct = (np.maximum(cos_sun, 0.0) * lit).astype(np.float32)
    sky = (light.ambient * light.norm * light.sky_colour).astype(np.float32)[:, None]
    sun = (light.norm * light.sun_colour).astype(np.float32)[:, None]
    return sky + sun * direct[None]


def to_linear(display: np.ndarray, gamma: float) -> np.ndarray:
    """Albedos and colours are written as display values; ``display ** gamma`` is linear."""
    return np.power(np.maximum(display, 0.0), np.float32(gamma)).astype(np.float32)
