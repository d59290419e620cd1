"""``udf adapt``'s job (:func:`adapt_frames`): adapt a checkpoint to the user's frames, predict
them with the adapted networks, and write everything ``udf predict`` writes plus::

    OUT/adapt/checkpoint.pt          the adapted networks (float32, loads like any checkpoint)
    OUT/adapt/loss.csv               step, total and every term of each step
    OUT/adapt/guard.csv              step and the guard's scores (flow, disp) of each check
    OUT/adapt/loss.png               the loss curve and the guard's scores
    OUT/adapt/before_after/NAME.png  frame 1, then flow and disparity before | after

Everything is written into a fresh folder beside ``OUT`` and moved into place at the end: a bad
input, an error or an interruption leaves no half-written output.
"""
from __future__ import annotations

import copy
import csv
import io
import os
import shutil
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch

from ..config_paths import ConfigError, parse_assignment
from ..checkpoints import (CHECKPOINT_FORMAT, find_checkpoint, load_checkpoint,
                           networks_from_checkpoint, save_checkpoint)
from ..data.kitti import StereoCalib
from ..evaluate import check_input_size, networks_predictor
from ..fileio import atomic_write_text, write_png
from ..predict import (FramePair, PredictInputError, check_frames, pair_batch, predict_frames,
                       restrict_predictor)
from ..predict.output import install_folder
from ..train_config import TrainConfig, config_to_dict
from ..viz import disparity_to_color, flow_to_color
from .loop import AdaptConfig, AdaptRecord, adapt_networks, spread

__all__ = ["ADAPT_FOLDER", "ADAPT_GROUPS", "AdaptSummary", "adapted_config", "adapt_frames", "MAX_PAIRS", "PICTURES"]

#: The folder of ``OUT`` that holds what only ``udf adapt`` writes.
ADAPT_FOLDER = "adapt"
#: At most this many pairs (spread over the input) are held in memory to adapt on.
MAX_PAIRS = 200
#: Before / after pictures of at most this many pairs (the first ones).
PICTURES = 8


@dataclass
class AdaptSummary:
    """What :func:`adapt_frames` did: the adaptation's record, the pairs predicted, the image
    size ``(W, H)``, the networks' size, and the notes of the prediction."""

    record: AdaptRecord
    pairs: int
    size: tuple[int, int]
    network_size: tuple[int, int]
    notes: list[str]


def _batches(pairs: Sequence[FramePair], camera: StereoCalib | None, size: tuple[int, int],
             original: tuple[int, int]) -> tuple[list[FramePair], list[dict[str, torch.Tensor]]]:
    """The pairs to adapt on (at most :data:`MAX_PAIRS`, spread) and their one-pair batches."""
    chosen = [pairs[i] for i in spread(len(pairs), MAX_PAIRS)]
    return chosen, [pair_batch(pair, camera, size, original) for pair in chosen]


def _labelled(image: np.ndarray, text: str) -> np.ndarray:
    """``image`` (RGB uint8) with ``text`` written in its top-left corner."""
    out = np.ascontiguousarray(image).copy()
    for colour, width in (((0, 0, 0), 3), ((255, 255, 255), 1)):
        cv2.putText(out, text, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, colour, width,
                    cv2.LINE_AA)
    return out


def before_after_picture(batch: dict[str, torch.Tensor], before: dict, after: dict
                         ) -> np.ndarray:
    """``(3H, 2W, 3)`` uint8 RGB: frame 1 (and the right image); the flow before | after on one
    colour scale; the disparity before | after on one colour scale (rows without a prediction
    are left out). ``before``, ``after``: the main :class:`~udf_lib.evaluate.Prediction`."""
    def rgb(t):
        return (t[0].permute(1, 2, 0).numpy() * 255 + 0.5).clip(0, 255).astype(np.uint8)

    left = rgb(batch["L1"])
    other = rgb(batch["R1"]) if "R1" in batch else rgb(batch.get("L2", batch["L1"]))
    rows = [np.concatenate([_labelled(left, "left frame 1"),
                            _labelled(other, "right frame 1" if "R1" in batch else "frame 2")],
                           axis=1)]
    if before.flow is not None:
        flows = [p.flow[0].permute(1, 2, 0).numpy() for p in (before, after)]
        scale = max(float(np.percentile(np.linalg.norm(f, axis=-1), 99)) for f in flows) + 1e-6
        rows.append(np.concatenate([_labelled(flow_to_color(f, max_flow=scale), what)
                                    for f, what in zip(flows, ("flow before", "flow after"))],
                                   axis=1))
    if before.disp is not None:
        disps = [p.disp[0, 0].numpy() for p in (before, after)]
        top = max(float(np.percentile(d, 99)) for d in disps) + 1e-6
        rows.append(np.concatenate([_labelled(disparity_to_color(d, top), what)
                                    for d, what in zip(disps, ("disparity before",
                                                               "disparity after"))], axis=1))
    return np.concatenate(rows, axis=0)


def _csv(rows: Sequence[dict[str, float]]) -> str:
    keys = list(dict.fromkeys(k for row in rows for k in row))
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=keys, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buffer.getvalue()


def loss_picture(record: AdaptRecord, path: Path) -> None:
    """The loss of every step and the guard's scores (kept steps marked), as a PNG."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.2))
    steps = [r["step"] for r in record.losses]
    a.plot(steps, [r.get("total", np.nan) for r in record.losses], lw=1)
    a.set(xlabel="step", ylabel="loss", title=f"{record.objective} loss")
    for part in record.kept:
        b.plot([g["step"] for g in record.guard], [g[part] for g in record.guard], "o-", ms=3,
               label=f"{part} (kept step {record.kept[part]})")
    b.set(xlabel="step", ylabel="census distance", title="guard (lower is better)")
    b.legend(fontsize=8)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=90)
    plt.close(fig)
    image = cv2.imdecode(np.frombuffer(buffer.getvalue(), np.uint8), cv2.IMREAD_COLOR)
    write_png(path, image)


def _checkpoint(ckpt: dict, config: TrainConfig, nets, record: AdaptRecord, source: Path,
                pairs: int, size: tuple[int, int]) -> dict:
    """The adapted checkpoint: the source's entries with the adapted networks (float32), the
    ``config`` adapted with (``--set``), and the networks' input ``size`` as its ``data.size``
    (what it predicts at)."""
    out = {k: ckpt[k] for k in ("stage", "step", "finished", "trained", "best",
                                "nonfinite", "elapsed_s") if k in ckpt}
    config = config.set("data.size", [int(size[0]), int(size[1])])
    out.update(format=CHECKPOINT_FORMAT, exported=True, source=str(source),
               config=config_to_dict(config),
               models={n: {k: v.detach().cpu().clone() for k, v in
                           getattr(nets, n).state_dict().items()}
                       for n in ("flow", "disp", "pose")},
               adapted={"objective": record.objective, "networks": list(record.networks),
                        "steps": record.steps, "seconds": record.seconds, "pairs": pairs,
                        "kept": dict(record.kept), "guard_start": dict(record.start),
                        "guard_best": dict(record.best)})
    return out


def _write_extras(folder: Path, ckpt: dict, config, nets, before_nets, record: AdaptRecord,
                  batches: list[dict], pairs: Sequence[FramePair], source: Path,
                  camera: StereoCalib | None) -> None:
    """``adapt/``: the checkpoint, the loss and guard logs, the loss picture, before / after."""
    folder.mkdir(parents=True)
    size = tuple(batches[0]["L1"].shape[-1:-3:-1])
    save_checkpoint(folder / "checkpoint.pt", _checkpoint(ckpt, config, nets, record, source,
                                                          len(batches), size))
    atomic_write_text(folder / "loss.csv", _csv(record.losses))
    atomic_write_text(folder / "guard.csv", _csv(record.guard))
    loss_picture(record, folder / "loss.png")
    rigid = camera is not None
    stereo, motion = pairs[0].stereo, pairs[0].motion
    before, after = (restrict_predictor(networks_predictor(n, ckpt["trained"], config,
                                                           rigid=rigid), stereo, rigid, motion)
                     for n in (before_nets, nets))
    before.size = after.size = size
    for pair, batch in zip(pairs[:PICTURES], batches):
        picture = before_after_picture(batch, before.predict(batch)[""],
                                       after.predict(batch)[""])
        write_png(folder / "before_after" / f"{pair.name}.png", picture[:, :, ::-1])


#: The config groups ``udf adapt --set`` may change: what the losses and the alignment do, not
#: what the networks are or were trained on.
ADAPT_GROUPS = ("loss", "options", "alignment")


def adapted_config(config: TrainConfig, settings: Sequence[str]) -> TrainConfig:
    """``config`` with each ``KEY=VALUE`` of ``settings`` applied, e.g.
    ``options.stereo_census_weight=1`` (:func:`udf_lib.config_paths.parse_assignment`).

    Raises:
        ConfigError: a bad assignment, or a key outside :data:`ADAPT_GROUPS` (one line).
    """
    for text in settings:
        key, value = parse_assignment(text)
        if key.split(".")[0] not in ADAPT_GROUPS:
            raise ConfigError(f"--set {text!r}: udf adapt changes only the keys of "
                              f"{', '.join(g + '.*' for g in ADAPT_GROUPS)} (the networks and "
                              f"their training data are the checkpoint's)")
        config = config.set(key, value)
    return config


def adapt_frames(checkpoint: str | os.PathLike, pairs: Sequence[FramePair], out: str | os.PathLike,
                 camera: StereoCalib | None = None, cfg: AdaptConfig = AdaptConfig(),
                 overwrite: bool = False, progress: bool = True,
                 size: tuple[int, int] | None = None,
                 settings: Sequence[str] = (), variational: bool = False) -> AdaptSummary:
    """Adapt ``checkpoint`` to ``pairs`` (:func:`~udf_lib.adapt.loop.adapt_networks`), predict
    every pair with the adapted networks (:func:`udf_lib.predict.predict_frames`: the same files
    as ``udf predict``) and write ``OUT/adapt/`` (module docstring).

    Args:
        checkpoint: a checkpoint file or run folder (stage 2 or 3 for disparity and pose).
        pairs: from :func:`udf_lib.predict.frame_pairs`; all of one kind.
        out: output folder; new or empty unless ``overwrite``.
        camera: the images' camera (:func:`udf_lib.predict.camera_for`), or None.
        cfg: the adaptation's budget and settings.
        size: the networks' input ``(W, H)`` while adapting and predicting, multiples of 8
            (None: the checkpoint's ``data.size``, 416 x 128 for the tutorial preset).
        settings: ``KEY=VALUE`` changes of the checkpoint's loss, options and alignment for
            the adaptation (:func:`adapted_config`); the adapted checkpoint stores them.
        variational: predict with the adapted networks' outputs refined by the variational
            energy (:mod:`udf_lib.variational`, ``udf predict --variational``).

    Raises:
        PredictInputError: a bad input (named), before any step is taken.
        CheckpointError: an unreadable or foreign checkpoint.
    """
    out = Path(out)
    if out.exists() and (not out.is_dir() or (any(out.iterdir()) and not overwrite)):
        raise PredictInputError(f"{out}: exists and is not an empty folder; choose a new "
                                f"folder, empty it, or pass --overwrite")
    if not pairs:
        raise PredictInputError("no frame pairs to adapt on")
    if size is not None and (size[0] % 8 or size[1] % 8):
        raise PredictInputError(f"--size {size[0]}x{size[1]}: adapting needs multiples of 8 "
                                f"(the losses' image pyramid), e.g. "
                                f"{round(size[0] / 8) * 8}x{round(size[1] / 8) * 8}")
    source = find_checkpoint(checkpoint)
    ckpt = load_checkpoint(source)
    nets, config = networks_from_checkpoint(ckpt)
    config = adapted_config(config, settings)
    before_nets = copy.deepcopy(nets)
    original = check_frames(pairs, progress)
    network_size = tuple(size) if size is not None else tuple(config.data.size)
    try:        # too small for the networks' coarsest stride (no warning: adapting fits the size)
        check_input_size(networks_predictor(before_nets, ckpt["trained"], config), network_size)
    except ValueError as e:
        raise PredictInputError(f"--size {e}") from None
    chosen, batches = _batches(pairs, camera, network_size, original)
    record = adapt_networks(nets, config, batches, ckpt["trained"], cfg, progress)
    predictor = networks_predictor(nets, ckpt["trained"], config, rigid=camera is not None,
                                   name=f"udf {config.name} stage {ckpt['stage']} adapted",
                                   variational=variational)
    predictor.size = network_size
    out.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.partial-"))
    try:
        summary = predict_frames(predictor, pairs, stage / "out", camera, progress=progress)
        _write_extras(stage / "out" / ADAPT_FOLDER, ckpt, config, nets, before_nets, record,
                      batches, chosen, source, camera)
        os.chmod(stage / "out", 0o755)
        install_folder(stage / "out", out)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    return AdaptSummary(record, summary.pairs, original, network_size, summary.notes)
