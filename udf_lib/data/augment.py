"""Photometric augmentation of a training item: brightness, contrast, gamma, colour and noise.

The original code has it written and commented out (``monodepth_dataloader.py``, Godard's
``augment_image_pair``: gamma in [0.8, 1.2], brightness in [0.5, 2.0], a colour factor per
channel in [0.8, 1.2], then clipping to [0, 1]); the paper trains without it. As there, one
draw of gamma, brightness, contrast and colour applies to all four images ``L1, R1, L2, R2``
alike, so that matching between them stays exact (the warps compare like with like); udf adds
a contrast factor and sensor noise, which is drawn for each image on its own, as a camera's is.

With ``x`` in [0, 1] and the mean ``m`` of the four images:

    x' = clip(colour * brightness * (m + contrast * (x ** gamma - m)) + noise, 0, 1).

It changes no geometry: ``K``, the baseline and every ground truth stay as they are.
"""
from __future__ import annotations

from typing import Mapping

import numpy as np
import torch
from torch import Tensor

__all__ = ["GAMMA", "BRIGHTNESS", "CONTRAST", "COLOUR", "NOISE", "photometric_augment"]

#: ranges of the draws (the first three as in the original code's commented-out augmentation)
GAMMA = (0.8, 1.2)
BRIGHTNESS = (0.5, 2.0)
COLOUR = (0.8, 1.2)
#: udf's additions: a contrast factor about the images' mean, and Gaussian noise of up to this
#: standard deviation
CONTRAST = (0.8, 1.2)
NOISE = 0.02

_IMAGES = ("L1", "R1", "L2", "R2")


def photometric_augment(sample: Mapping[str, Tensor], rng: np.random.Generator
                        ) -> dict[str, Tensor]:
    """A copy of ``sample`` with ``L1, R1, L2, R2`` (float ``(3, H, W)`` in [0, 1]) augmented
    by one draw of ``rng`` (module docstring); other entries are kept as they are."""
    gamma = float(rng.uniform(*GAMMA))
    brightness = float(rng.uniform(*BRIGHTNESS))
    contrast = float(rng.uniform(*CONTRAST))
    colour = torch.from_numpy(rng.uniform(*COLOUR, 3).astype(np.float32))[:, None, None]
    sigma = float(rng.uniform(0.0, NOISE))
    images = {k: sample[k].clamp(0, 1) ** gamma for k in _IMAGES}
    mean = torch.stack([images[k].mean() for k in _IMAGES]).mean()
    out = dict(sample)
    for k in _IMAGES:
        x = colour * brightness * (mean + contrast * (images[k] - mean))
        noise = torch.from_numpy(rng.standard_normal(x.shape, dtype=np.float32)) * sigma
        out[k] = (x + noise).clamp(0, 1).to(sample[k].dtype)
    return out
