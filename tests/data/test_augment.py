"""udf_lib.data.augment: one photometric draw for the four images, noise per image, no
geometry touched; RawPairs applies it after the coin flips, reproducibly."""
from __future__ import annotations

import numpy as np
import torch

from udf_lib.data.augment import BRIGHTNESS, GAMMA, photometric_augment
from udf_lib.data.datasets import RawPairs
from udf_lib.demo import DATA_SAMPLES


def _sample(seed=0):
    g = torch.Generator().manual_seed(seed)
    img = torch.rand(3, 8, 12, generator=g) * 0.5 + 0.25
    return {"L1": img, "R1": img.clone(), "L2": img.clone(), "R2": img.roll(1, 2),
            "K": torch.eye(3), "baseline": torch.tensor(0.54)}


def test_one_draw_for_all_four_images(monkeypatch):
    import udf_lib.data.augment as aug
    monkeypatch.setattr(aug, "NOISE", 0.0)                  # the shared part alone
    s = _sample()
    out = photometric_augment(s, np.random.default_rng(3))
    assert torch.equal(out["L1"], out["R1"]) and torch.equal(out["L1"], out["L2"])
    # R2 is L1 shifted by a column: the same map of values applies to it
    assert torch.allclose(out["R2"], out["L1"].roll(1, 2), atol=1e-6)
    assert not torch.allclose(out["L1"], s["L1"], atol=1e-3)
    assert out["K"] is s["K"] and out["baseline"] is s["baseline"]
    assert all(float(out[k].min()) >= 0 and float(out[k].max()) <= 1 for k in ("L1", "R2"))


def test_formula_and_noise_per_image():
    s = _sample()
    rng = np.random.default_rng(7)
    out = photometric_augment(s, rng)
    ref = np.random.default_rng(7)
    gamma, brightness, contrast = ref.uniform(*GAMMA), ref.uniform(*BRIGHTNESS), ref.uniform(0.8, 1.2)
    colour = ref.uniform(0.8, 1.2, 3)[:, None, None]
    x = {k: s[k].numpy().astype(np.float64) ** gamma for k in ("L1", "R1", "L2", "R2")}
    mean = np.mean([v.mean() for v in x.values()])
    expected = np.clip(colour * brightness * (mean + contrast * (x["L1"] - mean)), 0, 1)
    inside = (expected > 0.05) & (expected < 0.95)
    assert np.abs(out["L1"].numpy() - expected)[inside].mean() < 0.02   # + noise <= 0.02 sd
    # each image has its own noise: L1 and R1 were equal, now differ slightly
    assert 0 < (out["L1"] - out["R1"]).abs().mean() < 0.05


def test_rawpairs_applies_it_reproducibly():
    root = DATA_SAMPLES / "raw"
    plain = RawPairs(root, (64, 32), augment=True, seed=2)
    photo = RawPairs(root, (64, 32), augment=True, seed=2, photometric=True)
    a, b, c = plain[5], photo[5], photo[5]
    assert bool(a["mirrored"]) == bool(b["mirrored"])      # the coin flips are unchanged
    assert torch.equal(b["L1"], c["L1"])                     # the same item twice
    assert not torch.allclose(a["L1"], b["L1"], atol=1e-3)
    assert torch.equal(a["K"], b["K"])
