"""udf_lib.fileio: every write whole or not at all, through one atomic writer."""
from __future__ import annotations

import os
import stat
from pathlib import Path

import cv2
import numpy as np
import pytest

from udf_lib import fileio


def test_a_failing_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path: Path) -> None:
    path = tmp_path / "sub" / "a.bin"
    fileio.atomic_write_bytes(path, b"old")

    def half(f):
        f.write(b"ne")
        raise RuntimeError("killed mid-write")

    with pytest.raises(RuntimeError, match="killed"):
        fileio.atomic_write(path, half)
    assert path.read_bytes() == b"old"
    assert sorted(p.name for p in path.parent.iterdir()) == ["a.bin"]


def test_files_are_world_readable_and_durable_writes_reach_the_disk(tmp_path: Path,
                                                                    monkeypatch) -> None:
    synced = []
    real = os.fsync
    monkeypatch.setattr(os, "fsync", lambda fd: (synced.append(fd), real(fd)))
    fileio.atomic_write_text(tmp_path / "t.txt", "é\n")
    assert synced == []
    fileio.atomic_write(tmp_path / "c.pt", lambda f: f.write(b"x"), durable=True)
    assert len(synced) == 1
    assert (tmp_path / "t.txt").read_bytes() == "é\n".encode("utf-8")
    for name in ("t.txt", "c.pt"):
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == 0o644


@pytest.mark.parametrize("compression", [None, 1, 9])
def test_write_png_stores_the_pixels_exactly(tmp_path: Path, compression) -> None:
    rng = np.random.default_rng(0)
    grey16 = rng.integers(0, 65536, (5, 7), dtype=np.uint16)
    bgr8 = rng.integers(0, 256, (5, 7, 3), dtype=np.uint8)
    for name, array in (("g.png", grey16), ("c.png", bgr8[:, :, ::-1])):   # a view: any strides
        fileio.write_png(tmp_path / name, array, compression)
        np.testing.assert_array_equal(cv2.imread(str(tmp_path / name), cv2.IMREAD_UNCHANGED),
                                      array)


@pytest.mark.parametrize("wrapped", [False, True])
def test_a_failed_write_is_an_os_error_naming_the_file(tmp_path: Path, wrapped: bool) -> None:
    """A full disk or a file-size limit is an OSError naming the file it hit, also where the
    writer wraps it as torch.save does (a RuntimeError raised while handling the OSError)."""
    import errno

    def full(f):
        f.write(b"half")
        try:
            raise OSError(errno.EFBIG, "File too large")
        except OSError:
            if wrapped:
                raise RuntimeError("[enforce fail at inline_container.cc:672] . unexpected pos")
            raise

    path = tmp_path / "last.pt"
    with pytest.raises(OSError) as e:
        fileio.atomic_write(path, full)
    assert (e.value.errno, e.value.filename) == (errno.EFBIG, str(path))
    assert list(tmp_path.iterdir()) == []
