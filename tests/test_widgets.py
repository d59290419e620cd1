"""Helpers of the course notebooks: udf_lib.widgets."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from udf_lib.data.synthetic import make_world, render_sample
from udf_lib.widgets import find_data_samples, mask_iou, sample_tensors

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def sample():
    return render_sample(make_world(0), 3, (64, 32))


def test_find_data_samples_from_notebooks_dir_and_root():
    expected = (ROOT / "data_samples").resolve()
    assert find_data_samples(ROOT / "notebooks").resolve() == expected
    assert find_data_samples(ROOT).resolve() == expected


def test_find_data_samples_falls_back_to_package(tmp_path):
    # tmp_path holds no data_samples/: the package location is the fallback.
    assert find_data_samples(tmp_path).resolve() == (ROOT / "data_samples").resolve()


def test_find_data_samples_prefers_nearer_folder(tmp_path):
    for part in ("raw", "kitti2015", "odometry"):
        (tmp_path / "data_samples" / part).mkdir(parents=True)
    assert find_data_samples(tmp_path / "data_samples" / "raw") == tmp_path / "data_samples"


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_sample_tensors_layouts(sample, dtype):
    t = sample_tensors(sample, dtype)
    h, w = sample.depth1.shape
    assert t["L1"].shape == (1, 3, h, w) and t["flow"].shape == (1, 2, h, w)
    assert t["depth1"].shape == (1, 1, h, w) and t["K"].shape == (1, 3, 3)
    assert all(v.dtype == dtype for v in t.values())
    # Channel order: flow channel 0 is u, images are RGB as rendered.
    assert torch.equal(t["flow"][0, 0], torch.from_numpy(sample.flow[..., 0]).to(dtype))
    assert torch.equal(t["R2"][0, 2], torch.from_numpy(sample.right2[..., 2]).to(dtype))
    assert torch.equal(t["moving"][0, 0].bool(), torch.from_numpy(sample.obj_map > 0))
    assert float(t["baseline"]) == pytest.approx(sample.baseline)
    assert torch.allclose(t["T12"][0].double(), torch.from_numpy(sample.T12), atol=1e-6)


def test_sample_tensors_rejects_bad_input(sample):
    with pytest.raises(TypeError, match="Sample"):
        sample_tensors({"left1": 1})
    with pytest.raises(ValueError, match="floating"):
        sample_tensors(sample, torch.int64)


def test_mask_iou():
    a = np.zeros((4, 4), bool)
    b = np.zeros((4, 4), bool)
    assert mask_iou(a, b) == 1.0
    a[0, :2] = True
    b[0, 1:3] = True
    assert mask_iou(a, b) == pytest.approx(1 / 3)
    assert mask_iou(torch.from_numpy(a).float(), torch.from_numpy(a)) == 1.0
    with pytest.raises(ValueError, match="shape"):
        mask_iou(a, b[:2])
