"""The camera model: KITTI's intrinsics and stereo rig, and the sensor that makes the images.

Geometry: KITTI's rectified intrinsics (fx = fy = 721.5377, cx 609.5593, cy 172.854 at
1242 x 375) scaled to any output size as ``scale_intrinsics`` does (fx, cx by ``W / 1242``; fy,
cy by ``H / 375``); the right camera is the left one moved by +baseline along its x axis.

The sensor turns linear radiance ``L`` ``(H, W, 3)`` into a display image, in this order:

1. exposure of the drive (times a pair's relative exposure ``gain`` for frame t+1 of a pair,
   :func:`pair_exposure`) and vignetting ``1 - v r^2`` (``r = 1`` in the image corners);
2. optical blur, a Gaussian of ``blur_sigma`` pixels at 1242 wide (scaled with the width);
3. the camera's gain and white balance: the right camera differs from the left by a gain and a
   per-channel factor drawn per drive (KITTI's two colour cameras are not matched exactly);
4. the response ``display = L ** (1 / gamma)``, clipped to [0, 1] (bright surfaces saturate);
5. sensor noise, Gaussian with ``sigma^2 = read^2 + shot * display``, drawn from a generator
   seeded by (world seed, frame, camera), so that every render of a frame is the same.
6. the colour saturation ``display = grey + saturation * (rgb - grey)``, ``grey`` the luminance
   (Rec. 601 weights 0.299, 0.587, 0.114), then the clip to [0, 1]: as a camera's colour
   processing, it acts on the noisy values, so ``saturation = 0`` gives R = G = B exactly and
   oversaturating amplifies the chroma noise too (skipped at the default 1: same bits as before).

None of this touches the ground truth: it is computed from the geometry alone.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from .config import WorldConfig

__all__ = ["KITTI_FULL_SIZE", "KITTI_FX", "KITTI_CX", "KITTI_CY", "IDEAL_CAMERA",
           "LUMA_WEIGHTS", "kitti_intrinsics", "check_size", "Sensor", "draw_sensor",
           "pair_exposure", "develop"]

#: KITTI's rectified intrinsics at the full 1242 x 375 resolution (most raw drives).
KITTI_FULL_SIZE = (1242, 375)
KITTI_FX, KITTI_CX, KITTI_CY = 721.5377, 609.5593, 172.854
#: :class:`WorldConfig` overrides for a noise-free, perfectly matched pair of cameras (no
#: vignetting or blur): the exact photometric identities of the course hold pixel for pixel
#: (``make_world(seed, **IDEAL_CAMERA)``); the default camera is KITTI-like.
IDEAL_CAMERA = dict(noise_read=0.0, noise_shot=0.0, stereo_gain=0.0, stereo_white_balance=0.0,
                    vignetting=0.0, blur_sigma=0.0)
#: Rec. 601 luminance weights of R, G, B: the grey of the saturation step
LUMA_WEIGHTS = np.array([0.299, 0.587, 0.114], np.float32)


def check_size(size: tuple[int, int]) -> tuple[int, int]:
    """``(W, H)`` as integers >= 2, or a ValueError."""
    if len(size) != 2 or min(size) < 2 or any(int(s) != s for s in size):
        raise ValueError(f"size must be (W, H) with integers >= 2, got {size!r}")
    return int(size[0]), int(size[1])


def kitti_intrinsics(size: tuple[int, int]) -> np.ndarray:
    """KITTI's ``K`` scaled to ``size = (W, H)`` (``scale_intrinsics`` semantics): ``(3, 3)``."""
    w, h = check_size(size)
    sx, sy = w / KITTI_FULL_SIZE[0], h / KITTI_FULL_SIZE[1]
    return np.array([[KITTI_FX * sx, 0.0, KITTI_CX * sx],
                     [0.0, KITTI_FX * sy, KITTI_CY * sy],
                     [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class Sensor:
    """A drive's sensor settings: exposure and, per camera (0 left, 1 right), RGB gains."""
    exposure: float
    gains: np.ndarray       # (2, 3)


def draw_sensor(cfg: WorldConfig, rng: np.random.Generator) -> Sensor:
    """The sensor of a drive, drawn from the config's ranges."""
    right = (1.0 + cfg.stereo_gain * rng.standard_normal()) \
        * (1.0 + cfg.stereo_white_balance * rng.standard_normal(3))
    return Sensor(float(rng.uniform(*cfg.exposure)), np.stack([np.ones(3), right]))


def pair_exposure(cfg: WorldConfig, frame: int) -> float:
    """The relative exposure of frame ``frame + 1`` in the pair of frames ``(frame, frame + 1)``:
    ``exp(N(0, pair_exposure_jitter))`` from a generator of its own, seeded by (world seed,
    frame), so every render of a pair is the same; exactly 1.0 when the jitter is 0."""
    if cfg.pair_exposure_jitter <= 0:
        return 1.0
    rng = np.random.default_rng([cfg.seed, frame, 13])
    return float(np.exp(cfg.pair_exposure_jitter * rng.standard_normal()))


@functools.lru_cache(maxsize=8)
def _radius2(h: int, w: int) -> np.ndarray:
    """``r^2`` of the vignetting at the pixels of an ``h x w`` image (1 in the corners), float32;
    computed once per size (read-only)."""
    v, u = np.mgrid[0:h, 0:w].astype(np.float32)
    r2 = 0.5 * (((u - 0.5 * (w - 1)) / (0.5 * w)) ** 2 + ((v - 0.5 * (h - 1)) / (0.5 * h)) ** 2)
    r2.flags.writeable = False
    return r2


def _blur(img: np.ndarray, sigma: float) -> np.ndarray:
    """Separable Gaussian blur of ``(H, W, 3)`` with edge replication."""
    radius = int(np.ceil(3 * sigma))
    if sigma < 0.05 or radius < 1:
        return img
    x = np.arange(-radius, radius + 1)
    k = np.exp(-0.5 * (x / sigma) ** 2).astype(np.float32)
    k /= k.sum()
    pad = np.pad(img, ((radius, radius), (0, 0), (0, 0)), mode="edge")
    img = sum(k[i] * pad[i:i + img.shape[0]] for i in range(len(k)))
    pad = np.pad(img, ((0, 0), (radius, radius), (0, 0)), mode="edge")
    return sum(k[i] * pad[:, i:i + img.shape[1]] for i in range(len(k)))


def develop(cfg: WorldConfig, sensor: Sensor, radiance: np.ndarray, camera: int, frame: int,
            gain: float = 1.0) -> np.ndarray:
    """The display image ``(H, W, 3)`` float32 in [0, 1] of linear ``radiance`` ``(H, W, 3)``
    seen by ``camera`` (0 left, 1 right) at ``frame`` (module docstring, steps 1-6); ``gain``
    multiplies the drive's exposure (a pair's exposure change, :func:`pair_exposure`)."""
    h, w = radiance.shape[:2]
    r2 = _radius2(h, w)
    exposure = sensor.exposure if gain == 1.0 else sensor.exposure * gain
    img = radiance * (exposure * (1.0 - cfg.vignetting * r2))[..., None]
    img = _blur(img, cfg.blur_sigma * w / KITTI_FULL_SIZE[0])
    img = img * sensor.gains[camera].astype(np.float32)
    img = np.power(np.clip(img, 0.0, 1.0), np.float32(1.0 / cfg.gamma))
    if cfg.noise_read > 0 or cfg.noise_shot > 0:
        rng = np.random.default_rng([cfg.seed, frame, camera, 7])
        sigma = np.sqrt(cfg.noise_read ** 2 + cfg.noise_shot * img)
        img = img + sigma * rng.standard_normal(img.shape, dtype=np.float32)
    if cfg.saturation != 1.0:   # after the noise: colour processing acts on the noisy values
        grey = img @ LUMA_WEIGHTS
        img = grey[..., None] + np.float32(cfg.saturation) * (img - grey[..., None])
    return np.clip(img, 0.0, 1.0).astype(np.float32)
