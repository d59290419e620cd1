"""Helpers the course notebooks share: the shipped ``data_samples/`` folder, a rendered sample as
batched tensors, and the IoU of two masks."""
from __future__ import annotations

import os
from pathlib import Path
from typing import Union

import numpy as np
import torch
from torch import Tensor

from ..data.samples import MANIFEST, SHIPPED, ensure_samples
from ..data.synthetic import Sample


PathLike = Union[str, os.PathLike]
#: The parts every shipped ``data_samples/`` folder holds.
_SAMPLE_PARTS = ("raw", "kitti2015", "odometry")


def _is_samples(folder: Path) -> bool:
    """A ``data_samples/`` folder: all its parts, or the shipped ones and the manifest from which
    the others are rendered on first use (:mod:`udf_lib.data.samples`)."""
    return all((folder / part).is_dir() for part in _SAMPLE_PARTS) or (
        (folder / MANIFEST).is_file() and all((folder / part).is_dir() for part in SHIPPED))


def find_data_samples(*parts: str, start: PathLike | None = None) -> Path:
    """The ``data_samples/`` folder, with the ``parts`` a notebook uses (``"raw"``,
    ``"kitti2015"``, ``"odometry"``; none: only what ships, ``kitti2015/`` and the checkpoints).

    A part that is not there yet is rendered on first use, and only then: first one line says
    what is rendered and about how long it takes, then a progress bar
    (:func:`udf_lib.data.samples.ensure_samples`). Looks in ``start`` (default: the current
    directory) and each of its parents, then next to the installed package (the repository
    root of an editable install).

    Raises:
        ValueError: an unknown part.
        FileNotFoundError: no such folder exists; the message lists the places searched.
    """
    unknown = [p for p in parts if p not in _SAMPLE_PARTS]
    if unknown:
        raise ValueError(f"find_data_samples: unknown part {unknown[0]!r}; parts: "
                         f"{', '.join(_SAMPLE_PARTS)}")
    here = Path.cwd() if start is None else Path(start)
    candidates = [p / "data_samples" for p in (here.resolve(), *here.resolve().parents)]
    candidates.append(Path(__file__).resolve().parents[2] / "data_samples")
    for folder in candidates:
        if _is_samples(folder):
            return ensure_samples(parts, folder)
    searched = ", ".join(str(c) for c in candidates)
    raise FileNotFoundError(f"no data_samples/ folder with {'/, '.join(_SAMPLE_PARTS)}/ found; "
                            f"searched {searched}")


def _image(x: np.ndarray, dtype: torch.dtype) -> Tensor:
    """``(H, W, C)`` array -> ``(1, C, H, W)`` tensor."""
    return torch.from_numpy(np.ascontiguousarray(x.transpose(2, 0, 1))).to(dtype).unsqueeze(0)


def _map(x: np.ndarray, dtype: torch.dtype) -> Tensor:
    """``(H, W)`` array -> ``(1, 1, H, W)`` tensor."""
    return torch.from_numpy(np.ascontiguousarray(x)).to(dtype)[None, None]


def sample_tensors(sample: Sample, dtype: torch.dtype = torch.float32) -> dict[str, Tensor]:
    """A rendered sample as batch-of-one tensors (``docs/conventions.md`` layouts).

    Returns a dict with

    * ``L1, R1, L2, R2``: ``(1, 3, H, W)`` images in [0, 1];
    * ``depth1, depth2``: ``(1, 1, H, W)`` metres; ``disp1``, ``disp1_right``: ``(1, 1, H, W)`` px;
    * ``flow``: ``(1, 2, H, W)`` GT ``F12`` px (zero where ``flow_occ`` is invalid);
    * ``flow_occ_valid, flow_noc_valid, disp_noc_valid, moving``: ``(1, 1, H, W)`` float in
      {0, 1} (``moving`` = ``obj_map > 0``);
    * ``K``: ``(1, 3, 3)``; ``T12``: ``(1, 4, 4)``; ``baseline``: ``(1,)`` metres.

    Args:
        sample: from :func:`udf_lib.data.synthetic.render_sample`.
        dtype: floating dtype of every tensor.
    """
    if not isinstance(sample, Sample):
        raise TypeError(f"sample must be a udf_lib.data.synthetic.Sample, got {type(sample)!r}")
    if not dtype.is_floating_point:
        raise ValueError(f"dtype must be a floating dtype, got {dtype}")
    out = {name: _image(getattr(sample, attr), dtype) for name, attr in
           (("L1", "left1"), ("R1", "right1"), ("L2", "left2"), ("R2", "right2"), ("flow", "flow"))}
    for name in ("depth1", "depth2", "disp1", "disp1_right", "flow_occ_valid", "flow_noc_valid",
                 "disp_noc_valid"):
        out[name] = _map(getattr(sample, name), dtype)
    out["moving"] = _map(sample.obj_map > 0, dtype)
    out["K"] = torch.from_numpy(sample.K).to(dtype).unsqueeze(0)
    out["T12"] = torch.from_numpy(sample.T12).to(dtype).unsqueeze(0)
    out["baseline"] = torch.tensor([sample.baseline], dtype=dtype)
    return out


def mask_iou(a: Tensor | np.ndarray, b: Tensor | np.ndarray) -> float:
    """Intersection over union ``|a & b| / |a | b|`` of two boolean (or {0, 1}) masks of one
    shape; 1.0 when both are empty.

    Raises:
        ValueError: the shapes differ.
    """
    a = np.asarray(a.detach().cpu() if isinstance(a, Tensor) else a).astype(bool)
    b = np.asarray(b.detach().cpu() if isinstance(b, Tensor) else b).astype(bool)
    if a.shape != b.shape:
        raise ValueError(f"mask_iou: masks differ in shape, {a.shape} and {b.shape}")
    union = np.logical_or(a, b).sum()
    return 1.0 if union == 0 else float(np.logical_and(a, b).sum() / union)
