"""A procedural stereo-video world that looks and moves like KITTI, with exact ground truth.

KITTI cannot be shipped, so udf renders its own drives, written in KITTI's formats
(:mod:`udf_lib.data.layouts`), by vectorised ray casting in numpy. What the world *is* is kept
apart from how it is *rendered* (as in Kubric); one module per concept, every parameter in
:class:`WorldConfig`:

=================  ==========================================================================
``config``         :class:`WorldConfig`: every parameter, documented, with KITTI-like defaults
``layout``         the drive: road, lanes, cross streets, city / open-land zones, static objects
``furniture``      opt-in posts, signs with printed plates, street lamps, bollards by the kerbs
``cars``           opt-in car silhouettes (lower body, bonnet, deck, glass cab, tyres)
``trees``          opt-in tree crowns of clustered foliage with gaps and branches
``presets``        named worlds: :data:`STREET_WORLD` (the street look, KITTI-like statistics)
``motion``         the camera's speed profile (0 to about 2 m/frame, stops) and the traffic
``texture``        band-limited noise, lines and cells on surface coordinates
``materials``      albedo of asphalt, paving, grass, facades, windows, cars, foliage, backdrop
``light``          the drive's sun and sky, Lambertian shading
``raycast``        first hits of camera rays; shadow rays towards the sun
``camera``         KITTI intrinsics; the sensor (exposure, vignetting, blur, stereo gains,
                   gamma, noise, saturation), which touches the images only
``world``          :class:`World`: the seeded drive (everything random is drawn there)
``render``         views, :func:`render_sample` (a stereo pair + ground truth),
                   :func:`render_stereo`
=================  ==========================================================================

Why texture everywhere: a network (or any matcher) can only match what varies. Where a surface
is flat, the flow and disparity are decided by the smoothness prior and the world's layout, not
by the images (the aperture problem). KITTI has about 10 % flat pixels at 416 x 128; so has this
world (:func:`udf_lib.data.look.look_statistics`; ``data_samples/README.md``).

Coordinates: world frame = KITTI's camera convention at the start of the drive (x right,
y *down*, z forward); the ground is ``y = camera_height``; camera poses are camera-to-world
``(4, 4)``; the relative pose of a pair is ``T12 = inv(pose2) @ pose1`` (``X2 = T12 X1``).

Determinism: a world is drawn from ``numpy.random.default_rng(seed)`` once; rendering is numpy
arithmetic (and noise from generators seeded by world, frame and camera), so the same seed and
size give the same images on the same platform, and the same to one quantisation step on any
(``tests/data/test_data_samples.py`` states the tolerance).
"""
from __future__ import annotations

from .camera import IDEAL_CAMERA, KITTI_CX, KITTI_CY, KITTI_FULL_SIZE, KITTI_FX, kitti_intrinsics
from .config import WorldConfig, world_overrides
from .presets import STREET_WORLD, STREET_WORLD_TEXT, street_world
from .render import Sample, render_sample, render_stereo
from .world import World, make_world

__all__ = ["WorldConfig", "world_overrides", "World", "Sample", "make_world", "render_sample", "render_stereo",
           "kitti_intrinsics", "IDEAL_CAMERA", "KITTI_FULL_SIZE", "KITTI_FX", "KITTI_CX",
           "KITTI_CY", "STREET_WORLD", "STREET_WORLD_TEXT", "street_world"]
