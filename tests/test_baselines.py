"""OpenCV baselines: they recover a known shift, in udf's sign conventions."""
import cv2
import numpy as np
import pytest

from udf_lib.baselines import opencv_disparity, opencv_flow, opencv_right_disparity, search_range


def texture(h, w, seed=0):
    rng = np.random.default_rng(seed)
    small = rng.random((h // 4 + 2, w // 4 + 2, 3))
    big = cv2.resize(small, (w + 8, h + 8), interpolation=cv2.INTER_CUBIC)
    return (np.clip(big, 0, 1) * 255).astype(np.uint8)


@pytest.mark.parametrize("method", ["dis_fast", "dis_medium", "farneback"])
def test_flow_recovers_a_shift(method):
    big = texture(96, 128)
    img1 = big[4:100, 4:132]
    img2 = big[4:100, 1:129]          # content moves right by 3 px: F12 = (+3, 0)
    flow = opencv_flow(img1, img2, method)
    assert flow.shape == (96, 128, 2) and flow.dtype == np.float32
    inner = flow[16:-16, 16:-16]
    assert abs(np.median(inner[..., 0]) - 3.0) < 0.3
    assert abs(np.median(inner[..., 1])) < 0.3


@pytest.mark.parametrize("method", ["sgbm", "sgbm_3way", "bm"])
def test_disparity_recovers_a_shift(method):
    big = texture(96, 160, seed=1)
    left = big[4:100, 20:148]
    right = big[4:100, 26:154]        # u_right = u_left - 6: disparity +6
    disp = opencv_disparity(left, right, method, num_disparities=32)
    assert disp.shape == (96, 128)
    inner = disp[16:-16, 40:-16]
    assert abs(np.median(inner[inner > 0]) - 6.0) < 0.5


def test_right_disparity_recovers_the_shift_with_its_blind_band_on_the_right():
    """The right image's disparity of the same pair is +6 as well; the band the matcher cannot
    search (SGBM's first num_disparities columns of its left view) lies at the right image's
    right edge, so the mirroring is undone."""
    big = texture(96, 160, seed=1)
    left, right = big[4:100, 20:148], big[4:100, 26:154]
    d_right = opencv_right_disparity(left, right, "sgbm", num_disparities=32)
    assert d_right.shape == (96, 128) and d_right.dtype == np.float32
    inner = d_right[16:-16, 16:-40]
    assert abs(np.median(inner[inner > 0]) - 6.0) < 0.5
    assert (d_right[:, -24:] > 0).mean() < 0.1 < (d_right[:, :24] > 0).mean()


def test_search_range_is_a_fifth_of_the_width_in_steps_of_16():
    assert [search_range(w) for w in (128, 416, 1242)] == [32, 96, 256]


def test_unknown_methods_are_named():
    img = texture(32, 32)
    with pytest.raises(ValueError, match="dis_medium"):
        opencv_flow(img, img, "lucas")
    with pytest.raises(ValueError, match="sgbm"):
        opencv_disparity(img, img, "graphcut")
