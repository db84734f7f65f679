"""End-to-end browser tests: every notebook in JupyterLab, in headless Debian chromium.

Run alone with ``pytest -m browser tests/test_browser.py``. Needs the Debian
``chromium`` package (``scripts/setup.sh --browser`` installs it) and Playwright for
Python; Playwright's own browser download is never used. Skipped when chromium is
missing, unless ``LRBO_REQUIRE_BROWSER=1`` (set by ``.ci/run``), which turns the skip
into a failure.

For each notebook the suite (1) starts JupyterLab headless on 127.0.0.1 with a copy of
``notebooks/`` (so that the committed notebooks stay output-free) and a random token
(an empty token would let any local process run code in the test server; the pages are
opened with ``?token=`` and the API is called with it), (2) opens it with
``?reset``, waits for the kernel to be ``Idle`` and runs all cells, (3) saves it and
checks through the contents API that every code cell ran and none has an error output,
(4) checks by pixel statistics that a 3D view shows geometry (base ROI green, model
orange), polling until it does, and (5) writes screenshots to ``figures/browser/``.
The calibration notebook also moves one widget and waits for the result table to change.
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
import urllib.request
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.browser

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted(p.name for p in (ROOT / "notebooks").glob("*.ipynb"))
SHOTS = ROOT / "figures" / "browser"
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                 "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync"]
#: environment variables that would make lrbo_lib.viz pick static images
STATIC_ENV = ("PYTEST_CURRENT_TEST", "CI", "PYVISTA_OFF_SCREEN", "LRBO_VIZ_STATIC",
              "MPLBACKEND")
RUN_TIMEOUT_S = 420


def _require_browser():
    if CHROMIUM is None:
        msg = "Debian chromium not installed (apt-get install chromium)"
        if os.environ.get("LRBO_REQUIRE_BROWSER") == "1":
            pytest.fail(msg)
        pytest.skip(msg)
    pytest.importorskip("playwright.sync_api")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _get_json(url: str, token: str | None):
    headers = {"Authorization": f"token {token}"} if token else {}
    with urllib.request.urlopen(urllib.request.Request(url, headers=headers), timeout=10) as r:
        return json.loads(r.read().decode())


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """A JupyterLab server on 127.0.0.1 serving a copy of notebooks/, protected by a random
    token; yields (base URL, root folder, token)."""
    _require_browser()
    root = tmp_path_factory.mktemp("lab")
    for name in NOTEBOOKS:
        shutil.copy(ROOT / "notebooks" / name, root / name)
    port = _free_port()
    token = secrets.token_hex(24)
    env = {k: v for k, v in os.environ.items() if k not in STATIC_ENV}
    env["VTK_DEFAULT_OPENGL_WINDOW"] = "vtkEGLRenderWindow"
    env["JUPYTER_CONFIG_DIR"] = str(root / ".jupyter")  # no user settings leak in
    # the IdentityProvider.token default reads JUPYTER_TOKEN: unlike --IdentityProvider.token=
    # on the command line, the environment is not world-readable in /proc/<pid>/cmdline
    env["JUPYTER_TOKEN"] = token
    env.pop("JUPYTER_TOKEN_FILE", None)
    labconfig = root / ".jupyter" / "labconfig"
    labconfig.mkdir(parents=True)
    (labconfig / "page_config.json").write_text(json.dumps({
        "buildCheck": False, "buildAvailable": False,
        "disabledExtensions": {"@jupyterlab/apputils-extension:announcements": True}}))
    log = open(root / "lab.log", "w")
    proc = subprocess.Popen(
        [sys.executable, "-m", "jupyterlab", "--no-browser", "--allow-root",
         "--ip=127.0.0.1", f"--port={port}",
         f"--ServerApp.root_dir={root}", "--LabApp.news_url=None",
         "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate"],
        cwd=root, env=env, stdout=log, stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"
    deadline = time.time() + 90
    while True:
        try:
            _get_json(f"{url}/api/status", token)
            break
        except OSError:
            if proc.poll() is not None or time.time() > deadline:
                log.close()
                raise RuntimeError("JupyterLab did not start:\n"
                                   + (root / "lab.log").read_text()[-3000:])
            time.sleep(0.5)
    try:
        yield url, root, token
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
        log.close()


@pytest.fixture(scope="module")
def browser(lab):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True)
        try:
            yield b
        finally:
            b.close()


def _pixel_stats(png: bytes) -> dict:
    """Share of non-background, green (ROI) and orange (model) pixels in a PNG."""
    import io

    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    colours, counts = np.unique(img[::4, ::4].reshape(-1, 3), axis=0, return_counts=True)
    bg = colours[np.argmax(counts)]  # the commonest colour (a title may sit in a corner)
    non_bg = np.abs(img - bg).sum(-1) > 40
    green = (g > 150) & (r < 120) & (b < 120)          # limegreen (50, 205, 50)
    orange = (r > 200) & (g > 100) & (g < 180) & (b < 60)  # darkorange (255, 140, 0)
    return {"non_background": float(non_bg.mean()), "green": float(green.mean()),
            "orange": float(orange.mean()), "distinct": int(len(np.unique(
                img[::4, ::4].reshape(-1, 3) // 16, axis=0)))}


def _view_shows_geometry(s: dict, kind: str = "scan") -> bool:
    """``kind`` "scan": a scan with the green ROI and the orange model (the default);
    "any": any drawn geometry (a notebook whose metadata sets ``lrbo.browser_view``)."""
    drawn = s["non_background"] > 0.02 and s["distinct"] > 8
    return drawn and (kind == "any" or (s["green"] > 0.0005 and s["orange"] > 0.0005))


def _run_all(page, url, name, token):
    page.goto(f"{url}/lab/tree/{name}?reset&token={token}", wait_until="domcontentloaded")
    page.wait_for_selector(".jp-Notebook", timeout=90_000)
    page.wait_for_function(  # the status bar (its text, visible or for screen readers)
        """() => { const s = document.querySelector('#jp-main-statusbar');
                   return s && s.textContent.includes('| Idle'); }""",
        timeout=120_000, polling=500)
    page.get_by_role("menuitem", name="Run", exact=True).click()
    page.get_by_text("Run All Cells", exact=True).click()
    # done = every code cell has an execution count and none is queued or running
    page.wait_for_function(
        """() => {
            const prompts = [...document.querySelectorAll('.jp-CodeCell .jp-InputPrompt')];
            return prompts.length > 0 && prompts.every(p => /\\[\\d+\\]/.test(p.textContent));
        }""", timeout=RUN_TIMEOUT_S * 1000, polling=1000)


def _ran(nb) -> list | None:
    """The code cells of notebook JSON ``nb`` if every one has an execution count."""
    code = [c for c in nb["cells"] if c["cell_type"] == "code"]
    return code if code and all(c.get("execution_count") for c in code) else None


def _saved_outputs(page, url, name, token, root):
    """Save the notebook and read it back through the contents API (retrying the save:
    a key press can land in a 3D view's iframe instead of the notebook).

    The API is read only once the save has finished on disk (no intermediate ``.~NAME``
    file, the file parses and has every execution count): jupyter_server takes an
    intermediate file seen by a concurrent read for a failed write and "recovers" it,
    renaming the notebook to NAME.invalid under the running save."""
    for attempt in range(4):
        save = page.locator(".jp-NotebookPanel-toolbar [data-command='docmanager:save']")
        if save.count():
            save.first.click()
        else:
            page.locator(".jp-Notebook").first.click(position={"x": 5, "y": 5})
            page.keyboard.press("Control+s")
        deadline = time.time() + 15
        while time.time() < deadline:
            time.sleep(0.5)
            try:
                if (root / f".~{name}").exists() or not _ran(json.loads((root / name).read_text())):
                    continue
                nb = _get_json(f"{url}/api/contents/{name}?content=1", token)["content"]
            except (OSError, ValueError):  # a file being written, or a 400 from the server
                continue
            code = _ran(nb)
            if code:
                return code
    raise AssertionError(f"{name}: saved notebook lacks execution counts after 4 saves")


def _find_view(page, timeout_s=90, scope=".jp-OutputArea-output", kind="scan"):
    """Poll the 3D views (trame iframes) until one shows geometry; return (element, stats)."""
    deadline = time.time() + timeout_s
    stats = {}
    while time.time() < deadline:
        from playwright.sync_api import Error as PlaywrightError

        for el in page.query_selector_all(f"{scope} iframe"):
            try:  # a view being replaced (widget re-run) may detach under our feet
                el.scroll_into_view_if_needed(timeout=5_000)
                box = el.bounding_box()
                if not box or box["width"] < 100 or box["height"] < 100:
                    continue
                stats = _pixel_stats(el.screenshot(timeout=10_000))
            except PlaywrightError:
                continue
            if _view_shows_geometry(stats, kind):
                return el, stats
        time.sleep(1.0)
    raise AssertionError(f"no 3D view with geometry within {timeout_s} s; last stats {stats}")


def test_server_requires_the_token(lab):
    """The test server is not open to other local processes: no token, no access."""
    import urllib.error

    url, _, token = lab
    assert len(token) >= 32
    for bad in (None, "0" * len(token)):
        with pytest.raises(urllib.error.HTTPError) as exc:
            _get_json(f"{url}/api/contents", bad)
        assert exc.value.code in (401, 403)
    assert isinstance(_get_json(f"{url}/api/contents", token), dict)


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_notebook_in_browser(lab, browser, name):
    url, root, token = lab
    SHOTS.mkdir(parents=True, exist_ok=True)
    stem = Path(name).stem
    page = browser.new_page(viewport={"width": 1400, "height": 1000})
    try:
        _run_all(page, url, name, token)
        code = _saved_outputs(page, url, name, token, root)
        errors = [o for c in code for o in c.get("outputs", []) if o["output_type"] == "error"]
        assert not errors, f"{name}: error output {errors[0]['ename']}: {errors[0]['evalue']}"
        meta = json.loads((ROOT / "notebooks" / name).read_text()).get("metadata", {})
        kind = meta.get("lrbo", {}).get("browser_view", "scan")  # scan | any | none
        if kind != "none":  # "none": a notebook without 3D views (matplotlib only)
            view, stats = _find_view(page, kind=kind)
            view.screenshot(path=str(SHOTS / f"{stem}_view.png"))
        if stem.endswith("calibration"):
            _move_widget(page, stem)
        page.screenshot(path=str(SHOTS / f"{stem}.png"), full_page=False)
    finally:
        page.close()


def _move_widget(page, stem):
    """Change the method dropdown of the calibration panel; the table must change."""
    panel = page.locator(".lrbo-calibration-panel").first
    panel.scroll_into_view_if_needed()
    table = panel.locator(".lrbo-result-table")
    before = table.inner_text()
    select = panel.locator("select").nth(1)  # capture, method, detector
    current = select.input_value()
    target = "fpfh-ransac" if current != "fpfh-ransac" else "yaw-search"
    select.select_option(target)
    page.wait_for_function(
        """([sel, before]) => {
            const t = document.querySelector(sel);
            return t && t.innerText !== before;
        }""", arg=[".lrbo-calibration-panel .lrbo-result-table", before], timeout=120_000,
        polling=500)
    after = table.inner_text()
    assert target in after and after != before
    _find_view(page, scope=".lrbo-calibration-panel")  # the view was rebuilt and shows it
    panel.screenshot(path=str(SHOTS / f"{stem}_panel_{target}.png"))
    select.select_option(current)
    page.wait_for_function(
        """([sel, t]) => { const e = document.querySelector(sel); return e && e.innerText.includes(t); }""",
        arg=[".lrbo-calibration-panel .lrbo-result-table", current], timeout=120_000,
        polling=500)
    _find_view(page, scope=".lrbo-calibration-panel")
