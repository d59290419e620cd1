"""Write the students' copies of the course notebooks: ``notebooks/exercises/``.

Every code cell tagged ``solution`` (cell metadata ``tags``) is emptied: its source is replaced
by a short hint (the cell's ``hint`` metadata if present, else its first comment line) and a
placeholder. Everything else, including the check cells that follow, is kept, so a student knows
when the exercise is solved. Run ``make exercises``; ``tests/notebooks/test_exercises.py`` checks that the
copies are current.
"""
from __future__ import annotations

import copy
import json
import os
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
OUT = HERE / "exercises"


def exercise_cell(cell: dict) -> dict:
    """The student's version of one solution cell."""
    src = "".join(cell.get("source", []))
    hint = cell.get("metadata", {}).get("hint")
    if not hint:
        first = next((ln for ln in src.splitlines() if ln.strip().startswith("#")), "")
        hint = first.lstrip("# ").strip() or "implement this step"
    new = copy.deepcopy(cell)
    new["source"] = f"# EXERCISE: {hint}\n# Your code here (the check cell below tells you when it works).\n"
    new["outputs"], new["execution_count"] = [], None
    return new


def make_exercise(nb: dict) -> dict:
    out = copy.deepcopy(nb)
    out["cells"] = [exercise_cell(c) if "solution" in c.get("metadata", {}).get("tags", []) else c
                    for c in out["cells"]]
    return out


def render(nb: dict) -> str:
    return json.dumps(nb, indent=1, ensure_ascii=False) + "\n"


def course_notebooks() -> list[Path]:
    return sorted(p for p in HERE.glob("[0-9][0-9]_*.ipynb"))


def expected_copies() -> dict[str, str]:
    """File name -> text of every exercise copy that ``main`` would write."""
    return {p.name: render(make_exercise(json.loads(p.read_text()))) for p in course_notebooks()}


def main() -> int:
    OUT.mkdir(exist_ok=True)
    for name, text in expected_copies().items():
        fd, tmp = tempfile.mkstemp(dir=OUT, suffix=".tmp")
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, OUT / name)
        print(f"wrote {OUT / name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
