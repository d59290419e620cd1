"""The synthetic cameras' colour saturation (``WorldConfig.saturation``): a camera-model field,
``display = grey + saturation * (rgb - grey)`` (Rec. 601 luminance), that changes the images
only and leaves the default images bit for bit as they were."""
from __future__ import annotations

import numpy as np
import pytest

from udf_lib.data import synthetic as syn

SIZE = (104, 32)
SEED, LENGTH, FRAME = 6, 300.0, 40
IMAGES = ("left1", "right1", "left2", "right2")
GROUND_TRUTH = ("depth1", "depth2", "disp1", "disp1_right", "flow", "flow_occ_valid",
                "flow_noc_valid", "disp_occ_valid", "disp_noc_valid", "obj_map", "T12", "pose1", "pose2")


def _render(**overrides) -> syn.Sample:
    """Frame FRAME of the seed-SEED drive with the default (noisy, KITTI-like) camera."""
    return syn.render_sample(syn.make_world(seed=SEED, length=LENGTH, **overrides), FRAME, SIZE)


@pytest.fixture(scope="module")
def renders() -> dict:
    return {"default": _render(), "1": _render(saturation=1.0), "0": _render(saturation=0.0),
            "2": _render(saturation=2.0)}


def _spread(img: np.ndarray) -> float:
    """Mean over the pixels of the spread of the three channels."""
    return float((img.max(axis=-1) - img.min(axis=-1)).mean())


def test_saturation_zero_gives_grey_images(renders):
    """0 gives grey cameras: R == G == B exactly, sensor noise included, in all four images."""
    for name in IMAGES:
        img = getattr(renders["0"], name)
        assert img.dtype == np.float32 and img.min() >= 0.0 and img.max() <= 1.0, name
        assert np.array_equal(img[..., 0], img[..., 1]), name
        assert np.array_equal(img[..., 1], img[..., 2]), name
        assert _spread(getattr(renders["default"], name)) > 0.01, name  # the default has colour
    # the grey is the luminance: the mean brightness stays (up to noise and the clip)
    grey = renders["default"].left1 @ np.array([0.299, 0.587, 0.114], np.float32)
    assert abs(float(renders["0"].left1[..., 0].mean()) - float(grey.mean())) < 0.01


def test_saturation_one_equals_the_default_bit_for_bit(renders, monkeypatch):
    """1 (the default, as a float or an int) is today's camera: the colour step is skipped, not
    computed (``grey + 1 * (rgb - grey)`` differs from ``rgb`` in the last bit of about a third
    of the values). With NaN luminance weights the default images stay the same, bit for bit,
    while any saturation that is computed turns NaN (the patch takes effect)."""
    assert syn.WorldConfig().saturation == 1.0
    for name in IMAGES:
        assert np.array_equal(getattr(renders["1"], name), getattr(renders["default"], name)), name
    from udf_lib.data.synthetic import camera
    monkeypatch.setattr(camera, "LUMA_WEIGHTS", np.full(3, np.nan, np.float32))
    for overrides in ({}, {"saturation": 1}, {"saturation": 1.0}):
        s = _render(**overrides)
        for name in IMAGES:
            assert np.array_equal(getattr(s, name), getattr(renders["default"], name)), \
                (overrides, name)
    assert np.isnan(_render(saturation=0.5).left1).all()


def test_saturation_two_increases_the_channel_spread(renders):
    for name in IMAGES:
        default, more = _spread(getattr(renders["default"], name)), _spread(getattr(renders["2"],
                                                                                     name))
        assert more > 1.3 * default, (name, default, more)
        img = getattr(renders["2"], name)
        assert img.min() >= 0.0 and img.max() <= 1.0, name           # clipped


def test_saturation_changes_images_not_ground_truth(renders):
    for name in GROUND_TRUTH:
        assert np.array_equal(getattr(renders["0"], name), getattr(renders["1"], name)), name
        assert np.array_equal(getattr(renders["2"], name), getattr(renders["1"], name)), name
    assert not np.array_equal(renders["0"].left1, renders["1"].left1)


@pytest.mark.parametrize("value", [-0.1, -1.0, float("nan"), float("inf"), 3.5])
def test_bad_saturation_is_refused(value):
    with pytest.raises(ValueError, match=r"WorldConfig\.saturation"):
        syn.WorldConfig(saturation=value)


def test_world_override_parses_saturation_as_a_float():
    for text, value in (("saturation=0", 0.0), ("saturation=2", 2.0), ("saturation=0.5", 0.5)):
        out = syn.world_overrides(text)
        assert out == {"saturation": value} and type(out["saturation"]) is float, text
    with pytest.raises(ValueError, match=r"WorldConfig\.saturation"):
        syn.world_overrides("saturation=-1")


def test_render_command_takes_saturation_zero(tmp_path):
    """``udf render ... --world "saturation=0"`` writes grey images (and the same ground truth)."""
    import cv2

    from udf_lib.cli import main
    for name, extra in (("grey", ["--world", "saturation=0"]), ("colour", [])):
        assert main(["render", "kitti2015", str(tmp_path / name), "--size", "104x32", "--count",
                     "1", "--no-progress", *extra]) == 0
    grey = cv2.imread(str(tmp_path / "grey" / "image_2" / "000000_10.png"))
    colour = cv2.imread(str(tmp_path / "colour" / "image_2" / "000000_10.png"))
    assert (grey[..., 0] == grey[..., 1]).all() and (grey[..., 1] == grey[..., 2]).all()
    assert not (colour[..., 0] == colour[..., 1]).all()
    flow = [cv2.imread(str(tmp_path / n / "flow_occ" / "000000_10.png"), cv2.IMREAD_UNCHANGED)
            for n in ("grey", "colour")]
    assert np.array_equal(*flow)
