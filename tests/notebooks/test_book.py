"""The executed book of ``make book`` (``notebooks/make_book.py``).

The lesson facts of the index are read from a notebook's first cells; a notebook whose cell fails
gets its page with the error and makes the build fail. The book of two small course notebooks is
built into a temporary folder (under ``UDF_FAST=1``, as ``make test`` sets it) and opened in a
real browser, Debian's Chromium driven through Playwright as in ``test_browser.py``: the index
links both pages, and on each page every figure loads and no output is an error. Requests that
leave the machine (the pages' MathJax and require.js) are refused, so the test needs no network.
"""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import nbformat
import pytest

ROOT = Path(__file__).resolve().parents[2]
CHROMIUM = Path("/usr/bin/chromium")
#: two short notebooks of the course with figures
BOOK_NOTEBOOKS = ("02_warping.ipynb", "03_occlusion.ipynb")
STDERR = '[data-mime-type="application/vnd.jupyter.stderr"]'


def _make_book():
    spec = importlib.util.spec_from_file_location("make_book", ROOT / "notebooks" / "make_book.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["make_book"] = module   # (its dataclasses look their module up there)
    spec.loader.exec_module(module)
    return module


make_book = _make_book()


def _notebook(*cells):
    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_markdown_cell(c[3:]) if c.startswith("md:") else
                nbformat.v4.new_code_cell(c) for c in cells]
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3",
                                 "language": "python"}
    return nb


def test_lesson_info_reads_title_time_and_goals():
    nb = _notebook("md:# 07 · The mask\n\n**Time:** about 30 minutes, 5 under\n`UDF_FAST=1`.\n\n"
                   "**Learning goals.** After this you can\n* build $M_1$ from two\n  flows;\n"
                   "* say why [O1](https://x.org) matters.\n\nMore text.", "1 + 1")
    page = make_book.lesson_info(nb, "07_mask")
    assert page.title == "07 · The mask"
    assert page.time == "about 30 minutes, 5 under UDF_FAST=1."
    assert page.goals == ["build $M_1$ from two flows;", "say why O1 matters."]
    bare = make_book.lesson_info(_notebook("print(1)"), "99_bare")
    assert (bare.title, bare.time, bare.goals) == ("99_bare", "", [])


def test_a_failing_cell_keeps_its_page_and_fails_the_build(tmp_path, capsys):
    bad = tmp_path / "02_bad.ipynb"
    nbformat.write(_notebook("md:# 02 · Bad", "1 / 0", "print('after')"), bad)
    assert make_book.main([str(bad), "--out", str(tmp_path / "book")]) == 1
    assert "book: errors in 02_bad" in capsys.readouterr().err
    page = (tmp_path / "book" / "02_bad.html").read_text()
    assert "ZeroDivisionError" in page and "after" in page    # the run went on past the error
    index = (tmp_path / "book" / "index.html").read_text()
    assert 'href="02_bad.html"' in index and "ZeroDivisionError" in index


@pytest.fixture(scope="module")
def book(tmp_path_factory, monkeypatch_module):
    monkeypatch_module.setenv("UDF_FAST", "1")
    out = tmp_path_factory.mktemp("book")
    notebooks = [ROOT / "notebooks" / name for name in BOOK_NOTEBOOKS]
    assert make_book.main([*map(str, notebooks), "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def monkeypatch_module():
    with pytest.MonkeyPatch.context() as mp:
        yield mp


def test_the_book_opens_in_a_browser_with_every_figure(book, tmp_path):
    if not CHROMIUM.is_file():
        pytest.skip(f"{CHROMIUM} not found: install Debian's browser with `apt-get install -y "
                    f"chromium` to run the real-browser test")
    sync_api = pytest.importorskip("playwright.sync_api", reason="the Python package "
                                   "playwright is not installed (pip install playwright)")
    assert sorted(p.name for p in book.iterdir()) == sorted(
        ["index.html", *(n.replace(".ipynb", ".html") for n in BOOK_NOTEBOOKS)])
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), headless=True,
                                     args=["--no-sandbox", "--disable-gpu"])
        try:
            page = browser.new_page()
            page.route("**/*", lambda route: route.continue_()
                       if route.request.url.startswith(("file:", "data:")) else route.abort())
            page.goto((book / "index.html").as_uri(), wait_until="domcontentloaded")
            links = page.locator("section.nb h2 a")
            assert links.count() == len(BOOK_NOTEBOOKS)
            assert page.locator("section.nb li").count() > 0           # the learning goals
            targets = [links.nth(i).get_attribute("href") for i in range(links.count())]
            for target in targets:
                page.goto((book / target).as_uri(), wait_until="domcontentloaded")
                page.wait_for_function("() => [...document.images].every(i => i.complete)",
                                       timeout=30_000)
                sizes = page.evaluate("() => [...document.images].map(i => i.naturalWidth)")
                assert sizes and min(sizes) > 0, f"{target}: a figure did not load ({sizes})"
                errors = [t for t in page.locator(STDERR).all_inner_texts()
                          if "Traceback" in t]
                assert not errors, f"{target}: an output is an error:\n" + "\n".join(errors)
        finally:
            browser.close()
