"""Atomic file writes: every file udf writes (images, ground truth, checkpoints, logs, reports)
appears whole or not at all -- a temporary file ``.NAME.XXXXXXXX.tmp`` in the same folder, then
``os.replace``. A crash mid-write leaves the previous version intact. A failed write (a full
disk, a file-size limit, no permission) raises an ``OSError`` that names ``path``.

* :func:`atomic_write`: any writer of a binary file object (``torch.save``, ``np.save``, ...);
* :func:`atomic_write_bytes`, :func:`atomic_write_text`: bytes, UTF-8 text;
* :func:`write_png`: an image array as a PNG (OpenCV's channel order).
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import BinaryIO, Callable, Union

import cv2
import numpy as np

PathLike = Union[str, "os.PathLike[str]"]

__all__ = ["atomic_write", "atomic_write_bytes", "atomic_write_text", "write_png"]


def atomic_write(path: PathLike, write: Callable[[BinaryIO], object],
                 durable: bool = False) -> None:
    """Call ``write(f)`` on a temporary binary file next to ``path`` (parents created), then
    rename it over ``path``; on any failure the temporary file is removed and ``path`` is left
    as it was. The file gets ordinary permissions (0644), not mkstemp's 0600.

    Args:
        durable: also flush the file to disk (``fsync``) before the rename, so that the new
            version survives a power cut (checkpoints); slower, so off for the many small files.

    Raises:
        OSError: the file could not be written, with ``filename`` ``path`` (also where the
            writer wrapped the operating system's error, as ``torch.save`` does in a
            RuntimeError).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            if durable:
                f.flush()
                os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException as e:
        if os.path.exists(tmp):
            os.unlink(tmp)
        cause = _os_error(e)
        if cause is not None and cause.filename is None:
            raise OSError(cause.errno, cause.strerror, str(path)) from None
        raise


def _os_error(e: BaseException) -> OSError | None:
    """The ``OSError`` that ``e`` is or that caused it (``torch.save`` reports a failed write
    as a RuntimeError raised while handling the file's OSError)."""
    for _ in range(5):
        if isinstance(e, OSError):
            return e if e.errno is not None else None
        if e.__cause__ is None and e.__context__ is None:
            return None
        e = e.__cause__ or e.__context__
    return None


def atomic_write_bytes(path: PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` with :func:`atomic_write`."""
    atomic_write(path, lambda f: f.write(data))


def atomic_write_text(path: PathLike, text: str) -> None:
    """:func:`atomic_write_bytes` of UTF-8 text."""
    atomic_write_bytes(path, text.encode("utf-8"))


def write_png(path: PathLike, array: np.ndarray, compression: int | None = None) -> None:
    """Encode ``array`` as a PNG and write it with :func:`atomic_write_bytes`.

    Args:
        array: ``(H, W)`` grey or ``(H, W, 3)`` BGR (OpenCV's order), uint8 or uint16; the
            pixels are stored exactly.
        compression: zlib level 0-9 (the same pixels at any level; 9 is the smallest and
            slowest); None: OpenCV's default settings.

    Raises:
        OSError: OpenCV cannot encode the array (its shape or dtype).
    """
    params = [] if compression is None else [cv2.IMWRITE_PNG_COMPRESSION, int(compression)]
    ok, buf = cv2.imencode(".png", array, params)
    if not ok:
        raise OSError(f"{path}: OpenCV could not encode a PNG from an array of shape "
                      f"{array.shape} and dtype {array.dtype}")
    atomic_write_bytes(path, buf.tobytes())
