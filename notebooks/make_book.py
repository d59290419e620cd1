"""Execute the course notebooks and write them as a static HTML book: ``runs/book/``.

``make book`` runs every notebook ``NN_name.ipynb`` of ``notebooks/`` top to bottom in a fresh
kernel of this Python, from ``notebooks/`` as JupyterLab does, and writes

* ``runs/book/index.html``: the sequence, each notebook's time and learning goals (read from its
  first cells: a line starting ``**Time:**`` and the bullets after ``**Learning goals.**``), and
  whether it ran without an error;
* ``runs/book/NN_name.html``: the executed notebook, its figures embedded as PNG data.

With ``UDF_FAST=1`` in the environment the notebooks run in fast mode (tiny networks, seconds of
training: minutes for the book); without it, the full course (each training notebook its
budget). A notebook whose cell fails still gets its page, the error shown; the command then
exits with 1 and names it. ``python notebooks/make_book.py [NOTEBOOK ...] [--out DIR]`` builds
the book of some notebooks only (``tests/notebooks/test_book.py`` builds two).
"""
from __future__ import annotations

import argparse
import os
import html
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import nbformat

HERE = Path(__file__).resolve().parent
OUT = HERE.parent / "runs" / "book"
#: seconds a single cell may run (the full course's training cells run their budget, 10 min)
CELL_TIMEOUT = 3600
#: seconds between two looks for a cell's reply (:func:`_client_class`)
POLL_S = 0.5


@dataclass
class Page:
    """One notebook of the book: its file stem, title, time, goals, seconds and errors."""

    name: str
    title: str
    time: str = ""
    goals: list[str] = field(default_factory=list)
    seconds: float = 0.0
    errors: list[str] = field(default_factory=list)


def _markdown(nb, cells: int = 3) -> str:
    return "\n".join(c.source for c in nb.cells[:cells] if c.cell_type == "markdown")


def _plain(text: str) -> str:
    """Markdown of one line as plain text: no emphasis, code marks or link targets."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", text)
    return re.sub(r"[*`]", "", text).strip()


def lesson_info(nb, name: str) -> Page:
    """The title (the first ``# `` heading), the time (the paragraph that starts with
    ``**Time:**``) and the learning goals (the bullets after a line that holds ``goals``) of a
    notebook, from its first markdown cells."""
    text = _markdown(nb)
    title = next((ln[2:].strip() for ln in text.splitlines() if ln.startswith("# ")), name)
    found = re.search(r"\*\*Time:?\*\*:?(.*?)(?:\n\s*\n|$)", text, re.S)
    goals: list[str] = []
    lines = text.splitlines()
    start = next((i for i, ln in enumerate(lines) if "goals" in ln.lower()), None)
    if start is not None:
        for ln in lines[start + 1:]:
            if re.match(r"\s*[*-] ", ln):
                goals.append(re.sub(r"^\s*[*-] ", "", ln))
            elif goals and ln.startswith("  ") and ln.strip():
                goals[-1] += " " + ln.strip()
            elif goals:
                break
    return Page(name, _plain(title), _plain(" ".join(found.group(1).split())) if found else "",
                [_plain(g) for g in goals])


def error_outputs(nb) -> list[str]:
    """``ename: evalue`` of every error output of an executed notebook, with its cell number."""
    return [f"cell {i}: {out.get('ename', '')}: {out.get('evalue', '')}"
            for i, cell in enumerate(nb.cells) if cell.cell_type == "code"
            for out in cell.get("outputs", []) if out.get("output_type") == "error"]


def _client_class():
    """nbclient's ``NotebookClient``, waiting for each cell's reply in short polls.

    Waiting in one poll of the whole cell timeout, nbclient 0.11 misses the reply of a cell
    that displays an ipywidget (the explorer of notebook 13) until that timeout has passed
    (jupyter/nbclient#312); polling every :data:`POLL_S` seconds takes the reply when it comes.
    """
    import asyncio
    from queue import Empty

    from nbclient import NotebookClient
    from nbclient.util import ensure_async

    class Client(NotebookClient):
        async def _async_poll_for_reply(self, msg_id, cell, timeout, task_poll_output_msg,
                                        task_poll_kernel_alive):
            deadline = None if timeout is None else time.monotonic() + timeout
            while True:
                try:
                    msg = await ensure_async(self.kc.shell_channel.get_msg(timeout=POLL_S))
                except Empty:
                    if deadline is not None and time.monotonic() > deadline:
                        task_poll_kernel_alive.cancel()
                        await self._async_handle_timeout(timeout, cell)   # raises
                    continue
                if msg["parent_header"].get("msg_id") != msg_id:
                    continue
                try:
                    await asyncio.wait_for(task_poll_output_msg, self.iopub_timeout)
                except (asyncio.TimeoutError, Empty):
                    self.log.warning("Timeout waiting for IOPub output")
                task_poll_kernel_alive.cancel()
                return msg

    return Client


def execute(path: Path, timeout: int = CELL_TIMEOUT):
    """``path`` executed top to bottom in a fresh ``python3`` kernel (working directory: its
    folder); a failing cell is kept with its error and the run goes on."""
    nb = nbformat.read(path, as_version=4)
    client = _client_class()(nb, timeout=timeout, kernel_name="python3", allow_errors=True,
                             resources={"metadata": {"path": str(path.parent)}})
    client.execute()
    return nb


def to_html(nb, title: str) -> str:
    """One notebook as a standalone HTML page (JupyterLab's look; images embedded)."""
    from nbconvert import HTMLExporter

    exporter = HTMLExporter(template_name="lab")
    nb.metadata["title"] = title
    body, _ = exporter.from_notebook_node(nb)
    return body


def index_html(pages: list[Page], fast: bool) -> str:
    """The book's first page: the notebooks in order with their time, goals and state."""
    rows = []
    for p in pages:
        goals = "".join(f"<li>{html.escape(g)}</li>" for g in p.goals)
        state = ("ran without error" if not p.errors else
                 "<b>errors</b>: " + html.escape("; ".join(p.errors)))
        rows.append(f'<section class="nb"><h2><a href="{p.name}.html">{html.escape(p.title)}'
                    f'</a></h2><p class="time">{html.escape(p.time or "time not stated")}</p>'
                    f'<ul>{goals}</ul><p class="state">executed in {p.seconds:.0f} s, {state}'
                    f'</p></section>')
    mode = ("fast mode (UDF_FAST=1: tiny networks, seconds of training)" if fast else
            "the full course")
    return (f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>udf: the course</title><style>body{{font-family:sans-serif;max-width:60em;"
            f"margin:2em auto;line-height:1.4}} .time{{color:#555}} .nb{{border-top:1px solid "
            f"#ddd}}</style></head><body><h1>udf: the course, executed</h1>"
            f"<p>UnDepthflow (Wang et al., AAAI 2019, <a href=\"https://arxiv.org/abs/1810.03654\">"
            f"arXiv:1810.03654</a>) rebuilt piece by piece. Every notebook below was run top to "
            f"bottom in {mode}.</p>{''.join(rows)}</body></html>\n")


def build(notebooks: list[Path], out: Path, fast: bool, log=print) -> list[Page]:
    """Execute ``notebooks`` in order and write their pages and ``index.html`` into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    pages = []
    for path in notebooks:
        log(f"book: executing {path.name}")
        start = time.monotonic()
        nb = execute(path)
        page = lesson_info(nb, path.stem)
        page.seconds, page.errors = time.monotonic() - start, error_outputs(nb)
        (out / f"{path.stem}.html").write_text(to_html(nb, page.title), encoding="utf-8")
        log(f"book: {path.stem}.html ({page.seconds:.0f} s"
            + (f", {len(page.errors)} error(s))" if page.errors else ")"))
        pages.append(page)
    (out / "index.html").write_text(index_html(pages, fast), encoding="utf-8")
    return pages


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("notebooks", nargs="*", type=Path,
                        help="notebooks to build (default: every NN_name.ipynb of notebooks/)")
    parser.add_argument("--out", type=Path, default=OUT, help=f"output folder (default {OUT})")
    args = parser.parse_args(argv)
    notebooks = args.notebooks or sorted(HERE.glob("[0-9][0-9]_*.ipynb"))
    start = time.monotonic()
    pages = build([p.resolve() for p in notebooks], args.out, os.environ.get("UDF_FAST") == "1")
    failed = [p.name for p in pages if p.errors]
    print(f"book: {len(pages)} pages and index.html in {args.out} "
          f"({time.monotonic() - start:.0f} s)")
    if failed:
        print(f"book: errors in {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
