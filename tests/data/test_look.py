"""udf_lib.data.look against analytic images and, where ../shared is present, the maintainers'
reference script world_stats.py on the same PNGs."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from udf_lib.data import kitti
from udf_lib.data.look import REAL_KITTI, look_statistics
from udf_lib.data.synthetic import make_world, render_stereo

REFERENCE = Path(__file__).resolve().parents[3] / "shared" / "tools" / "world_stats.py"


def test_flat_and_noisy_images():
    flat = look_statistics([np.full((128, 416, 3), 0.5, np.float32)])
    assert flat["flat"] == 1.0 and flat["grad"] == 0.0 and flat["detail"] == 0.0
    noise = np.random.default_rng(0).uniform(0, 1, (128, 416, 3)).astype(np.float32)
    rough = look_statistics([noise])
    assert rough["flat"] == 0.0 and rough["detail"] > 0.1
    # noise averages away at coarse scales: the coarse gradient falls, as the docstring says
    assert rough["grad104"] < 0.5 * rough["grad"]
    with pytest.raises(ValueError, match="no images"):
        look_statistics([])


def test_a_vertical_edge():
    img = np.zeros((128, 416, 3), np.float32)
    img[:, 208:] = 1.0
    s = look_statistics([img])
    assert 0.95 < s["flat"] < 1.0 and 0 < s["grad"] < 0.01
    assert set(REAL_KITTI) == set(s)


def test_saturation_of_known_colours():
    """HSV saturation is (max - min) / max on 0-255: pure red 255, a grey 0, (200, 100, 100)
    127.5; a grey-camera image (2-D) 0."""
    red = np.zeros((128, 416, 3), np.uint8)
    red[..., 0] = 255
    assert look_statistics([red])["sat"] == 255
    assert look_statistics([np.full((64, 208, 3), 0.4, np.float32)])["sat"] == 0
    pink = np.zeros((128, 416, 3), np.uint8)
    pink[:] = (200, 100, 100)
    assert abs(look_statistics([pink])["sat"] - 127.5) <= 1
    half = np.concatenate([red[:, :208], pink[:, :208] * 0 + 128], axis=1)
    assert abs(look_statistics([half])["sat"] - 127.5) <= 1
    assert look_statistics([np.full((128, 416), 0.3, np.float32)])["sat"] == 0


@pytest.mark.skipif(not REFERENCE.is_file(),
                    reason="the maintainers' reference script world_stats.py is not here (a "
                           "user's clone does not have it)")
def test_agrees_with_the_reference_script(tmp_path):
    spec = importlib.util.spec_from_file_location("world_stats", REFERENCE)
    ref = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ref)
    world = make_world(seed=3, length=300.0)
    images, paths = [], []
    for i, frame in enumerate((20, 90)):
        left, right = render_stereo(world, frame, (416, 128))
        for j, img in enumerate((left, right)):
            path = tmp_path / f"{i}{j}.png"
            kitti.write_image(path, img)
            images.append(kitti.read_image(path))
            paths.append(str(path))
    ours = look_statistics(images)
    _, flat, grad, detail = ref.look(paths)
    coarse = ref.coarse(paths)
    assert abs(ours["flat"] - flat) < 0.005
    assert abs(ours["grad"] - grad) < 0.001 and abs(ours["detail"] - detail) < 0.001
    assert abs(ours["grad208"] - coarse[208]) < 0.001
    assert abs(ours["grad104"] - coarse[104]) < 0.001
    assert abs(ours["sat"] - ref.saturation(paths)) < 0.5
