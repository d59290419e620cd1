"""The students' copies in notebooks/exercises/ are current and really emptied."""
import importlib.util
import json
from pathlib import Path

NB = Path(__file__).resolve().parents[2] / "notebooks"
spec = importlib.util.spec_from_file_location("make_exercises", NB / "make_exercises.py")
mx = importlib.util.module_from_spec(spec)
spec.loader.exec_module(mx)


def test_exercise_copies_are_current():
    expected = mx.expected_copies()
    assert expected, "no course notebooks found"
    on_disk = {p.name: p.read_text() for p in (NB / "exercises").glob("*.ipynb")}
    stale = sorted(n for n in expected if on_disk.get(n) != expected[n])
    assert not stale, f"run `make exercises`: stale or missing copies {stale}"
    assert set(on_disk) == set(expected), "copies without a course notebook"


def test_solution_cells_are_emptied_and_others_kept():
    nb = {"cells": [
        {"cell_type": "code", "metadata": {"tags": ["solution"]}, "source": ["# warp with grid_sample\nx = 1\n"],
         "outputs": [], "execution_count": None},
        {"cell_type": "code", "metadata": {}, "source": ["assert x == 1\n"], "outputs": [], "execution_count": None},
    ], "metadata": {}, "nbformat": 4, "nbformat_minor": 5}
    ex = mx.make_exercise(nb)
    assert "x = 1" not in "".join(ex["cells"][0]["source"])
    assert "warp with grid_sample" in "".join(ex["cells"][0]["source"])
    assert ex["cells"][1] == nb["cells"][1]
    assert "x = 1" in "".join(nb["cells"][0]["source"])  # the original is untouched
