"""The explorer's expensive part (notebook 13), computed once per pair: the networks' outputs on a
pair of ``data_samples/kitti2015``, or, without checkpoints, that pair's ground truth made
imperfect in a controlled way."""
from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from ..data.datasets import Kitti2015Eval
from ..data.layouts import kitti2015_frames, world_for
from ..data.synthetic import render_sample
from ..evaluate import ModelPredictor, load_predictor
from ..geometry import depth_to_disparity, pose_vec_to_mat
from ..losses import depth_pyramid, image_pyramid, intrinsics_pyramid
from ..pipeline import Figure2, Figure2Plan, run_figure2
from .samples import PathLike, find_data_samples


#: Checkpoints the explorer looks for in ``data_samples/checkpoints/``, preferred first.
CHECKPOINT_NAMES = ("stage3.pt", "stage2.pt")
#: The default pair of ``data_samples/kitti2015``: several moving cars, one of them near.
EXPLORER_PAIR = 3
#: Pyramid scales of the losses (as in training).
EXPLORER_SCALES = 4
#: World seed of ``data_samples/kitti2015`` (``data_samples/README.md``).
KITTI2015_SEED = 1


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


@dataclass
class ExplorerInputs:
    """Everything expensive about one pair, computed once (batch of one, float32, CPU).

    Pyramids are lists over :data:`EXPLORER_SCALES` scales, finest first, as the losses take
    them (``udf_lib.losses``); flows and disparities in pixels of their scale.

    Attributes:
        source: where the estimates come from (a checkpoint, or the noisy ground truth).
        frame_id: the pair's id in ``data_samples/kitti2015`` (e.g. ``"000004"``).
        left1, right1, left2: image pyramids ``(1, 3, h, w)``.
        figure: the pipeline's outputs (:class:`udf_lib.pipeline.Figure2`, before the
            alignment): ``flow12``, ``flow21`` and ``visible1`` (``O1``), ``disp1`` (left and
            right disparities of ``(L1, R1)``), ``depth1`` per scale, ``depth2`` at scale 0,
            ``K`` per scale and ``T12`` (MotionNet, or the perturbed ground truth).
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
    figure: Figure2
    gt_flow: np.ndarray
    gt_valid_occ: np.ndarray
    gt_valid_noc: np.ndarray
    gt_moving: np.ndarray
    gt_T12: Tensor


def find_shipped_checkpoint(samples: PathLike | None = None) -> Path | None:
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
    figure = Figure2(K=K, baseline=baseline, flow12=_scale_pyramid(flow, n_scales, values=True),
                     visible1=_scale_pyramid(_hw(item["flow_noc_valid"]), n_scales, values=False),
                     disp1=disp, depth1=depth_pyramid(disp, K, baseline),
                     depth2=spoil(_hw(depth2)), T12=pose_vec_to_mat(offset) @ gt["gt_T12"])
    return ExplorerInputs(
        source=f"ground truth with {noise.describe()}",
        frame_id=str(item["frame_id"]),
        left1=image_pyramid(item["L1"], n_scales), right1=image_pyramid(item["R1"], n_scales),
        left2=image_pyramid(item["L2"], n_scales), figure=figure, **gt)


#: What the explorer computes of Figure 2 (:func:`udf_lib.pipeline.run_figure2`): everything
#: before the rigid alignment, which its sliders re-run.
EXPLORER_PLAN = Figure2Plan(flows="both", disparities="both", depth2=True, pose=True)


@torch.no_grad()
def network_inputs(predictor: ModelPredictor, item: Mapping[str, Any], source: str
                   ) -> ExplorerInputs:
    """The three networks' outputs on a pair: Figure 2 up to the rigid alignment
    (:data:`EXPLORER_PLAN`), on CPU; with a ``predictor.variational`` predictor the finest flows
    and left disparity refined (:mod:`udf_lib.variational`; the right disparity of the stereo
    loss stays the network's).

    Args:
        predictor: a :class:`~udf_lib.evaluate.ModelPredictor` with all three networks
            (:func:`udf_lib.evaluate.load_predictor`).
        item: :func:`load_pair`'s output.
        source: the label of the estimates (e.g. the checkpoint's path).
    """
    nets = (predictor.flow_net, predictor.disp_net, predictor.pose_net)
    if any(n is None for n in nets):
        raise ValueError("the explorer needs a predictor with flow, disparity and pose networks")
    batch = {k: item[k].to(predictor.device) for k in ("L1", "R1", "L2", "R2", "K", "baseline")}
    figure = run_figure2(predictor.networks, batch,
                         replace(EXPLORER_PLAN, variational=predictor.variational))
    n = len(figure.flow12)
    return ExplorerInputs(
        source=source, frame_id=str(item["frame_id"]),
        left1=image_pyramid(item["L1"], n), right1=image_pyramid(item["R1"], n),
        left2=image_pyramid(item["L2"], n), figure=_to_cpu(figure), **_ground_truth(item))


def _to_cpu(figure: Figure2) -> Figure2:
    """``figure`` with every tensor on the CPU."""
    def cpu(x):
        if isinstance(x, list):
            return [t.cpu() for t in x]
        return x.cpu() if isinstance(x, Tensor) else x
    return Figure2(**{f.name: cpu(getattr(figure, f.name)) for f in fields(figure)})


class ExplorerCache:
    """The expensive inputs of every pair of ``data_samples/kitti2015``, computed on first use.

    With a checkpoint (``checkpoint="auto"``: :func:`find_shipped_checkpoint`) the networks give
    the estimates (:func:`network_inputs`, loaded by :func:`udf_lib.evaluate.load_predictor`);
    without one the explorer says so and uses the noisy ground truth
    (:func:`noisy_ground_truth_inputs`).

    Args:
        samples: the ``data_samples/`` folder (default: :func:`find_data_samples`).
        checkpoint: ``"auto"``, a checkpoint path, or None (ground truth with noise).
        noise: the noise of the ground-truth fallback.
        verbose: print which source is used.
        variational: the networks' outputs refined by :mod:`udf_lib.variational` (``udf
            predict --variational``; beyond the paper).
    """

    def __init__(self, samples: PathLike | None = None, checkpoint: PathLike | None = "auto",
                 noise: ExplorerNoise = ExplorerNoise(), verbose: bool = True,
                 variational: bool = False) -> None:
        self.samples = find_data_samples() if samples is None else Path(samples)
        self.root = self.samples / "kitti2015"
        self.noise = noise
        self.predictor: ModelPredictor | None = None
        self._inputs: dict[int, ExplorerInputs] = {}
        self._count = len(Kitti2015Eval(self.root, size=None))
        path = find_shipped_checkpoint(self.samples) if checkpoint == "auto" else checkpoint
        if path is None:
            self.message = (f"no checkpoint ({' or '.join(CHECKPOINT_NAMES)}) in "
                            f"{self.samples / 'checkpoints'}")
        else:
            self.predictor = load_predictor(path, variational=variational)
            self.message = f"networks of {path}" + (", refined (variational)" if variational
                                                    else "")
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
