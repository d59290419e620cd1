"""Every parameter of the synthetic world, in one documented dataclass.

Lengths are metres, angles degrees, speeds metres per frame (KITTI records at 10 Hz, so
1 m/frame = 36 km/h), image values linear in [0, 1] unless stated. A pair ``(lo, hi)`` is a range
from which each world (drive) draws its own value with its seeded generator; a scalar is fixed.
Nothing in the camera-model group changes the ground truth: it acts on the images only.
"""
from __future__ import annotations

from dataclasses import dataclass, fields

__all__ = ["WorldConfig", "world_overrides"]


def _check_range(name: str, value, lo: float = float("-inf"), hi: float = float("inf")) -> None:
    pair = value if isinstance(value, tuple) else (value, value)
    if len(pair) != 2 or not (lo <= pair[0] <= pair[1] <= hi):
        raise ValueError(f"WorldConfig.{name}: need {lo} <= low <= high <= {hi}, got {value!r}")


@dataclass(frozen=True)
class WorldConfig:
    """The synthetic world's parameters (see the package docstring for the model).

    Drive and layout:
        seed: seed of the world; the same seed and config give the same world.
        length: metres of road; the drive has as many frames as the camera needs to cover it.
        camera_height: camera centre above the ground (KITTI 1.65 m).
        baseline: stereo baseline (udf and the original code: 0.54 m).
        lane_width: width of one lane.
        lanes_per_direction: choices for the number of lanes each way (one drawn per world): 1
            is a residential street with parked cars close to the camera, 2 an avenue.
        wobble_pitch, wobble_roll: amplitudes of the camera's pitch and roll oscillation, a
            function of the distance driven (a standing camera does not move).
        curve_slopes, curve_wavelengths: the centreline ``x = sum_k A_k sin(2 pi z / L_k +
            phi_k)`` with slope amplitudes ``curve_slopes`` (``A_k = slope_k L_k / 2 pi``).
        intersection_spacing: range of the distance between cross streets.
        building_gap: range of the gap between consecutive buildings of a city row.
        zone_length: range of the length of the alternating city and open-land zones.
        city_fraction: probability that the drive starts in a city zone.
        draw_distance, haze_start: primitives within ``draw_distance`` of the camera are drawn;
            surfaces fade into the backdrop between ``haze_start`` and ``draw_distance``.
        backdrop_margin: distance of the backdrop cylinder beyond the farthest road point.

    Motion (the camera's speed profile and the traffic):
        cruise_speed: range of the cruise speed of each stretch of road (m/frame).
        stretch_length: range of the length of a stretch of constant cruise speed.
        acceleration, deceleration: the camera's limits, m/frame per frame (0.025 = 2.5 m/s^2).
        stop_probability: probability that the camera stops before a cross street.
        stop_frames: range of the number of standing frames of a stop.
        traffic_speed: range of the speed of cars in the neighbouring and oncoming lanes.
        traffic_spacing: mean distance between cars of the neighbouring and oncoming lanes.
        lead_cars: range of the number of cars ahead in the camera's own lane; they follow the
            camera's profile with a lag, so they stop in the queue before it.
        parked_density: probability of a parked car per slot in city and in open land.

    Street furniture (off by default; the default world is drawn without it):
        street_furniture: items per metre of kerb on each side (0.04-0.08 is KITTI-like): thin
            rigid posts (0.06-0.15 m wide, 2.5-4 m), street lamps (a pole with an arm over the
            road and a head), bollards (0.1-0.2 m, 1 m) and signs on posts whose plate (0.5-0.9
            m) carries a high-contrast printed pattern (rings, arrows, stripes, digit-like
            blobs) in real sign colours. Thin vertical structure is where matchers and networks
            fail on real streets; these are boxes of the same ray caster as everything else, so
            the exact ground truth holds on them. They are drawn from a generator of their own
            (seeded by the world seed), so the rest of the world does not change with them.

    Street look (all off by default; the default world is drawn exactly as without them):
        car_shape: true (or 1) gives every car (parked, lane, lead and crossing) a real
            silhouette (:mod:`.cars`): a lower body 0.15-0.8 m above the ground, a bonnet
            lower than the cab, a rear deck or boot, a cab of window glass set back, and the
            tyres below the body; sedans, hatchbacks and vans. Each car stays one rigid object
            (its parts share the two ids of its body and cabin, and its object index).
        car_palette: "default" (the original palette), "muted" (real traffic: mostly greys,
            silvers, whites and blacks, dark blues and reds, few bright colours) or a number
            in [0, 1], the fraction of cars painted from the muted palette ("muted" = 1). The
            colours come from the same random draws as before, so nothing else changes.
        tree_crowns: "sphere" (one crown sphere per tree) or "clusters": 5-12 smaller
            jittered spheres (0.35-0.55 of the crown's radius) with gaps between them and 2-3
            branch boxes from the trunk, in the crown's place, drawn from a generator of their
            own (``default_rng([seed, TREE_STREAM])``, :mod:`.trees`).
        asphalt_grain: in [0, 1]; 0 is the original cloudy asphalt, 1 replaces its large light
            and dark blotches and repaired patches by fine, even grain (chippings of 2-16 cm,
            low amplitude) with faint tyre tracks; in between a blend. Markings stay.
        sky_exposure: factor on the sky's linear brightness (1 = as before, > 1 over-exposes
            it towards white as real KITTI frames do; the hills of the backdrop keep theirs).

    People and camera motion (all off by default; the default world is drawn exactly as
    without them):
        pedestrians: people per metre of sidewalk on each side (0.02-0.08 is a busy street;
            at most 0.5): standing, walking the sidewalks at 0.1-0.17 m/frame, and crossing the
            road at cross streets (:mod:`.people`). Each person is one rigid object (legs,
            torso, arms and head are boxes and a sphere), never overlapping cars or other
            people, with its own object index.
        cyclists: cyclists per metre of road edge on each side (at most 0.1): a rider on a
            bike (flat-box wheels, a tube frame) 0.38 m inside the road's edge at 0.3-0.6
            m/frame, with the traffic of that side. People and cyclists are drawn from a
            generator of their own (``default_rng([seed, PEOPLE_STREAM])``) after the traffic,
            so the rest of the world does not change with them.
        camera_creep: probability per stretch (``stretch_length``) that the camera creeps at
            0.1-0.4 m/frame over its first 8-25 m (slow traffic: nearly static pairs).
        lane_changes: probability per stretch that the camera changes to the neighbouring
            lane and back (avenues only: two lanes per direction), each a smooth 35-50 m
            transition; cars of that lane that would meet it are taken off the road.
        parked_stretches: probability per stretch that the camera stands 20-60 frames at its
            start (not near a cross street) while traffic and people move on.
            The three camera-motion fields draw from a generator of their own
            (``default_rng([seed, EGO_STREAM])``, :mod:`.ego`) and change nothing but the
            camera's path (and the lead cars', which follow it).

    Materials and light:
        texture_contrast: scale of every stochastic texture amplitude (0 = flat colours; the
            default 1.4 matches real KITTI frames' gradient and detail statistics).
        sun_elevation, sun_azimuth: range of the sun direction of a drive (azimuth relative to
            the drive's start heading).
        ambient: range of the sky's ambient light, relative to the sun's 1.
        shadows: whether objects cast shadows (shadow rays towards the sun).

    Camera model (images only):
        exposure: range of a drive's exposure factor (1 = a sunlit ground at full scale).
        gamma: the camera's response, ``display = linear ** (1 / gamma)``.
        saturation: colour saturation of the images, ``display = grey + saturation * (rgb -
            grey)`` with ``grey`` the pixel's luminance (Rec. 601: 0.299 R + 0.587 G + 0.114 B),
            clipped to [0, 1]: 0 gives grey cameras (R = G = B), above 1 oversaturates.
        vignetting: relative fall-off at the image corners (``1 - v r^2``, ``r = 1`` there).
        blur_sigma: optical blur (Gaussian sigma) in pixels of a 1242-wide image; scaled with the
            output width.
        noise_read, noise_shot: sensor noise ``sigma^2 = read^2 + shot * value`` (display units).
        stereo_gain, stereo_white_balance: standard deviations of the right camera's gain and of
            its per-channel white balance relative to the left camera (drawn per drive).
        pair_exposure_jitter: standard deviation of the log exposure change between the two
            frames of a pair (:func:`.render.render_sample`): frame t+1's left and right images
            get the exposure times ``exp(N(0, jitter))``, drawn per pair from a generator of
            its own (seeded by world seed and frame); frame t keeps the drive's exposure. Real
            auto-exposure varies from frame to frame, which breaks brightness constancy; the
            ground truth is unchanged. Off (0) by default.
    """
    seed: int = 0
    length: float = 1500.0
    camera_height: float = 1.65
    baseline: float = 0.54
    lane_width: float = 3.2
    lanes_per_direction: tuple[int, ...] = (1, 1, 2)
    wobble_pitch: float = 0.4
    wobble_roll: float = 0.25
    curve_slopes: tuple[float, float, float] = (0.35, 0.22, 0.13)
    curve_wavelengths: tuple[float, float, float] = (300.0, 170.0, 110.0)
    intersection_spacing: tuple[float, float] = (110.0, 240.0)
    building_gap: tuple[float, float] = (0.0, 5.0)
    zone_length: tuple[float, float] = (150.0, 350.0)
    city_fraction: float = 0.5
    draw_distance: float = 160.0
    haze_start: float = 100.0
    backdrop_margin: float = 1500.0
    cruise_speed: tuple[float, float] = (0.9, 2.1)
    stretch_length: tuple[float, float] = (60.0, 220.0)
    acceleration: float = 0.025
    deceleration: float = 0.04
    stop_probability: float = 0.35
    stop_frames: tuple[int, int] = (4, 20)
    traffic_speed: tuple[float, float] = (0.7, 1.6)
    traffic_spacing: float = 40.0
    lead_cars: tuple[int, int] = (0, 2)
    parked_density: tuple[float, float] = (0.55, 0.2)
    texture_contrast: float = 1.4
    sun_elevation: tuple[float, float] = (15.0, 45.0)
    sun_azimuth: tuple[float, float] = (0.0, 360.0)
    ambient: tuple[float, float] = (0.12, 0.35)
    shadows: bool = True
    exposure: tuple[float, float] = (1.2, 1.7)
    gamma: float = 2.2
    saturation: float = 1.0
    vignetting: float = 0.25
    blur_sigma: float = 0.8
    noise_read: float = 0.006
    noise_shot: float = 1.5e-4
    stereo_gain: float = 0.03
    stereo_white_balance: float = 0.015
    street_furniture: float = 0.0
    pair_exposure_jitter: float = 0.0
    pedestrians: float = 0.0
    cyclists: float = 0.0
    camera_creep: float = 0.0
    lane_changes: float = 0.0
    parked_stretches: float = 0.0
    car_shape: bool = False
    car_palette: str | float = "default"
    tree_crowns: str = "sphere"
    asphalt_grain: float = 0.0
    sky_exposure: float = 1.0

    def __post_init__(self) -> None:
        for f in fields(self):                       # ranges given as lists become tuples
            if isinstance(getattr(self, f.name), list):
                object.__setattr__(self, f.name, tuple(getattr(self, f.name)))
        if isinstance(self.seed, bool) or int(self.seed) != self.seed or self.seed < 0:
            raise ValueError(f"WorldConfig.seed must be an integer >= 0, got {self.seed!r}")
        if not self.length > 0:
            raise ValueError(f"WorldConfig.length must be > 0, got {self.length}")
        if not 0 < self.haze_start < self.draw_distance:
            raise ValueError("WorldConfig: need 0 < haze_start < draw_distance, got "
                             f"{self.haze_start}, {self.draw_distance}")
        if not self.lanes_per_direction or any(n not in (1, 2) for n in self.lanes_per_direction):
            raise ValueError("WorldConfig.lanes_per_direction: choices among 1 and 2, got "
                             f"{self.lanes_per_direction!r}")
        _check_range("cruise_speed", self.cruise_speed, 0.05, 5.0)
        _check_range("traffic_speed", self.traffic_speed, 0.05, 5.0)
        _check_range("stretch_length", self.stretch_length, 1.0)
        _check_range("stop_frames", self.stop_frames, 0)
        _check_range("lead_cars", self.lead_cars, 0, 6)
        _check_range("sun_elevation", self.sun_elevation, 5.0, 90.0)
        _check_range("ambient", self.ambient, 0.0, 10.0)
        _check_range("exposure", self.exposure, 0.05, 20.0)
        for name in ("acceleration", "deceleration", "gamma"):
            if not getattr(self, name) > 0:
                raise ValueError(f"WorldConfig.{name} must be > 0, got {getattr(self, name)}")
        for name in ("stop_probability", "city_fraction", "vignetting"):
            _check_range(name, getattr(self, name), 0.0, 1.0)
        for name in ("texture_contrast", "blur_sigma", "noise_read", "noise_shot", "stereo_gain",
                     "stereo_white_balance", "traffic_spacing"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"WorldConfig.{name} must be >= 0, got {getattr(self, name)}")
        if isinstance(self.saturation, bool) or not isinstance(self.saturation, (int, float)) \
                or not 0.0 <= self.saturation <= 3.0:      # NaN and inf fail too
            raise ValueError("WorldConfig.saturation must be a number in [0, 3], got "
                             f"{self.saturation!r}")
        _check_range("parked_density", tuple(sorted(self.parked_density)), 0.0, 1.0)
        for name, hi in (("street_furniture", 1.0), ("pair_exposure_jitter", 1.0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not 0.0 <= value <= hi:                 # NaN and inf fail too
                raise ValueError(f"WorldConfig.{name} must be a number in [0, {hi}], got "
                                 f"{value!r}")
        _check_street_look(self)
        _check_people_and_motion(self)


def _is_number(value, lo: float, hi: float) -> bool:
    """Whether ``value`` is a real number (not a bool) in ``[lo, hi]`` (NaN and inf are not)."""
    return not isinstance(value, bool) and isinstance(value, (int, float)) and lo <= value <= hi


def _check_street_look(cfg: WorldConfig) -> None:
    """Validate the street-look fields (``car_shape`` .. ``sky_exposure``) of ``cfg``."""
    if cfg.car_shape not in (True, False) or not isinstance(cfg.car_shape, (bool, int)):
        raise ValueError(f"WorldConfig.car_shape must be true/false (or 1/0), got "
                         f"{cfg.car_shape!r}")
    if not (cfg.car_palette in ("default", "muted") or _is_number(cfg.car_palette, 0.0, 1.0)):
        raise ValueError("WorldConfig.car_palette must be 'default', 'muted' or a number in "
                         f"[0, 1], got {cfg.car_palette!r}")
    if cfg.tree_crowns not in ("sphere", "clusters"):
        raise ValueError("WorldConfig.tree_crowns must be 'sphere' or 'clusters', got "
                         f"{cfg.tree_crowns!r}")
    if not _is_number(cfg.asphalt_grain, 0.0, 1.0):
        raise ValueError(f"WorldConfig.asphalt_grain must be a number in [0, 1], got "
                         f"{cfg.asphalt_grain!r}")
    if not _is_number(cfg.sky_exposure, 0.1, 10.0):
        raise ValueError(f"WorldConfig.sky_exposure must be a number in [0.1, 10], got "
                         f"{cfg.sky_exposure!r}")



def _check_people_and_motion(cfg: WorldConfig) -> None:
    """Validate the people and camera-motion fields (``pedestrians`` .. ``parked_stretches``)."""
    for name, hi in (("pedestrians", 0.5), ("cyclists", 0.1), ("camera_creep", 1.0),
                     ("lane_changes", 1.0), ("parked_stretches", 1.0)):
        value = getattr(cfg, name)
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not 0.0 <= value <= hi:                     # NaN and inf fail too
            raise ValueError(f"WorldConfig.{name} must be a number in [0, {hi}], got {value!r}")

def _preset_names() -> list[str]:
    from .presets import PRESETS
    return sorted(PRESETS)


def world_overrides(text: str) -> dict:
    """Parse ``"name=value;name=lo,hi;..."`` into :class:`WorldConfig` overrides (what
    ``udf render --world`` takes): a value with a comma is a tuple, ``true``/``false`` are bools,
    numbers keep the type of the field's default (an int field takes an int), a text field
    (``car_palette``, ``tree_crowns``) takes a word or a number. An item without ``=`` names a
    world of :data:`udf_lib.data.synthetic.presets.PRESETS` (``street``): its overrides, with
    the items after it on top (``"street;saturation=0.6"``). The seed is not an override
    (``--seed``).

    Raises:
        ValueError: an unknown field, a malformed item or a value the field refuses (the message
            names it).
    """
    known = {f.name: f for f in fields(WorldConfig) if f.name != "seed"}
    defaults = WorldConfig()
    out: dict = {}
    for item in (part.strip() for part in text.split(";")):
        if not item:
            continue
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep:
            from .presets import PRESETS       # presets builds on this module
            if name in PRESETS:
                out.update(PRESETS[name])
                continue
        if not sep or name not in known:
            raise ValueError(f"world override {item!r}: expected NAME=VALUE with NAME one of "
                             f"{sorted(known)}, or a named world ({', '.join(_preset_names())})")
        default = getattr(defaults, name)

        def scalar(v: str, like):
            v = v.strip()
            if isinstance(like, bool):
                if v.lower() not in ("true", "false", "1", "0"):
                    raise ValueError(f"world override {name}: {v!r} is not true/false")
                return v.lower() in ("true", "1")
            if isinstance(like, str):           # a word, or a number where the field takes one
                try:
                    return float(v)
                except ValueError:
                    return v.lower()
            try:
                return int(v) if isinstance(like, int) else float(v)
            except ValueError:
                kind = "a whole number" if isinstance(like, int) else "a number"
                raise ValueError(f"world override {name}: {v!r} is not {kind}") from None

        if isinstance(default, tuple):
            parts = value.split(",")
            out[name] = tuple(scalar(v, default[min(i, len(default) - 1)])
                              for i, v in enumerate(parts))
        else:
            out[name] = scalar(value, default)
    WorldConfig(**out)      # validates the values now, with the field names in the message
    return out
