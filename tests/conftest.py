"""Shared fixtures of the test suite."""
import shutil
from pathlib import Path

import pytest
import torch


@pytest.fixture(scope="module")
def small_val(tmp_path_factory) -> Path:
    """The first three pairs of the shipped evaluation set (validation is per image)."""
    return copy_val_pairs(tmp_path_factory.mktemp("val"), 3)


def copy_val_pairs(root: Path, count: int) -> Path:
    """The first ``count`` pairs of the shipped evaluation set ``data_samples/kitti2015``, copied
    into ``root`` (every folder of the layout; validation is per image)."""
    from udf_lib.demo import DATA_SAMPLES

    names = {f"{i:06d}" for i in range(count)}
    for folder in (DATA_SAMPLES / "kitti2015").iterdir():
        (root / folder.name).mkdir()
        for f in folder.iterdir():
            if f.name[:6] in names:
                shutil.copy(f, root / folder.name / f.name)
    return root


@pytest.fixture(scope="module")
def one_thread():
    """Run a test module with one torch thread: its tensors are small, one thread is as fast as
    several on an idle machine and avoids oversubscription on a shared one (2 threads made
    test_widgets 8x slower there). Use with ``pytestmark = pytest.mark.usefixtures(...)``."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="session", autouse=True)
def data_samples_rendered():
    """The parts of data_samples/ that are not in the repository (raw/, odometry/), rendered on
    first use and verified against data_samples/manifest.json before any test reads them (a
    fresh clone: a few minutes with one process per core; afterwards nothing)."""
    from udf_lib.data.samples import ensure_samples

    ensure_samples(progress=False, log=lambda message: None)
