"""The study interface as people play it: JupyterLab in headless Chromium, driven by Playwright.

The test starts JupyterLab on 127.0.0.1 on a copy of notebooks/05_user_study.ipynb with
``interactive = True`` (sessions and figures in a temporary folder), runs all cells, waits for the
interface, checks that it fits a 1280 x 720 window, clicks three frontiers on the map (checking
that the maps and the budget change each time) and plays on until the episode ends. The session
file must be saved and counted by Table I's loader with the notebook's own filter.

It prints the click-to-update times (never asserted: a timing must not fail CI) and saves its
screenshots under work/study_browser/. With ``MAPEXRL_RECORD_STUDY=1`` it also records them
(``study_click_max_s`` in results/benchmarks.json) and the screenshot after the third click
replaces figures/user_study_interface.png; without it a test run leaves every tracked file as
it was.

Chromium is the Debian package (``environment/setup_env.sh`` installs it when run as root with
apt); Playwright drives it through ``executable_path`` and never downloads a browser. Without
Chromium or Playwright the test is skipped, saying why. No wall-clock limit a busy machine can
hit: every wait is ten minutes.
"""
from __future__ import annotations

import json
import os
import platform
import secrets
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from mapexrl.config import REPO_ROOT

WAIT_MS = 3_600_000  # 60 min: generous, the test must not fail because the machine is busy
VIEWPORT = {"width": 1280, "height": 720}
SHOTS = REPO_ROOT / "work" / "study_browser"


def chromium_path() -> str | None:
    for name in ("chromium", "chromium-browser"):
        if path := shutil.which(name):
            return path
    return None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def lab(tmp_path):
    """JupyterLab on 127.0.0.1 serving ``tmp_path``, with a parameterised copy of notebook 05."""
    import nbformat
    from papermill.iorw import load_notebook_node
    from papermill.parameterize import parameterize_notebook
    nb = load_notebook_node(str(REPO_ROOT / "notebooks" / "05_user_study.ipynb"))
    params = {"interactive": True, "sessions_dir": str(tmp_path / "sessions"),
              "fig_dir": str(tmp_path / "figures"), "participant": "browser-test"}
    nbformat.write(parameterize_notebook(nb, params), tmp_path / "05_user_study.ipynb")
    settings = tmp_path / "lab-settings" / "@jupyterlab" / "apputils-extension"
    settings.mkdir(parents=True)
    (settings / "notification.jupyterlab-settings").write_text(
        json.dumps({"fetchNews": "false", "checkForUpdates": False}))
    port, token = _free_port(), secrets.token_hex(16)
    env = {**os.environ, "JUPYTERLAB_SETTINGS_DIR": str(tmp_path / "lab-settings"),
           "JUPYTERLAB_WORKSPACES_DIR": str(tmp_path / "lab-workspaces"),
           "JUPYTER_RUNTIME_DIR": str(tmp_path / "runtime"),
           "JUPYTER_DATA_DIR": str(tmp_path / "data"), "JUPYTER_CONFIG_DIR": str(tmp_path / "config"),
           "PYTHONHASHSEED": "0"}
    log = open(tmp_path / "jupyterlab.log", "w")
    proc = subprocess.Popen(
        [sys.executable, "-m", "jupyter", "lab", "--no-browser", "--ip=127.0.0.1", f"--port={port}",
         "--ServerApp.port_retries=0", "--allow-root", f"--IdentityProvider.token={token}",
         f"--ServerApp.root_dir={tmp_path}", "--LabApp.expose_app_in_browser=True"],
        cwd=tmp_path, env=env, stdout=log, stderr=subprocess.STDOUT)
    base = f"http://127.0.0.1:{port}"
    try:
        t = time.monotonic()
        while True:
            if proc.poll() is not None:
                pytest.fail(f"JupyterLab exited ({proc.returncode}): {(tmp_path / 'jupyterlab.log').read_text()[-2000:]}")
            try:
                urllib.request.urlopen(f"{base}/api/status?token={token}", timeout=5)
                break
            except OSError:
                if time.monotonic() - t > WAIT_MS / 1000:
                    pytest.fail(f"JupyterLab did not answer within {WAIT_MS // 60_000} minutes")
                time.sleep(0.5)
        yield {"url": f"{base}/lab/tree/05_user_study.ipynb?token={token}", "dir": tmp_path}
    finally:
        proc.terminate()
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            proc.kill()
        log.close()


def _tracked_changes() -> str:
    """What differs from the last commit in tracked files (``git status``), with the contents'
    hashes, so that a second change to an already modified file shows too."""
    out = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=REPO_ROOT,
                         capture_output=True, text=True).stdout
    paths = [line[3:] for line in out.splitlines() if not line.startswith(" D")]
    hashes = subprocess.run(["git", "hash-object", "--", *paths], cwd=REPO_ROOT,
                            capture_output=True, text=True).stdout if paths else ""
    return out + hashes


def _state(page) -> dict:
    return page.evaluate("""() => { const s = document.querySelector('.mx-app .mx-status');
        return s ? {state: s.dataset.state, choices: +s.dataset.choices, budget: +s.dataset.budget} : null; }""")


def _images(page) -> tuple[str, str]:
    return tuple(page.evaluate("""() => ['.mx-pred', '.mx-obs'].map(
        c => document.querySelector('.mx-app ' + c + ' image').getAttribute('href'))"""))


def _click_frontier(page, n_choices: int, pick: str = "first") -> tuple[float, int]:
    """Click one frontier dot on the observed map; returns (seconds until the screen shows the
    next decision or the end, frontier index)."""
    frs = page.locator(".mx-app .mx-obs g[data-frontier]")
    assert frs.count() > 0
    steps = [int(frs.nth(i).get_attribute("data-steps")) for i in range(frs.count())]
    k = 0 if pick == "first" else max(range(len(steps)), key=lambda i: steps[i])
    dot = page.locator(f".mx-app .mx-obs g[data-frontier='{k}'] .mx-dot")
    for _ in range(5):  # the notebook may still be laying out or scrolling: measure again
        # as a person scrolls: bring a dot outside the notebook's visible area to its middle
        dot.evaluate("""el => { const a = document.querySelector('.jp-NotebookPanel-notebook')
            .getBoundingClientRect(), b = el.getBoundingClientRect();
            if (b.top < a.top + 20 || b.bottom > a.bottom - 20) el.scrollIntoView({block: 'center'}); }""")
        box = dot.bounding_box()
        for _ in range(100):  # until a (smooth) scroll has come to rest
            page.wait_for_timeout(100)
            now = dot.bounding_box()
            if now == box:
                break
            box = now
        x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
        hit = page.evaluate("""([x, y]) => { const e = document.elementFromPoint(x, y);
            return e ? (e.id || e.tagName + '.' + e.getAttribute('class')) : 'nothing'; }""", [x, y])
        if hit.endswith(f"-{n_choices}-{k}-dot"):
            break
    assert hit.endswith(f"-{n_choices}-{k}-dot"), (hit, box)  # the dot is on top at its centre
    page.mouse.move(x, y)
    t = time.perf_counter()
    page.mouse.click(x, y)
    page.wait_for_function(
        """(n) => { const s = document.querySelector('.mx-app .mx-status');
            return s && +s.dataset.choices > n && s.dataset.state !== 'busy'; }""",
        arg=n_choices, timeout=WAIT_MS, polling="raf")
    return time.perf_counter() - t, k


def _record_benchmark(clicks: list[float]) -> None:
    """Merge study_click_max_s into results/benchmarks.json (other keys untouched) and the
    command beside it in results/benchmarks.meta.json."""
    out = REPO_ROOT / "results" / "benchmarks.json"
    results = json.loads(out.read_text()) if out.exists() else {}
    results["study_click_max_s"] = {
        "value": max(clicks), "target": "<= 2 s",
        "unit": (f"s, max click-to-update of {len(clicks)} clicks in JupyterLab / headless Chromium "
                 f"(first click {clicks[0]:.2f} s)")}
    out.write_text(json.dumps(results, indent=2, sort_keys=True) + "\n")
    meta_path = out.with_suffix(".meta.json")
    meta = json.loads(meta_path.read_text()) if meta_path.exists() else {}
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO_ROOT,
                            capture_output=True, text=True).stdout.strip()
    meta["study_browser"] = {
        "command": "MAPEXRL_RECORD_STUDY=1 python -m pytest -q tests/test_study_browser.py", "code_version": commit,
        "load_average_1min": round(os.getloadavg()[0], 2),  # other work on the machine meanwhile
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"}
    meta_path.write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")


def test_play_the_study_in_a_real_browser(lab):
    from mapexrl.pipeline import is_kth_data
    if not is_kth_data(None):   # without them notebook 05 plays generated plans with its own, untrained ensemble
        pytest.skip("no KTH maps here: the browser test plays Map 1 with the committed ensemble")
    browser_path = chromium_path()
    if browser_path is None:
        pytest.skip("Chromium not found: environment/setup_env.sh installs the Debian package "
                    "'chromium' when run as root with apt (or: apt-get install -y chromium)")
    sync_api = pytest.importorskip("playwright.sync_api",
                                   reason="Playwright missing: run environment/setup_env.sh")
    from mapexrl import user_study as us
    from mapexrl.pipeline import stage_paths
    from mapexrl.sources import maps_for

    SHOTS.mkdir(parents=True, exist_ok=True)
    committed = _tracked_changes()
    errors: list[str] = []
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=browser_path, headless=True)
        try:
            page = browser.new_page(viewport=VIEWPORT)
            page.set_default_timeout(WAIT_MS)
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(lab["url"])
            page.wait_for_function("""() => { const w = window.jupyterapp && window.jupyterapp.shell.currentWidget;
                const k = w && w.sessionContext && w.sessionContext.session && w.sessionContext.session.kernel;
                return k && w.sessionContext.isReady && k.status === 'idle'; }""")
            page.evaluate("() => window.jupyterapp.commands.execute('notebook:run-all-cells')")
            # the interface, or the first error of a cell
            page.wait_for_function("""() => document.querySelector(".mx-app .mx-status[data-state='ready']")
                || document.querySelector("[data-mime-type='application/vnd.jupyter.error']")""")
            err = page.locator("[data-mime-type='application/vnd.jupyter.error']")
            assert err.count() == 0, "a cell of notebook 05 failed: " + err.first.inner_text()[-3000:]
            # as the interface advises: the file browser hidden (Ctrl+B) for full-size maps
            page.evaluate("() => window.jupyterapp.commands.execute('application:toggle-left-area')")
            page.wait_for_function("() => !document.querySelector('#jp-left-stack') || "
                                   "document.querySelector('#jp-left-stack').offsetWidth === 0")
            page.evaluate("() => document.querySelector('.mx-app').scrollIntoView({block: 'start'})")
            page.wait_for_timeout(500)

            # one screen: the status bar and both maps visible in the 1280 x 720 window at once
            area = page.locator(".jp-NotebookPanel-notebook").bounding_box()
            for part in (".mx-status", ".mx-pred svg", ".mx-obs svg", "button.mx-stop"):
                b = page.locator(f".mx-app {part}").bounding_box()
                assert b["x"] >= area["x"] and b["y"] >= area["y"] - 1 \
                    and b["x"] + b["width"] <= area["x"] + area["width"] \
                    and b["y"] + b["height"] <= area["y"] + area["height"] + 1, (part, b, area)
            # readable numbers: >= 12 px as drawn (the font size times the map's on-screen scale)
            sizes = page.evaluate("""() => [...document.querySelectorAll('.mx-obs .mx-num')].map(t => {
                const svg = t.ownerSVGElement;
                return parseFloat(getComputedStyle(t).fontSize)
                    * svg.getBoundingClientRect().width / svg.viewBox.baseVal.width; })""")
            assert sizes and min(sizes) >= 12, sizes
            page.screenshot(path=str(SHOTS / "01_start.png"))

            page.evaluate("""() => { window.mxSeen = []; const app = document.querySelector('.mx-app');
                new MutationObserver(() => { const s = app.querySelector('.mx-status');
                    if (s) window.mxSeen.push(s.dataset.state + ': ' + s.innerText); })
                    .observe(app, {subtree: true, childList: true, characterData: true}); }""")
            clicks, budgets, images = [], [_state(page)["budget"]], [_images(page)]
            for i in range(3):  # three frontiers clicked on the map
                dt, _ = _click_frontier(page, i)
                clicks.append(dt)
                st = _state(page)
                assert st["choices"] == i + 1
                budgets.append(st["budget"])
                images.append(_images(page))
                if st["state"] == "over":
                    break
            assert all(b1 < b0 for b0, b1 in zip(budgets, budgets[1:])), budgets
            assert all(a[1] != b[1] for a, b in zip(images, images[1:])), "the observed map did not change"
            assert images[0][0] != images[-1][0], "the predicted map did not change"
            seen = page.evaluate("() => window.mxSeen")
            assert any(t.startswith("busy: ") and "Driving to frontier" in t for t in seen), seen
            # the hover highlight: the pointer rests on a frontier of the new decision
            if _state(page)["state"] == "ready":
                page.evaluate("() => document.querySelector('.mx-app').scrollIntoView({block: 'start'})")
                b = page.locator(".mx-app .mx-obs g[data-frontier='0'] .mx-dot").bounding_box()
                page.mouse.move(b["x"] + b["width"] / 2, b["y"] + b["height"] / 2)
                page.wait_for_function("""() => parseFloat(getComputedStyle(
                    document.querySelector(".mx-obs g[data-frontier='0'] .mx-dot")).r) > 6""")
            page.screenshot(path=str(SHOTS / "02_three_clicks.png"))

            # play on to the end (the farthest frontier each time: the budget goes quickly)
            while _state(page)["state"] != "over":
                dt, _ = _click_frontier(page, _state(page)["choices"], pick="farthest")
                clicks.append(dt)
                assert len(clicks) < 400
            page.screenshot(path=str(SHOTS / "03_end.png"))
            status = page.locator(".mx-app .mx-status").inner_text()
            assert "Episode over" in status and "Final reward" in status
            assert page.locator(".mx-app .mx-obs g[data-frontier]").count() == 0
            assert page.locator(".mx-app button.mx-stop").is_disabled()
            message = page.locator(".mx-app .mx-message").inner_text()
            assert "It counts in Table I" in message, message
        finally:
            browser.close()
    assert not errors, errors

    # the session is saved and Table I's loader counts it with the notebook's filter
    files = list((lab["dir"] / "sessions").glob("*.json"))
    assert len(files) == 1
    rec = json.loads(files[0].read_text())
    assert rec["predictor"] == "ensemble" and rec["participant"] == "browser-test"
    assert len(rec["choices"]) == len(clicks)
    smaps = us.study_maps(maps_for("test").maps)
    filt = us.table1_filter(smaps, predictor=stage_paths("paper", kth=True).predictor)
    rows = us.load_sessions(lab["dir"] / "sessions", table1=filt)
    assert list(rows["row"]) == ["Human (ours) R1"] and list(rows["map"]) == ["Map 1"]
    assert _tracked_changes() == committed, "playing changed committed files"
    if os.environ.get("MAPEXRL_RECORD_STUDY") == "1":
        shutil.copyfile(SHOTS / "02_three_clicks.png",
                        REPO_ROOT / "figures" / "user_study_interface.png")
        _record_benchmark(clicks)
    print(f"study clicks: {len(clicks)}, first {clicks[0]:.2f} s, max {max(clicks):.2f} s: "
          + ", ".join(f"{c:.2f}" for c in clicks))
