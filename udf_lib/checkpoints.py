"""Checkpoints: reading, writing and exporting the files of the three networks
(:class:`~udf_lib.models.networks.Networks`).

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

This module sits below both :mod:`udf_lib.train` and :mod:`udf_lib.evaluate` (docs/layout.md: one
import direction), which both read checkpoints.
"""
from __future__ import annotations

import os
import pickle
import zipfile
from pathlib import Path
from typing import Any, Mapping, Union

import torch

from .fileio import atomic_write
from .models.networks import Networks, build_networks
from .train_config import STAGES, TrainConfig, config_from_dict

__all__ = [
    "CHECKPOINT_FORMAT",
    "CheckpointError",
    "save_checkpoint",
    "load_checkpoint",
    "check_checkpoint",
    "networks_from_checkpoint",
    "find_checkpoint",
    "export_checkpoint",
]

PathLike = Union[str, os.PathLike]
#: ``format`` entry of every checkpoint written here.
CHECKPOINT_FORMAT = "udf-train-1"
#: Entries an exported checkpoint keeps.
EXPORTED_KEYS = ("format", "stage", "step", "finished", "trained", "models", "config", "best",
                 "nonfinite", "elapsed_s")


class CheckpointError(ValueError):
    """A checkpoint file is missing, unreadable, truncated, not a udf checkpoint, contains Python
    objects other than tensors and plain containers (refused by
    ``torch.load(weights_only=True)``), or holds weights that cannot be used: non-finite, or not
    of the networks its config describes."""


def save_checkpoint(path: PathLike, checkpoint: Mapping[str, Any]) -> None:
    """Write ``checkpoint`` atomically and durably (:func:`~udf_lib.fileio.atomic_write`): a
    crash at any moment leaves the previous ``path`` intact."""
    atomic_write(path, lambda f: torch.save(dict(checkpoint), f), durable=True)


def _first_line(e: BaseException) -> str:
    text = str(e).strip()
    return text.splitlines()[0] if text else type(e).__name__


def _unreadable(path: Path, e: BaseException) -> CheckpointError:
    """The refusal for a file that ``torch.load`` could not read, saying why as far as the
    file's own bytes tell: empty, cut short (a zip archive without its end), or not a torch
    checkpoint at all; a file that is whole is said to be so."""
    size = path.stat().st_size
    with open(path, "rb") as f:
        head = f.read(4)
    if size == 0:
        why = "an empty file (0 bytes)"
    elif head == b"PK\x03\x04" and not zipfile.is_zipfile(path):
        why = f"truncated: a zip archive of {size} bytes without its end (a copy or save cut short)"
    elif head != b"PK\x03\x04" and not head.startswith(b"\x80"):
        why = "not a torch checkpoint (neither a zip archive nor a pickle)"
    else:
        why = f"a complete file that torch.load could not read ({type(e).__name__}: " \
              f"{_first_line(e)})"
    return CheckpointError(f"{path}: {why}; use another checkpoint (a run folder's best.pt or "
                           f"last.pt) or write this one again")


def load_checkpoint(path: PathLike, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Read a checkpoint written by :func:`save_checkpoint` with ``weights_only=True`` and check
    it with :func:`check_checkpoint`.

    Raises:
        CheckpointError: no such file; a file that cannot be opened (permissions), is empty,
            truncated or not a torch checkpoint; a file that contains arbitrary Python objects
            (refused, never executed); not a udf training checkpoint; or one that
            :func:`check_checkpoint` refuses. The message names the file.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    try:
        with open(path, "rb") as f:
            f.read(1)
    except OSError as e:
        raise CheckpointError(f"{path}: cannot be read ({e.strerror or _first_line(e)}); "
                              f"check its permissions") from None
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as e:
        if "weights only" not in str(e).lower():
            raise _unreadable(path, e) from None
        raise CheckpointError(
            f"{path}: refused to load: the file contains Python objects other than tensors, "
            f"numbers, strings and containers, which could run arbitrary code "
            f"(torch.load(weights_only=True) says: {_first_line(e)})") from None
    except Exception as e:   # the reader's failures have no common type (KeyError for text)
        raise _unreadable(path, e) from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: not a udf training checkpoint (expected format "
                              f"{CHECKPOINT_FORMAT!r})")
    check_checkpoint(ckpt, path)
    return ckpt


def check_checkpoint(ckpt: Mapping[str, Any], path: PathLike) -> TrainConfig:
    """Check a loaded checkpoint before any network is built; returns its config.

    Checked: ``config`` present and a valid :class:`~udf_lib.train_config.TrainConfig` (its
    ranges included); ``models`` holds the three networks' state dicts; every stored tensor
    fits the networks of that config -- compared with networks built on the ``meta`` device,
    which allocates nothing, so an absurd config (a width of 1000) is refused at once instead
    of building a huge network; every floating-point weight finite.

    Raises:
        CheckpointError: naming ``path``, the network and what does not fit.
    """
    if "config" not in ckpt or not isinstance(ckpt["config"], Mapping):
        raise CheckpointError(f"{path}: no training config in the checkpoint; it cannot say "
                              f"which networks its weights belong to")
    try:
        config = config_from_dict(ckpt["config"])
    except ValueError as e:
        raise CheckpointError(f"{path}: its config is not valid ({_first_line(e)})") from None
    models = ckpt.get("models")
    if not isinstance(models, Mapping) or set(models) != {"flow", "disp", "pose"}:
        raise CheckpointError(f"{path}: 'models' must hold the flow, disp and pose state dicts")
    try:
        with torch.device("meta"):
            shapes = build_networks(config)
    except (ValueError, TypeError) as e:
        raise CheckpointError(f"{path}: its config describes no valid networks "
                              f"({_first_line(e)})") from None
    for name in ("flow", "disp", "pose"):
        state = models[name]
        if not state:   # an export keeps only the trained networks
            continue
        expected = getattr(shapes, name).state_dict()
        missing = sorted(set(expected) - set(state))
        extra = sorted(set(state) - set(expected))
        wrong = [k for k in expected if k in state
                 and tuple(state[k].shape) != tuple(expected[k].shape)]
        if missing or extra or wrong:
            detail = (f"{wrong[0]} is {tuple(state[wrong[0]].shape)}, the config's "
                      f"{tuple(expected[wrong[0]].shape)}" if wrong else
                      f"missing {missing[:2]}" if missing else f"unexpected {extra[:2]}")
            width = getattr(config.networks, name).width
            raise CheckpointError(f"{path}: its {name} network does not fit its own config "
                                  f"(networks.{name}.width {width}): {detail}")
        bad = [k for k, v in state.items()
               if v.is_floating_point() and not bool(torch.isfinite(v).all())]
        if bad:
            raise CheckpointError(f"{path}: its {name} network has non-finite weights ({bad[0]}"
                                  f"{f' and {len(bad) - 1} more' if len(bad) > 1 else ''}): "
                                  f"the training diverged before this save; use an earlier "
                                  f"checkpoint (best.pt) or train again")
    return config


def networks_from_checkpoint(ckpt: Mapping[str, Any]) -> tuple[Networks, TrainConfig]:
    """The networks (weights loaded, float32 whatever the file stores) and the config of a
    checkpoint from :func:`load_checkpoint` (which has checked that they fit)."""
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
