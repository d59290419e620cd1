"""The explorer notebook in a real browser.

JupyterLab runs headless on localhost (a free port, a random token, a temporary copy of
``notebooks/13_explorer.ipynb`` so nothing in the repository is written); Debian's Chromium
(``/usr/bin/chromium``, installed with ``apt-get install chromium``) is driven through
Playwright's Python API with a new, empty profile. Playwright never downloads a browser here:
only the ``playwright`` Python package is needed (never run ``playwright install``).

The test runs all cells from the Run menu, waits for the last cell, moves the explorer's delta
slider with the keyboard, and checks that the widget's figure changed and that no cell shows a
traceback. It is skipped (with the reason) only where Chromium or Playwright is missing.
"""
from __future__ import annotations

import json
import os
import secrets
import shutil
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
NOTEBOOK = ROOT / "notebooks" / "13_explorer.ipynb"
CHROMIUM = Path("/usr/bin/chromium")
LAUNCH_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
               "--disable-background-networking", "--disable-component-update",
               "--disable-sync"]
#: Seconds to wait for the server, for the run of all cells, and for a widget update.
SERVER_TIMEOUT, RUN_TIMEOUT, UPDATE_TIMEOUT = 40, 75, 20
STDERR = '.jp-RenderedText[data-mime-type="application/vnd.jupyter.stderr"]'
FIGURE = ".widget-interact .widget-output img"
#: Settings of a fresh JupyterLab profile: no news, no update check, no autosave, and every
#: cell kept in the page (JupyterLab 4 otherwise renders only the cells near the viewport).
LAB_SETTINGS = {
    "@jupyterlab/apputils-extension/notification.jupyterlab-settings":
        {"fetchNews": "false", "checkForUpdates": False},
    "@jupyterlab/docmanager-extension/plugin.jupyterlab-settings": {"autosave": False},
    "@jupyterlab/notebook-extension/tracker.jupyterlab-settings": {"windowingMode": "none"},
}
#: True once the page holds all ``n`` cells (a notebook is attached to the page gradually).
ALL_CELLS = "n => document.querySelectorAll('.jp-NotebookPanel .jp-Cell').length === n"
#: True once every code cell shows an execution count ``[n]`` (none pending ``[*]``).
ALL_EXECUTED = """n => {
  const prompts = [...document.querySelectorAll('.jp-CodeCell .jp-InputPrompt')];
  return prompts.length === n && prompts.every(p => /\\[\\d+\\]/.test(p.textContent));
}"""

if not CHROMIUM.is_file():
    pytest.skip(f"{CHROMIUM} not found: install Debian's browser with `apt-get install -y "
                f"chromium` to run the real-browser test", allow_module_level=True)
sync_api = pytest.importorskip(
    "playwright.sync_api",
    reason="the Python package playwright is not installed (pip install playwright; the "
           "browser is Debian's chromium, never `playwright install`)")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _get(url: str, token: str) -> int:
    req = urllib.request.Request(url, headers={"Authorization": f"token {token}"})
    with urllib.request.urlopen(req, timeout=5) as response:
        return response.status


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """A JupyterLab server on a copy of the explorer; yields ``(base_url, token)``."""
    tmp = tmp_path_factory.mktemp("lab")
    work, settings = tmp / "work", tmp / "settings"
    (work / "notebooks").mkdir(parents=True)
    shutil.copy(NOTEBOOK, work / "notebooks" / NOTEBOOK.name)
    for name, values in LAB_SETTINGS.items():
        path = settings / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(values))
    env = dict(os.environ, UDF_FAST="1", JUPYTER_CONFIG_DIR=str(tmp / "config"),
               JUPYTER_DATA_DIR=str(tmp / "data"), JUPYTER_RUNTIME_DIR=str(tmp / "runtime"),
               IPYTHONDIR=str(tmp / "ipython"))
    env.pop("MPLBACKEND", None)
    port, token = _free_port(), secrets.token_hex(16)
    log = tmp / "jupyterlab.log"
    cmd = [sys.executable, "-m", "jupyterlab", "--no-browser", "--ServerApp.ip=127.0.0.1",
           f"--ServerApp.port={port}", "--ServerApp.port_retries=0",
           f"--IdentityProvider.token={token}", f"--ServerApp.root_dir={work}",
           f"--LabApp.user_settings_dir={settings}", f"--LabApp.workspaces_dir={tmp / 'ws'}",
           "--LabApp.news_url=", "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate",
           "--LabApp.extension_manager=readonly"]
    if hasattr(os, "geteuid") and os.geteuid() == 0:   # containers and CI often run as root
        cmd.append("--allow-root")
    with open(log, "wb") as out:
        proc = subprocess.Popen(cmd, cwd=work, env=env, stdout=out, stderr=subprocess.STDOUT)
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + SERVER_TIMEOUT
        while True:
            if proc.poll() is not None:
                pytest.fail(f"JupyterLab exited with {proc.returncode}:\n{log.read_text()}")
            try:
                if _get(f"{base}/api/status", token) == 200:
                    break
            except (urllib.error.URLError, ConnectionError, TimeoutError):
                pass
            if time.monotonic() > deadline:
                pytest.fail(f"JupyterLab not up after {SERVER_TIMEOUT} s:\n{log.read_text()}")
            time.sleep(0.5)
        yield base, token
    finally:
        try:   # a clean shutdown also stops the kernel
            req = urllib.request.Request(f"{base}/api/shutdown", method="POST",
                                         headers={"Authorization": f"token {token}"})
            urllib.request.urlopen(req, timeout=5).close()
        except (urllib.error.URLError, ConnectionError, TimeoutError):
            pass
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _wait(page, condition: str, arg: int, what: str, timeout: float = RUN_TIMEOUT) -> None:
    """``page.wait_for_function`` that fails with the notebook's state (prompts, cells)."""
    try:
        page.wait_for_function(condition, arg=arg, timeout=timeout * 1000)
    except sync_api.TimeoutError:
        prompts = page.locator(".jp-CodeCell .jp-InputPrompt").all_text_contents()
        cells = page.locator(".jp-NotebookPanel .jp-Cell").count()
        pytest.fail(f"{what} not reached in {timeout} s: {cells} cells on the page, prompts "
                    f"{prompts}, tracebacks {_tracebacks(page)}")


#: True once some code cell is queued ``[*]`` or has run ``[n]``.
ANY_STARTED = """() => [...document.querySelectorAll('.jp-CodeCell .jp-InputPrompt')]
  .some(p => /\\[(\\*|\\d+)\\]/.test(p.textContent))"""


def _run_all(page, tries: int = 3) -> None:
    """Run > Run All Cells, as a student would. A click that lands while JupyterLab is still
    wiring the menu or the kernel is lost silently, so the click is repeated (up to ``tries``
    times) until some cell is seen queued or executed."""
    for attempt in range(tries):
        page.locator(".lm-MenuBar-item", has_text="Run").first.click()
        page.locator('.lm-Menu-item[data-command="runmenu:run-all"]').click()
        try:
            page.wait_for_function(ANY_STARTED, timeout=15_000)
            return
        except sync_api.TimeoutError:
            page.keyboard.press("Escape")
    pytest.fail(f"Run All Cells started no cell after {tries} tries; tracebacks {_tracebacks(page)}")


def _tracebacks(page) -> list[str]:
    """The texts of every stderr / error output that holds a traceback."""
    return [t for t in page.locator(STDERR).all_inner_texts() if "Traceback" in t]


def _wait_for_new_src(page, old: str, timeout: float) -> str | None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        srcs = page.locator(FIGURE).evaluate_all("els => els.map(e => e.src)")
        if srcs and srcs[0] != old:
            return srcs[0]
        page.wait_for_timeout(200)
    return None


def test_explorer_runs_and_its_slider_redraws_the_figure(lab, tmp_path):
    base, token = lab
    started = time.monotonic()
    with sync_api.sync_playwright() as pw:
        context = pw.chromium.launch_persistent_context(
            str(tmp_path / "profile"), executable_path=str(CHROMIUM), headless=True,
            args=LAUNCH_ARGS, viewport={"width": 1500, "height": 1000})
        try:
            page = context.pages[0] if context.pages else context.new_page()
            page.set_default_timeout(RUN_TIMEOUT * 1000)
            page.goto(f"{base}/lab/tree/notebooks/{NOTEBOOK.name}?token={token}")
            cells = json.loads(NOTEBOOK.read_text())["cells"]
            _wait(page, ALL_CELLS, len(cells), "all cells on the page")
            page.locator('.jp-Notebook-ExecutionIndicator[data-status="idle"]').wait_for()
            _run_all(page)
            _wait(page, ALL_EXECUTED, sum(c["cell_type"] == "code" for c in cells),
                  "every code cell executed")
            page.locator('.jp-Notebook-ExecutionIndicator[data-status="idle"]').wait_for()
            figure = page.locator(FIGURE).first
            figure.scroll_into_view_if_needed()
            figure.wait_for()
            assert not _tracebacks(page), "a cell shows an error:\n" + "\n".join(_tracebacks(page))

            # Move the delta slider by two steps with the keyboard (fires on release: the
            # sliders have continuous_update=False).
            before_src = figure.get_attribute("src")
            assert before_src and before_src.startswith("data:image/png"), before_src
            before_png = figure.screenshot()
            slider = page.locator(".widget-interact .widget-hslider", has_text="δ (px)").first
            slider.scroll_into_view_if_needed()
            handle = slider.locator(".noUi-handle").first
            handle.focus()
            page.keyboard.press("ArrowRight")
            page.keyboard.press("ArrowRight")
            after_src = _wait_for_new_src(page, before_src, UPDATE_TIMEOUT)
            assert after_src is not None, "the figure did not change after moving the slider"
            assert slider.locator(".widget-readout").inner_text().strip() == "3.50"
            assert page.locator(FIGURE).first.screenshot() != before_png
            assert not _tracebacks(page), "an update shows an error:\n" + "\n".join(
                _tracebacks(page))
        finally:
            context.close()
    assert time.monotonic() - started < 120, "the browser test took longer than 120 s"
