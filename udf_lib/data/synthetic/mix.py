"""World mixes: several :class:`~.config.WorldConfig` worlds in one training set.

A training set rendered from one world teaches the networks that world's light, colours,
textures and speeds; a *mix* renders each drive from another world, for domain variety. A mix is
a list of world override texts (the ``udf render --world`` syntax,
:func:`~.config.world_overrides`); drive ``d`` (``d = 0 .. N-1``) of a mix render is the world
``mix[d % len(mix)]`` with the seed ``seed + d`` and the drive number ``first_drive + d``
(:func:`mix_drives`).

A mix is given (:func:`load_mix`) as the name of a built-in mix (:data:`BUILTIN_MIXES`) or as a
file: one override text per line, ``#`` starting a comment (to the end of the line), blank lines
skipped, e.g.::

    # grey, slow, low sun
    saturation=0;cruise_speed=0.5,1.2;sun_elevation=6,15
    texture_contrast=0.8;pair_exposure_jitter=0.08   # flat textures, flickering exposure

Every function here is pure (no rendering; :func:`load_mix` reads the file it is given).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .config import WorldConfig, world_overrides

__all__ = ["WorldMix", "MixDrive", "BUILTIN_MIXES", "parse_mix", "load_mix", "mix_drives",
           "one_world_mix", "overrides_text"]

#: The built-in mixes: ``name -> override texts``, one world each.
BUILTIN_MIXES: dict[str, tuple[str, ...]] = {
    # five worlds spanning light (sun elevation, ambient, exposure), saturation (grey cameras
    # to 1.3), texture contrast, speed and traffic, street furniture and exposure flicker
    "varied": (
        # the KITTI-like defaults with street furniture (posts, lamps, bollards, signs)
        "street_furniture=0.06",
        # grey cameras at dusk: a low sun, a dim sky, contrasty textures, slow driving
        "saturation=0;sun_elevation=6,15;ambient=0.05,0.15;exposure=0.8,1.2;"
        "texture_contrast=1.7;cruise_speed=0.5,1.2",
        # vivid colours, a high sun, fast driving in dense traffic with lead cars
        "saturation=1.3;sun_elevation=40,65;ambient=0.25,0.45;exposure=1.5,2.0;"
        "cruise_speed=1.5,2.6;traffic_spacing=25;lead_cars=1,3",
        # pale colours, flat textures, a bright sky, auto-exposure flicker between frames
        "saturation=0.6;texture_contrast=0.8;ambient=0.2,0.45;pair_exposure_jitter=0.08",
        # very contrasty textures, sparse traffic, dense street furniture, a mid sun
        "saturation=0.85;texture_contrast=2.0;sun_elevation=20,35;traffic_spacing=70;"
        "lead_cars=0,1;street_furniture=0.08",
    ),
}
#: ``street_varied``: the five worlds of ``varied`` on top of the street look (the named world
#: ``street``: shaped cars, clustered crowns, fine asphalt, people, camera variety, ...)
BUILTIN_MIXES["street_varied"] = tuple("street;" + text for text in BUILTIN_MIXES["varied"])


@dataclass(frozen=True)
class WorldMix:
    """A mix of worlds.

    Attributes:
        name: the built-in mix's name, or the file it was read from.
        texts: the override text of each world, as given (comments stripped).
        overrides: the parsed :class:`~.config.WorldConfig` overrides of each world (same
            order as ``texts``; ranges as tuples).
    """

    name: str
    texts: tuple[str, ...]
    overrides: tuple[dict, ...]

    def __len__(self) -> int:
        return len(self.texts)


@dataclass(frozen=True)
class MixDrive:
    """One drive of a mix render.

    Attributes:
        index: ``d``, the drive's place in the render (0 first).
        drive: the KITTI raw drive number (``DATE_drive_NNNN_sync``).
        seed: the drive's world seed (``seed + d``).
        world: the index of its world in the mix (``d % len(mix)``).
        text: that world's override text (``""``: the defaults).
        overrides: that world's parsed overrides.
    """

    index: int
    drive: int
    seed: int
    world: int
    text: str
    overrides: dict


def parse_mix(text: str, name: str = "mix") -> WorldMix:
    """Parse a mix file's ``text`` (one override text per line, ``#`` comments, blank lines
    skipped) into a :class:`WorldMix` called ``name``.

    Raises:
        ValueError: a line that is not a valid override text (``NAME line N: why``), or no
            world at all.
    """
    texts, overrides = [], []
    for number, line in enumerate(text.splitlines(), 1):
        item = line.split("#", 1)[0].strip()
        if not item:
            continue
        try:
            overrides.append(world_overrides(item))
        except (ValueError, TypeError) as e:
            raise ValueError(f"{name} line {number}: {e}") from None
        texts.append(item)
    if not texts:
        raise ValueError(f"{name}: no world in the mix (one override text per line, e.g. "
                         f"'saturation=0;cruise_speed=0.5,1.2'; '#' starts a comment)")
    return WorldMix(name, tuple(texts), tuple(overrides))


def load_mix(name_or_path: str) -> WorldMix:
    """The mix called ``name_or_path`` (:data:`BUILTIN_MIXES`), else the mix file at that path
    (:func:`parse_mix`).

    Raises:
        ValueError: neither a built-in name nor an existing file, or a bad line of the file.
        OSError: the file cannot be read.
    """
    if name_or_path in BUILTIN_MIXES:
        return parse_mix("\n".join(BUILTIN_MIXES[name_or_path]), name_or_path)
    path = Path(name_or_path)
    if not path.is_file():
        what = "a folder, not a mix file" if path.is_dir() else "no such file"
        raise ValueError(f"{name_or_path}: {what}, and not a built-in mix (built-in: "
                         f"{', '.join(sorted(BUILTIN_MIXES))})")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a text file (a mix file holds one world override text "
                         f"per line)") from None
    return parse_mix(text, str(path))


def mix_drives(mix: WorldMix, drives: int, seed: int, first_drive: int = 1
               ) -> list[MixDrive]:
    """The ``drives`` drives of a mix render: drive ``d`` is world ``mix[d % len(mix)]``, seed
    ``seed + d``, drive number ``first_drive + d``.

    Raises:
        ValueError: ``drives < 1``; drive numbers beyond 9999 or seeds beyond 2**32 - 1; worlds
            of the mix with different stereo baselines (the drives of a date share one
            calibration file).
    """
    if isinstance(drives, bool) or not isinstance(drives, int) or drives < 1:
        raise ValueError(f"--drives must be a whole number >= 1, got {drives!r}")
    if first_drive < 0 or first_drive + drives - 1 > 9999:
        raise ValueError(f"drive numbers {first_drive}..{first_drive + drives - 1}: must lie in "
                         f"[0, 9999]; use a smaller --drive or fewer --drives")
    if seed < 0 or seed + drives - 1 > 2 ** 32 - 1:
        raise ValueError(f"seeds {seed}..{seed + drives - 1}: must lie in [0, {2 ** 32 - 1}]; "
                         f"use a smaller --seed")
    used = sorted({WorldConfig(**mix.overrides[d % len(mix)]).baseline
                   for d in range(min(drives, len(mix)))})
    if len(used) > 1:
        raise ValueError(f"{mix.name}: its worlds have different stereo baselines {used}, but "
                         f"the drives of a raw folder share one calibration; give every world "
                         f"the same baseline")
    return [MixDrive(d, first_drive + d, seed + d, d % len(mix), mix.texts[d % len(mix)],
                     dict(mix.overrides[d % len(mix)])) for d in range(drives)]


def overrides_text(overrides: dict) -> str:
    """``overrides`` as the text :func:`~.config.world_overrides` parses back into them
    (``"name=value;name=lo,hi"``; ``""`` for none)."""
    def value(v) -> str:
        if isinstance(v, tuple):
            return ",".join(value(x) for x in v)
        return str(v).lower() if isinstance(v, bool) else str(v)
    return ";".join(f"{k}={value(v)}" for k, v in overrides.items())


def one_world_mix(overrides: dict | None = None) -> WorldMix:
    """The mix of one world (``udf render raw --drives N`` without ``--worlds``): the
    ``--world`` overrides, or the defaults (none)."""
    overrides = dict(overrides or {})
    return WorldMix("one world", (overrides_text(overrides),), (overrides,))
