"""Named worlds: :class:`~.config.WorldConfig` overrides that go together.

:data:`STREET_WORLD` is the street look: street furniture (0.06 items per metre of kerb), the
exposure change between the frames of a pair (0.05), shaped cars in muted paints, clustered
tree crowns, fine asphalt grain, an over-exposed sky, pedestrians and cyclists, a camera that
sometimes creeps, stands parked or changes lanes, and the colour saturation that brings the
mean HSV saturation of the frames at 416 x 128 into real KITTI's range (45-65, KITTI 55).
``python benchmarks/world_look.py`` (:func:`udf_lib.data.look.look_statistics` on ``udf render
kitti2015 --count 20``, 80 images at 416 x 128; the saturation was chosen on seed 901, seed 902
held out)::

    world            seed  flat    grad    detail  sat   mean |flow|
    real KITTI             10.2 %  0.0523  0.0332  55.3
    default          901    7.2 %  0.0568  0.0355  82.2  17.4 px
    default          902    8.2 %  0.0529  0.0339  83.4  17.3 px
    STREET_WORLD     901   11.1 %  0.0563  0.0378  57.2  15.7 px
    STREET_WORLD     902   12.7 %  0.0530  0.0356  59.7  16.0 px

Use it as ``WorldConfig(**STREET_WORLD)``, :func:`street_world`, or on the command line by its
name in :data:`PRESETS`: ``udf render raw OUT --world street`` (``--world
"street;saturation=0.6"`` changes a field of it; :data:`STREET_WORLD_TEXT` is the same overrides
in :func:`~.config.world_overrides` syntax).
"""
from __future__ import annotations

from .config import WorldConfig

__all__ = ["STREET_WORLD", "STREET_WORLD_TEXT", "PRESETS", "street_world"]

#: overrides of the street look (module docstring)
STREET_WORLD: dict = dict(street_furniture=0.06, pair_exposure_jitter=0.05, car_shape=True,
                          car_palette="muted", tree_crowns="clusters", asphalt_grain=0.8,
                          sky_exposure=1.6, saturation=0.85, pedestrians=0.05, cyclists=0.01,
                          camera_creep=0.15, parked_stretches=0.1, lane_changes=0.2)

#: :data:`STREET_WORLD` as ``udf render --world`` text
STREET_WORLD_TEXT = ";".join(f"{k}={str(v).lower() if isinstance(v, bool) else v}"
                             for k, v in STREET_WORLD.items())


def street_world(seed: int = 0, **overrides) -> WorldConfig:
    """The street-look world of ``seed``: :data:`STREET_WORLD`, then ``overrides`` on top."""
    return WorldConfig(seed=seed, **{**STREET_WORLD, **overrides})


#: the named worlds that ``--world NAME`` (:func:`~.config.world_overrides`) accepts
PRESETS: dict[str, dict] = {"street": STREET_WORLD}
