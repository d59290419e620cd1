"""udf_lib.diagram: Figure 2 has every box it documents, highlights by name, refuses unknown
names, and its labels fit their boxes."""
import re

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import pytest
from matplotlib.colors import to_rgba

from udf_lib import diagram
from udf_lib.diagram import ACCENT, BOXES, GREY, GROUPS, draw_figure2, resolve_highlight


def patches_by_name(ax):
    return {p.get_gid(): p for p in ax.patches if p.get_gid()}


def documented_names():
    return set(re.findall(r'``"(\w+)"``', diagram.draw_figure2.__doc__))


def test_every_documented_name_is_a_box_or_group_and_every_box_is_documented():
    names = documented_names()
    assert names == set(BOXES) | set(GROUPS)
    ax = draw_figure2()
    assert set(patches_by_name(ax)) == set(BOXES)
    plt.close(ax.figure)


def test_the_paper_s_pieces_are_drawn():
    labels = " ".join(t.get_text() for t in draw_figure2().texts)
    for piece in ("PWC-Flow", "PWC-Disp", "MotionNet", "$L_1$", "$R_2$", "B f_x / d", "T_{12}",
                  "T'_{12}", "F^{rig}_{12}", "F^{rig'}_{12}", "region $R$", "\\delta", "O_1",
                  "l_{opt-ph}", "l_{opt-sm}", "l_{st}", "l_{rig}", "l_{con}"):
        assert piece in labels, piece
    plt.close("all")


def test_highlighted_boxes_have_the_accent_colour_and_the_others_grey():
    ax = draw_figure2(highlight=("alignment", "losses"))
    lit = {"alignment"} | GROUPS["losses"]
    for name, patch in patches_by_name(ax).items():
        expected = ACCENT if name in lit else GREY
        assert patch.get_edgecolor() == to_rgba(expected), name
    plt.close(ax.figure)


def test_no_highlight_uses_no_accent_and_a_string_is_one_name():
    plain = patches_by_name(draw_figure2())
    assert all(p.get_edgecolor() != to_rgba(ACCENT) for p in plain.values())
    one = patches_by_name(draw_figure2(highlight="mask"))
    assert [n for n, p in one.items() if p.get_edgecolor() == to_rgba(ACCENT)] == ["mask"]
    plt.close("all")


def test_groups_expand_and_stage3_is_everything():
    assert resolve_highlight(["stage1"]) == GROUPS["stage1"]
    assert resolve_highlight(["pwc_flow", "networks"]) == {"pwc_flow", "pwc_disp", "motionnet"}
    assert resolve_highlight("stage3") == set(BOXES)
    assert all(g <= set(BOXES) for g in GROUPS.values())


def test_an_unknown_name_raises_naming_it():
    with pytest.raises(ValueError, match="'aligment'"):
        draw_figure2(highlight=("aligment", "mask"))
    with pytest.raises(ValueError, match="'stage4'"):
        resolve_highlight("stage4")


def test_draws_into_a_given_axes_and_keeps_boxes_apart():
    fig, ax = plt.subplots()
    assert draw_figure2(ax) is ax
    boxes = list(BOXES.values())
    for i, a in enumerate(boxes):
        for b in boxes[i + 1:]:
            apart_x = abs(a.x - b.x) >= (a.width + b.width) / 2
            apart_y = abs(a.y - b.y) >= (a.height + b.height) / 2
            assert apart_x or apart_y, (a.label, b.label)
    plt.close(fig)


@pytest.mark.parametrize("figsize", [None, (6, 3)])
def test_every_label_fits_inside_its_box(figsize):
    ax = draw_figure2() if figsize is None else draw_figure2(plt.subplots(figsize=figsize)[1])
    ax.figure.canvas.draw()
    renderer = ax.figure.canvas.get_renderer()
    boxes = patches_by_name(ax)
    for text, name in zip(ax.texts, BOXES):
        inner, outer = text.get_window_extent(renderer), boxes[name].get_window_extent(renderer)
        assert outer.x0 <= inner.x0 and inner.x1 <= outer.x1, name
        assert outer.y0 <= inner.y0 and inner.y1 <= outer.y1, name
    plt.close(ax.figure)
