"""Named worlds: :class:`~.config.WorldConfig` overrides that go together.

:data:`STREET_WORLD` is the street look: street furniture (0.06 items per metre of kerb), the
exposure change between the frames of a pair (0.05), shaped cars in muted paints, clustered
tree crowns, fine asphalt grain, an over-exposed sky, and the colour saturation that brings the
mean HSV saturation of the frames at 416 x 128 into real KITTI's range (45-65, KITTI 55).
Measured with ``shared/tools/world_stats.py`` on ``udf render kitti2015 --count 20`` (80
images at 416 x 128; tuned on seed 901, seed 902 held out; real KITTI: flat 10.2 %, grad
0.052, detail 0.033, sat 55)::

    world            seed  flat    grad    detail  sat   mean |flow|
    default          901    7.2 %  0.0568  0.0355  82.2  17.5 px
    STREET_WORLD     901    9.9 %  0.0557  0.0375  56.8  17.1 px
    default          902    8.2 %  0.0529  0.0338  83.4  17.3 px
    STREET_WORLD     902   12.8 %  0.0519  0.0349  59.3  17.7 px

Use it as ``WorldConfig(**STREET_WORLD)``,
:func:`street_world`, or on the command line as ``udf render ... --world "$STREET_WORLD_TEXT"``
(:data:`STREET_WORLD_TEXT`, the same overrides in :func:`~.config.world_overrides` syntax).
"""
from __future__ import annotations

from .config import WorldConfig

__all__ = ["STREET_WORLD", "STREET_WORLD_TEXT", "street_world"]

#: overrides of the street look (module docstring)
STREET_WORLD: dict = dict(street_furniture=0.06, pair_exposure_jitter=0.05, car_shape=True,
                          car_palette="muted", tree_crowns="clusters", asphalt_grain=0.8,
                          sky_exposure=1.6, saturation=0.85)

#: :data:`STREET_WORLD` as ``udf render --world`` text
STREET_WORLD_TEXT = ";".join(f"{k}={str(v).lower() if isinstance(v, bool) else v}"
                             for k, v in STREET_WORLD.items())


def street_world(seed: int = 0, **overrides) -> WorldConfig:
    """The street-look world of ``seed``: :data:`STREET_WORLD`, then ``overrides`` on top."""
    return WorldConfig(seed=seed, **{**STREET_WORLD, **overrides})
