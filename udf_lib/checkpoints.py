"""Checkpoints: the three networks in one module, and reading, writing and exporting their files.

A training checkpoint (written by :mod:`udf_lib.train`) is a plain dict of tensors, numbers,
strings and containers, so that it loads with ``torch.load(weights_only=True)``:

* ``format`` (:data:`CHECKPOINT_FORMAT`), ``stage`` (1, 2, 3), ``step``, ``trained`` (the
  networks trained so far: stage 1 ``flow``; stage 2 adds ``disp``, ``pose``);
* ``models``: ``{"flow", "disp", "pose"}`` state dicts; ``config``: the
  :class:`~udf_lib.train_config.TrainConfig` as a dict;
* for resuming: ``optimizer``, ``rng``, ``position``, ``best``, ``nonfinite``, ``elapsed_s``.

An *exported* checkpoint (:func:`export_checkpoint`, ``udf export``) keeps what prediction needs
-- the networks (float16 by default: half the bytes, the weights round to 11 significant bits),
the config, the stage and the validation record -- and drops the optimizer and RNG states; it
has ``exported = True`` and cannot be resumed, only evaluated or used as ``--init``. Loading
(:func:`networks_from_checkpoint`) casts the weights back to the networks' float32.

This module sits below both :mod:`udf_lib.train` and :mod:`udf_lib.evaluate` (layout.md: one
import direction), which both read checkpoints.
"""
from __future__ import annotations

import os
import pickle
import tempfile
import zipfile
from pathlib import Path
from typing import Any, Mapping, Union

import torch
from torch import nn

from .models import MotionNet, PWCDisp, PWCFlow
from .train_config import STAGES, TrainConfig, config_from_dict

__all__ = [
    "CHECKPOINT_FORMAT",
    "TRAINED",
    "CheckpointError",
    "Networks",
    "build_networks",
    "save_checkpoint",
    "load_checkpoint",
    "networks_from_checkpoint",
    "find_checkpoint",
    "export_checkpoint",
]

PathLike = Union[str, os.PathLike]
#: ``format`` entry of every checkpoint written here.
CHECKPOINT_FORMAT = "udf-train-1"
#: The networks each stage trains (the others are frozen).
TRAINED = {1: ("flow",), 2: ("disp", "pose"), 3: ("flow", "disp", "pose")}
#: Entries an exported checkpoint keeps.
EXPORTED_KEYS = ("format", "stage", "step", "finished", "trained", "models", "config", "best",
                 "nonfinite", "elapsed_s")


class CheckpointError(ValueError):
    """A checkpoint file is missing, truncated, not a udf checkpoint, or contains Python objects
    other than tensors and plain containers (refused by ``torch.load(weights_only=True)``)."""


class Networks(nn.Module):
    """The paper's three networks in one module: ``flow`` (PWC-Flow), ``disp`` (PWC-Disp) and
    ``pose`` (MotionNet)."""

    def __init__(self, flow: PWCFlow, disp: PWCDisp, pose: MotionNet) -> None:
        super().__init__()
        self.flow, self.disp, self.pose = flow, disp, pose


def build_networks(config: TrainConfig, seed: int | None = None) -> Networks:
    """Fresh networks of ``config.networks`` size, initialised from ``seed`` (default
    ``config.seed``) without touching the global RNG."""
    overrides = {} if config.network_width is None else {"width": config.network_width}
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(config.seed if seed is None else seed)
        return Networks(PWCFlow(config.networks, **overrides),
                        PWCDisp(config.networks, **overrides),
                        MotionNet(config.networks, **overrides))


def save_checkpoint(path: PathLike, checkpoint: Mapping[str, Any]) -> None:
    """Write ``checkpoint`` atomically: to a temporary file in the same folder, flushed to disk,
    then renamed over ``path``. A crash at any moment leaves the previous ``path`` intact."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(dict(checkpoint), f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def load_checkpoint(path: PathLike, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Read a checkpoint written by :func:`save_checkpoint` with ``weights_only=True``.

    Raises:
        CheckpointError: no such file; a file that is truncated or not a torch checkpoint; a
            file that contains arbitrary Python objects (refused, never executed); or not a udf
            training checkpoint. The message names the file.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise CheckpointError(
            f"{path}: refused to load: the file contains Python objects other than tensors, "
            f"numbers, strings and containers, which could run arbitrary code "
            f"(torch.load(weights_only=True) says: {first})") from None
    except (RuntimeError, EOFError, OSError, zipfile.BadZipFile, ValueError) as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise CheckpointError(f"{path}: truncated or not a torch checkpoint ({first}); delete "
                              f"it or resume from another checkpoint") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: not a udf training checkpoint (expected format "
                              f"{CHECKPOINT_FORMAT!r})")
    return ckpt


def networks_from_checkpoint(ckpt: Mapping[str, Any]) -> tuple[Networks, TrainConfig]:
    """The networks (weights loaded, float32 whatever the file stores) and the config of a
    checkpoint from :func:`load_checkpoint`."""
    config = config_from_dict(ckpt["config"])
    nets = build_networks(config)
    for name in ("flow", "disp", "pose"):
        state = ckpt["models"][name]
        if state:   # an export keeps only the trained networks; the others stay fresh
            getattr(nets, name).load_state_dict(state)   # the copies cast to float32
    return nets, config


def find_checkpoint(path: PathLike) -> Path:
    """The checkpoint file of ``path``: the file itself, or in a run folder the most advanced
    stage's ``best.pt`` (else its ``last.pt``), stage 3 first.

    Raises:
        CheckpointError: nothing usable at ``path``.
    """
    path = Path(path)
    if path.is_file():
        return path
    if path.is_dir():
        for stage in reversed(STAGES):
            for name in ("best.pt", "last.pt"):
                candidate = path / f"stage{stage}" / name
                if candidate.is_file():
                    return candidate
        raise CheckpointError(f"{path}: a folder without stageN/best.pt or stageN/last.pt")
    raise CheckpointError(f"{path}: no such checkpoint file or run folder")


def export_checkpoint(src: PathLike, dst: PathLike, dtype: torch.dtype = torch.float16,
                      networks: tuple[str, ...] | None = None) -> dict[str, Any]:
    """Write the prediction-only copy of checkpoint ``src`` (a file or a run folder, as
    :func:`find_checkpoint`) to ``dst``, atomically; returns what was written.

    Floating-point weights are cast to ``dtype`` (float16 halves the file; integer buffers stay
    as they are); the optimizer and RNG states are dropped. ``networks`` (default: those the
    checkpoint trained, ``ckpt["trained"]``) selects the state dicts to keep; the others are
    stored empty and load as freshly initialised networks -- a stage-1 export carries PWC-Flow
    alone.

    Raises:
        CheckpointError: ``src`` is not a readable udf checkpoint.
        ValueError: ``dtype`` is not a floating-point type or ``networks`` names an unknown one.
    """
    if not dtype.is_floating_point:
        raise ValueError(f"export dtype must be a floating-point type, got {dtype}")
    ckpt = load_checkpoint(find_checkpoint(src))
    keep = tuple(ckpt["trained"]) if networks is None else tuple(networks)
    unknown = set(keep) - {"flow", "disp", "pose"}
    if unknown:
        raise ValueError(f"export: unknown networks {sorted(unknown)}")
    out = {k: ckpt[k] for k in EXPORTED_KEYS if k in ckpt}
    out["models"] = {
        name: ({k: (v.to(dtype) if v.is_floating_point() else v)
                for k, v in ckpt["models"][name].items()} if name in keep else {})
        for name in ("flow", "disp", "pose")}
    out["exported"] = True
    out["source"] = str(src)
    save_checkpoint(dst, out)
    return out
