"""The paper's Figure 2, drawn with matplotlib: where each piece of the course sits.

:func:`draw_figure2` draws the schematic overview of UnDepthflow as boxes and arrows, from the
four input images through the three networks, the rigid flow, the rigid alignment and the motion
mask to the five loss terms, and colours the boxes a notebook is about. The paper's own figure
leaves the rigid flow ``F_rig`` of the unrefined pose out "due to the space constraint"; it is
drawn here, because stage 2 trains MotionNet through it. Arrows show the data flow (not the
paper's red gradient arrows).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable

import matplotlib.pyplot as plt
from matplotlib.axes import Axes
from matplotlib.patches import FancyArrowPatch, FancyBboxPatch

__all__ = ["BOXES", "GROUPS", "ACCENT", "GREY", "draw_figure2", "resolve_highlight"]

ACCENT = "#e8590c"          # edge colour of a highlighted box (its face is ACCENT_FACE)
ACCENT_FACE = "#ffe8cc"
GREY = "#adb5bd"            # edge colour of a box that is not highlighted
GREY_FACE = "#f1f3f5"
# Colours of the plain figure (no highlight): networks blue, losses green as in the paper.
_KIND_COLOURS = {"input": ("#495057", "#ffffff"), "network": ("#1c7ed6", "#e7f5ff"),
                 "quantity": ("#495057", "#f8f9fa"), "module": ("#7048e8", "#f3f0ff"),
                 "loss": ("#2f9e44", "#ebfbee")}


@dataclass(frozen=True)
class Box:
    """One box of the figure: its label, centre ``(x, y)`` in figure units, size and kind."""

    label: str
    x: float
    y: float
    kind: str
    width: float = 2.3
    height: float = 0.8


BOXES: dict[str, Box] = {
    "L1": Box("$L_1$", 0.7, 9.6, "input", 1.0),
    "L2": Box("$L_2$", 0.7, 8.4, "input", 1.0),
    "R1": Box("$R_1$", 0.7, 3.6, "input", 1.0),
    "R2": Box("$R_2$", 0.7, 2.4, "input", 1.0),
    "pwc_flow": Box("PWC-Flow", 3.6, 9.0, "network", 2.0),
    "motionnet": Box("MotionNet", 3.6, 6.3, "network", 2.0),
    "pwc_disp": Box("PWC-Disp", 3.6, 3.0, "network", 2.0),
    "flow": Box("$F^{opt}_{12}$ ($L_1 \\to L_2$)", 7.0, 10.9, "quantity", 2.5),
    "occlusion": Box("occlusion $O_1$ (from $F^{opt}_{21}$)", 7.0, 8.6, "quantity", 3.3),
    "pose": Box("pose $T_{12}$", 7.0, 6.3, "quantity", 1.8),
    "disparity": Box("disparity $d$", 7.0, 2.2, "quantity", 2.1),
    "depth": Box("depth $D = B f_x / d$", 7.0, 3.6, "quantity", 2.6),
    "alignment": Box("rigid alignment\nSVD over region $R$", 10.9, 7.3, "module", 2.7, 1.1),
    "rigid_flow": Box("rigid flow $F^{rig}_{12}$", 10.9, 4.0, "quantity", 2.5),
    "refined": Box("$T'_{12}$, $F^{rig'}_{12}$", 14.2, 7.3, "quantity", 2.1),
    "mask": Box("$M_1 = 1(\\|F^{opt} - F^{rig'}\\| > \\delta \\cap O_1)$", 14.2, 9.0, "module",
                3.8),
    "loss_photometric": Box("photometric $l_{opt-ph}$", 18.2, 10.9, "loss", 2.8),
    "loss_smoothness": Box("smoothness $l_{opt-sm}$", 18.2, 9.3, "loss", 2.8),
    "loss_consistency": Box("consistency $l_{con}$", 18.2, 7.0, "loss", 2.8),
    "loss_rigid": Box("rigid $l_{rig}$", 18.2, 4.8, "loss", 2.8),
    "loss_stereo": Box("stereo $l_{st}$", 18.2, 2.2, "loss", 2.8),
}

ARROWS: tuple[tuple[str, str], ...] = (
    ("L1", "pwc_flow"), ("L2", "pwc_flow"), ("L1", "motionnet"), ("L2", "motionnet"),
    ("L1", "pwc_disp"), ("L2", "pwc_disp"), ("R1", "pwc_disp"), ("R2", "pwc_disp"),
    ("pwc_flow", "flow"), ("pwc_flow", "occlusion"), ("motionnet", "pose"),
    ("pwc_disp", "disparity"), ("disparity", "depth"),
    ("depth", "rigid_flow"), ("pose", "rigid_flow"),
    ("flow", "alignment"), ("occlusion", "alignment"), ("pose", "alignment"),
    ("depth", "alignment"), ("alignment", "refined"),
    ("flow", "mask"), ("occlusion", "mask"), ("refined", "mask"),
    ("flow", "loss_photometric"), ("occlusion", "loss_photometric"),
    ("flow", "loss_smoothness"), ("mask", "loss_smoothness"),
    ("refined", "loss_consistency"), ("mask", "loss_consistency"),
    ("rigid_flow", "loss_rigid"), ("refined", "loss_rigid"), ("mask", "loss_rigid"),
    ("disparity", "loss_stereo"),
)

_LOSSES = ("loss_photometric", "loss_smoothness", "loss_stereo", "loss_rigid", "loss_consistency")
GROUPS: dict[str, frozenset[str]] = {
    "inputs": frozenset({"L1", "L2", "R1", "R2"}),
    "networks": frozenset({"pwc_flow", "pwc_disp", "motionnet"}),
    "losses": frozenset(_LOSSES),
    "warp": frozenset({"loss_photometric", "loss_stereo", "loss_rigid", "alignment"}),
    "stage1": frozenset({"L1", "L2", "pwc_flow", "flow", "occlusion", "loss_photometric",
                         "loss_smoothness"}),
    "stage2": frozenset({"L1", "L2", "R1", "R2", "pwc_disp", "motionnet", "disparity", "depth",
                         "pose", "occlusion", "rigid_flow", "loss_stereo", "loss_rigid"}),
    "stage3": frozenset(BOXES),
}


def resolve_highlight(highlight: Iterable[str] | str) -> frozenset[str]:
    """The box names that ``highlight`` stands for: box names as they are, groups expanded.

    Raises:
        ValueError: naming every entry that is neither a box nor a group.
    """
    names = (highlight,) if isinstance(highlight, str) else tuple(highlight)
    unknown = [n for n in names if n not in BOXES and n not in GROUPS]
    if unknown:
        raise ValueError(f"unknown box or group {', '.join(map(repr, unknown))}; boxes: "
                         f"{', '.join(BOXES)}; groups: {', '.join(GROUPS)}")
    out: set[str] = set()
    for n in names:
        out |= GROUPS.get(n, {n})
    return frozenset(out)


def _edge_point(box: Box, toward: tuple[float, float], pad: float = 0.08) -> tuple[float, float]:
    """Where the line from the centre of ``box`` to ``toward`` leaves the box."""
    dx, dy = toward[0] - box.x, toward[1] - box.y
    half_w, half_h = box.width / 2 + pad, box.height / 2 + pad
    t = min(half_w / abs(dx) if dx else float("inf"), half_h / abs(dy) if dy else float("inf"))
    return box.x + t * dx, box.y + t * dy


_XLIM, _YLIM = (-0.1, 19.8), (1.5, 11.6)


def _font_size(ax: Axes) -> float:
    """The labels' size in points: 0.9 per inch of the drawing's width, so that they fit."""
    fig = ax.figure
    pos = ax.get_position()
    width, height = pos.width * fig.get_figwidth(), pos.height * fig.get_figheight()
    aspect = (_XLIM[1] - _XLIM[0]) / (_YLIM[1] - _YLIM[0])
    return max(4.0, min(10.0, 0.9 * min(width, height * aspect)))


def _colours(name: str, lit: frozenset[str]) -> tuple[str, str, str]:
    """(edge, face, text) colour of box ``name`` when the boxes ``lit`` are highlighted."""
    if not lit:
        edge, face = _KIND_COLOURS[BOXES[name].kind]
        return edge, face, "black"
    if name in lit:
        return ACCENT, ACCENT_FACE, "black"
    return GREY, GREY_FACE, "#868e96"


def draw_figure2(ax: Axes | None = None, highlight: Iterable[str] | str = ()) -> Axes:
    """Draw the paper's Figure 2 (schematic overview) and highlight the named boxes.

    Args:
        ax: the Axes to draw into; ``None`` makes a new figure of 11 x 5 inches.
        highlight: names of boxes or groups (a single name may be a string). With none, every
            box has its kind's colour (networks blue, modules violet, losses green as in the
            paper); otherwise the highlighted boxes, and the arrows between two of them, are
            drawn in ``ACCENT`` and all others in ``GREY``.

            Boxes: ``"L1"``, ``"L2"``, ``"R1"``, ``"R2"`` (the inputs); ``"pwc_flow"``,
            ``"pwc_disp"``, ``"motionnet"`` (the networks); ``"flow"`` (``F_opt``, L1 -> L2),
            ``"occlusion"`` (``O1`` from ``F21``), ``"pose"`` (``T12``), ``"disparity"``
            (``d``), ``"depth"`` (``D = B fx / d``), ``"rigid_flow"`` (``F_rig`` of ``D1`` and
            ``T12``), ``"alignment"`` (the rigid alignment, SVD over region ``R``),
            ``"refined"`` (``T'12`` and ``F_rig'``), ``"mask"`` (``M1``);
            ``"loss_photometric"``, ``"loss_smoothness"``, ``"loss_stereo"``, ``"loss_rigid"``,
            ``"loss_consistency"``.

            Groups: ``"inputs"``, ``"networks"``, ``"losses"`` (the five loss boxes);
            ``"warp"`` (where Eq. 2 warps: the photometric, stereo and rigid losses and the
            alignment's point cloud); ``"stage1"`` (PWC-Flow, ``F_opt``, ``O1`` and the
            photometric and smoothness losses), ``"stage2"`` (PWC-Disp, MotionNet, disparity,
            depth, pose, ``O1`` of the frozen flow, ``F_rig``, the stereo and rigid losses),
            ``"stage3"`` (every box).

    Returns:
        The Axes. Each box is a patch whose ``get_gid()`` is its name.

    Raises:
        ValueError: a name in ``highlight`` is neither a box nor a group (the message names it).

    Example::

        draw_figure2(highlight=("alignment", "refined"))
        plt.show()
    """
    lit = resolve_highlight(highlight)
    if ax is None:
        fig, ax = plt.subplots(figsize=(11, 5))
        fig.subplots_adjust(left=0.01, right=0.99, bottom=0.01, top=0.99)
    fontsize = _font_size(ax)
    for start, end in ARROWS:
        a, b = BOXES[start], BOXES[end]
        on = bool(lit) and start in lit and end in lit
        colour = ACCENT if on else ("#495057" if not lit else "#ced4da")
        ax.add_patch(FancyArrowPatch(_edge_point(a, (b.x, b.y)), _edge_point(b, (a.x, a.y)),
                                     arrowstyle="-|>", mutation_scale=9, color=colour,
                                     lw=1.4 if on else 0.8, zorder=1))
    for name, box in BOXES.items():
        edge, face, text = _colours(name, lit)
        patch = FancyBboxPatch((box.x - box.width / 2, box.y - box.height / 2), box.width,
                               box.height, boxstyle="round,pad=0.05", fc=face, ec=edge,
                               lw=2.0 if name in lit else 1.0, zorder=2)
        patch.set_gid(name)
        ax.add_patch(patch)
        ax.text(box.x, box.y, box.label, ha="center", va="center", fontsize=fontsize, color=text,
                zorder=3)
    ax.set_xlim(*_XLIM)
    ax.set_ylim(*_YLIM)
    ax.set_aspect("equal")
    ax.axis("off")
    return ax
