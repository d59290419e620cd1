"""The paper's Figure 2, written once: every output of the UnDepthflow pipeline for a batch.

::

    L1, L2 --PWC-Flow--> F12, F21 --> O1 = occlusion(F21)
    L1, R1 --PWC-Disp--> d1 --> D1 = B fx / d1            (L2, R2 --> D2 the same way)
    L1, L2 --MotionNet--> T12
    D1, D2, T12, F12, O1 --rigid alignment (Eq. 3-4)--> T'12, region R
    D1, T12 --Eq. 5--> F_rig;   D1, T'12 --> F_rig'
    F12, F_rig', O1 --> M1 = 1(|F12 - F_rig'| > delta  and  O1)

Beyond the paper, at prediction only, ``Figure2Plan.variational`` refines the finest ``F12``,
``F21`` and left disparities by a variational energy (:mod:`udf_lib.variational`) right after
the networks, so that ``O1``, the depths, the alignment and ``M1`` are computed from the refined
ones.

:func:`run_figure2` computes what a :class:`Figure2Plan` asks for and returns a
:class:`Figure2`; training (:mod:`udf_lib.train.objective`), evaluation and validation
(:class:`udf_lib.evaluate.ModelPredictor`) and the explorer (:mod:`udf_lib.widgets`) all consume
it. The steps after the networks (:func:`align`, :meth:`Figure2.rigid_flow`,
:meth:`Figure2.motion_mask`) are pure functions of a :class:`Figure2`, so a slider can re-run them
with other settings.

Shapes: ``B`` the batch, ``H x W`` the input size (divisible by 8), scale ``s`` of a pyramid has
``H / 2^s x W / 2^s``. Flows and disparities are in pixels of their own scale, depths in metres,
poses ``(B, 4, 4)`` map camera-1 to camera-2 coordinates (``docs/conventions.md``).
"""
from __future__ import annotations

import contextlib
from collections.abc import Collection, Mapping
from dataclasses import dataclass, replace
from typing import Any, Literal, Optional

import torch
from torch import Tensor, nn

from .alignment import ALIGN_FRACTION, Selection, refine_pose
from .geometry import disparity_to_depth, pose_vec_to_mat, rigid_flow
from .losses.pyramids import depth_pyramid, intrinsics_pyramid
from .motion_mask import PAPER_DELTA, VISIBLE_THRESHOLD, motion_mask
from .variational import refine_disparity, refine_flow
from .warp import occlusion_mask

__all__ = ["Figure2Plan", "Figure2", "run_figure2", "align", "STAGE_PLANS"]

#: Which optical flows to compute: both directions, only ``F21`` (for ``O1``), or none.
Flows = Literal["both", "backward", "forward", "none"]
#: Which disparities of ``(L1, R1)``: left and right (the stereo loss), left only, or none.
Disparities = Literal["both", "left", "none"]


@dataclass(frozen=True)
class Figure2Plan:
    """What :func:`run_figure2` computes.

    Attributes:
        flows: PWC-Flow's outputs: ``"both"`` ``F12`` and ``F21`` (``O1`` from ``F21``),
            ``"backward"`` ``F21`` and ``O1`` only, ``"forward"`` ``F12`` only, ``"none"``.
        disparities: PWC-Disp on ``(L1, R1)``: ``"both"`` channels (left, right), ``"left"``
            (skips the right-image decoder), ``"none"``.
        depth2: also the depth ``D2`` of ``(L2, R2)`` (left disparity, no gradient).
        pose: MotionNet's ``T12``.
        align: the rigid alignment module (needs all of the above): ``T'12`` and ``R``.
        selection, iterations, fraction: the alignment's region rule, rounds and share of the
            visible points (:func:`udf_lib.alignment.refine_pose`; paper: ``"paper"``, 1, 25 %).
        trainable: the networks (``"flow"``, ``"disp"``, ``"pose"``) whose outputs keep their
            gradient; the others run under ``no_grad``.
        shared_pyramid: compute both flow directions in one pass that runs the feature pyramid
            once per image (:meth:`udf_lib.models.PWCFlow.bidirectional`: training's cheaper
            pass). False runs the two directions as two calls, bit-identical to a one-direction
            call at any batch size (evaluation).
        bf16: run the networks under bfloat16 autocast; every output is cast to float32.
        variational: refine the finest ``F12``, ``F21`` and left disparities by the variational
            energy (:mod:`udf_lib.variational`, beyond the paper) before ``O1``, the depths
            and the alignment are computed from them; prediction only (no gradient).
    """

    flows: Flows = "both"
    disparities: Disparities = "left"
    depth2: bool = False
    pose: bool = True
    align: bool = False
    selection: Selection = "paper"
    iterations: int = 1
    fraction: float = ALIGN_FRACTION
    trainable: frozenset[str] = frozenset()
    shared_pyramid: bool = False
    bf16: bool = False
    variational: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "trainable", frozenset(self.trainable))
        if self.variational and self.trainable:
            raise ValueError("Figure2Plan: the variational refinement has no gradient; it is "
                             "for prediction (trainable must be empty)")
        if self.align and not (self.flows == "both" and self.disparities != "none"
                               and self.depth2 and self.pose):
            raise ValueError("Figure2Plan: align needs flows='both', a disparity, depth2 and "
                             "pose (the rigid alignment reads F12, O1, D1, D2 and T12)")


#: What each training stage computes (the stage's own fields are set by
#: :func:`udf_lib.train.objective.stage_plan`): stage 1 both flows; stage 2 ``O1`` from the
#: frozen flow, both disparities, the pose; stage 3 everything, the alignment included.
STAGE_PLANS: Mapping[int, Figure2Plan] = {
    1: Figure2Plan(flows="both", disparities="none", pose=False,
                   trainable=frozenset({"flow"}), shared_pyramid=True),
    2: Figure2Plan(flows="backward", disparities="both", pose=True,
                   trainable=frozenset({"disp", "pose"}), shared_pyramid=True),
    3: Figure2Plan(flows="both", disparities="both", depth2=True, pose=True, align=True,
                   trainable=frozenset({"flow", "disp", "pose"}), shared_pyramid=True),
}


@dataclass
class Figure2:
    """The pipeline's outputs for one batch (None: not computed by the plan).

    Pyramids are lists over the networks' scales, finest (the input size) first.

    Attributes:
        K: per scale ``(B, 3, 3)`` intrinsics in pixels of that scale (computed with the
            disparities, where the batch has a camera).
        baseline: ``(B,)`` stereo baseline, metres.
        flow12, flow21: per scale ``(B, 2, h, w)`` optical flows ``F12``, ``F21``, pixels.
        visible1: per scale ``(B, 1, h, w)`` ``O1 = occlusion_mask(F21)`` in ``[0, 1]``, no
            gradient.
        disp1: per scale ``(B, C, h, w)`` disparities of ``(L1, R1)``, pixels, ``d >= 0``:
            channel 0 the left image's, channel 1 (where planned) the right image's.
        depth1: per scale ``(B, 1, h, w)`` ``D1 = B fx / d`` of the left disparity, metres.
        depth2: ``(B, 1, H, W)`` ``D2`` of ``(L2, R2)``, metres, no gradient.
        T12: ``(B, 4, 4)`` MotionNet's pose.
        T12_refined: ``(B, 4, 4)`` ``T'12 = dT T12`` (Eq. 4), no gradient.
        region: ``(B, 1, H, W)`` the alignment region ``R`` (1 inside).
    """

    K: Optional[list[Tensor]] = None
    baseline: Optional[Tensor] = None
    flow12: Optional[list[Tensor]] = None
    flow21: Optional[list[Tensor]] = None
    visible1: Optional[list[Tensor]] = None
    disp1: Optional[list[Tensor]] = None
    depth1: Optional[list[Tensor]] = None
    depth2: Optional[Tensor] = None
    T12: Optional[Tensor] = None
    T12_refined: Optional[Tensor] = None
    region: Optional[Tensor] = None

    def rigid_flow(self, refined: bool = False, scale: int = 0) -> Tensor:
        """``(B, 2, h, w)`` rigid flow of scale ``scale`` (Eq. 5): ``F_rig`` of ``D1`` and
        ``T12``, or ``F_rig'`` of ``T'12`` (``refined``), pixels of that scale."""
        pose = self.T12_refined if refined else self.T12
        if pose is None or self.depth1 is None or self.K is None:
            raise ValueError("Figure2.rigid_flow needs the depth, the camera and the "
                             + ("refined pose" if refined else "pose"))
        return rigid_flow(self.depth1[scale], pose, self.K[scale])

    def motion_mask(self, delta: float = PAPER_DELTA,
                    visible_threshold: float = VISIBLE_THRESHOLD) -> Tensor:
        """``(B, 1, H, W)`` ``M1 = 1(|F12 - F_rig'| > delta  and  O1)`` at the input size, with
        ``F_rig'`` of the refined pose where the plan aligned, else of MotionNet's ``T12``."""
        if self.flow12 is None or self.visible1 is None:
            raise ValueError("Figure2.motion_mask needs F12 and O1 (flows='both')")
        refined = self.T12_refined is not None
        return motion_mask(self.flow12[0], self.rigid_flow(refined), self.visible1[0], delta,
                           visible_threshold=visible_threshold)


def _network_call(trainable: bool, bf16: bool, device: torch.device):
    """The context of one network call: ``no_grad`` unless it trains, bf16 autocast."""
    stack = contextlib.ExitStack()
    if not trainable:
        stack.enter_context(torch.no_grad())
    stack.enter_context(torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16))
    return stack


def _floats(xs: list[Tensor]) -> list[Tensor]:
    return [x.float() for x in xs]


def _optical_flows(flow_net: nn.Module, L1: Tensor, L2: Tensor, plan: Figure2Plan,
                   out: Figure2) -> None:
    """``F12``, ``F21`` and ``O1`` per scale as ``plan.flows`` asks."""
    with _network_call("flow" in plan.trainable, plan.bf16, L1.device):
        if plan.flows == "both" and plan.shared_pyramid:
            f12, f21 = flow_net.bidirectional(L1, L2)
        else:
            f12 = flow_net(L1, L2) if plan.flows in ("both", "forward") else None
            f21 = flow_net(L2, L1) if plan.flows in ("both", "backward") else None
    out.flow12 = _floats(f12) if f12 is not None else None
    if out.flow12 is not None and plan.variational:
        out.flow12[0] = refine_flow(L1, L2, out.flow12[0])
    if f21 is not None:
        out.flow21 = _floats(f21)
        if plan.variational:
            out.flow21[0] = refine_flow(L2, L1, out.flow21[0])
        out.visible1 = [occlusion_mask(f.detach()) for f in out.flow21]


def _left_disparity(disp_net: nn.Module, left: Tensor, right: Tensor) -> list[Tensor]:
    """Per scale ``(B, 1, h, w)`` left disparity: ``PWCDisp.left_disparity`` where the network
    has it (skips the right-image decoder), else channel 0 of its output."""
    alone = getattr(disp_net, "left_disparity", None)
    if alone is not None:
        return alone(left, right)
    return [d[:, :1] for d in disp_net(left, right)]


def _disparities(disp_net: nn.Module, batch: Mapping[str, Tensor], plan: Figure2Plan,
                 out: Figure2) -> None:
    """``d1`` per scale; where the batch has a camera, ``K`` per scale of ``d1``, ``D1`` (and
    ``D2``)."""
    L1, R1 = batch["L1"], batch["R1"]
    with _network_call("disp" in plan.trainable, plan.bf16, L1.device):
        disp1 = (disp_net(L1, R1) if plan.disparities == "both"
                 else _left_disparity(disp_net, L1, R1))
    out.disp1 = _floats(disp1)
    if plan.variational:
        d = out.disp1[0]
        out.disp1[0] = torch.cat([refine_disparity(L1, R1, d[:, :1]), d[:, 1:]], dim=1)
    if "K" not in batch or "baseline" not in batch:
        return
    out.K = intrinsics_pyramid(batch["K"].to(L1.device, torch.float32), len(out.disp1))
    out.baseline = batch["baseline"].to(L1.device, torch.float32)
    out.depth1 = depth_pyramid(out.disp1, out.K, out.baseline)
    if plan.depth2:
        with _network_call(False, plan.bf16, L1.device):
            disp2 = _left_disparity(disp_net, batch["L2"], batch["R2"])[0].float()
        if plan.variational:
            disp2 = refine_disparity(batch["L2"], batch["R2"], disp2)
        out.depth2 = disparity_to_depth(disp2, out.K[0][:, 0, 0], out.baseline)


def align(out: Figure2, selection: Selection = "paper", iterations: int = 1,
          fraction: float = ALIGN_FRACTION) -> Figure2:
    """``out`` with ``T12_refined`` and ``region`` of the rigid alignment module (Eq. 3-4,
    :func:`udf_lib.alignment.refine_pose` at scale 0, no gradient); the rest is shared."""
    T_ref, region = refine_pose(out.depth1[0], out.depth2, out.T12, out.K[0], out.flow12[0],
                                out.visible1[0], fraction, selection=selection,
                                iterations=iterations)
    return replace(out, T12_refined=T_ref, region=region)


def run_figure2(nets: Any, batch: Mapping[str, Tensor], plan: Figure2Plan) -> Figure2:
    """Figure 2 for ``batch``: what ``plan`` asks for, in the paper's order.

    Args:
        nets: an object with attributes ``flow`` (PWC-Flow), ``disp`` (PWC-Disp) and ``pose``
            (MotionNet), such as :class:`udf_lib.models.Networks`; a network the plan does not
            use may be None.
        batch: ``L1, R1, L2, R2`` ``(B, 3, H, W)`` in ``[0, 1]`` on the networks' device;
            ``K`` ``(B, 3, 3)`` at ``H x W`` and ``baseline`` ``(B,)`` metres where depths are
            wanted (without them only the networks' outputs are computed).
        plan: what to compute (:class:`Figure2Plan`).

    Returns:
        a :class:`Figure2`.
    """
    L1 = batch["L1"]
    out = Figure2()
    if plan.flows != "none":
        _optical_flows(nets.flow, L1, batch["L2"], plan, out)
    if plan.disparities != "none":
        _disparities(nets.disp, batch, plan, out)
    if plan.pose:
        with _network_call("pose" in plan.trainable, plan.bf16, L1.device):
            pose = nets.pose(L1, batch["L2"])
        out.T12 = pose_vec_to_mat(pose.float())
    if plan.align:
        out = align(out, plan.selection, plan.iterations, plan.fraction)
    return out
