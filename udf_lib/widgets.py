"""Small pure helpers shared by the course notebooks (``notebooks/``).

Every figure or widget of a notebook wraps a plain function; the ones that several notebooks need
live here so that they are tested without a browser (``tests/test_widgets.py``):

* :func:`find_data_samples`: the shipped ``data_samples/`` folder, found from the notebook's
  working directory (``notebooks/`` under nbval and JupyterLab) or from the package location.
* :func:`sample_tensors`: a rendered :class:`udf_lib.data.synthetic.Sample` as batched torch
  tensors in the layouts of ``conventions.md``.
* :func:`mask_iou`: intersection over union of two binary masks.

The explorer of notebook 13 (sliders for the hyperparameters of stage 3) splits its work into
an expensive part, computed once per sample, and a cheap part, recomputed on every slider move:

* :class:`ExplorerInputs` (expensive): the networks' outputs on one pair of
  ``data_samples/kitti2015``, or, without checkpoints, that pair's ground truth made imperfect
  in a controlled way (:class:`ExplorerNoise`); :class:`ExplorerCache` holds them per pair.
* :func:`explore` (cheap): for :class:`ExplorerSettings` (``delta``, the region fraction, the
  loss weights, ``alpha``, ``beta``) the rigid alignment, the refined rigid flow, the motion mask
  ``M1``, the stage-3 loss terms and the errors against the ground truth
  (:class:`ExplorerResult`); :func:`explorer_figure` draws it and :func:`explorer_widget` puts
  sliders on it.
"""
from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping, Union

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from .alignment import ALIGN_FRACTION, refine_pose
from .consistency import PAPER_DELTA, motion_mask
from .data.datasets import Kitti2015Eval
from .data.layouts import kitti2015_frames, world_for
from .data.samples import MANIFEST, SHIPPED, ensure_samples
from .data.synthetic import Sample, render_sample
from .evaluate import ModelPredictor, load_predictor
from .geometry import depth_to_disparity, disparity_to_depth, pose_vec_to_mat, rigid_flow
from .losses import LossConfig, depth_pyramid, image_pyramid, intrinsics_pyramid, stage3_loss
from .metrics import flow_errors, moving_fraction_in_region, segmentation_scores
from .warp import occlusion_mask

if TYPE_CHECKING:
    import ipywidgets
    from matplotlib.figure import Figure

__all__ = [
    "find_data_samples",
    "sample_tensors",
    "mask_iou",
    "CHECKPOINT_NAMES",
    "EXPLORER_PAIR",
    "EXPLORER_SCALES",
    "KITTI2015_SEED",
    "ExplorerNoise",
    "ExplorerSettings",
    "ExplorerInputs",
    "ExplorerResult",
    "find_checkpoint",
    "load_pair",
    "second_frame_truth",
    "noisy_ground_truth_inputs",
    "network_inputs",
    "ExplorerCache",
    "Alignment",
    "align",
    "loss_terms",
    "explore",
    "format_terms",
    "explorer_figure",
    "explorer_sliders",
    "explorer_widget",
]

PathLike = Union[str, os.PathLike]

#: The parts every shipped ``data_samples/`` folder holds.
_SAMPLE_PARTS = ("raw", "kitti2015", "odometry")


def _is_samples(folder: Path) -> bool:
    """A ``data_samples/`` folder: all its parts, or the shipped ones and the manifest from which
    the others are rendered on first use (:mod:`udf_lib.data.samples`)."""
    return all((folder / part).is_dir() for part in _SAMPLE_PARTS) or (
        (folder / MANIFEST).is_file() and all((folder / part).is_dir() for part in SHIPPED))


def find_data_samples(start: PathLike | None = None) -> Path:
    """The ``data_samples/`` folder (holding ``raw/``, ``kitti2015/``, ``odometry/``); parts
    not in the repository are rendered on first use, with a progress bar.

    Looks in ``start`` (default: the current directory) and each of its parents, then next to the
    installed package (the repository root of an editable install).

    Raises:
        FileNotFoundError: no such folder exists; the message lists the places searched.
    """
    here = Path.cwd() if start is None else Path(start)
    candidates = [p / "data_samples" for p in (here.resolve(), *here.resolve().parents)]
    candidates.append(Path(__file__).resolve().parents[1] / "data_samples")
    for folder in candidates:
        if _is_samples(folder):
            return ensure_samples(_SAMPLE_PARTS, folder)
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
    """A rendered sample as batch-of-one tensors (``conventions.md`` layouts).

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


# --------------------------------------------------------------------------------------------
# the explorer (notebook 13): expensive inputs once per sample, cheap updates per slider move

#: Checkpoints the explorer looks for in ``data_samples/checkpoints/``, preferred first.
CHECKPOINT_NAMES = ("stage3.pt", "stage2.pt")
#: The default pair of ``data_samples/kitti2015``: several moving cars, one of them near.
EXPLORER_PAIR = 3
#: Pyramid scales of the losses (as in training).
EXPLORER_SCALES = 4
#: World seed of ``data_samples/kitti2015`` (``data_samples/README.md``).
KITTI2015_SEED = 1
#: The loss terms of stage 3 in the total, with the setting that weighs each (``None``: 1).
_WEIGHTED_TERMS = (("opt_ph", None), ("opt_sm", "lambda_sm"), ("st", "lambda_st"),
                   ("rig", "lambda_rig"), ("con", "lambda_con"))
#: The flows whose errors the explorer shows, and their titles.
_FLOW_TITLES = {"optical": "F_opt", "rigid": "F_rig (initial pose)",
                "rigid_refined": "F_rig' (refined pose)"}


@dataclass(frozen=True)
class ExplorerNoise:
    """How the ground truth stands in for the networks when no checkpoint exists.

    The flow gets additive noise, the depths (and disparities) multiplicative noise
    ``x exp(sigma n)``; ``n`` is smooth, unit-variance Gaussian noise (white noise on a grid of
    ``cell`` pixels, bilinearly upsampled: errors of a network are spatially correlated). The
    initial pose (the MotionNet stand-in) is ``pose_vec_to_mat(pose_offset) @ T12_gt``.

    Attributes:
        flow_sigma: standard deviation of the flow noise, pixels.
        depth_sigma: standard deviation of ``log`` depth and disparity (0.01: about 1 %).
        pose_offset: ``(tx, ty, tz, rx, ry, rz)`` metres and radians (see ``pose_vec_to_mat``).
        cell: correlation length of the noise, pixels (>= 1).
        seed: seed of the noise.
    """

    flow_sigma: float = 0.5
    depth_sigma: float = 0.01
    pose_offset: tuple[float, float, float, float, float, float] = (0.03, 0.0, 0.10,
                                                                    0.0, 0.01, 0.0)
    cell: int = 16
    seed: int = 0

    def __post_init__(self) -> None:
        if not (self.flow_sigma >= 0 and self.depth_sigma >= 0):
            raise ValueError(f"ExplorerNoise: flow_sigma and depth_sigma must be >= 0, got "
                             f"{self.flow_sigma}, {self.depth_sigma}")
        if len(self.pose_offset) != 6:
            raise ValueError(f"ExplorerNoise.pose_offset must have 6 numbers (tx, ty, tz, rx, "
                             f"ry, rz), got {self.pose_offset!r}")
        if self.cell < 1:
            raise ValueError(f"ExplorerNoise.cell must be >= 1 pixel, got {self.cell}")

    def describe(self) -> str:
        """The noise in words, e.g. ``"flow noise 0.5 px, depth noise 1 %, pose offset 10.4 cm
        and 0.57 deg"``."""
        t = math.hypot(*self.pose_offset[:3])
        r = math.degrees(math.hypot(*self.pose_offset[3:]))
        return (f"flow noise {self.flow_sigma:g} px, depth noise {100 * self.depth_sigma:g} %, "
                f"pose offset {100 * t:.1f} cm and {r:.2f} deg")


@dataclass(frozen=True)
class ExplorerSettings:
    """The explorer's sliders; defaults are the paper's values (``LossConfig``, 25 % region).

    Attributes:
        delta: motion-mask threshold ``delta``, pixels at full resolution.
        fraction: fraction of the visible points in the alignment region ``R``, in ``(0, 1]``.
        lambda_sm, lambda_st, lambda_rig, lambda_con: weights of the stage-3 total.
        alpha: SSIM weight in ``Psi``; beta: edge weight of the smoothness terms.
    """

    delta: float = PAPER_DELTA
    fraction: float = ALIGN_FRACTION
    lambda_sm: float = LossConfig.lambda_sm
    lambda_st: float = LossConfig.lambda_st
    lambda_rig: float = LossConfig.lambda_rig
    lambda_con: float = LossConfig.lambda_con
    alpha: float = LossConfig.alpha
    beta: float = LossConfig.beta

    def __post_init__(self) -> None:
        if not 0.0 < self.fraction <= 1.0:
            raise ValueError(f"ExplorerSettings.fraction must be in (0, 1], got {self.fraction}")
        self.loss_config()

    def loss_config(self) -> LossConfig:
        """The :class:`~udf_lib.losses.LossConfig` of these settings (other options: paper's)."""
        return LossConfig(lambda_sm=float(self.lambda_sm), lambda_st=float(self.lambda_st),
                          lambda_rig=float(self.lambda_rig), lambda_con=float(self.lambda_con),
                          alpha=float(self.alpha), beta=float(self.beta),
                          delta=float(self.delta))


@dataclass
class ExplorerInputs:
    """Everything expensive about one pair, computed once (batch of one, float32, CPU).

    Pyramids are lists over :data:`EXPLORER_SCALES` scales, finest first, as the losses take
    them (``udf_lib.losses``); flows and disparities in pixels of their scale.

    Attributes:
        source: where the estimates come from (a checkpoint, or the noisy ground truth).
        frame_id: the pair's id in ``data_samples/kitti2015`` (e.g. ``"000004"``).
        left1, right1, left2: image pyramids ``(1, 3, h, w)``.
        flow12: optical flow ``F_opt`` per scale ``(1, 2, h, w)``.
        visible1: ``O1`` per scale ``(1, 1, h, w)``, in ``[0, 1]``.
        disp1: left and right disparities of ``(L1, R1)`` per scale ``(1, 2, h, w)``.
        depth1: depth of ``L1`` per scale ``(1, 1, h, w)``, metres.
        depth2: depth of ``L2`` at scale 0 ``(1, 1, H, W)``, metres.
        K: intrinsics per scale ``(1, 3, 3)``.
        T12: initial pose ``(1, 4, 4)`` (MotionNet, or the perturbed ground truth).
        gt_flow: ``(H, W, 2)`` ground-truth ``F12`` (numpy, KITTI layout).
        gt_valid_occ, gt_valid_noc, gt_moving: ``(H, W)`` bool: ``flow_occ`` / ``flow_noc``
            valid, ``obj_map > 0``.
        gt_T12: ``(1, 4, 4)`` ground-truth pose.
    """

    source: str
    frame_id: str
    left1: list[Tensor]
    right1: list[Tensor]
    left2: list[Tensor]
    flow12: list[Tensor]
    visible1: list[Tensor]
    disp1: list[Tensor]
    depth1: list[Tensor]
    depth2: Tensor
    K: list[Tensor]
    T12: Tensor
    gt_flow: np.ndarray
    gt_valid_occ: np.ndarray
    gt_valid_noc: np.ndarray
    gt_moving: np.ndarray
    gt_T12: Tensor


@dataclass
class Alignment:
    """The part of the explorer that depends on the region fraction alone (:func:`align`).

    Attributes:
        fraction: the fraction of the visible points in ``R``.
        T12_refined: ``(1, 4, 4)`` refined pose ``T'12 = dT T12`` (Eq. 4).
        region: ``(1, 1, H, W)`` alignment region ``R``.
        flows: ``"optical"`` ``F_opt``, ``"rigid"`` ``F_rig`` (initial pose) and
            ``"rigid_refined"`` ``F_rig'``, each ``(1, 2, H, W)`` pixels.
        epe: per flow name, ``(H, W)`` end-point error against the ground truth (NaN where the
            ground truth is invalid), pixels.
        flow_metrics: per flow name, :func:`udf_lib.metrics.flow_errors` (``epe_all``,
            ``epe_noc``, ``epe_move``, ``epe_static``, ...).
        moving_in_region: fraction of the moving-car pixels inside ``R`` (NaN without cars).
        pose_errors: ``"initial"`` and ``"refined"``: ``(translation error m, rotation error
            deg)`` against the ground-truth pose.
    """

    fraction: float
    T12_refined: Tensor
    region: Tensor
    flows: dict[str, Tensor]
    epe: dict[str, np.ndarray]
    flow_metrics: dict[str, dict[str, float]]
    moving_in_region: float
    pose_errors: dict[str, tuple[float, float]]


@dataclass
class ExplorerResult:
    """What one setting of the sliders gives (:func:`explore`).

    Attributes:
        settings: the settings used.
        alignment: the rigid alignment with ``settings.fraction`` (:class:`Alignment`).
        motion: ``(1, 1, H, W)`` motion mask ``M1`` at scale 0 (``settings.delta``).
        mask_scores: :func:`udf_lib.metrics.segmentation_scores` of ``M1`` against ``obj_map``.
        terms: the unweighted stage-3 terms (:func:`udf_lib.losses.stage3_loss`), floats.
        weighted: each term of the total times its weight (``opt_ph``, ``opt_sm``, ``st``,
            ``rig``, ``con``); they sum to ``total``.
        total: the stage-3 loss.
    """

    settings: ExplorerSettings
    alignment: Alignment
    motion: Tensor
    mask_scores: dict[str, float]
    terms: dict[str, float]
    weighted: dict[str, float]
    total: float


def find_checkpoint(samples: PathLike | None = None) -> Path | None:
    """The first of :data:`CHECKPOINT_NAMES` in ``<data_samples>/checkpoints/``, or None.

    Args:
        samples: the ``data_samples/`` folder (default: :func:`find_data_samples`).
    """
    folder = (find_data_samples() if samples is None else Path(samples)) / "checkpoints"
    return next((folder / n for n in CHECKPOINT_NAMES if (folder / n).is_file()), None)


def load_pair(root: PathLike, index: int) -> dict[str, Any]:
    """Pair ``index`` of a KITTI 2015 folder at its own resolution (a ``Kitti2015Eval`` item)
    with images and ``K`` as batch-of-one tensors.

    Raises:
        IndexError: ``index`` is not a pair of ``root``.
        ValueError: the folder lacks ``depth/``, ``pose/`` or ``obj_map/`` (udf's extras), or
            its size is not divisible by 8 (the networks' and pyramids' requirement).
    """
    dataset = Kitti2015Eval(root, size=None)
    if not 0 <= index < len(dataset):
        raise IndexError(f"{root}: pair index {index} out of range 0..{len(dataset) - 1}")
    missing = {"depth", "T12", "obj_map"} - set(dataset.optional)
    if missing:
        raise ValueError(f"{root}: the explorer needs the ground truth {sorted(missing)} "
                         f"(folders depth/, pose/, obj_map/ of a rendered world)")
    item = dataset[index]
    h, w = item["L1"].shape[-2:]
    if h % 8 or w % 8:
        raise ValueError(f"{root}: images are {w}x{h}; the explorer needs sizes divisible by 8")
    for key in ("L1", "R1", "L2", "R2", "K"):
        item[key] = item[key].unsqueeze(0).float()
    item["baseline"] = item["baseline"].reshape(1).float()
    return item


def second_frame_truth(root: PathLike, index: int, seed: int = KITTI2015_SEED
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Depth of frame 2 and right-image disparity of frame 1 for a pair of the shipped
    ``kitti2015`` folder, which KITTI's layout does not store: the pair is rendered again from
    its world, with the world length and frame choice of ``udf render kitti2015 --seed 1``
    (:func:`udf_lib.data.layouts.write_kitti2015`, ``data_samples/README.md``).

    Returns:
        ``depth2`` ``(H, W)`` metres and ``disp1_right`` ``(H, W)`` pixels, float32.

    Raises:
        ValueError: the rendered pair's depth differs from the folder's ``depth/`` file (the
            folder was rendered with other arguments).
    """
    dataset = Kitti2015Eval(root, size=None)
    count = len(dataset)
    depth1 = dataset[index]["depth"]
    world = world_for(seed, 2 * count + 10)
    frame = int(kitti2015_frames(world, count)[index])
    sample = render_sample(world, frame, (depth1.shape[1], depth1.shape[0]))
    if not np.allclose(sample.depth1, depth1, rtol=1e-5, atol=1e-4):
        raise ValueError(f"{root}: pair {index} is not frame {frame} of world seed {seed} "
                         f"({count} pairs): regenerate it as data_samples/README.md says")
    return sample.depth2.astype(np.float32), sample.disp1_right.astype(np.float32)


def _smooth_noise(shape: tuple[int, int, int, int], cell: int, generator: torch.Generator
                  ) -> Tensor:
    """Unit-variance Gaussian noise ``(B, C, H, W)`` correlated over about ``cell`` pixels."""
    b, c, h, w = shape
    coarse = torch.randn(b, c, math.ceil(h / cell) + 1, math.ceil(w / cell) + 1,
                         generator=generator)
    fine = F.interpolate(coarse, size=(h, w), mode="bilinear", align_corners=True)
    return fine / fine.std().clamp(min=1e-12)


def _scale_pyramid(x: Tensor, n: int, values: bool) -> list[Tensor]:
    """``n`` scales of ``x`` by 2x2 average pooling; ``values``: divide by ``2^s`` (pixels)."""
    return [t / 2 ** s if values else t for s, t in enumerate(image_pyramid(x, n))]


def _hw(x: np.ndarray) -> Tensor:
    return torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))[None, None]


def _ground_truth(item: Mapping[str, Any]) -> dict[str, Any]:
    return {"gt_flow": np.asarray(item["flow_occ"], np.float32),
            "gt_valid_occ": np.asarray(item["flow_occ_valid"], bool),
            "gt_valid_noc": np.asarray(item["flow_noc_valid"], bool),
            "gt_moving": np.asarray(item["obj_map"]) > 0,
            "gt_T12": torch.from_numpy(np.asarray(item["T12"])).float().unsqueeze(0)}


def noisy_ground_truth_inputs(item: Mapping[str, Any], depth2: np.ndarray,
                              disp1_right: np.ndarray, noise: ExplorerNoise = ExplorerNoise(),
                              n_scales: int = EXPLORER_SCALES) -> ExplorerInputs:
    """Stand-ins for the networks' outputs: the ground truth of a pair with controlled noise.

    ``F_opt = F_gt + flow_sigma n`` (``F_gt`` from ``flow_occ``), ``O1`` = the ``flow_noc``
    mask, ``D1, D2, d_R`` = the true depths and right disparity times ``exp(depth_sigma n)``,
    ``T12 = pose_vec_to_mat(pose_offset) @ T12_gt``. Coarser scales average-pool the finest
    (flows and disparities also divided by ``2^s``).

    Args:
        item: :func:`load_pair`'s output.
        depth2, disp1_right: ``(H, W)`` from :func:`second_frame_truth`.
        noise: the noise.
        n_scales: pyramid scales.
    """
    _, _, h, w = item["L1"].shape
    for name, x in (("depth2", depth2), ("disp1_right", disp1_right)):
        if np.shape(x) != (h, w):
            raise ValueError(f"{name} must have shape {(h, w)}, got {np.shape(x)}")
    g = torch.Generator().manual_seed(noise.seed)
    K0, baseline = item["K"], item["baseline"]
    fx = K0[:, 0, 0]

    def spoil(x: Tensor) -> Tensor:
        return x * torch.exp(noise.depth_sigma * _smooth_noise(tuple(x.shape), noise.cell, g))

    gt_flow = torch.from_numpy(np.ascontiguousarray(item["flow_occ"].transpose(2, 0, 1)))[None]
    flow = gt_flow.float() + noise.flow_sigma * _smooth_noise((1, 2, h, w), noise.cell, g)
    disp_left = depth_to_disparity(spoil(_hw(item["depth"])), fx, baseline)
    disp_right = spoil(_hw(disp1_right))
    disp = _scale_pyramid(torch.cat([disp_left, disp_right], 1), n_scales, values=True)
    K = intrinsics_pyramid(K0, n_scales)
    offset = torch.tensor([noise.pose_offset], dtype=torch.float32)
    gt = _ground_truth(item)
    return ExplorerInputs(
        source=f"ground truth with {noise.describe()}",
        frame_id=str(item["frame_id"]),
        left1=image_pyramid(item["L1"], n_scales), right1=image_pyramid(item["R1"], n_scales),
        left2=image_pyramid(item["L2"], n_scales),
        flow12=_scale_pyramid(flow, n_scales, values=True),
        visible1=_scale_pyramid(_hw(item["flow_noc_valid"]), n_scales, values=False),
        disp1=disp, depth1=depth_pyramid(disp, K, baseline), depth2=spoil(_hw(depth2)), K=K,
        T12=pose_vec_to_mat(offset) @ gt["gt_T12"], **gt)


@torch.no_grad()
def network_inputs(predictor: ModelPredictor, item: Mapping[str, Any], source: str,
                   n_scales: int = EXPLORER_SCALES) -> ExplorerInputs:
    """The three networks' outputs on a pair, as training computes them (``udf_lib.train``):
    ``F12`` and ``F21`` from PWC-Flow, ``O1 = occlusion_mask(F21)``, the disparities of
    ``(L1, R1)`` and ``(L2, R2)`` from PWC-Disp, ``T12`` from MotionNet.

    Args:
        predictor: a :class:`~udf_lib.evaluate.ModelPredictor` with all three networks
            (:func:`udf_lib.evaluate.load_predictor`).
        item: :func:`load_pair`'s output.
        source: the label of the estimates (e.g. the checkpoint's path).
        n_scales: pyramid scales (the networks return 4).
    """
    nets = (predictor.flow_net, predictor.disp_net, predictor.pose_net)
    if any(n is None for n in nets):
        raise ValueError("the explorer needs a predictor with flow, disparity and pose networks")
    flow_net, disp_net, pose_net = nets
    device = predictor.device
    L1, R1, L2, R2 = (item[k].to(device) for k in ("L1", "R1", "L2", "R2"))
    K0, baseline = item["K"], item["baseline"]
    flow12 = [f.float().cpu() for f in flow_net(L1, L2)][:n_scales]
    flow21 = [f.float().cpu() for f in flow_net(L2, L1)][:n_scales]
    disp1 = [d.float().cpu() for d in disp_net(L1, R1)][:n_scales]
    disp2 = disp_net(L2, R2)[0][:, :1].float().cpu()
    T12 = pose_vec_to_mat(pose_net(L1, L2).float().cpu())
    K = intrinsics_pyramid(K0, n_scales)
    return ExplorerInputs(
        source=source, frame_id=str(item["frame_id"]),
        left1=image_pyramid(item["L1"], n_scales), right1=image_pyramid(item["R1"], n_scales),
        left2=image_pyramid(item["L2"], n_scales), flow12=flow12,
        visible1=[occlusion_mask(f) for f in flow21], disp1=disp1,
        depth1=depth_pyramid(disp1, K, baseline),
        depth2=disparity_to_depth(disp2, K0[:, 0, 0], baseline), K=K, T12=T12,
        **_ground_truth(item))


class ExplorerCache:
    """The expensive inputs of every pair of ``data_samples/kitti2015``, computed on first use.

    With a checkpoint (``checkpoint="auto"``: :func:`find_checkpoint`) the networks give the
    estimates (:func:`network_inputs`, loaded by :func:`udf_lib.evaluate.load_predictor`);
    without one the explorer says so and uses the noisy ground truth
    (:func:`noisy_ground_truth_inputs`).

    Args:
        samples: the ``data_samples/`` folder (default: :func:`find_data_samples`).
        checkpoint: ``"auto"``, a checkpoint path, or None (ground truth with noise).
        noise: the noise of the ground-truth fallback.
        verbose: print which source is used.
    """

    def __init__(self, samples: PathLike | None = None, checkpoint: PathLike | None = "auto",
                 noise: ExplorerNoise = ExplorerNoise(), verbose: bool = True) -> None:
        self.samples = find_data_samples() if samples is None else Path(samples)
        self.root = self.samples / "kitti2015"
        self.noise = noise
        self.predictor: ModelPredictor | None = None
        self._inputs: dict[int, ExplorerInputs] = {}
        self._count = len(Kitti2015Eval(self.root, size=None))
        path = find_checkpoint(self.samples) if checkpoint == "auto" else checkpoint
        if path is None:
            self.message = (f"no checkpoint ({' or '.join(CHECKPOINT_NAMES)}) in "
                            f"{self.samples / 'checkpoints'}")
        else:
            self.predictor = load_predictor(path)
            self.message = f"networks of {path}"
        if verbose:
            print(f"explorer: {self.message}")
            if self.predictor is None:
                print(f"explorer: FALLBACK - the estimates are the ground truth of {self.root} "
                      f"with {noise.describe()}; each slider still does what it does in "
                      f"training")

    def __len__(self) -> int:
        return self._count

    def get(self, index: int) -> ExplorerInputs:
        """The inputs of pair ``index`` (computed once, then reused)."""
        if index not in self._inputs:
            item = load_pair(self.root, index)
            if self.predictor is not None:
                self._inputs[index] = network_inputs(self.predictor, item, self.message)
            else:
                depth2, disp_right = second_frame_truth(self.root, index)
                self._inputs[index] = noisy_ground_truth_inputs(item, depth2, disp_right,
                                                                self.noise)
        return self._inputs[index]


def _pose_error(T: Tensor, T_gt: Tensor) -> tuple[float, float]:
    """Translation error (m) and rotation angle (degrees) of ``T`` against ``T_gt``."""
    E = torch.linalg.inv(T_gt[0].double()) @ T[0].double()
    cos = ((torch.trace(E[:3, :3]) - 1) / 2).clamp(-1.0, 1.0)
    return float(E[:3, 3].norm()), math.degrees(float(torch.acos(cos)))


def _hwc(flow: Tensor) -> np.ndarray:
    return flow[0].permute(1, 2, 0).numpy()


@torch.no_grad()
def align(inputs: ExplorerInputs, fraction: float = ALIGN_FRACTION) -> Alignment:
    """The rigid alignment and the flows' errors for one region fraction.

    ``T'12, R = refine_pose(D1, D2, T12, K, F_opt, O1, fraction)`` (Eq. 3-4);
    ``F_rig = rigid_flow(D1, T12)``, ``F_rig' = rigid_flow(D1, T'12)`` (Eq. 5); end-point errors
    of the three flows and the moving-car pixels inside ``R`` (:mod:`udf_lib.metrics`).
    """
    depth1, K0, flow = inputs.depth1[0], inputs.K[0], inputs.flow12[0]
    T_ref, region = refine_pose(depth1, inputs.depth2, inputs.T12, K0, flow, inputs.visible1[0],
                                fraction=fraction)
    flows = {"optical": flow, "rigid": rigid_flow(depth1, inputs.T12, K0),
             "rigid_refined": rigid_flow(depth1, T_ref, K0)}
    epe, metrics = {}, {}
    for name, f in flows.items():
        e = np.linalg.norm(_hwc(f) - inputs.gt_flow, axis=2)
        epe[name] = np.where(inputs.gt_valid_occ, e, np.nan)
        metrics[name] = flow_errors(_hwc(f), inputs.gt_flow, inputs.gt_valid_occ,
                                    inputs.gt_valid_noc, inputs.gt_moving)
    return Alignment(
        fraction=float(fraction), T12_refined=T_ref, region=region, flows=flows, epe=epe,
        flow_metrics=metrics,
        moving_in_region=moving_fraction_in_region(region[0, 0], inputs.gt_moving),
        pose_errors={"initial": _pose_error(inputs.T12, inputs.gt_T12),
                     "refined": _pose_error(T_ref, inputs.gt_T12)})


@torch.no_grad()
def loss_terms(inputs: ExplorerInputs, alignment: Alignment, settings: ExplorerSettings
               ) -> dict[str, float]:
    """The unweighted terms of :func:`udf_lib.losses.stage3_loss` over all scales (its dict
    without ``total``), with the refined pose of ``alignment`` and ``delta``, ``alpha``, ``beta``
    of ``settings``; the loss weights do not change them."""
    _, terms = stage3_loss(inputs.left1, inputs.right1, inputs.left2, inputs.flow12,
                           inputs.disp1, inputs.depth1, inputs.K, inputs.T12,
                           alignment.T12_refined, inputs.visible1, settings.loss_config())
    return {k: float(v) for k, v in terms.items() if k != "total"}


@torch.no_grad()
def explore(inputs: ExplorerInputs, settings: ExplorerSettings = ExplorerSettings(),
            alignment: Alignment | None = None, terms: Mapping[str, float] | None = None
            ) -> ExplorerResult:
    """Everything that the sliders change, from the cached ``inputs``.

    :func:`align` (``settings.fraction``); ``M1 = motion_mask(F_opt, F_rig', O1, delta)`` and its
    segmentation scores against ``obj_map``; :func:`loss_terms`; the weighted total
    ``l_opt-ph + lambda_sm l_opt-sm + lambda_st l_st + lambda_rig l_rig + lambda_con l_con``.

    Args:
        inputs: the pair's cached estimates.
        settings: the sliders.
        alignment, terms: results of :func:`align` and :func:`loss_terms` for these settings,
            when already known (the widget memoises them); computed when None.
    """
    if alignment is None:
        alignment = align(inputs, settings.fraction)
    elif alignment.fraction != settings.fraction:
        raise ValueError(f"alignment was computed for fraction {alignment.fraction}, the "
                         f"settings have {settings.fraction}")
    terms = dict(loss_terms(inputs, alignment, settings) if terms is None else terms)
    motion = motion_mask(inputs.flow12[0], alignment.flows["rigid_refined"], inputs.visible1[0],
                         settings.delta)
    weighted = {k: terms[k] * (1.0 if w is None else float(getattr(settings, w)))
                for k, w in _WEIGHTED_TERMS}
    return ExplorerResult(settings=settings, alignment=alignment, motion=motion,
                          mask_scores=segmentation_scores(motion[0, 0], inputs.gt_moving),
                          terms=terms, weighted=weighted, total=sum(weighted.values()))


def format_terms(result: ExplorerResult) -> str:
    """One line: the stage-3 total and each weighted term (``weight x value``)."""
    s = result.settings
    parts = [f"{1.0 if w is None else getattr(s, w):g} x {k} {result.terms[k]:.4f}"
             for k, w in _WEIGHTED_TERMS]
    return f"stage-3 loss {result.total:.4f} = " + " + ".join(parts)


#: Gap between the panels of the explorer's mosaic and height of a title band, pixels.
_GAP, _TITLE = 8, 34


def _mosaic(panels: list[np.ndarray], ncols: int) -> tuple[np.ndarray, list[tuple[float, float]]]:
    """Equal-size ``(h, w, 3)`` uint8 panels laid out on white with a title band above each
    row; returns the image and the (x, y) pixel position of each panel's title (bottom centre)."""
    h, w = panels[0].shape[:2]
    nrows = -(-len(panels) // ncols)
    out = np.full((nrows * (h + _TITLE), ncols * w + (ncols - 1) * _GAP, 3), 255, np.uint8)
    anchors = []
    for i, panel in enumerate(panels):
        top, left = (i // ncols) * (h + _TITLE) + _TITLE, (i % ncols) * (w + _GAP)
        out[top:top + h, left:left + w] = panel
        anchors.append((left + w / 2, top - 3))
    return out, anchors


def explorer_figure(inputs: ExplorerInputs, result: ExplorerResult,
                    max_error: float = 10.0) -> "Figure":
    """The explorer's figure: ``M1`` over the moving cars, region ``R``, the refined rigid flow,
    the end-point-error maps of ``F_opt``, ``F_rig``, ``F_rig'`` (black = 0, yellow >=
    ``max_error`` px, grey where the ground truth is invalid) and the weighted loss terms.

    The six maps are one mosaic in one axes (drawing is what an update waits for; one axes
    draws several times faster than six).

    Returns:
        A matplotlib ``Figure`` made with ``pyplot`` (``plt.show()`` displays it).
    """
    import matplotlib.pyplot as plt

    from .viz import error_to_color, flow_to_color, mask_overlay

    s, al, L1 = result.settings, result.alignment, inputs.left1[0]
    moving, valid = inputs.gt_moving, inputs.gt_valid_occ
    max_flow = float(np.linalg.norm(inputs.gt_flow, axis=2)[valid].max(initial=1.0))
    cars = mask_overlay(L1, moving, (255, 40, 40), 0.35)
    t_err, r_err = al.pose_errors["refined"]
    panels = [
        (mask_overlay(cars, result.motion[0, 0], (40, 255, 40), 0.55),
         f"M1 (green) over moving cars (red), δ = {s.delta:g} px\n"
         f"mean IoU with the cars {result.mask_scores['mean_iou']:.2f}"),
        (mask_overlay(cars, al.region[0, 0], (40, 90, 255), 0.55),
         f"region R: {100 * s.fraction:.0f} % of the visible points\n"
         f"moving-car pixels in R: {100 * al.moving_in_region:.1f} %"),
        (flow_to_color(_hwc(al.flows["rigid_refined"]), max_flow),
         f"F_rig' (refined pose)\npose error {100 * t_err:.1f} cm, {r_err:.2f}°"),
    ]
    for name in ("optical", "rigid", "rigid_refined"):
        m = al.flow_metrics[name]
        img = error_to_color(np.nan_to_num(al.epe[name]), max_error)
        img[~valid] = 128
        panels.append((img, f"EPE {_FLOW_TITLES[name]}\nstatic {m['epe_static']:.2f} px, "
                            f"moving {m['epe_move']:.2f} px"))
    mosaic, anchors = _mosaic([p for p, _ in panels], 3)
    fig = plt.figure(figsize=(13.0, 5.4))
    ax = fig.add_axes((0.01, 0.36, 0.98, 0.63))
    ax.imshow(mosaic, interpolation="nearest")
    ax.axis("off")
    for (x, y), (_, title) in zip(anchors, panels):
        ax.text(x, y, title, ha="center", va="bottom", fontsize=9)
    ax = fig.add_axes((0.07, 0.06, 0.9, 0.22))
    names = [k for k, _ in _WEIGHTED_TERMS]
    values = [result.weighted[k] for k in names]
    bars = ax.barh(names, values, color="#4c72b0")
    for bar, (k, w) in zip(bars, _WEIGHTED_TERMS):
        weight = 1.0 if w is None else getattr(s, w)
        ax.text(bar.get_width(), bar.get_y() + bar.get_height() / 2,
                f" {weight:g} x {result.terms[k]:.4f}", va="center", fontsize=8)
    ax.invert_yaxis()
    ax.set_xlim(0, max(max(values), 1e-6) * 1.35)
    ax.set_title(f"stage-3 loss {result.total:.4f} (weighted terms; α = {s.alpha:g}, "
                 f"β = {s.beta:g})", fontsize=9)
    ax.tick_params(labelsize=8)
    return fig


def explorer_sliders(settings: ExplorerSettings = ExplorerSettings(), index: int = EXPLORER_PAIR,
                     count: int = 1) -> dict[str, "ipywidgets.Widget"]:
    """One slider per field of :class:`ExplorerSettings` plus ``pair`` (which sample), all with
    ``continuous_update=False`` (they fire on release). Loss weights use log sliders."""
    import ipywidgets as w

    common = {"continuous_update": False, "style": {"description_width": "8em"},
              "layout": w.Layout(width="30em")}

    def log(name: str, label: str, lo: int, hi: int) -> "ipywidgets.Widget":
        return w.FloatLogSlider(value=getattr(settings, name), base=10, min=lo, max=hi,
                                step=0.1, description=label, readout_format=".3g", **common)

    return {
        "pair": w.IntSlider(value=index, min=0, max=max(count - 1, 0), description="pair",
                            **common),
        "delta": w.FloatSlider(value=settings.delta, min=0.25, max=10.0, step=0.25,
                               description="δ (px)", **common),
        "fraction": w.FloatSlider(value=settings.fraction, min=0.05, max=1.0, step=0.05,
                                  description="region fraction", **common),
        "lambda_sm": log("lambda_sm", "λ_sm", -2, 2),
        "lambda_st": log("lambda_st", "λ_st", -2, 1),
        "lambda_rig": log("lambda_rig", "λ_rig", -2, 2),
        "lambda_con": log("lambda_con", "λ_con", -4, 0),
        "alpha": w.FloatSlider(value=settings.alpha, min=0.0, max=1.0, step=0.05,
                               description="α (SSIM)", **common),
        "beta": w.FloatSlider(value=settings.beta, min=0.0, max=30.0, step=0.5,
                              description="β (edges)", **common),
    }


def explorer_widget(cache: ExplorerCache, index: int = EXPLORER_PAIR,
                    settings: ExplorerSettings = ExplorerSettings(),
                    memo_size: int = 64) -> "ipywidgets.interactive":
    """The explorer: :func:`explorer_sliders` wired to :func:`explore` and
    :func:`explorer_figure` with ``ipywidgets.interactive``; each update draws the figure into
    the widget's ``Output`` (``plt.show()``) and prints :func:`format_terms`.

    The networks' outputs come from ``cache`` (once per pair); :func:`align` is memoised per
    ``(pair, fraction)`` and :func:`loss_terms` per ``(pair, fraction, delta, alpha, beta)``, so
    moving a loss weight only re-weights the terms and redraws. The returned widget's
    ``result`` is the latest :class:`ExplorerResult` (``interactive`` sets it), which makes the
    wiring testable without a browser.
    """
    import ipywidgets as w
    import matplotlib.pyplot as plt

    if not 0 <= index < len(cache):
        raise IndexError(f"explorer_widget: pair index {index} out of range 0..{len(cache) - 1}")

    @functools.lru_cache(maxsize=memo_size)
    def aligned(pair: int, fraction: float) -> Alignment:
        return align(cache.get(pair), fraction)

    @functools.lru_cache(maxsize=memo_size)
    def terms(pair: int, fraction: float, delta: float, alpha: float, beta: float
              ) -> dict[str, float]:
        return loss_terms(cache.get(pair), aligned(pair, fraction),
                          ExplorerSettings(fraction=fraction, delta=delta, alpha=alpha,
                                           beta=beta))

    def update(pair: int, **values: float) -> ExplorerResult:
        s = ExplorerSettings(**values)
        inputs = cache.get(pair)
        result = explore(inputs, s, aligned(pair, s.fraction),
                         terms(pair, s.fraction, s.delta, s.alpha, s.beta))
        fig = explorer_figure(inputs, result)
        plt.show()
        plt.close(fig)
        print(f"pair {inputs.frame_id}: {format_terms(result)}")
        return result

    return w.interactive(update, **explorer_sliders(settings, index, len(cache)))
