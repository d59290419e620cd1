"""Every course notebook is a lesson: goals, a time, the paper and KITTI linked, its piece of
Figure 2 drawn, an exercise whose hint says what to build followed by a check, a summary and
discussion questions (the frame that ``notebooks/make_book.py`` reads for its index)."""
import json
import re
from pathlib import Path

import pytest

NOTEBOOKS = sorted((Path(__file__).resolve().parents[2] / "notebooks").glob("[0-9][0-9]_*.ipynb"))
#: hints that say nothing about what to build
GENERIC = re.compile(r"^(implement (this|the) step|your code here|todo)\.?$", re.IGNORECASE)


def _cells(path: Path) -> list[dict]:
    return json.loads(path.read_text())["cells"]


def _text(cell: dict) -> str:
    return "".join(cell.get("source", []))


def test_the_course_has_its_notebooks():
    assert len(NOTEBOOKS) >= 15 and NOTEBOOKS[0].name.startswith("00_")


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_a_notebook_has_the_frame_of_a_lesson(path):
    cells = _cells(path)
    markdown = "\n".join(_text(c) for c in cells if c["cell_type"] == "markdown")
    code = "\n".join(_text(c) for c in cells if c["cell_type"] == "code")
    assert re.search(r"\*\*(Learning )?[Gg]oals\.?\*\*", markdown), "no Goals"
    assert re.search(r"\*\*Time:\*\* about \d+ minutes", markdown), "no **Time:** about N minutes"
    assert "https://arxiv.org/abs/1810.03654" in markdown, "no link to the paper"
    assert "https://www.cvlibs.net/datasets/kitti/" in markdown, "no link to KITTI"
    assert "draw_figure2(" in code, "no Figure 2 diagram"
    assert re.search(r"^## Summary", markdown, re.MULTILINE), "no Summary"
    assert re.search(r"^## Discussion questions", markdown, re.MULTILINE), "no Discussion"
    assert re.search(r"^1\. ", markdown.split("## Discussion questions")[-1], re.MULTILINE), \
        "the discussion has no numbered question"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_every_exercise_says_what_to_build_and_is_checked(path):
    cells = _cells(path)
    solutions = [i for i, c in enumerate(cells)
                 if "solution" in c.get("metadata", {}).get("tags", [])]
    assert solutions, "no exercise (a code cell tagged 'solution')"
    for i, end in zip(solutions, solutions[1:] + [len(cells)]):
        hint = cells[i]["metadata"].get("hint", "").strip()
        assert len(hint) >= 40 and not GENERIC.match(hint), f"cell {i}: hint {hint!r}"
        after = [c for c in cells[i + 1:end] if c["cell_type"] == "code"]
        assert any(re.search(r"^\s*assert ", _text(c), re.MULTILINE) for c in after), \
            f"cell {i}: no check (an assert) after the exercise, before the next one"
